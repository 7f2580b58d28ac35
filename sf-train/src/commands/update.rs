//! `sf-train update`: replace the model of a running device over its serial link
//! (`docs/PROTOCOL.md`), without reflashing.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use sf_train::hil::image::{self, Slot};
use sf_train::hil::link::Link;
use sf_train::hil::update::{send_update, Interrupt};
use sf_train::hil::{firmware_for_blob, Board};

/// `sf-train update`.
#[derive(clap::Args)]
pub struct UpdateCli {
    /// The board: its buffers and slot size decide which models it takes.
    #[arg(long, value_enum)]
    pub board: Board,
    /// The blob to send; a relative path not in the current directory is looked up in the
    /// workspace.
    #[arg(long)]
    pub model: PathBuf,
    /// The device's serial port (e.g. /dev/ttyACM0). Without it, the board's model-less
    /// firmware is started in QEMU (on a pseudo-terminal, opened like a real port) with
    /// `--boot-model` in slot A, and updated.
    #[arg(long)]
    pub port: Option<String>,
    /// The port's baud rate.
    #[arg(long, default_value_t = 115_200, value_parser = clap::value_parser!(u32).range(1..))]
    pub baud: u32,
    /// The new slot's sequence number; 0: one above the serving slot's.
    #[arg(long, default_value_t = 0)]
    pub seq: u32,
    /// Without --port: the model the emulated device boots with (none: an empty partition).
    #[arg(long)]
    pub boot_model: Option<PathBuf>,
    /// Timeout per answer (ms).
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    pub timeout_ms: u64,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

pub fn update(a: &UpdateCli) -> anyhow::Result<ExitCode> {
    // Everything is read and checked before the device is touched.
    let path = super::resolve_input(&a.model, "--model")?;
    let blob = std::fs::read(&path).with_context(|| format!("--model {}", path.display()))?;
    // The same checks as `sf-train image`: valid, fits the slot and the firmware's buffers.
    image::slot_segment(a.board, &blob, Slot::A, 1)
        .with_context(|| format!("--model {} for --board {}", path.display(), a.board.name()))?;
    let timeout = Duration::from_millis(a.timeout_ms);
    let (mut link, _slot_file, port) = match &a.port {
        Some(port) => (Link::open_port(port, a.baud)?, None, port.clone()),
        None => {
            let boot = match &a.boot_model {
                Some(p) => {
                    let p = super::resolve_input(p, "--boot-model")?;
                    Some(std::fs::read(&p).with_context(|| format!("--boot-model {}", p.display()))?)
                }
                None => None,
            };
            // The emulated board runs a build that serves the new model (feature `universal`
            // for a universal one); a universal boot model is then served as well.
            let elf = firmware_for_blob(a.board, &blob)?;
            let file = match &boot {
                Some(b) => Some(sf_train::hil::SlotFile::write(a.board, b, Slot::A, 1)?),
                None => None,
            };
            let loads: Vec<_> = file.iter().map(|f| (f.path.clone(), f.addr)).collect();
            let (link, pty) = Link::spawn_pty(&a.board.qemu_args_loading(&elf, &loads), a.baud)?;
            (link, file, format!("{pty} (QEMU {})", a.board.name()))
        }
    };
    // Whatever the device sent at boot (Ready, or Error without a model) is not needed here.
    while link.recv(Duration::from_millis(300))?.is_some() {}
    let r = send_update(&mut link, &blob, a.seq, timeout, Interrupt::None)
        .with_context(|| format!("updating the device on {port}"))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    }
    match (&r.refused, r.slot_seq) {
        (None, Some(seq)) => {
            if !a.json {
                println!(
                    "{port}: {} ({} B) committed as slot seq {seq} in {:.2} s, {:.0} B/s; task {}",
                    path.display(),
                    r.bytes,
                    r.seconds,
                    r.bytes_per_s,
                    if r.task_kept == Some(true) { "kept" } else { "dropped (send SetTask)" }
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        (refused, _) => {
            eprintln!(
                "{port}: the device refused the update ({}); the old model keeps serving",
                refused.as_deref().unwrap_or("no Commit")
            );
            Ok(ExitCode::FAILURE)
        }
    }
}
