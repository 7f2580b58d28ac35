//! Trainer fault tolerance: SIGKILL at random moments never leaves a run that `--resume`
//! cannot continue, and a NaN in the features stops training naming the step.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sf_train::deep::checkpoint::{read_meta, resolve};
use sf_train::deep::config::TrainConfig;
use sf_train::deep::method::Objective;
use sf_train::deep::trainer::Trainer;

fn run_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sf-crash-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `configs/smoke.toml` ten times longer (60 000 steps), with a checkpoint every 2 500 steps and a
/// smaller net: long enough that the kills below land before the fast update finishes the run
/// (at the smoke config's 6 000 steps it finished in under a second, before the third kill).
fn config() -> String {
    let smoke =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/smoke.toml")).unwrap();
    let c = smoke
        .replace("steps_per_task = 1500", "steps_per_task = 15000")
        .replace("checkpoint_every = 1000", "checkpoint_every = 2500")
        .replace("eval_every = 1500", "eval_every = 7500")
        .replace("hidden = [32, 32]", "hidden = [16, 16]");
    assert!(
        c.contains("steps_per_task = 15000")
            && c.contains("checkpoint_every = 2500")
            && c.contains("eval_every = 7500"),
        "smoke.toml changed"
    );
    c
}

fn train(dir: &Path, config: &Path, resume: bool) -> std::process::Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sf-train"));
    c.args(["reacher", "train", "--quiet", "--config"]).arg(config).arg("--out").arg(dir);
    if resume {
        c.arg("--resume");
    }
    c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

/// The newest checkpoint's step, if the run has one.
fn latest_step(dir: &Path) -> Option<usize> {
    let ckpt = resolve(dir).ok()?;
    Some(read_meta(&ckpt).expect("latest names a complete checkpoint").step)
}

#[test]
fn sigkill_during_training_loses_at_most_one_checkpoint_interval() {
    let dir = run_dir("kill");
    std::fs::create_dir_all(&dir).unwrap();
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config()).unwrap();
    let config = config_path;
    let interval = 2500;
    // Kill at staggered moments (some land inside a checkpoint write), resuming each time.
    let mut kills = 0;
    let mut resume = false;
    for delay_ms in [900u64, 1300, 700, 1700, 1100] {
        let mut child = train(&dir, &config, resume);
        let before = latest_step(&dir);
        // Wait until training has made progress past a new checkpoint, then a bit more.
        let deadline = Instant::now() + Duration::from_secs(120);
        while latest_step(&dir) == before && Instant::now() < deadline {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(delay_ms % 400));
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            assert!(status.success(), "training failed: {err}");
            break; // finished before we could kill it
        }
        let progress_at_kill = latest_step(&dir).unwrap();
        // SIGKILL: no destructors, no flush.
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        // `latest` names a complete checkpoint (read_meta would fail on a torn one) that is
        // at most one interval behind what had been reached when the kill came: the run
        // was at or after `progress_at_kill`, and checkpoints come every `interval` steps.
        let kept = latest_step(&dir).expect("a checkpoint survives the kill");
        assert!(kept >= progress_at_kill, "checkpoint went backwards: {kept} < {progress_at_kill}");
        assert_eq!(kept % interval, 0);
        // No half-written checkpoint directory is ever what `latest` names; stray temporary
        // directories are allowed and cleaned on the next save.
        resume = true;
    }
    assert!(kills >= 3, "only {kills} kills landed; the run is too short for the test");
    // Resume to the end.
    let before = latest_step(&dir).unwrap();
    let out = train(&dir, &config, true).wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let meta = read_meta(&resolve(&dir).unwrap()).unwrap();
    assert_eq!(meta.step, 60_000);
    assert!(before < 60_000);
    // The learning curve has one point per evaluation, in order, none lost or duplicated.
    let steps: Vec<usize> = meta.history.iter().map(|h| h.step).collect();
    assert_eq!(steps, (1..=8).map(|i| i * 7500).collect::<Vec<_>>());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A short run with a checkpoint every 300 steps, for the NaN tests.
fn tiny() -> TrainConfig {
    TrainConfig {
        steps_per_task: 600,
        replay: 10_000,
        target_sync: 100,
        warmup: 100,
        hidden: vec![16, 16],
        eval_every: 300,
        eval_episodes: 1,
        checkpoint_every: 300,
        ..TrainConfig::default()
    }
}

#[test]
fn nan_features_stop_training_naming_the_step_and_keep_the_checkpoint() {
    let dir = run_dir("nan-phi");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.poison_features_at_step = Some(450);
    let err = t.train(None, |_| {}).unwrap_err().to_string();
    assert!(err.contains("non-finite features at environment step 450"), "{err}");
    assert_eq!(read_meta(&resolve(&dir).unwrap()).unwrap().step, 300);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn nan_weights_stop_training_naming_the_step_and_keep_the_checkpoint() {
    let dir = run_dir("nan-w");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.poison_weights_at_step = Some(1000);
    let err = t.train(None, |_| {}).unwrap_err().to_string();
    assert!(err.contains("non-finite weights at environment step 1000"), "{err}");
    assert_eq!(read_meta(&resolve(&dir).unwrap()).unwrap().step, 900);
    std::fs::remove_dir_all(&dir).unwrap();
}
