//! `firmware-example`: an `sf-infer` model embedded in flash, answering GPI queries over a
//! UART with the protocol of `docs/PROTOCOL.md`.
//!
//! - [`board`]: one UART (`embedded-io`), a SysTick tick counter and stack painting per board,
//!   chosen by a `board-*` cargo feature.
//! - [`app`]: the protocol loop, written against `embedded-io` only.
//! - `baseline` (feature `f32-baseline`): a plain f32 implementation of the same network, the
//!   baseline of `bench/mcu.sh`.
//!
//! The firmware holds no model: at boot it validates both slots of the model partition
//! (`docs/PARTITION.md`, [`sf_infer::partition`]) against its own buffers and serves the valid
//! one with the highest sequence number; with none it reports why and answers `NoModel`. A
//! build with `SF_BLOB` set embeds that blob instead (validated the same way).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod app;
#[cfg(feature = "f32-baseline")]
mod baseline;
#[allow(unsafe_code)]
mod board;

use board::Board;
use cortex_m_rt::entry;

/// The embedded model, copied into `OUT_DIR` by build.rs (only with `SF_BLOB`).
#[cfg(sf_embedded_blob)]
static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.sfb"));

/// The model to serve: the newer valid slot of the partition.
#[cfg(not(sf_embedded_blob))]
fn find_model() -> app::Found {
    let (a, b) = board::slots::slots();
    let sel = sf_infer::partition::select(a, b, &app::BUFFERS);
    match sel.chosen {
        Some((_, slot)) => Ok((slot.model, slot.blob)),
        None => Err(sel.boot_error()),
    }
}

/// The model to serve: the embedded blob.
#[cfg(sf_embedded_blob)]
fn find_model() -> app::Found {
    let model = sf_infer::Model::from_bytes(BLOB)?;
    sf_infer::partition::check_fits(&model, &app::BUFFERS)?;
    Ok((model, BLOB))
}

/// Ticks and stack measurement from the board, for the protocol loop.
struct Platform {
    ticks: board::Ticks,
    stack: fn() -> usize,
}

impl app::Platform for Platform {
    fn measure<T>(&mut self, f: impl FnOnce() -> T) -> (T, u32) {
        let (out, ticks) = self.ticks.measure(f);
        (out, u32::try_from(ticks).unwrap_or(u32::MAX))
    }

    fn stack_peak_bytes(&self) -> u32 {
        u32::try_from((self.stack)()).unwrap_or(u32::MAX)
    }
}

#[entry]
fn main() -> ! {
    let Board { mut uart, ticks } = Board::init();
    let mut platform = Platform { ticks, stack: board::stack_peak_bytes };
    app::serve(find_model(), &mut uart, &mut platform)
}
