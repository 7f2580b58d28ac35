//! `sf-train image`: a model as a flash image of its partition slot (`docs/PARTITION.md`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use sf_train::hil::image::{self, Format, Slot};
use sf_train::hil::Board;

/// `sf-train image`.
#[derive(clap::Args)]
pub struct ImageCli {
    /// The board whose partition the image is for.
    #[arg(long, value_enum)]
    pub board: Board,
    /// The blob to put in the slot; a relative path not in the current directory is looked up
    /// in the workspace.
    #[arg(long)]
    pub model: PathBuf,
    /// The slot.
    #[arg(long, value_enum, default_value = "a")]
    pub slot: Slot,
    /// The slot's sequence number: of two valid slots the firmware serves the higher.
    #[arg(long, default_value_t = 1)]
    pub seq: u32,
    /// The file format.
    #[arg(long, value_enum)]
    pub format: Format,
    /// A firmware ELF to write into the same image (one file to flash).
    #[arg(long)]
    pub with_firmware: Option<PathBuf>,
    /// The file to write (the only file written).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn image(a: &ImageCli) -> anyhow::Result<ExitCode> {
    // Everything is read and checked before the one file is written.
    sf_train::outfile::check(&a.out, "--out")?;
    let model_path = super::resolve_input(&a.model, "--model")?;
    let blob = std::fs::read(&model_path).with_context(|| format!("--model {}", model_path.display()))?;
    let slot = image::slot_segment(a.board, &blob, a.slot, a.seq)
        .with_context(|| format!("--model {}", model_path.display()))?;
    let mut segments = match &a.with_firmware {
        Some(elf) => {
            sf_train::hil::elf::check_for_board(elf, "--with-firmware", a.board)?;
            image::elf_segments(a.board, elf)?
        }
        None => Vec::new(),
    };
    segments.push(slot.clone());
    let bytes = match a.format {
        Format::Bin => image::to_bin(&segments).1,
        Format::Hex => image::to_hex(&segments)?.into_bytes(),
        Format::Uf2 => image::to_uf2(&segments, a.board.uf2_family()),
    };
    image::write_named(&a.out, &bytes)?;
    let p = a.board.partition()?;
    println!(
        "{}: slot {:?} of {} at {:#x} (seq {}, {} B header + blob of {} B; the slot holds {} B)",
        a.out.display(),
        a.slot,
        a.board.name(),
        slot.addr,
        a.seq,
        sf_infer::partition::SLOT_HEADER_LEN,
        blob.len(),
        p.slot_len
    );
    match a.format {
        Format::Bin => {
            let (base, _) = image::to_bin(&segments);
            println!("  raw binary: {} B, base address {base:#x}", bytes.len());
        }
        Format::Uf2 => {
            println!("  UF2: {} blocks, family ID {:#010x}", bytes.len() / 512, a.board.uf2_family())
        }
        Format::Hex => println!("  Intel HEX: {} B", bytes.len()),
    }
    Ok(ExitCode::SUCCESS)
}
