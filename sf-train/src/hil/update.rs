//! The host side of an update over the serial link (`sf-train update`, `docs/PROTOCOL.md`):
//! `BeginUpdate`, the blob in `Chunk`s of [`CHUNK_MAX`] bytes, each acknowledged before the
//! next, then `Commit`. A chunk the device could not read (`FrameCrc`, `FrameEncoding`: a
//! corrupt frame never reaches the update) is sent again; any other error ends the update,
//! which leaves the old model serving.
//!
//! The same code runs against QEMU (stdio or `-serial pty`) and a real port; for tests it can
//! also interrupt itself ([`Interrupt`]).

use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use sf_infer::update::blob_crc;
use sf_infer::wire::{DeviceMsg, HostMsg, CHUNK_MAX};
use sf_infer::Error;

use super::link::{Incoming, Link};

/// How often one chunk is sent again after the device could not read it.
const RESENDS: usize = 8;

/// A deliberately broken update, for the tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interrupt {
    /// The whole update.
    None,
    /// The host stops after half of the chunks: no `Commit`.
    StopHalfway,
    /// The chunk at the middle goes out with one bit flipped (its frame CRC fails), and the
    /// host, as if it had not noticed, carries on with the next chunk and commits.
    CorruptChunk,
}

/// What an update did.
#[derive(Debug, Clone, Serialize)]
pub struct UpdateReport {
    /// Bytes of the blob.
    pub bytes: usize,
    /// Chunks sent (resends included).
    pub chunks: usize,
    /// Chunks sent again after the device could not read them.
    pub resends: usize,
    /// From `BeginUpdate` to the answer to `Commit` (or to the interruption), in seconds.
    pub seconds: f64,
    /// `bytes / seconds`.
    pub bytes_per_s: f64,
    /// The new slot's sequence number, if committed.
    pub slot_seq: Option<u32>,
    /// The new blob's own CRC as the device reports it, if committed.
    pub blob_crc: Option<u32>,
    /// Whether the device kept (folded again) the task set before, if committed.
    pub task_kept: Option<bool>,
    /// Why the update did not commit (the device's error), if it did not.
    pub refused: Option<String>,
}

/// The next answer from the device, `Error` included.
fn answer(link: &mut Link, timeout: Duration, what: &str) -> anyhow::Result<DeviceMsg> {
    match link.recv(timeout)? {
        Some(Incoming::Msg(m)) => Ok(m),
        Some(Incoming::BadFrame(e)) => anyhow::bail!("the device sent an unreadable frame ({e}) for {what}"),
        Some(Incoming::OtherProtocol(v)) => Err(Incoming::protocol_error(v)),
        None => anyhow::bail!("timed out after {timeout:?} waiting for the answer to {what}"),
    }
}

fn error_name(code: u8) -> &'static str {
    Error::code_name(code)
}

/// Sends `blob` as an update with sequence number `seq` (0: one above the serving slot).
/// `Ok` with the report whether or not the device committed it (`refused` says why not); `Err`
/// if the link failed or the device answered out of protocol.
pub fn send_update(
    link: &mut Link,
    blob: &[u8],
    seq: u32,
    timeout: Duration,
    interrupt: Interrupt,
) -> anyhow::Result<UpdateReport> {
    let len = u32::try_from(blob.len()).context("the blob is over 4 GiB")?;
    let started = Instant::now();
    let mut r = UpdateReport {
        bytes: blob.len(),
        chunks: 0,
        resends: 0,
        seconds: 0.0,
        bytes_per_s: 0.0,
        slot_seq: None,
        blob_crc: None,
        task_kept: None,
        refused: None,
    };
    let finish = |mut r: UpdateReport| {
        r.seconds = started.elapsed().as_secs_f64();
        r.bytes_per_s = if r.seconds > 0.0 { r.bytes as f64 / r.seconds } else { 0.0 };
        Ok(r)
    };
    link.send(&HostMsg::BeginUpdate { len, crc: blob_crc(blob), seq })?;
    match answer(link, timeout, "BeginUpdate")? {
        DeviceMsg::Ack { offset: 0 } => {}
        DeviceMsg::Error { code, .. } if code == Error::FrameMalformed.code() => anyhow::bail!(
            "the device does not know BeginUpdate (FrameMalformed): its firmware speaks serial protocol 1, \
             which has no updates"
        ),
        DeviceMsg::Error { code, .. } => {
            r.refused = Some(error_name(code).to_string());
            return finish(r);
        }
        other => anyhow::bail!("expected Ack {{ offset: 0 }} after BeginUpdate, got {other:?}"),
    }
    let chunks: Vec<&[u8]> = blob.chunks(CHUNK_MAX).collect();
    let middle = chunks.len() / 2;
    for (i, c) in chunks.iter().enumerate() {
        if interrupt == Interrupt::StopHalfway && i == middle {
            return finish(r);
        }
        let offset = (i * CHUNK_MAX) as u32;
        let msg = HostMsg::Chunk {
            offset,
            bytes: heapless::Vec::from_slice(c).map_err(|_| anyhow::anyhow!("chunk"))?,
        };
        let mut tries = 0;
        loop {
            r.chunks += 1;
            if interrupt == Interrupt::CorruptChunk && i == middle && tries == 0 {
                let mut buf = [0u8; sf_infer::wire::MAX_FRAME];
                let mut frame = sf_infer::wire::encode(&msg, &mut buf).map_err(anyhow::Error::msg)?.to_vec();
                // A payload byte near the end, flipped so that it stays non-zero (COBS intact).
                let at = frame.len() - 8;
                frame[at] = if frame[at] == 0x01 { 0x03 } else { frame[at] ^ 0x01 };
                link.send_raw(&frame)?;
                // The device answers FrameCrc; this host ignores it and moves on.
                answer(link, timeout, "a corrupted Chunk")?;
                break;
            }
            link.send(&msg)?;
            match answer(link, timeout, "Chunk")? {
                DeviceMsg::Ack { offset: o } if o == offset + c.len() as u32 => break,
                DeviceMsg::Error { code, .. }
                    if (code == Error::FrameCrc.code() || code == Error::FrameEncoding.code())
                        && tries < RESENDS =>
                {
                    tries += 1;
                    r.resends += 1;
                }
                DeviceMsg::Error { code, .. } => {
                    r.refused = Some(error_name(code).to_string());
                    return finish(r);
                }
                other => {
                    anyhow::bail!("expected Ack {{ offset: {} }}, got {other:?}", offset + c.len() as u32)
                }
            }
        }
        if interrupt == Interrupt::CorruptChunk && i == middle {
            continue;
        }
    }
    link.send(&HostMsg::Commit)?;
    match answer(link, timeout, "Commit")? {
        DeviceMsg::Committed { slot_seq, blob_crc, task_kept } => {
            r.slot_seq = Some(slot_seq);
            r.blob_crc = Some(blob_crc);
            r.task_kept = Some(task_kept);
        }
        DeviceMsg::Error { code, .. } => r.refused = Some(error_name(code).to_string()),
        other => anyhow::bail!("expected Committed after Commit, got {other:?}"),
    }
    finish(r)
}
