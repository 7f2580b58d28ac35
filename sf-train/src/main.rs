//! The `sf-train` command line.

mod commands;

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
    /// Tabular SFs on a finite MDP: exact GPI transfer, SF learning, export.
    #[command(subcommand)]
    Tabular(commands::tabular::Tabular),
    /// The two-joint reacher on rapier2d: rollouts and renders.
    #[command(subcommand)]
    Reacher(commands::reacher::ReacherCmd),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Demo => commands::demo(),
        Command::Tabular(t) => commands::tabular::run(t),
        Command::Reacher(r) => commands::reacher::run(r),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
