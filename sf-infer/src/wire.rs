//! The serial protocol between a host and a device running `sf-infer` (spec:
//! `docs/PROTOCOL.md`). Both sides use these types, so they cannot drift.
//!
//! A frame is `COBS(postcard(message) ‖ CRC-32(postcard(message)))` followed by one `0x00`
//! delimiter. The CRC is the blob's CRC-32 (ISO-HDLC), little-endian. A frame is at most
//! [`MAX_FRAME`] bytes including the delimiter; [`FrameReader`] discards longer ones.
//!
//! ```text
//! host → device: Ping | SetTask { w } | Observe { seq, obs } | SetMode { folded } | GetStats
//! device → host: Ready { .. } | Pong | TaskSet { ticks } | Action { seq, action, policy, q, ticks }
//!                | Error { seq, code } | Stats { .. }
//! ```

use heapless::Vec;
use postcard::ser_flavors::{crc::CrcModifier, Cobs, Slice};
use serde::{Deserialize, Serialize};

use crate::blob::CRC32;
use crate::capacity::{MAX_FEATURES, MAX_INPUTS};
use crate::error::{Error, Result};

/// The longest frame on the link, delimiter included. The longest message is `SetTask` or
/// `Observe` at capacity (32 or 64 int16 values, ≤ 3 bytes each as varints), plus the CRC and
/// COBS overhead.
pub const MAX_FRAME: usize = 256;

/// `seq` of an [`DeviceMsg::Error`] answering a frame that could not be read at all.
pub const SEQ_UNKNOWN: u32 = 0;

/// Host → device.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum HostMsg {
    /// Liveness check; answered by [`DeviceMsg::Pong`].
    Ping,
    /// Sets (and folds) the task: raw int16 w with the blob's `w_frac_bits`. Answered by
    /// [`DeviceMsg::TaskSet`] or an error; on error the previous task stays.
    SetTask {
        /// The task weights.
        w: Vec<i16, MAX_FEATURES>,
    },
    /// One observation (raw int16, the blob's `obs_frac_bits`); answered by
    /// [`DeviceMsg::Action`]. `seq` must not be [`SEQ_UNKNOWN`].
    Observe {
        /// Echoed in the answer.
        seq: u32,
        /// The observation.
        obs: Vec<i16, MAX_INPUTS>,
    },
    /// Chooses the folded (default) or unfolded decision path; answered by `Pong`.
    SetMode {
        /// `true`: `Model::gpi_folded`; `false`: `Model::gpi`.
        folded: bool,
    },
    /// Asks for [`DeviceMsg::Stats`].
    GetStats,
}

/// Device → host.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeviceMsg {
    /// Sent once at boot after the blob validated.
    Ready {
        /// Model kind byte (0 tabular, 1 MLP).
        kind: u8,
        /// P.
        policies: u8,
        /// A.
        actions: u8,
        /// d: the length `SetTask` must have.
        features: u8,
        /// The length `Observe` must have (0 for tabular).
        inputs: u8,
        /// The CRC-32 stored in the blob, to tell which model is flashed.
        blob_crc: u32,
    },
    /// Answer to `Ping` and `SetMode`.
    Pong,
    /// The task was set; `ticks` is what folding it cost.
    TaskSet {
        /// SysTick ticks spent in `fold_task`.
        ticks: u32,
    },
    /// The GPI decision for `Observe { seq, .. }`.
    Action {
        /// The observation's seq.
        seq: u32,
        /// The chosen action.
        action: u8,
        /// The source policy that attains it.
        policy: u8,
        /// Its Q value, raw, with the blob's `psi_frac_bits + w_frac_bits` fractional bits.
        q: i64,
        /// SysTick ticks spent in the decision.
        ticks: u32,
    },
    /// A request failed; `code` is [`Error::code`]. `seq` is the request's, or
    /// [`SEQ_UNKNOWN`] when the frame could not be read.
    Error {
        /// The failed request's seq.
        seq: u32,
        /// The error code.
        code: u8,
    },
    /// Counters since boot.
    Stats {
        /// Deepest stack use seen, by stack painting.
        stack_peak_bytes: u32,
        /// Frames decoded successfully.
        frames_ok: u32,
        /// Frames rejected (bad COBS, CRC, length or content).
        frames_bad: u32,
        /// Decisions made.
        decisions: u32,
    },
}

/// Encodes `msg` as one frame, delimiter included, into `buf`; returns the bytes used.
pub fn encode<'b, T: Serialize>(msg: &T, buf: &'b mut [u8]) -> Result<&'b [u8]> {
    let cobs = Cobs::try_new(Slice::new(buf)).map_err(|_| Error::FrameOverflow)?;
    let out = postcard::serialize_with_flavor(msg, CrcModifier::new(cobs, CRC32.digest()))
        .map_err(|_| Error::FrameOverflow)?;
    Ok(out)
}

/// Decodes one frame **without** its delimiter, in place (COBS decoding rewrites `frame`).
///
/// Errors: [`Error::FrameEncoding`] (not COBS), [`Error::FrameCrc`] (CRC mismatch, including
/// frames too short to hold one), [`Error::FrameMalformed`] (unknown tag, bad field, a vector
/// over capacity, or unused bytes).
pub fn decode<'f, T: Deserialize<'f>>(frame: &'f mut [u8]) -> Result<T> {
    let n = cobs::decode_in_place(frame).map_err(|_| Error::FrameEncoding)?;
    let data = frame.get(..n).ok_or(Error::FrameEncoding)?;
    let split = n.checked_sub(4).ok_or(Error::FrameCrc)?;
    let (body, crc) = data.split_at(split);
    let stored = u32::from_le_bytes([crc_byte(crc, 0), crc_byte(crc, 1), crc_byte(crc, 2), crc_byte(crc, 3)]);
    if CRC32.checksum(body) != stored {
        return Err(Error::FrameCrc);
    }
    match postcard::take_from_bytes::<T>(body) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(Error::FrameMalformed),
    }
}

fn crc_byte(crc: &[u8], i: usize) -> u8 {
    crc.get(i).copied().unwrap_or(0)
}

/// Collects bytes into frames at each `0x00` delimiter, in a fixed buffer of `N` bytes.
///
/// A frame longer than `N` is discarded up to its delimiter and reported once as
/// [`Error::FrameOverflow`]; nothing is lost after it.
#[derive(Debug, Clone)]
pub struct FrameReader<const N: usize = MAX_FRAME> {
    buf: [u8; N],
    len: usize,
    overflowed: bool,
}

/// What one byte did to a [`FrameReader`].
#[derive(Debug, PartialEq, Eq)]
pub enum Push<'a> {
    /// The frame is not complete yet.
    Pending,
    /// A complete frame (without its delimiter), ready for [`decode`].
    Frame(&'a mut [u8]),
    /// A frame was longer than the buffer and has been dropped.
    Overflow,
}

impl<const N: usize> FrameReader<N> {
    /// An empty reader.
    pub const fn new() -> Self {
        FrameReader { buf: [0; N], len: 0, overflowed: false }
    }

    /// Feeds one byte. Empty frames (two delimiters in a row) are skipped.
    pub fn push(&mut self, byte: u8) -> Push<'_> {
        if byte == 0 {
            let (len, overflowed) = (self.len, self.overflowed);
            self.len = 0;
            self.overflowed = false;
            return match (overflowed, len) {
                (true, _) => Push::Overflow,
                (false, 0) => Push::Pending,
                (false, n) => match self.buf.get_mut(..n) {
                    Some(f) => Push::Frame(f),
                    None => Push::Overflow,
                },
            };
        }
        match self.buf.get_mut(self.len) {
            Some(slot) if !self.overflowed => {
                *slot = byte;
                self.len += 1;
            }
            _ => self.overflowed = true,
        }
        Push::Pending
    }
}

impl<const N: usize> Default for FrameReader<N> {
    fn default() -> Self {
        Self::new()
    }
}
