//! The emulated boards: their names, Rust targets and QEMU command lines.

use std::path::{Path, PathBuf};

use serde::Serialize;

/// An emulated board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Board {
    /// Cortex-M4F, MPS2 AN386.
    #[value(name = "mps2-an386")]
    Mps2An386,
    /// Cortex-M3, TI Stellaris LM3S6965 evaluation board.
    #[value(name = "lm3s6965evb")]
    Lm3s6965evb,
    /// Cortex-M0, BBC micro:bit (nRF51, 16 KiB RAM).
    #[value(name = "microbit")]
    Microbit,
}

impl Board {
    /// Every board.
    pub const ALL: [Board; 3] = [Board::Mps2An386, Board::Lm3s6965evb, Board::Microbit];

    /// QEMU `-machine` and the name used in paths.
    pub fn name(self) -> &'static str {
        match self {
            Board::Mps2An386 => "mps2-an386",
            Board::Lm3s6965evb => "lm3s6965evb",
            Board::Microbit => "microbit",
        }
    }

    /// The core and its architecture, in words.
    pub fn core(self) -> &'static str {
        match self {
            Board::Mps2An386 => "Cortex-M4F (ARMv7E-M with FPU)",
            Board::Lm3s6965evb => "Cortex-M3 (ARMv7-M)",
            Board::Microbit => "Cortex-M0 (ARMv6-M)",
        }
    }

    /// The Rust target.
    pub fn target(self) -> &'static str {
        match self {
            Board::Mps2An386 => "thumbv7em-none-eabihf",
            Board::Lm3s6965evb => "thumbv7m-none-eabi",
            Board::Microbit => "thumbv6m-none-eabi",
        }
    }

    /// The QEMU command line (after `qemu-system-arm`) that runs `elf` with the UART on stdio.
    pub fn qemu_args(self, elf: &Path) -> Vec<String> {
        self.qemu_args_loading(elf, &[])
    }

    /// [`Board::qemu_args`], and each `(file, address)` of `raw` written to memory before the
    /// core starts by QEMU's generic loader, as raw bytes (`-device loader,…,force-raw=on`):
    /// how a flasher puts a slot image in place beside a firmware that holds no model.
    pub fn qemu_args_loading(self, elf: &Path, raw: &[(PathBuf, u64)]) -> Vec<String> {
        let loads = raw.iter().flat_map(|(file, addr)| {
            ["-device".to_string(), format!("loader,file={},addr={addr:#x},force-raw=on", file.display())]
        });
        [
            "-machine",
            self.name(),
            "-display",
            "none",
            "-monitor",
            "none",
            "-serial",
            "stdio",
            "-icount",
            "shift=0",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([elf.display().to_string()])
        .chain(loads)
        .collect()
    }
}

/// The repository root (where `firmware-example/` is), from this crate's location.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}
