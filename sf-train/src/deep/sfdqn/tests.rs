use std::collections::BTreeMap;

use candle_nn::VarMap;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::deep::config::{Backend, Layout};
use crate::deep::fastmlp::FastSf;
use crate::deep::method::one_hot;
use crate::deep::trainer::random_replay;
use crate::reacher::config::FEATURES;

/// A method with a prefilled replay buffer, updated as the trainer updates it.
pub(crate) struct Bench<M> {
    pub m: M,
    pub replay: Replay,
    pub rng: ChaCha8Rng,
    pub cfg: TrainConfig,
    updates: usize,
}

impl<M: Method> Bench<M> {
    /// `method` with the replay and stream of a fresh trainer after `prefill_random(3000)`.
    pub fn new(method: M, cfg: TrainConfig) -> Bench<M> {
        let (replay, rng) = random_replay(&method, &cfg, 3000);
        Bench { m: method, replay, rng, cfg, updates: 0 }
    }

    /// `Trainer::update_once(task)` at environment step 0.
    pub fn update_once(&mut self, task: usize) -> f64 {
        let batch = self.replay.sample(self.cfg.batch, &mut self.rng);
        let u =
            Update { task, lr: self.cfg.lr_at(0), index: self.updates, poison: false, rng: &mut self.rng };
        let l = self.m.update(batch, u).unwrap();
        self.updates += 1;
        l
    }
}

fn bench(backend: Backend, layout: Layout, name: &str) -> Bench<SfDqn> {
    let objective =
        if name.starts_with("dqn") { Objective::Dqn(one_hot(7)) } else { Objective::train_targets() };
    let cfg = TrainConfig { target_sync: 100, backend, layout, ..TrainConfig::default() };
    Bench::new(SfDqn::new(&cfg, objective).unwrap(), cfg)
}

fn vars_of(vars: &VarMap) -> BTreeMap<String, Vec<f32>> {
    let data = vars.data().lock().unwrap();
    data.iter().map(|(n, v)| (n.clone(), v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())).collect()
}

fn max_abs_diff(a: &VarMap, b: &VarMap) -> f32 {
    let (a, b) = (vars_of(a), vars_of(b));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    a.iter().flat_map(|(n, x)| x.iter().zip(&b[n]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max)
}

/// The largest weight difference, online or target, between two learners (brought up to date).
pub(crate) fn learner_diff(a: &Learner, b: &Learner) -> f32 {
    let ((ao, at), (bo, bt)) = (a.vars().unwrap(), b.vars().unwrap());
    max_abs_diff(ao, bo).max(max_abs_diff(at, bt))
}

/// How far `a`'s online weights are from `b`'s.
pub(crate) fn online_diff(a: &Learner, b: &Learner) -> f32 {
    max_abs_diff(a.vars().unwrap().0, b.vars().unwrap().0)
}

/// The fast update against the candle one from the same seed: same batches (the replay and
/// the RNG are shared code), 200 updates on task 0, 200 on task 1 and 600 on task 3, target
/// syncs every 100. Returns the largest weight difference and the largest loss difference.
fn fast_against_candle(layout: Layout, name: &str) -> (f32, f64) {
    let mut c = bench(Backend::Candle, layout, name);
    let mut f = bench(Backend::Fast, layout, name);
    assert_eq!((c.m.learner.backend(), f.m.learner.backend()), ("candle", "fast"));
    assert_eq!(online_diff(&c.m.learner, &f.m.learner), 0.0, "the two start from different weights");
    let mut loss_diff = 0.0f64;
    let tasks = c.m.spec.tasks.len() - 1;
    for (task, n) in [(0, 200), (1.min(tasks), 200), (3.min(tasks), 600)] {
        for _ in 0..n {
            let (lc, lf) = (c.update_once(task), f.update_once(task));
            loss_diff = loss_diff.max((lc - lf).abs() / lc.abs().max(1e-6));
        }
    }
    let w = learner_diff(&c.m.learner, &f.m.learner);
    // The weights did move: the comparison is not between two untouched networks.
    let fresh = bench(Backend::Candle, layout, name);
    let moved = online_diff(&c.m.learner, &fresh.m.learner);
    assert!(moved > 0.05, "1000 updates moved the weights by only {moved}");
    (w, loss_diff)
}

#[test]
fn the_fast_update_follows_the_candle_update_for_1000_updates_shared_trunk() {
    let (w, l) = fast_against_candle(Layout::Shared, "shared");
    eprintln!("shared: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
    // Measured: 2e-6 and 7e-7; a real difference in the math shows at 1e-3 and more.
    assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
    assert!(l < 1e-5, "losses differ by {l} (relative)");
}

#[test]
fn the_fast_update_follows_the_candle_update_for_1000_updates_per_policy_trunks() {
    let (w, l) = fast_against_candle(Layout::PerPolicy, "perpolicy");
    eprintln!("per-policy: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
    // Measured: 2e-6 and 7e-7; a real difference in the math shows at 1e-3 and more.
    assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
    assert!(l < 1e-5, "losses differ by {l} (relative)");
}

#[test]
fn the_fast_update_follows_the_candle_update_for_1000_updates_dqn() {
    let (w, l) = fast_against_candle(Layout::Shared, "dqn");
    eprintln!("dqn: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
    // Measured: 1.6e-6 and 1.4e-5 (DQN's one-feature losses are small, so their relative
    // rounding is larger).
    assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
    assert!(l < 1e-4, "losses differ by {l} (relative)");
}

#[test]
fn the_fast_gradient_equals_candles_autograd_with_and_without_fma() {
    for layout in [Layout::Shared, Layout::PerPolicy] {
        let mut c = bench(Backend::Candle, layout, "grad");
        // Move the weights off their initial values, and the target network off the online one.
        for _ in 0..150 {
            c.update_once(1);
        }
        let batch = c.replay.sample(c.cfg.batch, &mut c.rng);
        let l = &c.m.learner;
        for active in [1, 2, 4] {
            let next = obs_tensor(&batch.next_obs).unwrap();
            let next_psi = l.target_psi(&next).unwrap();
            let boot = c.m.training_bootstrap(&next, &next_psi).unwrap();
            let loss = l.candle_loss(&batch, &boot, active).unwrap();
            let grads = loss.backward().unwrap();
            let want_loss = loss.to_scalar::<f32>().unwrap();
            let data = l.online.data().lock().unwrap().clone();
            for fma in [true, false] {
                let mut f = FastSf::from_vars(&l.shape, &c.m.spec.tasks, &l.online, &l.target).unwrap();
                if !fma {
                    f = f.without_fma();
                }
                let got_loss = f.loss(&batch, active, c.cfg.gamma, Bootstrap::Greedy);
                assert!(
                    (got_loss - want_loss).abs() <= 1e-6 * want_loss.abs(),
                    "loss {got_loss} vs {want_loss}"
                );
                let mut gmax = 0.0f32;
                let mut worst = 0.0f32;
                for (name, g) in f.gradient() {
                    let want: Vec<f32> = match grads.get(data[&name].as_tensor()) {
                        Some(t) => t.flatten_all().unwrap().to_vec1().unwrap(),
                        None => vec![0.0; g.len()],
                    };
                    for (x, y) in g.iter().zip(&want) {
                        gmax = gmax.max(y.abs());
                        worst = worst.max((x - y).abs());
                    }
                }
                assert!(gmax > 0.0);
                assert!(
                    worst <= 1e-5 * gmax,
                    "{layout:?}, {active} policies, fma {fma}: |Δg| {worst} of {gmax}"
                );
            }
        }
    }
}

#[test]
fn dueling_heads_and_double_targets_fall_back_to_candle() {
    for cfg in [
        TrainConfig { head: crate::deep::config::Head::Dueling, ..TrainConfig::default() },
        TrainConfig { double_target: true, ..TrainConfig::default() },
    ] {
        let m = SfDqn::new(&cfg, Objective::train_targets()).unwrap();
        assert_eq!(m.learner.backend(), "candle");
    }
}

#[test]
fn the_frozen_actions_are_each_policys_own_greedy_action_by_the_f32_policy() {
    let cfg = TrainConfig { hidden: vec![8, 8], replay: 10_000, ..TrainConfig::default() };
    let mut b = Bench::new(SfDqn::new(&cfg, Objective::train_targets()).unwrap(), cfg);
    // Move the weights off their start, every policy by its own task.
    for task in 0..4 {
        for _ in 0..150 {
            b.update_once(task);
        }
    }
    let frozen = b.m.greedy_next_actions(&b.replay).unwrap();
    let p = b.m.spec.shape.policies;
    assert_eq!(frozen.len(), b.replay.len() * p);
    // Independent reference: `policy::gpi_argmax` over one source, on the f32 arrays.
    let policy = b.m.learner.policy().unwrap();
    let next = b.replay.next_observations();
    let mut seen = std::collections::HashSet::new();
    for i in 0..b.replay.len() {
        let obs: Vec<f64> = next[i * OBS_DIM..(i + 1) * OBS_DIM].iter().map(|&x| x as f64).collect();
        for j in 0..p {
            let psi = policy.psi_of(j, &obs);
            let want = gpi_argmax(&psi, ACTIONS, FEATURES, &b.m.spec.tasks[j], 0..1).1;
            assert_eq!(frozen[i * p + j] as usize, want, "transition {i}, policy {j}");
            seen.insert(want);
        }
    }
    assert!(seen.len() > 1, "every frozen action is the same, so the test shows little");
}
