//! The faults the host injects into the link, and how each one is put on the wire.

use std::time::Duration;

use serde::Serialize;
use sf_infer::wire::HostMsg;

use super::session::Session;

/// A fault the host injects before a chosen decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// A valid `Observe` frame with one CRC byte flipped.
    BadCrc,
    /// The first half of a valid frame, then the delimiter.
    Truncated,
    /// 1 KiB of pseudo-random bytes.
    Garbage,
    /// A frame longer than the device's frame buffer.
    Oversized,
    /// A well-framed message with an unknown tag.
    UnknownTag,
    /// An `Observe` with one value too many.
    WrongInputLength,
    /// 200 ms with nothing on the line.
    Silence,
}

impl Fault {
    /// Every fault, in injection order.
    pub const ALL: [Fault; 7] = [
        Fault::BadCrc,
        Fault::Truncated,
        Fault::Garbage,
        Fault::Oversized,
        Fault::UnknownTag,
        Fault::WrongInputLength,
        Fault::Silence,
    ];
}

impl Session {
    /// Sends `fault` in place of decision `seq`, then resynchronises.
    pub(super) fn inject(
        &mut self,
        fault: Fault,
        seq: u32,
        obs: &[i16],
        inputs: usize,
    ) -> anyhow::Result<()> {
        use sf_infer::wire::{encode, MAX_FRAME};
        let mut buf = [0u8; MAX_FRAME];
        let valid = |buf: &mut [u8; MAX_FRAME]| -> anyhow::Result<Vec<u8>> {
            let obs = heapless::Vec::from_slice(obs).map_err(|_| anyhow::anyhow!("obs"))?;
            Ok(encode(&HostMsg::Observe { seq, obs }, buf).map_err(anyhow::Error::msg)?.to_vec())
        };
        match fault {
            Fault::BadCrc => {
                let mut f = valid(&mut buf)?;
                let n = f.len();
                f[n - 2] = if f[n - 2] == 0x55 { 0x56 } else { 0x55 };
                self.link.send_raw(&f)?;
            }
            Fault::Truncated => {
                let f = valid(&mut buf)?;
                let mut t = f[..f.len() / 2].to_vec();
                t.push(0);
                self.link.send_raw(&t)?;
            }
            Fault::Garbage => {
                let mut x = 0x2545_F491_4F6C_DD1Du64 ^ u64::from(seq);
                let g: Vec<u8> = (0..1024)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 7;
                        x ^= x << 17;
                        (x >> 24) as u8
                    })
                    .collect();
                self.link.send_raw(&g)?;
                self.link.send_raw(&[0])?;
            }
            Fault::Oversized => {
                let mut f = vec![0x11u8; 3 * MAX_FRAME];
                f.push(0);
                self.link.send_raw(&f)?;
            }
            Fault::UnknownTag => {
                let mut body = vec![0xEEu8, 0x01];
                body.extend_from_slice(&sf_infer::blob::CRC32.checksum(&body).to_le_bytes());
                let mut enc = vec![0u8; body.len() + 4];
                let n = cobs::encode(&body, &mut enc);
                enc.truncate(n);
                enc.push(0);
                self.link.send_raw(&enc)?;
            }
            Fault::WrongInputLength => {
                let mut long = obs.to_vec();
                long.resize(inputs + 1, 0);
                let obs = heapless::Vec::from_slice(&long).map_err(|_| anyhow::anyhow!("obs"))?;
                self.link.send(&HostMsg::Observe { seq, obs })?;
            }
            Fault::Silence => std::thread::sleep(Duration::from_millis(200)),
        }
        self.resync()
    }
}
