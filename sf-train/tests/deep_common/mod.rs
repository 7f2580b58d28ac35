//! What the deep-RL tests share: a tiny training config and a fresh run directory.
#![allow(dead_code)]

use std::path::PathBuf;

use sf_train::deep::config::TrainConfig;

/// A config small enough for a run of a few seconds: 600 steps per task, a 16-16 network.
pub fn tiny() -> TrainConfig {
    TrainConfig {
        replay: 10_000,
        target_sync: 100,
        steps_per_task: 600,
        warmup: 100,
        hidden: vec![16, 16],
        eval_every: 150,
        eval_episodes: 1,
        checkpoint_every: 300,
        ..TrainConfig::default()
    }
}

/// A fresh directory for a run named `name` of the test binary `suite`.
pub fn run_dir(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sf-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}
