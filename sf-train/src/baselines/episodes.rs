//! Scoring a continuous controller on the evaluation episodes of `reacher eval`.
//!
//! Episode `k` of evaluation seed `E` starts at `reset(eval_seed(E, k))`
//! ([`crate::deep::eval::eval_seed`]), the starts every method in this repository is scored on;
//! `reacher results` uses `E = 1000 + seed`. The return is undiscounted, `Σ_t φ_tᵀw` over the
//! 100 steps, φ read after each step, as [`crate::deep::eval::episode_return`] computes it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::model::reward;
use crate::deep::eval::eval_seed;
use crate::env::Env;
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES, TARGETS};
use crate::reacher::env::Reacher;

/// Steps at the end of an episode whose tip distance is reported.
pub const TAIL_STEPS: usize = 20;

/// A policy on the torque box.
pub trait Controller {
    /// The action at `env`'s current state (its raw state, clock and tip are readable), in
    /// `[−1, 1]²`; an action outside is the environment's error, never clamped.
    fn act(&mut self, env: &Reacher) -> anyhow::Result<[f64; 2]>;
    /// Called before each episode with its seed, so a stochastic controller can restart its
    /// stream there and every episode repeats on its own.
    fn begin(&mut self, _episode_seed: u64) {}
}

/// One evaluation episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// `Σ_t φ_tᵀw`.
    pub ret: f64,
    /// Distance (cm) from the tip to the target after each of the last [`TAIL_STEPS`] steps.
    pub tail_cm: Vec<f64>,
}

/// Runs one episode from `reset(seed)` on task `w`, target `target` for the tip distances.
pub fn run_episode(
    env: &mut Reacher,
    seed: u64,
    w: &[f64],
    target: usize,
    ctrl: &mut dyn Controller,
) -> anyhow::Result<Episode> {
    env.reset(seed);
    ctrl.begin(seed);
    let mut phi = [0.0; FEATURES];
    let (mut ret, mut dist) = (0.0, Vec::new());
    loop {
        let a = ctrl.act(env)?;
        let (_, done) = env.step_continuous(a, &mut phi)?;
        ret += reward(&phi, w);
        let (tip, t) = (env.tip(), TARGETS[target]);
        dist.push(100.0 * ((tip[0] - t[0]).powi(2) + (tip[1] - t[1]).powi(2)).sqrt());
        if done {
            let tail_cm = dist.split_off(dist.len().saturating_sub(TAIL_STEPS));
            return Ok(Episode { ret, tail_cm });
        }
    }
}

/// Episodes `0..episodes` of evaluation seed `eval`.
pub fn run_episodes(
    cfg: &ReacherConfig,
    eval: u64,
    episodes: usize,
    w: &[f64],
    target: usize,
    ctrl: &mut dyn Controller,
    mut each: impl FnMut(usize, &Episode),
) -> anyhow::Result<Vec<Episode>> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    (0..episodes)
        .map(|k| {
            let e = run_episode(&mut env, eval_seed(eval, k), w, target, ctrl)?;
            each(k, &e);
            Ok(e)
        })
        .collect()
}

/// The return of `reacher eval`'s random policy on episode `seed`: uniform over the 9 discrete
/// actions, drawn from the same stream as [`crate::deep::eval::episode_return`] at ε = 1 (one
/// uniform draw for the ε test, then the action), so it equals the `random` entries of
/// `reacher results` on the same starts.
pub fn random_return(cfg: &ReacherConfig, seed: u64, w: &[f64]) -> anyhow::Result<f64> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xACE);
    env.reset(seed);
    let mut phi = [0.0; FEATURES];
    let mut ret = 0.0;
    loop {
        let _epsilon_draw: f64 = rng.random();
        let (_, done) = env.step(rng.random_range(0..ACTIONS), &mut phi);
        ret += reward(&phi, w);
        if done {
            return Ok(ret);
        }
    }
}

/// The `q`-quantile of `xs` (0 ≤ q ≤ 1) by linear interpolation between order statistics
/// (NumPy's default); NaN for no values.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (pos - lo as f64) * (v[hi] - v[lo])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deep::method::one_hot;

    /// The `random` entry of `results/fast-5seeds/reacher-transfer.json` for seed 0, target 4
    /// (30 episodes of evaluation seed 1000), recomputed.
    #[test]
    fn the_random_policy_matches_the_results_table() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../results/fast-5seeds/reacher-transfer.json");
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        let rows = doc["rows"].as_array().unwrap_or_else(|| panic!("no rows"));
        let row = rows
            .iter()
            .find(|r| r["seed"] == 0 && r["target"] == 4)
            .unwrap_or_else(|| panic!("no seed 0, target 4"));
        let want = row["random"].as_f64().unwrap_or(f64::NAN);
        let cfg = ReacherConfig::default();
        let got: f64 = (0..30)
            .map(|k| random_return(&cfg, eval_seed(1000, k), &one_hot(4)).unwrap_or(f64::NAN))
            .sum::<f64>()
            / 30.0;
        assert!((got - want).abs() < 1e-9, "{got} vs the table's {want}");
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let xs = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&xs, 0.5), 2.5);
        assert_eq!(quantile(&xs, 0.0), 1.0);
        assert_eq!(quantile(&xs, 1.0), 4.0);
        assert!((quantile(&xs, 0.9) - 3.7).abs() < 1e-12);
        assert!(quantile(&[], 0.5).is_nan());
    }

    struct Still;
    impl Controller for Still {
        fn act(&mut self, _: &Reacher) -> anyhow::Result<[f64; 2]> {
            Ok([0.0, 0.0])
        }
    }

    #[test]
    fn an_episode_sums_the_rewards_and_keeps_the_last_tip_distances() {
        let cfg = ReacherConfig::default();
        let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
        let e = run_episode(&mut env, 5, &one_hot(8), 8, &mut Still).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(e.tail_cm.len(), TAIL_STEPS);
        // φ_8 = 1 − δ_8 (m), so the return is 100 − Σ δ_t; the tail's distances are among them.
        let last = *e.tail_cm.last().unwrap_or(&f64::NAN);
        assert_eq!(env.t(), 100);
        let t = TARGETS[8];
        let d = 100.0 * ((env.tip()[0] - t[0]).powi(2) + (env.tip()[1] - t[1]).powi(2)).sqrt();
        assert_eq!(last, d);
        assert!(e.ret < 100.0 && e.ret > 100.0 - 100.0 * 0.5);
    }
}
