//! Weight averaging of a run's kept checkpoints, in the manner of stochastic weight averaging
//! (Izmailov et al. 2018; for DQN, Nikishin et al. 2018): the online weights of the newest
//! checkpoints are averaged element by element into one new checkpoint, which `eval`,
//! `results` and `export` read like any other. Averaging late checkpoints of a constant-rate run
//! cancels part of the SGD noise in the weights; the README measures what that does to transfer.
//!
//! The result holds no target network and no replay buffer: it is for evaluation and export
//! only, and `--resume` refuses it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use candle_core::{Device, Tensor};

use super::checkpoint::{list, read_meta};

/// Averages the online weights of every complete checkpoint (`ckpt-*` holding `meta.json`) in
/// `run` into `out/ckpt-{newest step}`, points `out/latest` at it and returns its path. `out`
/// must not exist yet. The checkpoints must share one network shape; the metadata is the newest
/// one's, with `command` extended by `averaged`, which should say how the average was made.
pub fn average_run(run: &Path, out: &Path, averaged: &str) -> anyhow::Result<PathBuf> {
    // A fresh directory only: `out` = `run` would overwrite the newest checkpoint.
    anyhow::ensure!(!out.exists(), "{} exists; averaging writes a new run directory", out.display());
    let mut dirs = list(run).with_context(|| format!("reading run directory {}", run.display()))?;
    dirs.retain(|d| d.join("meta.json").exists());
    anyhow::ensure!(
        dirs.len() >= 2,
        "{} holds {} complete checkpoint(s); averaging needs at least two",
        run.display(),
        dirs.len()
    );
    let newest = dirs.last().context("no checkpoint")?;
    let mut meta = read_meta(newest)?;
    let mut sum: HashMap<String, Tensor> = HashMap::new();
    for dir in &dirs {
        let m = read_meta(dir)?;
        anyhow::ensure!(
            m.shape == meta.shape,
            "{} has another network shape than {}",
            dir.display(),
            newest.display()
        );
        let file = dir.join("online.safetensors");
        let weights = candle_core::safetensors::load(&file, &Device::Cpu)
            .with_context(|| format!("reading {}", file.display()))?;
        if !sum.is_empty() {
            anyhow::ensure!(
                weights.len() == sum.len() && weights.keys().all(|k| sum.contains_key(k)),
                "{} names other tensors than {}",
                file.display(),
                dirs[0].display()
            );
        }
        for (name, w) in weights {
            let total = match sum.remove(&name) {
                Some(s) => (s + w)?,
                None => w,
            };
            sum.insert(name, total);
        }
    }
    let n = dirs.len() as f64;
    let mean: HashMap<String, Tensor> =
        sum.into_iter().map(|(k, v)| Ok((k, (v / n)?))).collect::<candle_core::Result<_>>()?;
    meta.command = format!("{} && {averaged}", meta.command);
    let name = newest.file_name().context("checkpoint name")?;
    let dir = out.join(name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    candle_core::safetensors::save(&mean, dir.join("online.safetensors"))?;
    std::fs::write(dir.join("meta.json"), serde_json::to_string_pretty(&meta)?)?;
    std::fs::write(out.join("latest"), name.to_string_lossy().as_bytes())?;
    Ok(dir)
}
