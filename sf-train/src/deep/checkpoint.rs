//! Checkpoints: safetensors weights plus a small JSON of metadata, written crash-safely.
//!
//! Layout of a run directory:
//! ```text
//! runs/NAME/
//!   latest                      name of the newest complete checkpoint (replaced by rename)
//!   ckpt-000020000/online.safetensors, target.safetensors, meta.json[, replay.safetensors]
//! ```
//! A checkpoint directory is written completely under a temporary name and renamed into place;
//! only then is `latest` replaced (write `latest.tmp`, rename). A kill at any moment leaves the
//! previous checkpoint intact and `latest` pointing at a complete one. Older checkpoints are
//! removed after the switch, keeping the newest two. Only the newest keeps its replay buffer
//! (`replay.safetensors`, up to `replay · (13 + d) · 4` bytes, 40 MB after a 400k-step run):
//! `--resume` needs it, evaluation and export do not.

use std::path::{Path, PathBuf};

use anyhow::Context;
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use super::config::TrainConfig;
use super::net::NetShape;
use super::replay::Replay;

/// The replay buffer's file inside a checkpoint directory.
pub const REPLAY_FILE: &str = "replay.safetensors";

/// One point of a learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    /// Environment steps so far.
    pub step: usize,
    /// The training task being learned.
    pub task: usize,
    /// Mean evaluation return (GPI over the policies learned so far, on that task).
    pub eval_return: f64,
    /// Mean training loss since the previous point; NaN (written as JSON `null`) for a point
    /// with no update before it, such as an adapted run's zero-shot point.
    #[serde(deserialize_with = "nan_for_null")]
    pub loss: f64,
}

/// serde_json writes a NaN as `null`; read it back as NaN.
fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// What a checkpoint's `meta.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Meta {
    /// `"sfdqn"` or `"dqn"`.
    pub kind: String,
    /// Network shape.
    pub shape: NetShape,
    /// The training configuration.
    pub config: TrainConfig,
    /// The task weights of each policy, in the network's feature space.
    pub tasks: Vec<Vec<f64>>,
    /// For DQN: the 12-feature task whose reward `φᵀw` it learned.
    pub dqn_task: Option<Vec<f64>>,
    /// Environment steps taken.
    pub step: usize,
    /// Gradient updates taken.
    pub updates: usize,
    /// Position of the ChaCha8 stream, as a decimal string (u128).
    pub rng_word_pos: String,
    /// Learning curve so far.
    pub history: Vec<EvalPoint>,
    /// Training wall time so far (s).
    pub wall_seconds: f64,
    /// The command that produced it.
    pub command: String,
}

impl Meta {
    /// Environment steps of the whole run: `steps_per_task` for each policy (one for DQN).
    pub fn total_steps(&self) -> usize {
        self.tasks.len() * self.config.steps_per_task
    }
}

/// Writes a checkpoint (with the replay buffer) atomically and points `latest` at it.
pub fn save(
    run: &Path,
    online: &VarMap,
    target: &VarMap,
    replay: &Replay,
    meta: &Meta,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(run).with_context(|| format!("creating {}", run.display()))?;
    let name = format!("ckpt-{:09}", meta.step);
    let tmp = run.join(format!(".{name}.tmp"));
    let dir = run.join(&name);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    online.save(tmp.join("online.safetensors"))?;
    target.save(tmp.join("target.safetensors"))?;
    replay.save(&tmp.join(REPLAY_FILE))?;
    std::fs::write(tmp.join("meta.json"), serde_json::to_string_pretty(meta)?)?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::rename(&tmp, &dir)?;
    let latest_tmp = run.join("latest.tmp");
    std::fs::write(&latest_tmp, &name)?;
    std::fs::rename(&latest_tmp, run.join("latest"))?;
    // Keep the newest two complete checkpoints.
    let old = list(run)?;
    for p in old.iter().rev().skip(2) {
        let _ = std::fs::remove_dir_all(p);
    }
    // The previous checkpoint's buffer is superseded by the new one's.
    if let Some(previous) = old.iter().rev().nth(1) {
        let _ = std::fs::remove_file(previous.join(REPLAY_FILE));
    }
    Ok(dir)
}

/// A run's checkpoint directories (`ckpt-*`), oldest first. Temporary ones being written are
/// named `.ckpt-*.tmp` and are not listed.
pub fn list(run: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(run)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("ckpt-")))
        .collect();
    dirs.sort();
    Ok(dirs)
}

/// The newest complete checkpoint of a run directory — or the directory itself if it is a
/// checkpoint (holds `meta.json`).
pub fn resolve(path: &Path) -> anyhow::Result<PathBuf> {
    if path.join("meta.json").exists() {
        return Ok(path.to_path_buf());
    }
    let latest = path.join("latest");
    let name = std::fs::read_to_string(&latest).with_context(|| {
        format!("{} is neither a checkpoint (no meta.json) nor a run (no latest)", path.display())
    })?;
    let dir = path.join(name.trim());
    anyhow::ensure!(
        dir.join("meta.json").exists(),
        "{} names {}, which is incomplete",
        latest.display(),
        dir.display()
    );
    Ok(dir)
}

/// Reads a checkpoint's metadata.
pub fn read_meta(dir: &Path) -> anyhow::Result<Meta> {
    let p = dir.join("meta.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}
