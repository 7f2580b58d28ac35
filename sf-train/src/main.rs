//! The `sf-train` command line.

mod commands;

/// rapier2d and candle allocate small vectors on every step; mimalloc takes 8 % off a reacher
/// step against glibc malloc (bench/reacher_steps.sh). The bench uses the same allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "sf-train", version, about = "Successor features and GPI: train, quantize, export, test")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job on built-in defaults: seed examples, export, HIL on the M4F, plots.
    Demo {
        /// Where the blobs, plots and pictures go.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// The emulated board for the HIL loop.
        #[arg(long, value_enum, default_value = "mps2-an386")]
        board: sf_train::hil::Board,
        /// Episodes per test task (quantization report and HIL).
        #[arg(long, default_value_t = 2)]
        episodes: usize,
    },
    /// Tabular SFs on a finite MDP: exact GPI transfer, SF learning, export.
    #[command(subcommand)]
    Tabular(commands::tabular::Tabular),
    /// The two-joint reacher on rapier2d: rollouts and renders.
    #[command(subcommand)]
    Reacher(commands::reacher::ReacherCmd),
    /// Quantize an SF-DQN checkpoint to an int8 sf-infer blob (post-training quantization).
    Export {
        /// A checkpoint directory, or a run directory (its latest checkpoint).
        #[arg(long)]
        checkpoint: PathBuf,
        /// The blob to write.
        #[arg(long, default_value = "models/reacher.sfb")]
        out: PathBuf,
        /// Calibration states, from rollouts on the training tasks.
        #[arg(long, default_value_t = 4096)]
        calib: usize,
        /// Seed of the calibration and report rollouts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Fractional bits of w in the blob (|w| must stay below 2^(15−f)).
        #[arg(long, default_value_t = 12)]
        w_frac_bits: u8,
        /// Print the quantization report (held-out states, test tasks).
        #[arg(long)]
        report: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Held-out states for the report.
        #[arg(long, default_value_t = 2048)]
        held_out: usize,
        /// Greedy episodes per test task for the report's returns.
        #[arg(long, default_value_t = 16)]
        episodes: usize,
        /// Also write golden vectors (decisions of sf-infer on fixed inputs) to this file.
        #[arg(long)]
        golden: Option<PathBuf>,
        /// Observations in the golden vectors.
        #[arg(long, default_value_t = 32)]
        golden_obs: usize,
    },
    /// Hardware-in-the-loop: the reacher on the host drives the firmware in QEMU over its UART.
    Hil {
        /// The emulated board.
        #[arg(long, value_enum, default_value = "mps2-an386")]
        board: sf_train::hil::Board,
        /// The blob to embed (and to check against on the host).
        #[arg(long, default_value = "models/reacher.sfb")]
        blob: PathBuf,
        /// A firmware ELF built with that blob; by default it is built now.
        #[arg(long)]
        elf: Option<PathBuf>,
        /// Golden vectors to replay on the device (folded and unfolded).
        #[arg(long)]
        golden: Option<PathBuf>,
        /// Episodes per task.
        #[arg(long, default_value_t = 1)]
        episodes: usize,
        /// Steps per episode (at most the episode length, 100).
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// Seed of the episode starts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A task w (12 comma-separated values); repeat for several. Default: the 8 test tasks.
        #[arg(long = "w")]
        ws: Vec<String>,
        /// Timeout per answer (ms).
        #[arg(long, default_value_t = 5000)]
        timeout_ms: u64,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Show what blobs hold and cost; exits non-zero if any is invalid.
    Inspect {
        /// Blob files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Demo { out, board, episodes } => commands::demo(&out, board, episodes),
        Command::Tabular(t) => commands::tabular::run(t),
        Command::Reacher(r) => commands::reacher::run(r),
        Command::Export {
            checkpoint,
            out,
            calib,
            seed,
            w_frac_bits,
            report,
            json,
            held_out,
            episodes,
            golden,
            golden_obs,
        } => commands::export::export(
            &checkpoint,
            &out,
            &commands::export::ExportArgs {
                calib,
                seed,
                w_frac_bits,
                report,
                json,
                held_out,
                episodes,
                golden,
                golden_obs,
            },
        ),
        Command::Inspect { files, json } => commands::export::inspect(&files, json),
        Command::Hil { board, blob, elf, golden, episodes, steps, seed, ws, timeout_ms, json } => {
            commands::hil::hil(&commands::hil::HilArgs {
                board,
                blob,
                elf,
                golden,
                episodes,
                steps,
                seed,
                ws,
                timeout_ms,
                json,
            })
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
