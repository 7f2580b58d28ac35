//! `sf-train tabular …`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Subcommand};
use sf_train::plot::{line_chart, Series};
use sf_train::tabular::fourroom::{compare_seeds, FourRoomConfig};
use sf_train::tabular::ktd::KtdParams;
use sf_train::tabular::mdp::Mdp;
use sf_train::tabular::report::{learn_report_with, Algo, LearnOptions, DEFAULT_DELTA};

use super::exit_for;
use super::progress::Progress;
use sf_train::tabular::transfer::{gpi_with_eps, TransferReport};

#[derive(Subcommand)]
pub enum Tabular {
    /// Exact GPI transfer from the training tasks to every test task, with the bound.
    Gpi {
        #[command(flatten)]
        mdp: MdpArg,
        /// ε of the SFs in the transfer bound, e.g. a posterior ε from `learn --algo ktd --json`
        /// (`ktd.test_tasks[i].eps`); the GPI policy itself uses the exact SFs.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        eps: f64,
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
        #[arg(long, default_value_t = 100_000, value_parser = super::positive)]
        steps: usize,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        ktd: KtdArgs,
        /// KTD: δ of the (1 − δ) posterior bounds on |ψ̂ᵀw − ψᵀw|.
        #[arg(long, default_value_t = DEFAULT_DELTA, allow_negative_numbers = true)]
        delta: f64,
        /// Print one JSON object and nothing else on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The two-stage revaluation task (Momennejad et al. 2017): TD-SF, KTD-SF and a
    /// model-based agent, reward and transition revaluation scores with 95 % t-intervals.
    Revaluation {
        /// Seeds per agent and revaluation.
        #[arg(long, default_value_t = 20, value_parser = super::positive)]
        seeds: usize,
        /// Write the bar plot `revaluation.png` and `revaluation.json` into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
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

/// KTD-SF's prior and noise model (`--algo ktd` only).
#[derive(Args)]
pub struct KtdArgs {
    /// KTD: prior variance c of each SF weight (P₀ = c·I; finite, > 0).
    #[arg(long, default_value_t = KtdParams::default().prior_var, allow_negative_numbers = true)]
    prior_var: f64,
    /// KTD: observation-noise variance r per feature (finite, > 0).
    #[arg(long, default_value_t = KtdParams::default().obs_noise, allow_negative_numbers = true)]
    obs_noise: f64,
    /// KTD: process-noise variance q added to each weight per step (finite, ≥ 0).
    #[arg(long, default_value_t = KtdParams::default().process_noise, allow_negative_numbers = true)]
    process_noise: f64,
}

#[derive(Args)]
pub struct MdpArg {
    /// The MDP JSON file (see examples/seed.json and the README).
    #[arg(long)]
    mdp: PathBuf,
}

impl MdpArg {
    fn load(&self) -> anyhow::Result<Mdp> {
        Ok(Mdp::from_file(&super::resolve_input(&self.mdp, "--mdp")?)?)
    }

    /// The MDP, which must have a test task to transfer to (`gpi`, `learn`).
    fn load_with_test_tasks(&self) -> anyhow::Result<Mdp> {
        let mdp = self.load()?;
        anyhow::ensure!(
            !mdp.test_tasks.is_empty(),
            "{}: test_tasks is empty or absent; GPI transfers to the test tasks, so give at least one",
            self.mdp.display()
        );
        Ok(mdp)
    }
}

#[derive(Subcommand)]
pub enum Demo {
    /// SFQL against Q-learning from scratch over a sequence of four-room tasks.
    Fourroom(FourroomArgs),
    /// SFQL with KTD-SF ((cell, action) inputs) against SFQL with TD-SF on four rooms, and the
    /// coverage of KTD's 95 % posterior bounds against the exact SFs.
    FourroomKtd(FourroomArgs),
}

/// The four-room demos' task sequence, seeds and output.
#[derive(clap::Args)]
pub struct FourroomArgs {
    /// Tasks in the sequence.
    #[arg(long, default_value_t = 20, value_parser = super::positive)]
    tasks: usize,
    /// Steps per task for each method.
    #[arg(long, default_value_t = 20_000, value_parser = super::positive)]
    steps: usize,
    /// First seed of the tasks and learners.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of seeds to average over (2 or more for a spread).
    #[arg(long, default_value_t = 5, value_parser = super::positive)]
    seeds: usize,
    /// Output directory for the plots and the JSON results.
    #[arg(long, default_value = "out")]
    out: PathBuf,
}

pub fn run(cmd: Tabular) -> anyhow::Result<ExitCode> {
    match cmd {
        Tabular::Gpi { mdp, eps, json } => {
            anyhow::ensure!(eps.is_finite() && eps >= 0.0, "--eps {eps}: must be finite and ≥ 0");
            let out = gpi_with_eps(&mdp.load_with_test_tasks()?, eps)?;
            if json {
                println!("{}", serde_json::to_string(&out)?);
            } else {
                for (j, p) in out.train_policies.iter().enumerate() {
                    let p: Vec<String> = p.iter().map(usize::to_string).collect();
                    println!("training policy {j} (action per state): {}", p.join(" "));
                }
                print_values(&out.test_tasks);
                print_transfer_table(&out.test_tasks);
            }
            Ok(exit_for(out.test_tasks.iter().all(|t| t.bound_holds)))
        }
        Tabular::Learn { mdp, algo, steps, seed, ktd, delta, json } => {
            let ktd = KtdParams {
                prior_var: ktd.prior_var,
                obs_noise: ktd.obs_noise,
                process_noise: ktd.process_noise,
            };
            ktd.validate()?;
            anyhow::ensure!(delta > 0.0 && delta < 1.0, "--delta {delta}: must be in (0, 1)");
            let mdp = mdp.load_with_test_tasks()?;
            let name = algo.name();
            let mut progress: Option<Progress> = None;
            let options = LearnOptions { ktd, delta };
            let report = learn_report_with(&mdp, algo, steps, seed, options, |done, total| {
                let p = progress.get_or_insert_with(|| Progress::new(total, 1, "stage", json));
                p.update(done, || {
                    if done == 1 {
                        "exact SFs computed".to_string()
                    } else if algo == Algo::Sfql {
                        format!("{name}: all training tasks learned, {steps} steps each")
                    } else {
                        format!("{name}: policy {} learned from {steps} samples", done - 2)
                    }
                });
            })?;
            if let Some(p) = &progress {
                p.finish();
            }
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("SFs learned by {name}, {steps} steps, seed {seed}");
                for (j, e) in report.psi_error.iter().enumerate() {
                    println!("  policy {j}: max |ψ̂ − ψ| = {e:.4e}");
                }
                print_transfer_table(&report.test_tasks);
                if let Some(k) = &report.ktd {
                    println!(
                        "KTD posterior (δ = {}): pointwise bound z·‖w‖·σ with z = {:.4}; ε for the bound at δ/(J·S·A)",
                        k.delta, k.z
                    );
                    println!(
                        "{:>5} {:>24} {:>24} {:>10} {:>10} {:>6}",
                        "task", "max pointwise bound", "coverage", "ε", "bound", "holds"
                    );
                    for t in &k.test_tasks {
                        let list = |v: &[f64], p: usize| {
                            v.iter().map(|x| format!("{x:.p$}")).collect::<Vec<_>>().join(" ")
                        };
                        println!(
                            "{:>5} {:>24} {:>24} {:>10.3e} {:>10.4} {:>6}",
                            t.index,
                            list(&t.eps_pointwise, 4),
                            list(&t.coverage, 3),
                            t.eps,
                            t.bound,
                            t.bound_holds
                        );
                    }
                }
            }
            Ok(exit_for(report.test_tasks.iter().all(|t| t.bound_holds)))
        }
        Tabular::Revaluation { seeds, out, json } => revaluation(seeds, out.as_deref(), json),
        Tabular::Export { mdp, out, json } => {
            sf_train::outfile::check(&out, "--out")?;
            let mdp = mdp.load()?;
            let (blob, report) = sf_train::tabular::export::export_tabular(&mdp)?;
            sf_train::outfile::write(&out, "--out", &blob)?;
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
        Tabular::Demo(Demo::Fourroom(FourroomArgs { tasks, steps, seed, seeds, out })) => {
            fourroom(tasks, steps, seed, seeds, &out)
        }
        Tabular::Demo(Demo::FourroomKtd(FourroomArgs { tasks, steps, seed, seeds, out })) => {
            use sf_train::tabular::fourroom_ktd::{compare_ktd, FOURROOM_KTD};
            sf_train::outfile::check_dir(&out, "--out")?;
            let cfg = FourRoomConfig { tasks, steps_per_task: steps, seed, ..FourRoomConfig::default() };
            let mut bar = Progress::new(seeds, 1, "seed", false);
            let summary = compare_ktd(&cfg, seeds, FOURROOM_KTD, |k| {
                bar.update(k, || format!("SFQL with TD-SF and with KTD-SF, {tasks} tasks × {steps} steps"));
            })?;
            bar.update(seeds, || "done".into());
            bar.finish();
            std::fs::create_dir_all(&out).with_context(|| format!("creating --out {}", out.display()))?;
            let path = out.join("fourroom-ktd.json");
            std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")?;
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            for r in &summary.runs {
                println!(
                    "seed {:>3}: mean reward per task SFQL/TD-SF {:>8.2}, SFQL/KTD-SF {:>8.2}; KTD 95 % coverage {:.3}",
                    r.seed,
                    mean(&r.sfql_td),
                    mean(&r.sfql_ktd),
                    mean(&r.coverage)
                );
            }
            println!(
                "over {seeds} seeds: TD-SF {:.2}, KTD-SF {:.2} mean reward per task; coverage {:.3}; wrote {}",
                summary.mean_reward_td,
                summary.mean_reward_ktd,
                summary.coverage_mean,
                path.display()
            );
            Ok(ExitCode::SUCCESS)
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
    anyhow::ensure!(tasks > 0 && steps > 0 && seeds > 0, "--tasks, --steps and --seeds must be at least 1");
    sf_train::outfile::check_dir(out, "--out")?;
    let cfg = FourRoomConfig { tasks, steps_per_task: steps, seed, ..FourRoomConfig::default() };
    let mut bar = Progress::new(seeds, 1, "seed", false);
    let summary = compare_seeds(&cfg, seeds, |k| {
        bar.update(k, || format!("SFQL and Q-learning, {tasks} tasks × {steps} steps"));
    });
    bar.update(seeds, || "done".into());
    bar.finish();
    std::fs::create_dir_all(out).with_context(|| format!("creating --out {}", out.display()))?;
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
        &format!(
            "Four rooms: reward collected in each task, mean of {seeds} seed{}",
            if seeds == 1 { "" } else { "s" }
        ),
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
            "seed {:>3}: mean reward per task SFQL {:>8.2}, Q-learning {:>8.2}, SFQL − Q-learning {:+.2}",
            r.seed,
            mean(&r.sfql),
            mean(&r.q_learning),
            r.advantage
        );
    }
    match summary.advantage_std {
        Some(sd) => println!(
            "SFQL − Q-learning, mean reward per task over {seeds} seeds: {:+.2} ± {sd:.2} (mean ± sd; > 0: SFQL collects more)",
            summary.advantage_mean
        ),
        None => println!(
            "SFQL − Q-learning, mean reward per task: {:+.2} (one seed, so no spread; > 0: SFQL collects more)",
            summary.advantage_mean
        ),
    }
    println!("wrote {} and {}", png.display(), json_path.display());
    Ok(ExitCode::SUCCESS)
}

fn revaluation(seeds: usize, out: Option<&std::path::Path>, json: bool) -> anyhow::Result<ExitCode> {
    use sf_train::tabular::revaluation::revaluation as run_all;
    if let Some(dir) = out {
        sf_train::outfile::check_dir(dir, "--out")?;
    }
    let report = run_all(seeds);
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating --out {}", dir.display()))?;
        sf_train::tabular::revaluation::plot(&report, &dir.join("revaluation.png"))?;
        std::fs::write(dir.join("revaluation.json"), serde_json::to_string_pretty(&report)? + "\n")?;
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("revaluation score, mean [95 % t-interval] over {seeds} seeds (1: full reversal, 0: none)");
        println!("{:>6} {:>28} {:>28}", "agent", "reward", "transition");
        for a in &report.agents {
            let f = |i: &sf_train::tabular::revaluation::Interval| {
                format!("{:.3} [{:.3}, {:.3}]", i.mean, i.lo, i.hi)
            };
            println!("{:>6} {:>28} {:>28}", a.name, f(&a.reward), f(&a.transition));
        }
        if let Some(dir) = out {
            println!(
                "wrote {} and {}",
                dir.join("revaluation.png").display(),
                dir.join("revaluation.json").display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Pairs shown per test task in `gpi`'s text output; `--json` holds every one.
const VALUE_ROWS: usize = 16;

/// `Q*`, `max_j Q^{π_j}` and `Q^{GPI}` per (state, action), the values the gaps are taken over.
fn print_values(tasks: &[TransferReport]) {
    for t in tasks {
        let w: Vec<String> = t.w.iter().map(|x| format!("{x}")).collect();
        println!("test task {} (w = [{}]):", t.index, w.join(", "));
        println!(
            "  {:>5} {:>6} {:>12} {:>14} {:>12} {:>4}",
            "state", "action", "q_star", "q_best_source", "q_gpi", "GPI"
        );
        let pairs: Vec<(usize, usize)> =
            (0..t.q_star.len()).flat_map(|s| (0..t.q_star[s].len()).map(move |a| (s, a))).collect();
        for &(s, a) in pairs.iter().take(VALUE_ROWS) {
            println!(
                "  {:>5} {:>6} {:>12.4} {:>14.4} {:>12.4} {:>4}",
                s,
                a,
                t.q_star[s][a],
                t.q_best_source[s][a],
                t.q_gpi[s][a],
                if t.gpi_policy.get(s) == Some(&a) { "*" } else { "" }
            );
        }
        if pairs.len() > VALUE_ROWS {
            println!("  … {} more pairs (--json prints all)", pairs.len() - VALUE_ROWS);
        }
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
