//! The `sf-train` command line.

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
    /// Run the main job on built-in defaults (today: the seed's example through sf-infer).
    Demo,
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Demo => match sf_train::demo::seed_one_hot() {
            Ok(r) => {
                println!("seed one-hot example: psi(s1,a1)·w");
                println!("  f64          Q = {:.6}", r.q_f64);
                println!(
                    "  sf-infer     Q = {:.6}  (|error| {:.2e} ≤ bound {:.2e})",
                    r.q_fixed,
                    (r.q_fixed - r.q_f64).abs(),
                    r.bound
                );
                println!("  blob         {} bytes", r.blob_bytes);
                println!("Training, export and the HIL loop are not built yet (see the open issues).");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
