//! `sf-train reacher adapt`: a finished transfer run learns a new task, from GPI zero-shot
//! (see `sf_train::deep::trainer::Trainer::adapt`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use sf_train::deep::checkpoint;
use sf_train::deep::eval::one_hot_target;
use sf_train::deep::method::one_hot;
use sf_train::deep::trainer::{AdaptSettings, Trainer};
use sf_train::reacher::config::FEATURES;

/// `reacher adapt`'s flags.
#[derive(clap::Args)]
pub struct AdaptCli {
    /// The finished SF-DQN or USFA run (its newest checkpoint, with its replay buffer).
    #[arg(
        long = "checkpoint",
        visible_alias = "run",
        value_name = "DIR",
        required_unless_present = "resume"
    )]
    checkpoint: Option<PathBuf>,
    /// The new task as 12 comma-separated weights.
    #[arg(long, conflicts_with = "target", required_unless_present_any = ["target", "resume"])]
    w: Option<String>,
    /// The new task as one target's one-hot w (0..=11).
    #[arg(long, value_name = "K")]
    target: Option<usize>,
    /// Environment steps of adaptation.
    #[arg(long, default_value_t = 100_000, value_parser = super::positive)]
    steps: usize,
    /// Seed of the run and of its evaluation episodes [default: the source run's].
    #[arg(long)]
    seed: Option<u64>,
    /// The new run directory.
    #[arg(long)]
    out: PathBuf,
    /// Continue the adaptation in --out from its newest checkpoint.
    #[arg(long, conflicts_with_all = ["checkpoint", "w", "target", "seed"])]
    resume: bool,
    /// Steps between two points of the learning curve.
    #[arg(long, default_value_t = 5000, value_parser = super::positive)]
    eval_every: usize,
    /// Evaluation episodes per point.
    #[arg(long, default_value_t = 20, value_parser = super::positive)]
    eval_episodes: usize,
    /// Print one JSON object (the learning curve) instead of the summary.
    #[arg(long)]
    json: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// `reacher adapt`.
pub fn run(a: AdaptCli) -> anyhow::Result<ExitCode> {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut t = if a.resume {
        Trainer::resume(&a.out, command).with_context(|| format!("resuming {}", a.out.display()))?
    } else {
        anyhow::ensure!(
            !a.out.join("latest").exists(),
            "--out {} already holds a run; pass --resume to continue it",
            a.out.display()
        );
        let w = match (&a.w, a.target) {
            (Some(w), _) => super::deep::parse_w(w)?,
            (None, Some(k)) => {
                anyhow::ensure!(k < FEATURES, "--target {k}: there are {FEATURES} targets, 0..=11");
                one_hot(k)
            }
            (None, None) => anyhow::bail!("give the new task as --w or --target"),
        };
        let source = a.checkpoint.as_deref().ok_or_else(|| anyhow::anyhow!("give --checkpoint"))?;
        let settings = AdaptSettings {
            w,
            steps: a.steps,
            seed: a.seed,
            eval_every: a.eval_every,
            eval_episodes: a.eval_episodes,
        };
        Trainer::adapt(source, &settings, &a.out, command)?
    };
    let (dir, line) = super::deep::train_to_end(&mut t, a.quiet)?;
    let meta = checkpoint::read_meta(&dir)?;
    let task = meta.tasks.len() - 1;
    let start = task * meta.config.steps_per_task;
    let curve: Vec<(usize, f64)> =
        meta.history.iter().filter(|h| h.task == task).map(|h| (h.step - start, h.eval_return)).collect();
    let w = &meta.tasks[task];
    let (zero_shot, last) = (curve.first().map(|c| c.1), curve.last().map(|c| c.1));
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "kind": meta.kind,
                "w": w,
                "target": one_hot_target(w),
                "seed": meta.config.seed,
                "steps": meta.config.steps_per_task,
                "eval_episodes": meta.config.eval_episodes,
                "epsilon_test": meta.config.epsilon_test,
                "zero_shot": zero_shot,
                "final": last,
                "curve": curve,
                "checkpoint": dir,
                "command": meta.command,
            })
        );
    } else {
        println!("{line}");
        let f = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.2}"));
        println!(
            "return on the new task ({} episodes): zero-shot {}, after {} steps {}",
            meta.config.eval_episodes,
            f(zero_shot),
            meta.config.steps_per_task,
            f(last)
        );
    }
    Ok(ExitCode::SUCCESS)
}
