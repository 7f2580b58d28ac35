//! `sf-train reacher baseline`: the continuous-action baselines, each on every task asked for,
//! scored on the evaluation episodes of `reacher eval`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;
use sf_train::baselines::episodes::{quantile, random_return, run_episodes, Episode};
use sf_train::baselines::greedy::{Greedy, GreedySettings};
use sf_train::baselines::mpc::{Mpc, MpcSettings};
use sf_train::baselines::td3::{self, Actor, CurvePoint, Td3Settings};
use sf_train::deep::config::TrainConfig;
use sf_train::deep::eval::eval_seed;
use sf_train::deep::method::one_hot;
use sf_train::reacher::config::{TARGETS, TEST_TARGETS};

use super::progress::Progress;

/// A continuous-action baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BaselineMethod {
    /// One-step greedy on the true model over a fixed candidate set.
    Greedy1,
    /// CEM model-predictive control on the true simulator, replanned every step.
    Mpc,
    /// TD3 trained on the task with the DQN baseline's budget.
    Td3,
}

impl BaselineMethod {
    /// The name `--method` takes.
    fn name(self) -> &'static str {
        match self {
            BaselineMethod::Greedy1 => "greedy1",
            BaselineMethod::Mpc => "mpc",
            BaselineMethod::Td3 => "td3",
        }
    }
}

#[derive(clap::Args, Debug)]
pub struct BaselineCli {
    /// Which baseline.
    #[arg(long, value_enum)]
    method: BaselineMethod,
    /// Target index 0..=11 (the task is its one-hot w); repeat for several [default: the 8 test
    /// targets, 4..=11].
    #[arg(long = "target", value_name = "K")]
    targets: Vec<usize>,
    /// Seed of CEM's sampling and of TD3's training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Evaluation episodes per task.
    #[arg(long, default_value_t = 30, value_parser = super::positive)]
    episodes: usize,
    /// Seed of the episode starts, as `reacher eval --seed` (1000 is `reacher results`' seed 0,
    /// whose DQN and random returns are in results/fast-5seeds/).
    #[arg(long, default_value_t = 1000)]
    eval_seed: u64,
    /// TOML hyper-parameters: γ, TD3's budget (steps_per_task) and widths (hidden), the reacher.
    #[arg(long, default_value = "configs/reacher.toml")]
    config: PathBuf,
    /// greedy1: lattice points per axis.
    #[arg(long, default_value_t = 11)]
    grid: usize,
    /// greedy1: rounds of 5 × 5 local refinement.
    #[arg(long, default_value_t = 2)]
    refine: usize,
    /// mpc: planning horizon (steps).
    #[arg(long, default_value_t = 15, value_parser = super::positive)]
    horizon: usize,
    /// mpc: sequences per CEM round.
    #[arg(long, default_value_t = 64, value_parser = super::positive)]
    population: usize,
    /// mpc: CEM rounds per decision.
    #[arg(long, default_value_t = 5, value_parser = super::positive)]
    iterations: usize,
    /// mpc: sequences kept by each refit.
    #[arg(long, default_value_t = 6, value_parser = super::positive)]
    elites: usize,
    /// mpc: σ of the sampling Gaussian at the start of each decision.
    #[arg(long, default_value_t = 0.5)]
    init_std: f64,
    /// td3: environment steps [default: the config's steps_per_task].
    #[arg(long, value_parser = super::positive)]
    steps: Option<usize>,
    /// Write baseline.json, and TD3's weights per task, into this directory.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// One task's result.
#[derive(Debug, Serialize)]
struct TaskResult {
    target: usize,
    mean_return: f64,
    returns: Vec<f64>,
    /// `reacher eval`'s random policy on the same episodes.
    random_return: f64,
    random_returns: Vec<f64>,
    /// Tip-to-target distance over each episode's last 20 steps, all episodes pooled (cm).
    tip_cm_median: f64,
    tip_cm_p90: f64,
    /// Wall seconds of the evaluation episodes (TD3's training apart).
    eval_seconds: f64,
    /// Evaluation wall time per decision (ms).
    decision_ms: f64,
    /// Simulated steps per decision (planners).
    #[serde(skip_serializing_if = "Option::is_none")]
    simulated_steps_per_decision: Option<f64>,
    /// TD3: wall seconds of training, environment steps per second, and the learning curve.
    #[serde(skip_serializing_if = "Option::is_none")]
    train_seconds: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    train_steps_per_second: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    curve: Option<Vec<CurvePoint>>,
    /// TD3: where its weights were written.
    #[serde(skip_serializing_if = "Option::is_none")]
    weights: Option<String>,
}

#[derive(Debug, Serialize)]
struct Report {
    method: BaselineMethod,
    command: String,
    settings: serde_json::Value,
    episodes: usize,
    eval_seed: u64,
    /// Mean over the tasks of each task's mean return.
    mean_return: f64,
    wall_seconds: f64,
    tasks: Vec<TaskResult>,
}

/// `reacher baseline`.
pub fn baseline(a: &BaselineCli) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let targets: Vec<usize> = if a.targets.is_empty() { TEST_TARGETS.to_vec() } else { a.targets.clone() };
    for &k in &targets {
        anyhow::ensure!(k < TARGETS.len(), "--target {k}: there are {} targets, 0..=11", TARGETS.len());
    }
    let config = super::resolve_input(&a.config, "--config")?;
    let cfg = TrainConfig::from_file(&config)?;
    let out_file = a.out.as_ref().map(|d| d.join("baseline.json"));
    if let (Some(dir), Some(file)) = (&a.out, &out_file) {
        sf_train::outfile::check_dir(dir, "--out")?;
        sf_train::outfile::check(file, "--out")?;
    }
    let greedy = GreedySettings { grid: a.grid, refine: a.refine };
    let mpc = MpcSettings {
        horizon: a.horizon,
        population: a.population,
        iterations: a.iterations,
        elites: a.elites,
        init_std: a.init_std,
        gamma: cfg.gamma,
    };
    let td3_settings = Td3Settings {
        steps: a.steps.unwrap_or(cfg.steps_per_task),
        gamma: cfg.gamma,
        hidden: cfg.hidden.clone(),
        seed: a.seed,
        ..Td3Settings::default()
    };
    let settings = match a.method {
        BaselineMethod::Greedy1 => {
            greedy.validate().map_err(|e| anyhow::anyhow!("--grid: {e}"))?;
            serde_json::to_value(greedy)?
        }
        BaselineMethod::Mpc => {
            mpc.validate().map_err(|e| anyhow::anyhow!("mpc: {e}"))?;
            serde_json::to_value(mpc)?
        }
        BaselineMethod::Td3 => {
            anyhow::ensure!(
                a.out.is_some(),
                "--method td3 needs --out DIR: the trained weights are written there"
            );
            td3_settings.validate().map_err(|e| anyhow::anyhow!("--config {}: {e}", config.display()))?;
            super::deep::single_thread();
            serde_json::to_value(&td3_settings)?
        }
    };
    let mut tasks = Vec::new();
    for &k in &targets {
        let w = one_hot(k);
        let log = |msg: String| {
            if !a.quiet {
                eprintln!("{msg}");
            }
        };
        let each = |e: usize, ep: &Episode| {
            log(format!(
                "{} target {k}: episode {}/{}: return {:.2}, tip {:.1} cm at the end ({:.0} s)",
                a.method.name(),
                e + 1,
                a.episodes,
                ep.ret,
                ep.tail_cm.last().copied().unwrap_or(f64::NAN),
                started.elapsed().as_secs_f64()
            ))
        };
        let mut train = None;
        let t0 = Instant::now();
        let (episodes, sim_steps) = match a.method {
            BaselineMethod::Greedy1 => {
                let mut c = Greedy::new(&cfg.reacher, &w, greedy)?;
                let eps = run_episodes(&cfg.reacher, a.eval_seed, a.episodes, &w, k, &mut c, each)?;
                (eps, Some(c.simulated_steps()))
            }
            BaselineMethod::Mpc => {
                let mut c = Mpc::new(&cfg.reacher, &w, mpc, a.seed)?;
                let eps = run_episodes(&cfg.reacher, a.eval_seed, a.episodes, &w, k, &mut c, each)?;
                (eps, Some(c.simulated_steps()))
            }
            BaselineMethod::Td3 => {
                let total = td3_settings.steps;
                let mut pb = Progress::new(total, (total / 20).max(1), "step", a.quiet);
                let trained =
                    td3::train(&cfg.reacher, &w, td3_settings.clone(), 10_000, 8, &mut |s, msg| {
                        pb.update(s, || format!("target {k}: {}", msg()));
                    })?;
                pb.finish();
                let dir = a.out.as_deref().unwrap_or(Path::new(".")).join(format!("td3-t{k}-s{}", a.seed));
                save_td3(&dir, &trained)?;
                let mut c = Actor(&trained.td3);
                let eps = run_episodes(&cfg.reacher, a.eval_seed, a.episodes, &w, k, &mut c, each)?;
                train = Some((trained.wall_seconds, total, trained.curve.clone(), dir));
                (eps, None)
            }
        };
        let eval_seconds = t0.elapsed().as_secs_f64() - train.as_ref().map_or(0.0, |t| t.0);
        let decisions = (a.episodes * cfg.reacher.episode_steps) as f64;
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let random_returns: Vec<f64> = (0..a.episodes)
            .map(|e| random_return(&cfg.reacher, eval_seed(a.eval_seed, e), &w))
            .collect::<anyhow::Result<_>>()?;
        let tail: Vec<f64> = episodes.iter().flat_map(|e| e.tail_cm.iter().copied()).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        tasks.push(TaskResult {
            target: k,
            mean_return: mean(&returns),
            random_return: mean(&random_returns),
            returns,
            random_returns,
            tip_cm_median: quantile(&tail, 0.5),
            tip_cm_p90: quantile(&tail, 0.9),
            eval_seconds,
            decision_ms: 1000.0 * eval_seconds / decisions,
            simulated_steps_per_decision: sim_steps.map(|s| s as f64 / decisions),
            train_seconds: train.as_ref().map(|t| t.0),
            train_steps_per_second: train.as_ref().map(|t| t.1 as f64 / t.0),
            curve: train.as_ref().map(|t| t.2.clone()),
            weights: train.as_ref().map(|t| t.3.display().to_string()),
        });
    }
    let report = Report {
        method: a.method,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        settings,
        episodes: a.episodes,
        eval_seed: a.eval_seed,
        mean_return: tasks.iter().map(|t| t.mean_return).sum::<f64>() / tasks.len() as f64,
        wall_seconds: started.elapsed().as_secs_f64(),
        tasks,
    };
    if let Some(file) = &out_file {
        sf_train::outfile::write(file, "--out", serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{}, {} episodes from eval seed {} ({:.0} s)",
            report.method.name(),
            report.episodes,
            report.eval_seed,
            report.wall_seconds
        );
        println!(
            "{:>6} {:>8} {:>8} {:>10} {:>10} {:>11}",
            "target", "return", "random", "tip cm p50", "tip cm p90", "ms/decision"
        );
        for t in &report.tasks {
            println!(
                "{:>6} {:>8.2} {:>8.2} {:>10.2} {:>10.2} {:>11.2}",
                t.target, t.mean_return, t.random_return, t.tip_cm_median, t.tip_cm_p90, t.decision_ms
            );
        }
        println!("mean return {:.2}", report.mean_return);
        if let Some(f) = &out_file {
            println!("wrote {}", f.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// TD3's final networks: `online.safetensors` (actor and critics), `target.safetensors`, and
/// `curve.json`.
fn save_td3(dir: &Path, t: &td3::Trained) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("--out {}: {e}", dir.display()))?;
    t.td3.vars().save(dir.join("online.safetensors"))?;
    t.td3.target_vars().save(dir.join("target.safetensors"))?;
    let doc = serde_json::json!({
        "settings": t.td3.settings, "updates": t.td3.updates, "wall_seconds": t.wall_seconds, "curve": t.curve,
    });
    sf_train::outfile::write(&dir.join("td3.json"), "--out", serde_json::to_string_pretty(&doc)?.as_bytes())
}
