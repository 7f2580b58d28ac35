//! The serial protocol between a host and a device running `sf-infer` (spec:
//! `docs/PROTOCOL.md`). Both sides use these types, so they cannot drift.
//!
//! A frame is `COBS(postcard(message) ‖ CRC-32(postcard(message)))` followed by one `0x00`
//! delimiter. The CRC is the blob's CRC-32 (ISO-HDLC), little-endian. A frame is at most
//! [`MAX_FRAME`] bytes including the delimiter: [`encode`] writes no longer one, and a
//! [`FrameReader`]`<MAX_FRAME>` discards longer ones (it takes at most `MAX_FRAME − 1` bytes
//! before the delimiter).
//!
//! ```text
//! host → device: Ping | SetTask { w } | Observe { seq, obs } | SetMode { folded } | GetStats
//!                | BeginUpdate { len, crc, seq } | Chunk { offset, bytes } | Commit | Abort
//! device → host: Ready { protocol, .. } | Pong | TaskSet { ticks }
//!                | Action { seq, action, policy, q, ticks } | Error { seq, code } | Stats { .. }
//!                | Ack { offset } | Committed { slot_seq, blob_crc, task_kept }
//!                | ContinuousAction { seq, action, policy, q, eps_argmax, ticks }
//! ```
//!
//! The protocol's version is [`PROTOCOL_VERSION`]; `Ready` carries it as its first field, and
//! [`ready_protocol`] reads it from any version's `Ready` (version 1 had none), so a host tells a
//! device of another version by number instead of misreading it.

use cobs::{EncoderState, PushResult};
use heapless::Vec;
use postcard::ser_flavors::Flavor;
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

/// The version of this protocol, sent first in [`DeviceMsg::Ready`]. Version 1 had no update
/// messages and no version field; version 2 added both; version 3 added
/// [`DeviceMsg::ContinuousAction`] (`docs/PROTOCOL.md`).
pub const PROTOCOL_VERSION: u16 = 3;

/// The most blob bytes one [`HostMsg::Chunk`] carries. Frames could carry up to 241 (with the
/// tag, a 5-byte offset, a 2-byte length, the CRC and the COBS overhead within [`MAX_FRAME`]);
/// 128 keeps a `Chunk` no larger than an `Observe` of 64 values, so `HostMsg` and the stack
/// frames that hold one do not grow on the 16 KiB-RAM micro:bit.
pub const CHUNK_MAX: usize = 128;

mod ser;

/// Host → device. Its `Serialize` is written out in `ser` (the same bytes as postcard's derive).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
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
    /// Opens an update of the slot that is not serving (`docs/PARTITION.md`): erases it and
    /// expects `len` blob bytes. Answered by `Ack { offset: 0 }`; a new `BeginUpdate` restarts.
    BeginUpdate {
        /// Bytes of the blob to come.
        len: u32,
        /// CRC-32/ISO-HDLC of those bytes, checked at `Commit`.
        crc: u32,
        /// The new slot's sequence number: above the serving slot's, or 0 for "one above".
        seq: u32,
    },
    /// Blob bytes at `offset` (from the blob's first byte), which must be the next byte
    /// expected; answered by `Ack { offset: offset + bytes.len() }`. The frame's CRC-32 is
    /// the chunk's integrity check.
    Chunk {
        /// Where `bytes` go in the blob.
        offset: u32,
        /// At most [`CHUNK_MAX`] bytes.
        bytes: Vec<u8, CHUNK_MAX>,
    },
    /// Validates the received blob as boot would, then writes the slot's header (making it
    /// the one boot serves) and switches to it; answered by [`DeviceMsg::Committed`].
    Commit,
    /// Abandons the open update (the old model keeps serving); answered by `Pong`.
    Abort,
}

/// Device → host. Its `Serialize` is written out in `ser` (the same bytes as postcard's derive).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub enum DeviceMsg {
    /// Sent once at boot after the blob validated.
    Ready {
        /// [`PROTOCOL_VERSION`]: the first field of `Ready` in every version from 2 on.
        protocol: u16,
        /// Model kind byte ([`crate::ModelKind`]): 0 tabular, 1 MLP, 2 MLP with int16 heads,
        /// 3 universal (USFA; served only by a build with sf-infer's feature `universal`),
        /// 4 continuous (answers `Observe` with `ContinuousAction`; feature `continuous`).
        kind: u8,
        /// P.
        policies: u8,
        /// A (for a continuous model: its basis functions, 6).
        actions: u8,
        /// d: the length `SetTask` must have.
        features: u8,
        /// The length `Observe` must have (0 for tabular).
        inputs: u8,
        /// The CRC-32 stored in the blob, to tell which model is flashed.
        blob_crc: u32,
        /// The serving slot's sequence number (0 for an embedded blob): an update takes a
        /// higher one.
        slot_seq: u32,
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
    /// An update step succeeded: `offset` blob bytes have been received (and written).
    Ack {
        /// The next offset the update expects.
        offset: u32,
    },
    /// `Commit` succeeded: the new slot is written, valid, and serving.
    Committed {
        /// Its sequence number.
        slot_seq: u32,
        /// Its blob's own CRC (the blob's last 4 bytes), as `Ready` reports it.
        blob_crc: u32,
        /// `true` if the task set before was folded again for the new model; `false` if the
        /// new model's dims differ (or no task was set), so `SetTask` must come first.
        task_kept: bool,
    },
    /// The decision of a continuous model (module `continuous`, feature `continuous`) for
    /// `Observe { seq, .. }`.
    ContinuousAction {
        /// The observation's seq.
        seq: u32,
        /// The action, Q12 per dimension (4096 is 1.0), inside the box `[−1, 1]²`.
        action: [i16; 2],
        /// The source policy whose box maximum it is.
        policy: u8,
        /// Its Q value, raw, with the blob's `psi_frac_bits + w_frac_bits` fractional bits.
        q: i64,
        /// The decision's certificate in the same units: `q` is within `eps_argmax` of the
        /// model's maximum over the box and the policies.
        eps_argmax: i64,
        /// SysTick ticks spent in the decision.
        ticks: u32,
    },
}

/// The protocol version of a device whose `Ready` frame (without its delimiter) is `frame`:
/// 1 for a version-1 `Ready` (which had no version field), else its first field. `None` if
/// the frame is no `Ready` of any version. Decodes in place, like [`decode`].
///
/// A version-1 `Ready` is recognised by decoding it completely in the old layout, which never
/// succeeds on a later `Ready` (one more field after it is left over); only then is the first
/// field read as the version.
pub fn ready_protocol(frame: &mut [u8]) -> Option<u16> {
    #[derive(Deserialize)]
    enum ReadyV1 {
        #[allow(dead_code)]
        Ready { kind: u8, policies: u8, actions: u8, features: u8, inputs: u8, blob_crc: u32 },
    }
    let n = cobs_decode_in_place(frame)?;
    let body = frame.get(..n.checked_sub(4)?)?;
    let crc = frame.get(n.checked_sub(4)?..n)?;
    if CRC32.checksum(body).to_le_bytes()
        != [crc_byte(crc, 0), crc_byte(crc, 1), crc_byte(crc, 2), crc_byte(crc, 3)]
    {
        return None;
    }
    if let Ok((ReadyV1::Ready { .. }, [])) = postcard::take_from_bytes::<ReadyV1>(body) {
        return Some(1);
    }
    match body.split_first() {
        Some((0, rest)) => postcard::take_from_bytes::<u16>(rest).ok().map(|(v, _)| v),
        _ => None,
    }
}

/// Encodes `msg` as one frame, delimiter included, into `buf`; returns the bytes used.
pub fn encode<'b, T: Serialize>(msg: &T, buf: &'b mut [u8]) -> Result<&'b [u8]> {
    let writer = FrameWriter::new(buf, CRC32.digest()).map_err(|_| Error::FrameOverflow)?;
    postcard::serialize_with_flavor(msg, writer).map_err(|_| Error::FrameOverflow)
}

/// The postcard flavor of [`encode`]: `COBS(bytes ‖ CRC-32(bytes)) ‖ 0x00` into a slice.
///
/// It writes exactly the bytes of postcard's `CrcModifier<Cobs<Slice>>` (the same
/// [`EncoderState`] decides them), but only through checked `get_mut`, so a full buffer is an
/// error and never a panic: postcard's `Cobs` flavor indexes its output with an asserting
/// `IndexMut`, which the link-time no-panic proof (`scripts/no-panic.sh`) cannot discharge.
struct FrameWriter<'b, 'c> {
    buf: &'b mut [u8],
    len: usize,
    cobs: EncoderState,
    digest: crc::Digest<'c, u32>,
}

impl<'b, 'c> FrameWriter<'b, 'c> {
    /// Starts a frame with the placeholder of its first COBS code byte.
    fn new(buf: &'b mut [u8], digest: crc::Digest<'c, u32>) -> postcard::Result<Self> {
        let mut w = FrameWriter { buf, len: 0, cobs: EncoderState::default(), digest };
        w.put(0)?;
        Ok(w)
    }

    /// Appends one encoded byte.
    fn put(&mut self, byte: u8) -> postcard::Result<()> {
        *self.buf.get_mut(self.len).ok_or(postcard::Error::SerializeBufferFull)? = byte;
        self.len += 1;
        Ok(())
    }

    /// Overwrites an already written code byte.
    fn set(&mut self, idx: usize, byte: u8) -> postcard::Result<()> {
        *self.buf.get_mut(idx).ok_or(postcard::Error::SerializeBufferFull)? = byte;
        Ok(())
    }

    /// Feeds one raw byte to the COBS encoder.
    fn push_cobs(&mut self, data: u8) -> postcard::Result<()> {
        match self.cobs.push(data) {
            PushResult::AddSingle(n) => self.put(n),
            PushResult::ModifyFromStartAndSkip((idx, code)) => {
                self.set(idx, code)?;
                self.put(0)
            }
            PushResult::ModifyFromStartAndPushAndSkip((idx, code, n)) => {
                self.set(idx, code)?;
                self.put(n)?;
                self.put(0)
            }
        }
    }
}

impl<'b> Flavor for FrameWriter<'b, '_> {
    type Output = &'b [u8];

    fn try_push(&mut self, data: u8) -> postcard::Result<()> {
        self.digest.update(&[data]);
        self.push_cobs(data)
    }

    fn finalize(mut self) -> postcard::Result<&'b [u8]> {
        let crc = self.digest.clone().finalize();
        for byte in crc.to_le_bytes() {
            self.push_cobs(byte)?;
        }
        let (idx, code) = self.cobs.clone().finalize();
        self.set(idx, code)?;
        self.put(0)?;
        let FrameWriter { buf, len, .. } = self;
        let buf: &'b [u8] = buf;
        buf.get(..len).ok_or(postcard::Error::SerializeBufferFull)
    }
}

/// Decodes one frame **without** its delimiter, in place (COBS decoding rewrites `frame`).
///
/// Errors: [`Error::FrameEncoding`] (not COBS), [`Error::FrameCrc`] (CRC mismatch, including
/// frames too short to hold one), [`Error::FrameMalformed`] (unknown tag, bad field, a vector
/// over capacity, or unused bytes).
pub fn decode<'f, T: Deserialize<'f>>(frame: &'f mut [u8]) -> Result<T> {
    let n = cobs_decode_in_place(frame).ok_or(Error::FrameEncoding)?;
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

/// COBS-decodes `buf` in place up to its first `0x00` (or its end) and returns the decoded
/// length, or `None` if `buf` is empty or not valid COBS.
///
/// The same acceptance and output as `cobs::decode_in_place` 0.3, whose indexing the link-time
/// no-panic proof cannot discharge; here every access is checked. The destination never
/// overtakes the source (`dst < src` after each code byte), so decoding in place is sound.
fn cobs_decode_in_place(buf: &mut [u8]) -> Option<usize> {
    if buf.is_empty() {
        return None;
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let (mut src, mut dst) = (0usize, 0usize);
    while src < end {
        let code = usize::from(*buf.get(src)?);
        if src + code > end && code != 1 {
            return None;
        }
        src += 1;
        for _ in 1..code {
            let byte = *buf.get(src)?;
            *buf.get_mut(dst)? = byte;
            src += 1;
            dst += 1;
        }
        if code != 0xFF && src < end {
            *buf.get_mut(dst)? = 0;
            dst += 1;
        }
    }
    Some(dst)
}

fn crc_byte(crc: &[u8], i: usize) -> u8 {
    crc.get(i).copied().unwrap_or(0)
}

/// Collects bytes into frames at each `0x00` delimiter, in a fixed buffer of `N` bytes.
///
/// `N` counts the delimiter, as [`MAX_FRAME`] does: a frame of more than `N − 1` bytes before
/// its delimiter (more than `N` on the link) is discarded up to the delimiter and reported
/// once as [`Error::FrameOverflow`]; nothing is lost after it.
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
        // The last byte of `buf` stays unused: `N` includes the delimiter.
        match self.buf.get_mut(self.len) {
            Some(slot) if !self.overflowed && self.len + 1 < N => {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `n` non-zero bytes and a delimiter; `true` if they came out as one frame.
    fn takes<const N: usize>(reader: &mut FrameReader<N>, n: usize) -> bool {
        for _ in 0..n {
            assert_eq!(reader.push(0x55), Push::Pending);
        }
        match reader.push(0) {
            Push::Frame(f) => f.len() == n && f.iter().all(|&b| b == 0x55),
            _ => false,
        }
    }

    /// The limit is [`MAX_FRAME`] bytes on the link, delimiter included: 255 bytes and the
    /// delimiter make a frame; 256 and the delimiter overflow, and the reader recovers.
    #[test]
    fn a_frame_is_at_most_max_frame_bytes_with_its_delimiter() {
        let mut reader = FrameReader::<MAX_FRAME>::new();
        assert!(takes(&mut reader, MAX_FRAME - 1));
        for _ in 0..MAX_FRAME {
            assert_eq!(reader.push(0x55), Push::Pending);
        }
        assert_eq!(reader.push(0), Push::Overflow);
        assert!(takes(&mut reader, 1));
        // The largest request, `Observe` of 64 three-byte varints with a 5-byte seq, is
        // encoded within MAX_FRAME and read back whole.
        let big = HostMsg::Observe {
            seq: u32::MAX,
            obs: Vec::from_slice(&[i16::MIN; MAX_INPUTS]).unwrap_or_default(),
        };
        let mut buf = [0u8; MAX_FRAME];
        let frame = encode(&big, &mut buf).unwrap_or(&[]);
        assert!(frame.len() > 200 && frame.len() <= MAX_FRAME, "{} bytes", frame.len());
        let mut got = None;
        for &b in frame.iter() {
            if let Push::Frame(f) = reader.push(b) {
                got = decode::<HostMsg>(f).ok();
            }
        }
        assert_eq!(got, Some(big));
        let mut small = FrameReader::<4>::new();
        assert!(takes(&mut small, 3));
        assert!(!takes(&mut small, 4));
    }
}
