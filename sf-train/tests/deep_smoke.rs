//! SF-DQN in miniature: the loss falls, evaluation works, checkpoints resume, NaNs stop training
//! with the last good checkpoint kept, configs fail with the field named. The real run is
//! `bench/reacher_transfer.sh`; this is the CI smoke test.

mod deep_common;
use deep_common::tiny;

use std::path::PathBuf;
use std::process::Command;

use sf_train::deep::checkpoint::{read_meta, resolve, REPLAY_FILE};
use sf_train::deep::config::{ConfigError, Head, TrainConfig};
use sf_train::deep::method::{one_hot, Objective};
use sf_train::deep::results::{collect, load_policy};
use sf_train::deep::sfdqn::Settle;
use sf_train::deep::trainer::Trainer;

fn run_dir(name: &str) -> PathBuf {
    deep_common::run_dir("deep", name)
}

#[test]
fn the_loss_falls_and_checkpoints_hold_the_curve() {
    let dir = run_dir("loss");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    let ckpt = t.train(None, |_| {}).unwrap();
    let meta = read_meta(&ckpt).unwrap();
    assert_eq!(meta.step, 2400);
    assert_eq!(meta.history.len(), 16);
    assert!(meta.history.iter().all(|h| h.eval_return.is_finite()));
    let task0: Vec<f64> = meta.history.iter().filter(|h| h.task == 0).map(|h| h.loss).collect();
    assert!(task0.last().unwrap() < task0.first().unwrap(), "task-0 loss did not fall: {task0:?}");
    assert!(ckpt.join("online.safetensors").exists() && ckpt.join("target.safetensors").exists());
    assert_eq!(resolve(&dir).unwrap(), ckpt);
}

#[test]
fn dueling_heads_train_and_load_as_the_same_function() {
    let dir = run_dir("dueling");
    let cfg = TrainConfig { head: Head::Dueling, lr_final: Some(1e-4), ..tiny() };
    let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
    let ckpt = t.train(None, |_| {}).unwrap();
    let meta = read_meta(&ckpt).unwrap();
    assert_eq!(meta.shape.head, Head::Dueling);
    let task0: Vec<f64> = meta.history.iter().filter(|h| h.task == 0).map(|h| h.loss).collect();
    assert!(task0.last().unwrap() < task0.first().unwrap(), "task-0 loss did not fall: {task0:?}");
    // The checkpoint holds the value parts too: loaded, it is the trainer's network (the fold
    // itself is checked against candle's forward in `deep::policy`'s unit test).
    let (policy, _) = load_policy(&dir).unwrap();
    assert_eq!(
        policy.psi(&[1.0, 0.0, 0.5, 0.5, 0.1, -0.2]),
        t.policy().unwrap().psi(&[1.0, 0.0, 0.5, 0.5, 0.1, -0.2])
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn double_targets_train_and_change_the_updates() {
    let run = |double_target: bool, name: &str| {
        let cfg = TrainConfig { double_target, steps_per_task: 300, ..tiny() };
        let dir = run_dir(name);
        let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
        t.train(Some(600), |_| {}).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        (t.history.clone(), t.policy().unwrap().psi(&[1.0, 0.0, 0.5, 0.5, 0.1, -0.2]))
    };
    let (history, psi) = run(true, "double");
    let task0: Vec<f64> = history.iter().filter(|h| h.task == 0).map(|h| h.loss).collect();
    assert!(task0.last().unwrap() < task0.first().unwrap(), "task-0 loss did not fall: {task0:?}");
    // Same seed and first samples: the runs part where an online and a target argmax first
    // differ, so the weights must too.
    assert_ne!(psi, run(false, "single").1);
}

#[test]
fn training_is_repeatable_for_a_seed() {
    let cfg = TrainConfig { steps_per_task: 300, ..tiny() };
    let run = |name: &str| {
        let mut t =
            Trainer::new(cfg.clone(), Objective::train_targets(), &run_dir(name), "test".into()).unwrap();
        t.train(Some(400), |_| {}).unwrap();
        t.history.clone()
    };
    assert_eq!(run("rep-a"), run("rep-b"));
}

#[test]
fn resume_continues_from_the_last_checkpoint() {
    let dir = run_dir("resume");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(Some(900), |_| {}).unwrap();
    drop(t);
    let mut r = Trainer::resume(&dir, "test --resume".into()).unwrap();
    assert_eq!(r.step, 900);
    // The buffer comes back whole, so updates continue at once instead of after a new warm-up.
    assert_eq!(r.replay_len(), 900);
    r.train(Some(901), |_| {}).unwrap();
    assert_eq!(r.updates, 900 - 100 + 1 + 1);
    let ckpt = r.train(None, |_| {}).unwrap();
    let meta = read_meta(&ckpt).unwrap();
    assert_eq!(meta.step, 2400);
    // Only the newest checkpoint keeps its replay buffer.
    let with_replay: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("meta.json").exists())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), p.join(REPLAY_FILE).exists()))
        .collect();
    assert_eq!(with_replay.len(), 2, "{with_replay:?}");
    assert!(with_replay.iter().all(|(name, has)| *has == name.ends_with("2400")), "{with_replay:?}");
    let steps: Vec<usize> = meta.history.iter().map(|h| h.step).collect();
    assert_eq!(steps, (1..=16).map(|i| i * 150).collect::<Vec<_>>());
}

#[test]
fn a_resumed_run_reports_only_its_own_steps_and_updates() {
    let dir = run_dir("resume-cli");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(Some(1800), |_| {}).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(["reacher", "train", "--out", dir.to_str().unwrap(), "--resume", "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // 600 steps remain, each with one update (the restored buffer is past the warm-up); the
    // 1 700 updates before the resume are not this run's.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with("trained 600 steps, 600 updates in "), "{stdout}");
}

#[test]
fn a_logged_run_prints_plain_progress_lines() {
    // stderr is a pipe here, as in a log file: indicatif would draw nothing.
    let dir = run_dir("progress-lines");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(Some(1800), |_| {}).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(["reacher", "train", "--out", dir.to_str().unwrap(), "--resume"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("step ")).collect();
    // Every 120 steps (a twentieth of 2400) from the resumed 1800, and the last.
    assert_eq!(lines.len(), 5, "{err}");
    assert!(lines[0].starts_with("step 1920/2400 (80 %"), "{err}");
    assert!(lines[4].starts_with("step 2400/2400 (100 %"), "{err}");
    assert!(lines.iter().all(|l| l.contains(" loss ") && !l.contains("NaN")), "{err}");
}

#[test]
fn a_nan_loss_stops_training_naming_the_step_and_keeps_the_checkpoint() {
    let dir = run_dir("nan");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.poison_at_update = Some(400);
    let err = t.train(None, |_| {}).unwrap_err().to_string();
    assert!(err.contains("non-finite loss at environment step"), "{err}");
    assert!(err.contains("update 400"), "{err}");
    // The checkpoint at step 300 is intact and is what `latest` names.
    let kept = resolve(&dir).unwrap();
    assert_eq!(read_meta(&kept).unwrap().step, 300);
    assert!(err.contains(&kept.display().to_string()), "{err}");
}

#[test]
fn dqn_baseline_trains_on_one_task() {
    let dir = run_dir("dqn");
    let mut w = vec![0.0; 12];
    w[5] = 1.0;
    let mut t =
        Trainer::new(TrainConfig { steps_per_task: 400, ..tiny() }, Objective::Dqn(w), &dir, "test".into())
            .unwrap();
    let meta = read_meta(&t.train(None, |_| {}).unwrap()).unwrap();
    assert_eq!((meta.kind.as_str(), meta.shape.policies, meta.shape.features), ("dqn", 1, 1));
}

#[test]
fn results_take_only_finished_runs() {
    let runs = run_dir("results");
    let cfg = TrainConfig { steps_per_task: 300, ..tiny() };
    let mut sf =
        Trainer::new(cfg.clone(), Objective::train_targets(), &runs.join("sfdqn-s0"), "test".into()).unwrap();
    sf.train(Some(600), |_| {}).unwrap();
    let err = collect(&runs, &[0], 1, None, None).unwrap_err().to_string();
    assert!(err.contains("sfdqn-s0 stopped at step 600 of 1200"), "{err}");
    sf.train(None, |_| {}).unwrap();
    let err = collect(&runs, &[0], 1, None, None).unwrap_err().to_string();
    assert!(err.contains("dqn-t4-s0"), "a missing baseline must be named: {err}");
    let dqn = |k: usize, stop: Option<usize>| {
        let dir = runs.join(format!("dqn-t{k}-s0"));
        Trainer::new(cfg.clone(), Objective::Dqn(one_hot(k)), &dir, "test".into())
            .unwrap()
            .train(stop, |_| {})
            .unwrap();
    };
    for k in 4..12 {
        dqn(k, if k == 9 { Some(150) } else { None });
    }
    let err = collect(&runs, &[0], 1, None, None).unwrap_err().to_string();
    assert!(err.contains("dqn-t9-s0 stopped at step 150 of 300"), "{err}");
    dqn(9, None);
    let table = collect(&runs, &[0], 1, None, None).unwrap();
    assert_eq!(table.rows.iter().map(|r| r.target).collect::<Vec<_>>(), (4..12).collect::<Vec<_>>());
    // An ε override reaches every policy: at ε = 1 GPI, the sources and DQN all take the
    // episode stream's random actions, so each return is the random policy's to the bit.
    let random = collect(&runs, &[0], 1, Some(1.0), None).unwrap();
    assert_eq!(random.epsilon_override, Some(1.0));
    for r in &random.rows {
        assert_eq!((r.gpi, r.best_source, r.dqn), (r.random, r.random, r.random), "target {}", r.target);
    }
    assert!(table.rows.iter().any(|r| r.gpi != r.random), "ε 0.03 must not act at random");
    for bad in [1.5, -0.1, f64::NAN] {
        let err = collect(&runs, &[0], 1, Some(bad), None).unwrap_err().to_string();
        assert!(err.contains("the evaluation ε = ") && err.contains("is outside [0, 1]"), "{err}");
    }
}

#[test]
fn eval_reports_gpi_sources_and_random_as_json() {
    let dir = run_dir("eval");
    let mut t = Trainer::new(
        TrainConfig { steps_per_task: 200, ..tiny() },
        Objective::train_targets(),
        &dir,
        "test".into(),
    )
    .unwrap();
    t.train(None, |_| {}).unwrap();
    let bin = env!("CARGO_BIN_EXE_sf-train");
    let out = Command::new(bin)
        .args(["reacher", "eval", "--checkpoint", dir.to_str().unwrap(), "--episodes", "2", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tasks = v["tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 8, "the 8 test targets by default");
    for t in tasks {
        assert_eq!(t["w"].as_array().unwrap().len(), 12);
        assert!(t["gpi_return"].as_f64().unwrap().is_finite());
        assert_eq!(t["source_returns"].as_array().unwrap().len(), 4);
        assert!(t["random_return"].as_f64().unwrap().is_finite());
    }
    // Explicit tasks, and a bad one.
    let w = "0,0,0,0,0,0,0,0,1,0,0,0";
    let out = Command::new(bin)
        .args([
            "reacher",
            "eval",
            "--checkpoint",
            dir.to_str().unwrap(),
            "--episodes",
            "1",
            "--w",
            w,
            "--w",
            w,
            "--json",
        ])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["tasks"].as_array().unwrap().len(), 2);
    // --learn-w: ŵ regressed from observed rewards, GPI on ŵ scored under the given w.
    let out = Command::new(bin)
        .args(["reacher", "eval", "--checkpoint", dir.to_str().unwrap(), "--episodes", "1", "--w", w])
        .args(["--learn-w", "--learn-steps", "150", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = &v["tasks"][0];
    assert_eq!(t["w_hat"].as_array().unwrap().len(), 12);
    assert!(t["gpi_return_learned_w"].as_f64().unwrap().is_finite());
    let bad = Command::new(bin)
        .args(["reacher", "eval", "--checkpoint", dir.to_str().unwrap(), "--w", "1,2,3"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--w has 3 values"));
}

#[test]
fn config_errors_name_the_field() {
    let good =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/reacher.toml")).unwrap();
    assert!(TrainConfig::from_toml(&good).is_ok());
    let cases = [
        (good.replace("gamma = 0.9", "gamma = 1.5"), "gamma = 1.5 is outside [0, 1)"),
        (good.replace("batch = 32", "batch = 0"), "batch must be at least 1"),
        (good.replace("lr = 1e-3", "lr = \"fast\""), "lr"),
        (good.replace("seed = 0", "seed = 0\nlearning_rate = 3"), "unknown field `learning_rate`"),
        (good.replace("layout = \"shared\"", "layout = \"tree\""), "layout"),
        (good.clone() + "\n[reacher]\ndamping = -1.0\n", "reacher"),
    ];
    for (text, want) in cases {
        let err = TrainConfig::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains(want), "{err:?} should mention {want:?}");
    }
    let missing = TrainConfig::from_file(std::path::Path::new("/nonexistent.toml")).unwrap_err();
    assert!(matches!(missing, ConfigError::Io { .. }) && missing.to_string().contains("/nonexistent.toml"));
}

#[test]
fn averaging_checkpoints_gives_the_mean_weights_and_refuses_to_resume() {
    use candle_core::Device;
    use sf_train::deep::average::average_run;
    let dir = run_dir("avg");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(Some(300), |_| {}).unwrap();
    let out = run_dir("avg-out");
    let err = average_run(&dir, &out, "avg").unwrap_err().to_string();
    assert!(err.contains("holds 1 complete checkpoint(s)"), "{err}");
    t.train(None, |_| {}).unwrap();
    let made = average_run(&dir, &out, "avg").unwrap();
    assert_eq!(made, out.join("ckpt-000002400"));
    assert_eq!(resolve(&out).unwrap(), made);
    // The independent reference: each weight is the mean of the kept checkpoints' (2100, 2400).
    let load =
        |p: PathBuf| candle_core::safetensors::load(p.join("online.safetensors"), &Device::Cpu).unwrap();
    let (a, b, m) = (load(dir.join("ckpt-000002100")), load(dir.join("ckpt-000002400")), load(made.clone()));
    assert_eq!(m.len(), a.len());
    let mut moved = 0.0f64;
    for (name, mean) in &m {
        let flat = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let (x, y, z) = (flat(&a[name]), flat(&b[name]), flat(mean));
        for i in 0..z.len() {
            let want = (x[i] as f64 + y[i] as f64) / 2.0;
            assert!((z[i] as f64 - want).abs() <= 1e-6 * want.abs().max(1.0), "{name}[{i}]");
            moved += (x[i] - y[i]).abs() as f64;
        }
    }
    assert!(moved > 0.0, "the two checkpoints are identical, so the test shows nothing");
    let meta = read_meta(&made).unwrap();
    assert_eq!((meta.step, meta.command.as_str()), (2400, "test && avg"));
    load_policy(&out).unwrap();
    let err = Trainer::resume(&out, "resume".into()).err().unwrap().to_string();
    assert!(err.contains("cannot be resumed"), "{err}");
    let err = average_run(&dir, &out, "avg").unwrap_err().to_string();
    assert!(err.contains("exists"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn settling_fits_the_frozen_policies_into_a_new_run_and_leaves_the_old_one() {
    use candle_core::Device;
    let dir = run_dir("settle");
    let cfg = TrainConfig { steps_per_task: 300, ..tiny() };
    let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(Some(600), |_| {}).unwrap();
    let err = t.settle(10, Settle::Frozen, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("settling follows a finished run") && err.contains("600 of 1200"), "{err}");
    let done = t.train(None, |_| {}).unwrap();
    let before = read_meta(&done).unwrap();

    let out = run_dir("settle-out");
    let mut s = Trainer::resume(&dir, "test && settle".into()).unwrap();
    s.relocate(&out);
    let mut losses = Vec::new();
    s.settle(1500, Settle::Frozen, |u, l| {
        assert_eq!(u, losses.len() + 1);
        losses.push(l)
    })
    .unwrap();
    // The targets' policies are fixed and the rate falls to 0, so the TD loss settles lower.
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (first, last) = (mean(&losses[..200]), mean(&losses[losses.len() - 200..]));
    assert!(last < first, "settling loss did not fall: {first} -> {last}");
    let made = s.checkpoint(std::time::Instant::now()).unwrap();
    assert_eq!(made, out.join("ckpt-000001200"));
    let meta = read_meta(&made).unwrap();
    assert_eq!((meta.step, meta.updates), (before.step, before.updates + 1500));
    assert_eq!(meta.command, "test && settle");
    // The finished run is untouched and its weights differ from the settled ones.
    assert_eq!(resolve(&dir).unwrap(), done);
    let load =
        |p: &PathBuf| candle_core::safetensors::load(p.join("online.safetensors"), &Device::Cpu).unwrap();
    type Weights = std::collections::HashMap<String, candle_core::Tensor>;
    let l1 = |a: &Weights, b: &Weights| -> f32 {
        a.iter()
            .map(|(k, x)| (x - &b[k]).unwrap().abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap())
            .sum()
    };
    let (a, b) = (load(&done), load(&made));
    assert!(l1(&a, &b) > 0.0, "settling changed no weight");
    load_policy(&out).unwrap();
    // The ablation, moving targets, starts from the same state and draws the same batches, so
    // only its bootstrap actions differ: its weights must come out different.
    let moving = run_dir("settle-moving");
    let mut m = Trainer::resume(&dir, "test && settle --targets moving".into()).unwrap();
    m.relocate(&moving);
    m.settle(1500, Settle::Moving, |_, _| {}).unwrap();
    let c = load(&m.checkpoint(std::time::Instant::now()).unwrap());
    assert!(l1(&b, &c) > 0.0, "frozen and moving targets gave the same weights");
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&moving).unwrap();
}
