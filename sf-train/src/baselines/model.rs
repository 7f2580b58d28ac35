//! The true model: the reacher's own simulator, restarted at a raw state, as a planner's
//! look-ahead.
//!
//! [`Reacher::set_state`] rebuilds the rapier world from `[θ1, θ2, θ̇1, θ̇2]`. The arm has no
//! colliders and reduced-coordinate joints, so those four numbers are the whole physical state;
//! what a rebuilt world could lose is bits: the angles come back wrapped to (−π, π], and the
//! link poses are recomputed from them. The test below measures it: a world rebuilt from the
//! state of a running one starts bit-identical to it and, stepped with the same actions, stays
//! within 1e-15 of it over 100 steps (rounding, not hidden solver state), so a plan simulated
//! here is what the environment will do, to rounding.

use crate::reacher::config::{ReacherConfig, FEATURES};
use crate::reacher::env::{ActionError, Reacher};

/// `φᵀw`.
pub fn reward(phi: &[f64], w: &[f64]) -> f64 {
    phi.iter().zip(w).map(|(p, w)| p * w).sum()
}

/// A private reacher for look-ahead, reset to any raw state before each simulated sequence.
pub struct TrueModel {
    sim: Reacher,
    /// Simulated control steps so far (the compute a planner spends).
    pub steps: u64,
}

impl TrueModel {
    /// A model with the environment's constants.
    pub fn new(cfg: &ReacherConfig) -> Result<TrueModel, String> {
        Ok(TrueModel { sim: Reacher::new(cfg.clone())?, steps: 0 })
    }

    /// `Σ_t γ^t φ(s_{t+1})ᵀw` of the action sequence `actions` from raw state `state`, the
    /// reward of each step read after it, as the environment's.
    pub fn discounted_return(
        &mut self,
        state: [f64; 4],
        actions: &[[f64; 2]],
        w: &[f64],
        gamma: f64,
    ) -> Result<f64, ActionError> {
        self.sim.set_state(state);
        let mut phi = [0.0; FEATURES];
        let (mut total, mut disc) = (0.0, 1.0);
        for &a in actions {
            self.sim.step_continuous(a, &mut phi)?;
            self.steps += 1;
            total += disc * reward(&phi, w);
            disc *= gamma;
        }
        Ok(total)
    }

    /// `φ(s')ᵀw` one step of `a` after raw state `state`.
    pub fn next_reward(&mut self, state: [f64; 4], a: [f64; 2], w: &[f64]) -> Result<f64, ActionError> {
        self.discounted_return(state, &[a], w, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::env::Env;

    /// From every 10th state of 5 random-action episodes, a world rebuilt by `set_state` and the
    /// running world, given the same 100 further actions, agree to rounding: rapier keeps no
    /// solver state that carries across steps here, and what differs is the last bits of the
    /// re-wrapped angles and recomputed poses. Measured: the state is bit-identical at the
    /// rebuild and the tip (from the recomputed link pose) within 1.0e-16; over the 5 000
    /// compared steps after it, at most 8.9e-16 in any state component, tip coordinate or φ.
    #[test]
    fn set_state_restores_the_simulator_to_rounding() {
        let cfg = ReacherConfig::default();
        let (mut worst, mut at_rebuild) = (0.0f64, 0.0f64);
        let mut compared = 0usize;
        for episode in 0..5u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(episode);
            let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
            env.reset(episode);
            let mut phi = [0.0; FEATURES];
            let mut taken = Vec::new();
            for t in 0..100 {
                let a = [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)];
                taken.push(a);
                env.step_continuous(a, &mut phi).unwrap_or_else(|e| panic!("{e}"));
                if t % 10 != 9 {
                    continue;
                }
                // A rebuilt copy, and a world that ran the same episode without a rebuild.
                let mut copy = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
                copy.set_state(env.state());
                let mut running = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
                running.reset(episode);
                for &a in &taken {
                    running.step_continuous(a, &mut phi).unwrap_or_else(|e| panic!("{e}"));
                }
                assert_eq!(running.state(), env.state(), "replaying the episode is deterministic");
                let gap = |x: &Reacher, y: &Reacher| {
                    let (s, u) = (x.state(), y.state());
                    let d = (0..4).map(|k| (s[k] - u[k]).abs()).fold(0.0, f64::max);
                    d.max((x.tip()[0] - y.tip()[0]).abs()).max((x.tip()[1] - y.tip()[1]).abs())
                };
                assert_eq!(copy.state(), running.state(), "the rebuilt world starts at the same state");
                at_rebuild = at_rebuild.max(gap(&copy, &running));
                let mut more = ChaCha8Rng::seed_from_u64(1000 + t as u64);
                let (mut pa, mut pb) = ([0.0; FEATURES], [0.0; FEATURES]);
                for _ in 0..100 {
                    let a = [more.random_range(-1.0..=1.0), more.random_range(-1.0..=1.0)];
                    copy.step_continuous(a, &mut pa).unwrap_or_else(|e| panic!("{e}"));
                    running.step_continuous(a, &mut pb).unwrap_or_else(|e| panic!("{e}"));
                    worst = worst.max(gap(&copy, &running));
                    worst = pa.iter().zip(&pb).map(|(p, q)| (p - q).abs()).fold(worst, f64::max);
                    compared += 1;
                }
            }
        }
        assert_eq!(compared, 5 * 10 * 100);
        assert!(at_rebuild < 1e-15, "the rebuilt tip is {at_rebuild:e} from the running one");
        assert!(worst < 1e-13, "a rebuilt world drifts from the running one by up to {worst:e}");
        eprintln!("set_state round trip: tip {at_rebuild:e} at the rebuild, largest gap {worst:e} over {compared} steps");
    }

    #[test]
    fn the_model_returns_what_the_environment_earns() {
        let cfg = ReacherConfig::default();
        let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
        env.reset(11);
        let mut model = TrueModel::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
        let w: Vec<f64> = (0..FEATURES).map(|k| if k == 8 { 1.0 } else { 0.0 }).collect();
        let actions: Vec<[f64; 2]> = (0..15).map(|t| [(t as f64 * 0.37).sin(), -0.6]).collect();
        let planned =
            model.discounted_return(env.state(), &actions, &w, 0.9).unwrap_or_else(|e| panic!("{e}"));
        let mut phi = [0.0; FEATURES];
        let mut earned = 0.0;
        for (t, &a) in actions.iter().enumerate() {
            env.step_continuous(a, &mut phi).unwrap_or_else(|e| panic!("{e}"));
            earned += 0.9f64.powi(t as i32) * phi[8];
        }
        assert_eq!(planned, earned);
        assert_eq!(model.steps, 15);
    }
}
