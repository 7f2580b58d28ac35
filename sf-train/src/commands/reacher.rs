//! `sf-train reacher …`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Subcommand;
use sf_train::reacher::config::ReacherConfig;
use sf_train::reacher::render::render_png;
use sf_train::reacher::rollout::{record, ScriptedPolicy};

#[derive(Subcommand)]
pub enum ReacherCmd {
    /// Run one episode and print its constants and every step.
    Rollout {
        /// Episode seed (initial state, and the random policy's actions).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Control steps.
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
        /// Control steps.
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// How to act.
        #[arg(long, value_enum, default_value_t = ScriptedPolicy::Reach)]
        policy: ScriptedPolicy,
        /// Target index for `--policy reach`.
        #[arg(long, default_value_t = 8)]
        target: usize,
        /// The PNG to write.
        #[arg(long, default_value = "out/reacher.png")]
        out: PathBuf,
    },
}

pub fn run(cmd: ReacherCmd) -> anyhow::Result<ExitCode> {
    let cfg = ReacherConfig::default();
    match cmd {
        ReacherCmd::Rollout { seed, steps, policy, target, json } => {
            let r = record(&cfg, seed, steps, policy, target).map_err(anyhow::Error::msg)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{:>4} {:>7} {:>7} {:>7} {:>7} {:>6} {:>16}",
                    "t", "θ1", "θ2", "θ̇1", "θ̇2", "action", "tip"
                );
                for s in &r.steps {
                    println!(
                        "{:>4} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>6} ({:>6.3}, {:>6.3})",
                        s.t, s.state[0], s.state[1], s.state[2], s.state[3], s.action, s.tip[0], s.tip[1]
                    );
                }
            }
        }
        ReacherCmd::Render { seed, steps, policy, target, out } => {
            let r = record(&cfg, seed, steps, policy, target).map_err(anyhow::Error::msg)?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            let title = match policy {
                ScriptedPolicy::Reach => format!("reacher: IK servo to target {target}, seed {seed}"),
                other => format!("reacher: {other:?} policy, seed {seed}"),
            };
            render_png(&r, &out, &title)?;
            println!("wrote {}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
