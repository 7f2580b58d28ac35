//! `sf-train tabular …`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use sf_train::plot::{line_chart, Series};
use sf_train::tabular::fourroom::{compare_seeds, FourRoomConfig};
use sf_train::tabular::mdp::Mdp;
use sf_train::tabular::report::{learn_report, Algo};
use sf_train::tabular::transfer::{gpi_exact, TransferReport};

#[derive(Subcommand)]
pub enum Tabular {
    /// Exact GPI transfer from the training tasks to every test task, with the bound.
    Gpi {
        #[command(flatten)]
        mdp: MdpArg,
        /// Print one JSON object and nothing else on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Learn the training policies' SFs from samples and transfer with them.
    Learn {
        #[command(flatten)]
        mdp: MdpArg,
        /// The learner.
        #[arg(long, value_enum)]
        algo: Algo,
        /// Samples per training policy (per task for sfql).
        #[arg(long, default_value_t = 100_000)]
        steps: usize,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print one JSON object and nothing else on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Quantize the training policies' SFs into an sf-infer tabular blob.
    Export {
        #[command(flatten)]
        mdp: MdpArg,
        /// Where to write the blob.
        #[arg(long)]
        out: PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Built-in demonstrations.
    #[command(subcommand)]
    Demo(Demo),
}

#[derive(Args)]
pub struct MdpArg {
    /// The MDP JSON file (see examples/seed.json and the README).
    #[arg(long)]
    mdp: PathBuf,
}

impl MdpArg {
    fn load(&self) -> anyhow::Result<Mdp> {
        Ok(Mdp::from_file(&self.mdp)?)
    }
}

#[derive(Subcommand)]
pub enum Demo {
    /// SFQL against Q-learning from scratch over a sequence of four-room tasks.
    Fourroom {
        /// Tasks in the sequence.
        #[arg(long, default_value_t = 20)]
        tasks: usize,
        /// Steps per task for each method.
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// First seed of the tasks and learners.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of seeds to average over.
        #[arg(long, default_value_t = 5)]
        seeds: usize,
        /// Output directory for the plot and the JSON results.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
}

pub fn run(cmd: Tabular) -> anyhow::Result<ExitCode> {
    match cmd {
        Tabular::Gpi { mdp, json } => {
            let out = gpi_exact(&mdp.load()?)?;
            if json {
                println!("{}", serde_json::to_string(&out)?);
            } else {
                for (j, p) in out.train_policies.iter().enumerate() {
                    println!("train policy {j}: {p:?}");
                }
                print_transfer_table(&out.test_tasks);
            }
            Ok(exit_for(out.test_tasks.iter().all(|t| t.bound_holds)))
        }
        Tabular::Learn { mdp, algo, steps, seed, json } => {
            let mdp = mdp.load()?;
            let spinner = (!json).then(|| spinner(format!("learning SFs with {algo:?}, {steps} steps")));
            let report = learn_report(&mdp, algo, steps, seed)?;
            if let Some(s) = spinner {
                s.finish_and_clear();
            }
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("{algo:?}, {steps} steps, seed {seed}");
                for (j, e) in report.psi_error.iter().enumerate() {
                    println!("  policy {j}: max |ψ̂ − ψ| = {e:.4e}");
                }
                print_transfer_table(&report.test_tasks);
            }
            Ok(exit_for(report.test_tasks.iter().all(|t| t.bound_holds)))
        }
        Tabular::Export { mdp, out, json } => {
            let mdp = mdp.load()?;
            let (blob, report) = sf_train::tabular::export::export_tabular(&mdp)?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            std::fs::write(&out, &blob).with_context(|| format!("writing {}", out.display()))?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "wrote {} ({} bytes; ψ Q.{}, w Q.{}); ε_quant = {:.3e}",
                    out.display(),
                    report.bytes,
                    report.psi_frac_bits,
                    report.w_frac_bits,
                    report.eps_quant
                );
                println!("{:>5} {:>12} {:>12} {:>18}", "task", "ε_quant", "bound", "GPI agrees");
                for t in &report.tasks {
                    println!(
                        "{:>5} {:>12.3e} {:>12.4} {:>10} / {:<6}",
                        t.index, t.eps_quant, t.bound, t.agreeing_states, t.checked_states
                    );
                }
            }
            Ok(exit_for(report.all_agree))
        }
        Tabular::Demo(Demo::Fourroom { tasks, steps, seed, seeds, out }) => {
            fourroom(tasks, steps, seed, seeds, &out)
        }
    }
}

fn fourroom(
    tasks: usize,
    steps: usize,
    seed: u64,
    seeds: usize,
    out: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(tasks > 0 && steps > 0 && seeds > 0, "--tasks, --steps and --seeds must be positive");
    let cfg = FourRoomConfig { tasks, steps_per_task: steps, seed, ..FourRoomConfig::default() };
    let bar = ProgressBar::new(seeds as u64).with_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:20} seed {pos}/{len}: {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("SFQL and Q-learning, {tasks} tasks × {steps} steps"));
    let summary = compare_seeds(&cfg, seeds, |k| bar.set_position(k as u64));
    bar.finish_and_clear();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let png = out.join("fourroom-sfql-vs-ql.png");
    let mean_curve =
        |pick: fn(&sf_train::tabular::fourroom::FourRoomReport) -> &Vec<f64>| -> Vec<(f64, f64)> {
            (0..tasks)
                .map(|t| {
                    let m = summary.runs.iter().map(|r| pick(r)[t]).sum::<f64>() / summary.runs.len() as f64;
                    (t as f64 + 1.0, m)
                })
                .collect()
        };
    line_chart(
        &png,
        &format!("Four rooms: reward per task, mean of {seeds} seeds"),
        "task",
        &format!("reward collected in {steps} steps"),
        &[
            Series { label: "SFQL (GPI over earlier tasks)", points: mean_curve(|r| &r.sfql) },
            Series { label: "Q-learning from scratch", points: mean_curve(|r| &r.q_learning) },
        ],
    )?;
    let json_path = out.join("fourroom.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&summary)?)?;
    for r in &summary.runs {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "seed {:>3}: mean reward per task SFQL {:>8.2}, Q-learning {:>8.2}, ratio {:.2}",
            r.seed,
            mean(&r.sfql),
            mean(&r.q_learning),
            r.ratio
        );
    }
    println!(
        "ratio SFQL / Q-learning over {seeds} seeds: {:.2} ± {:.2}",
        summary.ratio_mean, summary.ratio_std
    );
    println!("wrote {} and {}", png.display(), json_path.display());
    Ok(ExitCode::SUCCESS)
}

fn spinner(msg: String) -> ProgressBar {
    let s = ProgressBar::new_spinner().with_message(msg);
    s.enable_steady_tick(std::time::Duration::from_millis(120));
    s
}

fn exit_for(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    }
}

fn print_transfer_table(tasks: &[TransferReport]) {
    println!(
        "{:>5} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6}",
        "task", "repr gap", "xfer gap", "total", "ε", "bound", "holds"
    );
    for t in tasks {
        println!(
            "{:>5} {:>10.4} {:>10.4} {:>10.4} {:>10.2e} {:>10.4} {:>6}",
            t.index, t.representation_gap, t.transfer_gap, t.total_gap, t.eps, t.bound, t.bound_holds
        );
    }
}
