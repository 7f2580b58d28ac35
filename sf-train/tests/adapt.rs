//! `reacher adapt` in miniature: the curve starts at zero-shot GPI, the new head starts as a
//! copy of a source head, the old heads come over unchanged, resume and the NaN stop work, and
//! bad input is refused by name. The real curves are `bench/adapt_curves.sh`.

mod deep_common;
use deep_common::tiny;

use std::path::PathBuf;
use std::process::Command;

use sf_train::deep::checkpoint::read_meta;
use sf_train::deep::config::TrainConfig;
use sf_train::deep::eval::evaluate;
use sf_train::deep::method::{one_hot, Objective};
use sf_train::deep::results::load_policy;
use sf_train::deep::trainer::{AdaptSettings, Trainer};

fn run_dir(name: &str) -> PathBuf {
    deep_common::run_dir("adapt", name)
}

/// A finished tiny SF-DQN run on the four training targets.
fn source(name: &str) -> PathBuf {
    finished(name, tiny())
}

fn settings(steps: usize) -> AdaptSettings {
    AdaptSettings { w: one_hot(8), steps, seed: Some(3), eval_every: 200, eval_episodes: 3 }
}

/// A finished run of `cfg` on the four training targets.
fn finished(name: &str, cfg: TrainConfig) -> PathBuf {
    let dir = run_dir(name);
    let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
    t.train(None, |_| {}).unwrap();
    dir
}

/// Zero-shot GPI of the run `src` on target 8, on [`settings`]' episodes (seed 3, 3 episodes,
/// the run's test ε), computed by `reacher eval`'s function from its checkpoint.
fn zero_shot_gpi(src: &std::path::Path) -> f64 {
    let (policy, meta) = load_policy(src).unwrap();
    let report =
        evaluate(&policy, &meta.tasks, &meta.config.reacher, &[one_hot(8)], 3, 3, meta.config.epsilon_test)
            .unwrap();
    report.tasks[0].gpi_return
}

#[test]
fn the_curve_starts_at_zero_shot_gpi_and_the_new_head_copies_a_source() {
    let src = source("src");
    let out = run_dir("out");
    let t = Trainer::adapt(&src, &settings(600), &out, "test".into()).unwrap();
    assert_eq!(t.history.len(), 1);
    assert_eq!(t.history[0].step, 4 * 600);
    assert_eq!(t.history[0].eval_return, zero_shot_gpi(&src));
    let (policy, _) = load_policy(&src).unwrap();
    // The adapted network: heads 0..4 are the source's, head 4 a copy of one of them.
    let adapted = t.policy().unwrap();
    assert_eq!(adapted.shape.policies, 5);
    let x = [0.3, -0.2, 0.1, 0.5, -1.0, 0.7];
    let (old, new) = (policy.psi(&x), adapted.psi(&x));
    let block = 9 * 12;
    assert_eq!(&new[..4 * block], &old[..], "the old heads come over unchanged");
    let copy = &new[4 * block..];
    assert!((0..4).any(|j| copy == &old[j * block..(j + 1) * block]), "head 4 copies no source head");
}

#[test]
fn adaptation_learns_resumes_and_keeps_its_curve() {
    let src = source("src2");
    let out = run_dir("out2");
    let mut t = Trainer::adapt(&src, &settings(600), &out, "test".into()).unwrap();
    let before = t.policy().unwrap();
    t.train(Some(4 * 600 + 300), |_| {}).unwrap();
    drop(t);
    let mut t = Trainer::resume(&out, "test".into()).unwrap();
    let ckpt = t.train(None, |_| {}).unwrap();
    let meta = read_meta(&ckpt).unwrap();
    assert_eq!(meta.tasks.len(), 5);
    assert_eq!(meta.tasks[4], one_hot(8));
    assert_eq!(meta.step, 5 * 600);
    let steps: Vec<usize> = meta.history.iter().filter(|h| h.task == 4).map(|h| h.step - 2400).collect();
    assert_eq!(steps, [0, 200, 400, 600], "the curve: zero-shot, then every 200 steps");
    assert!(meta.history.iter().filter(|h| h.task == 4).all(|h| h.eval_return.is_finite()));
    let x = [0.3, -0.2, 0.1, 0.5, -1.0, 0.7];
    let after = t.policy().unwrap();
    let moved = before
        .psi(&x)
        .iter()
        .zip(after.psi(&x))
        .skip(4 * 108)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(moved > 1e-3, "the new head did not learn: moved {moved}");
}

#[test]
fn a_nan_stops_adaptation_naming_the_step() {
    let src = source("src3");
    let out = run_dir("out3");
    let mut t = Trainer::adapt(&src, &settings(600), &out, "test".into()).unwrap();
    t.poison_at_update = Some(t.updates + 50);
    let err = t.train(None, |_| {}).unwrap_err().to_string();
    assert!(err.contains("non-finite loss at environment step"), "{err}");
}

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).output().unwrap()
}

#[test]
fn bad_adaptations_are_refused_by_name() {
    let src = source("src4");
    let s = src.to_str().unwrap();
    let out = run_dir("out4");
    let o = out.to_str().unwrap();
    let stderr = |args: &[&str]| {
        let r = cli(args);
        assert!(!r.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&r.stderr).to_string()
    };
    let e = stderr(&["reacher", "adapt", "--checkpoint", s, "--w", "1,2,3", "--out", o]);
    assert!(e.contains("--w has 3 values"), "{e}");
    let e = stderr(&["reacher", "adapt", "--checkpoint", s, "--target", "12", "--out", o]);
    assert!(e.contains("--target 12"), "{e}");
    let e = stderr(&["reacher", "adapt", "--checkpoint", s, "--out", o]);
    assert!(e.contains("--target") || e.contains("--w"), "{e}");
    // A DQN run has no SFs to adapt.
    let dqn = run_dir("dqn");
    let mut t = Trainer::new(tiny(), Objective::Dqn(one_hot(5)), &dqn, "test".into()).unwrap();
    t.train(None, |_| {}).unwrap();
    let e = stderr(&["reacher", "adapt", "--checkpoint", dqn.to_str().unwrap(), "--target", "8", "--out", o]);
    assert!(e.contains("a dqn run has no successor features"), "{e}");
    // An unfinished run.
    let part = run_dir("part");
    let mut t = Trainer::new(tiny(), Objective::train_targets(), &part, "test".into()).unwrap();
    t.train(Some(900), |_| {}).unwrap();
    let e =
        stderr(&["reacher", "adapt", "--checkpoint", part.to_str().unwrap(), "--target", "8", "--out", o]);
    assert!(e.contains("stopped at step 900 of 2400"), "{e}");
    // A finished adaptation is not overwritten.
    let ok = cli(&[
        "reacher",
        "adapt",
        "--checkpoint",
        s,
        "--target",
        "8",
        "--steps",
        "200",
        "--out",
        o,
        "--quiet",
        "--json",
    ]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!(doc["target"], 8);
    assert_eq!(doc["curve"].as_array().map(|c| c.len()), Some(2), "{doc}");
    let e = stderr(&["reacher", "adapt", "--checkpoint", s, "--target", "8", "--out", o]);
    assert!(e.contains("already holds a run; pass --resume"), "{e}");
}

/// USFA adapts by fine-tuning at z = w: the same network (no new head), w joins the candidates,
/// and the curve starts at USFA-GPI over C = {w} ∪ the training tasks, `reacher eval`'s number.
#[test]
fn usfa_is_fine_tuned_at_z_equals_w_from_its_zero_shot_gpi() {
    use sf_train::deep::config::Method;
    use sf_train::deep::usfa::behaviour::Behaviour;
    use sf_train::deep::usfa::UsfaConfig;
    let cfg = TrainConfig {
        method: Method::Usfa,
        usfa: Some(UsfaConfig { behaviour: Behaviour::Dz, ..UsfaConfig::default() }),
        steps_per_task: 300,
        ..tiny()
    };
    let dir = finished("usfa-src", cfg);
    let out = run_dir("usfa-out");
    let mut a = Trainer::adapt(&dir, &settings(400), &out, "test".into()).unwrap();
    assert_eq!(a.history[0].eval_return, zero_shot_gpi(&dir));
    let ckpt = a.train(None, |_| {}).unwrap();
    let m = read_meta(&ckpt).unwrap();
    assert_eq!((m.kind.as_str(), m.shape.policies, m.tasks.len()), ("usfa", 1, 5));
    // Adaptation acts on w itself, whatever the source's behaviour was.
    assert_eq!(m.config.usfa.map(|u| u.behaviour), Some(Behaviour::Train));
    assert_eq!(m.history.iter().filter(|h| h.task == 4).count(), 3);
}

/// With one trunk per policy (and dueling heads), the new policy copies a source's trunk too.
#[test]
fn a_per_policy_dueling_run_adapts_from_its_zero_shot_gpi() {
    use sf_train::deep::config::{Head, Layout};
    let cfg = TrainConfig { layout: Layout::PerPolicy, head: Head::Dueling, ..tiny() };
    let dir = finished("pp-src", cfg);
    let out = run_dir("pp-out");
    let mut a = Trainer::adapt(&dir, &settings(200), &out, "test".into()).unwrap();
    assert_eq!(a.history[0].eval_return, zero_shot_gpi(&dir));
    let ckpt = a.train(None, |_| {}).unwrap();
    assert_eq!(read_meta(&ckpt).unwrap().shape.policies, 5);
}
