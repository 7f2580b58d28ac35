//! `sf-train reacher …`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Subcommand;
use sf_train::deep::sfdqn::Settle;
use sf_train::reacher::config::ReacherConfig;
use sf_train::reacher::render::render_png;
use sf_train::reacher::rollout::{record, ScriptedPolicy};

/// The update `reacher speed` times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SpeedBackend {
    /// `deep::fastmlp`.
    Fast,
    /// candle's autograd and AdamW.
    Candle,
}

#[derive(Subcommand)]
pub enum ReacherCmd {
    /// Train SF-DQN on the four training targets in sequence.
    Train {
        /// TOML hyper-parameters (a relative path not in the current directory is looked up in
        /// the workspace).
        #[arg(long, default_value = "configs/reacher.toml")]
        config: PathBuf,
        /// Run directory for checkpoints and curves.
        #[arg(long)]
        out: PathBuf,
        /// Continue the run in --out from its newest checkpoint.
        #[arg(long)]
        resume: bool,
        /// Override the config's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// Zero-shot GPI returns on tasks (default: the 8 test targets), against each source and random.
    Eval {
        /// A run directory (its newest checkpoint) or one checkpoint directory.
        #[arg(long = "run", visible_alias = "checkpoint", value_name = "DIR")]
        run: PathBuf,
        /// A task as 12 comma-separated weights; repeat for several.
        #[arg(long = "w")]
        w: Vec<String>,
        /// Episodes per task.
        #[arg(long, default_value_t = 20, value_parser = super::positive)]
        episodes: usize,
        /// Seed of the episode starts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Regress each task's w from rewards seen in `--learn-steps` random steps, act by GPI on
        /// the regressed ŵ, and report its return under the given w.
        #[arg(long)]
        learn_w: bool,
        /// Interaction budget for `--learn-w`.
        #[arg(long, default_value_t = 200, value_parser = super::positive)]
        learn_steps: usize,
        /// Evaluation ε for GPI and the sources, in place of the checkpoint's `epsilon_test`
        /// (0: greedy, as `reacher baseline` acts).
        #[arg(long)]
        epsilon: Option<f64>,
    },
    /// Collect the transfer experiment (bench/reacher_transfer.sh) into results/ and plots; every
    /// run must have finished. Given a sweep folder (`sf-train sweep`), merge its finished jobs.
    Results {
        /// Directory holding sfdqn-s{seed} and dqn-t{k}-s{seed}, or a sweep folder (it holds
        /// sweep.json).
        #[arg(long, default_value = "runs")]
        runs: PathBuf,
        /// Seeds, comma-separated [default: 0,1,2]; a sweep folder's jobs name their own.
        #[arg(long)]
        seeds: Option<String>,
        /// Evaluation episodes per task.
        #[arg(long, default_value_t = 30, value_parser = super::positive)]
        episodes: usize,
        /// Output directory for reacher-transfer.json and the plots (required: nothing is
        /// written into results/ unless named).
        #[arg(long)]
        out: PathBuf,
        /// Evaluation ε for every policy, DQN included, in place of each run's `epsilon_test`
        /// (0: greedy).
        #[arg(long)]
        epsilon: Option<f64>,
        /// Normalize by the DQN returns of this earlier reacher-transfer.json instead of training
        /// dqn-t{k}-s{seed} runs (it must have been evaluated with the same episodes and ε).
        #[arg(long, value_name = "FILE")]
        baselines: Option<PathBuf>,
    },
    /// Average the online weights of a run's kept checkpoints (the newest two) into a new run
    /// directory that `eval`, `results` and `export` read; it cannot be resumed.
    Average {
        /// The run directory whose checkpoints are averaged.
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
        /// The new run directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Learn a new task from a finished SF-DQN or USFA run, starting from GPI zero-shot: a new
    /// ψ for the task trained with GPI over the old policies as behaviour (SF-DQN), or the
    /// universal network fine-tuned at z = w (USFA); writes its learning curve.
    Adapt(super::adapt::AdaptCli),
    /// Settle a finished run: freeze its policies and fit their SFs to them with more updates
    /// on its replay buffer, into a new run directory (no environment steps).
    Settle {
        /// The finished run directory (its newest checkpoint and replay buffer are read).
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
        /// The new run directory.
        #[arg(long)]
        out: PathBuf,
        /// Settling updates.
        #[arg(long, default_value_t = 100_000, value_parser = super::positive)]
        updates: usize,
        /// Bootstrap policies: frozen (policy evaluation) or moving (training's targets; the
        /// ablation).
        #[arg(long, value_enum, default_value_t = Settle::Frozen)]
        targets: Settle,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// Time SF-DQN gradient updates on one thread (bench/train_speed.sh): a replay buffer of
    /// random-action transitions, then `--updates` updates on task `--task` (policies 0..=task).
    Speed {
        /// TOML hyper-parameters (batch, widths, layout, heads).
        #[arg(long, default_value = "configs/reacher.toml")]
        config: PathBuf,
        /// Which update: fast or candle (the reference).
        #[arg(long, value_enum, default_value_t = SpeedBackend::Fast)]
        backend: SpeedBackend,
        /// Timed updates (after 200 untimed ones, and the recorded one).
        #[arg(long, default_value_t = 5000, value_parser = super::positive)]
        updates: usize,
        /// Training task; 3 trains all four policies.
        #[arg(long, default_value_t = 3)]
        task: usize,
        /// Random-action transitions in the replay buffer.
        #[arg(long, default_value_t = 20_000, value_parser = super::positive)]
        fill: usize,
        /// Also write one update's weights, batch, loss and gradient as JSON here (for
        /// `bench/torch_sfdqn.py --check`).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// The DQN baseline on one target, same budget and width: the normalization's 1.
    Dqn {
        /// Target index 0..=11 (the same index as `rollout --target`).
        #[arg(long = "target", visible_alias = "task", value_name = "K")]
        target: usize,
        /// TOML hyper-parameters (steps_per_task is the budget).
        #[arg(long, default_value = "configs/reacher.toml")]
        config: PathBuf,
        /// Run directory.
        #[arg(long)]
        out: PathBuf,
        /// Override the config's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// A continuous-action baseline (one-step greedy or CEM-MPC on the true simulator, or TD3
    /// trained on the task) on each target, scored on `reacher eval`'s episode starts.
    Baseline(super::baseline::BaselineCli),
    /// The references of the transfer tables on their own episodes: a discrete MPC oracle (CEM
    /// over the 9 actions on the true simulator), one-step greedy and random, per seed × target.
    References(super::references::ReferencesCli),
    /// Transfer tables normalized by their DQN and by the MPC oracle of `references`, with the
    /// IQM and its stratified-bootstrap interval (report.md, report.json, report.png).
    Report(super::report::ReportCli),
    /// Quantize an SF-DQN checkpoint to an int8 sf-infer blob (post-training quantization).
    Export(super::export::ExportCli),
    /// Q_w(s, ·) over the action box of a continuous blob at a few states of one episode, with
    /// the device's action and each policy's box maximum marked (PNG).
    QBox(super::qbox::QBoxCli),
    /// Run one episode and print its constants (one `# name value` line each) and every step.
    Rollout {
        /// Episode seed (initial state, and the random policy's actions).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Control steps, 1..=100 (one episode).
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// How to act.
        #[arg(long, value_enum, default_value_t = ScriptedPolicy::Random)]
        policy: ScriptedPolicy,
        /// Target index for `--policy reach`.
        #[arg(long, default_value_t = 8)]
        target: usize,
        /// Print one JSON object `{"constants": …, "steps": […]}` and nothing else.
        #[arg(long)]
        json: bool,
    },
    /// Draw an episode (arm, targets, tip path) to a PNG.
    Render {
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Control steps, 1..=100 (one episode).
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// How to act.
        #[arg(long, value_enum, default_value_t = ScriptedPolicy::Reach)]
        policy: ScriptedPolicy,
        /// Target index for `--policy reach`.
        #[arg(long, default_value_t = 8)]
        target: usize,
        /// The PNG to write (its name must end in .png).
        #[arg(long, default_value = "out/reacher.png")]
        out: PathBuf,
    },
}

pub fn run(cmd: ReacherCmd) -> anyhow::Result<ExitCode> {
    let cfg = ReacherConfig::default();
    match cmd {
        ReacherCmd::Train { config, out, resume, seed, quiet } => {
            return super::deep::train(&config, &out, resume, seed, quiet)
        }
        ReacherCmd::Eval { run, w, episodes, seed, json, learn_w, learn_steps, epsilon } => {
            return super::deep::eval(&run, &w, episodes, seed, json, learn_w.then_some(learn_steps), epsilon)
        }
        ReacherCmd::Export(a) => return super::export::export(&a),
        ReacherCmd::QBox(a) => return super::qbox::q_box(&a),
        ReacherCmd::Baseline(a) => return super::baseline::baseline(&a),
        ReacherCmd::References(a) => return super::references::references(&a),
        ReacherCmd::Report(a) => return super::report::report(&a),
        ReacherCmd::Results { runs, seeds, episodes, out, epsilon, baselines } => {
            return super::deep::results(
                &runs,
                seeds.as_deref(),
                episodes,
                epsilon,
                baselines.as_deref(),
                &out,
            )
        }
        ReacherCmd::Average { run, out } => {
            let command = format!("sf-train reacher average --run {} --out {}", run.display(), out.display());
            let dir = sf_train::deep::average::average_run(&run, &out, &command)?;
            println!("averaged {} into {}", run.display(), dir.display());
        }
        ReacherCmd::Adapt(a) => return super::adapt::run(a),
        ReacherCmd::Settle { run, out, updates, targets, quiet } => {
            return super::deep::settle(&run, &out, updates, targets, quiet)
        }
        ReacherCmd::Speed { config, backend, updates, task, fill, record, json } => {
            return super::deep::speed(&config, backend, updates, task, fill, record.as_deref(), json)
        }
        ReacherCmd::Dqn { target, config, out, seed, quiet } => {
            return super::deep::dqn(target, &config, &out, seed, quiet)
        }
        ReacherCmd::Rollout { seed, steps, policy, target, json } => {
            check_steps(steps, &cfg)?;
            let r = record(&cfg, seed, steps, policy, target).map_err(anyhow::Error::msg)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print!("{}", constants_text(&r.constants)?);
                println!(
                    "{:>4} {:>7} {:>7} {:>7} {:>7} {:>6} {:>16}",
                    "t", "θ1", "θ2", "θ̇1", "θ̇2", "action", "tip"
                );
                for s in &r.steps {
                    println!(
                        "{:>4} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>6} ({:>6.3}, {:>6.3})",
                        s.t,
                        s.state[0],
                        s.state[1],
                        s.state[2],
                        s.state[3],
                        s.action.map_or_else(|| "box".to_string(), |a| a.to_string()),
                        s.tip[0],
                        s.tip[1]
                    );
                }
            }
        }
        ReacherCmd::Render { seed, steps, policy, target, out } => {
            check_steps(steps, &cfg)?;
            anyhow::ensure!(
                out.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")),
                "--out {}: the picture is a PNG; give a file name ending in .png",
                out.display()
            );
            sf_train::outfile::check(&out, "--out")?;
            let r = record(&cfg, seed, steps, policy, target).map_err(anyhow::Error::msg)?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("--out {}: creating {}", out.display(), dir.display()))?;
            }
            let title = match policy {
                ScriptedPolicy::Reach => format!(
                    "reacher: IK servo to target {target}, seed {seed}; tip ends {:.1} cm from it",
                    100.0 * sf_train::reacher::render::final_distance(&r, target)
                ),
                other => format!("reacher: {other:?} policy, seed {seed}"),
            };
            let commanded = (policy == ScriptedPolicy::Reach).then_some(target);
            render_png(&r, &out, &title, commanded).with_context(|| format!("--out {}", out.display()))?;
            println!("wrote {}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The rollout's constants in text mode: one `# name value` line each, the same fields as the
/// JSON's `constants`.
fn constants_text(c: &sf_train::reacher::rollout::Constants) -> anyhow::Result<String> {
    let serde_json::Value::Object(fields) = serde_json::to_value(c)? else {
        anyhow::bail!("the constants are not a JSON object");
    };
    let mut s = String::new();
    for (name, v) in fields {
        let v = match v {
            serde_json::Value::String(t) => t,
            other => other.to_string().replace(',', ", "),
        };
        s += &format!("# {name:<14} {v}\n");
    }
    Ok(s)
}

/// `--steps` of a rollout or render: one episode at most, and at least one step.
fn check_steps(steps: usize, cfg: &ReacherConfig) -> anyhow::Result<()> {
    let n = cfg.episode_steps;
    anyhow::ensure!(
        (1..=n).contains(&steps),
        "--steps {steps}: an episode has {n} control steps; give 1..={n}"
    );
    Ok(())
}
