//! One-step greedy over the reacher's 9 discrete actions on the true model:
//! `k = argmax_k φ(s')ᵀw`, `s'` one simulated step of `action_signs(k)` from the current state.
//!
//! Nine simulated steps per decision; ties go to the lower index (a strict `>` keeps the first),
//! so the choice is a deterministic function of the state. It is the myopic reference the MPC
//! oracle must beat: it already scores above the per-task DQN on most test targets.

use super::model::TrueModel;
use super::protocol::DiscretePlanner;
use crate::reacher::config::{action_signs, ReacherConfig, ACTIONS};
use crate::reacher::env::Reacher;

/// One-step greedy on the true model.
pub struct OneStepGreedy {
    model: TrueModel,
    w: Vec<f64>,
}

impl OneStepGreedy {
    /// A greedy planner for task `w`.
    pub fn new(cfg: &ReacherConfig, w: &[f64]) -> anyhow::Result<OneStepGreedy> {
        Ok(OneStepGreedy { model: TrueModel::new(cfg).map_err(anyhow::Error::msg)?, w: w.to_vec() })
    }

    /// The best action at raw state `state` and its one-step reward.
    pub fn best(&mut self, state: [f64; 4]) -> anyhow::Result<(usize, f64)> {
        let mut best = (0, f64::NEG_INFINITY);
        for k in 0..ACTIONS {
            let r = self.model.next_reward(state, action_signs(k), &self.w)?;
            if r > best.1 {
                best = (k, r);
            }
        }
        Ok(best)
    }
}

impl DiscretePlanner for OneStepGreedy {
    fn choose(&mut self, env: &Reacher) -> anyhow::Result<usize> {
        Ok(self.best(env.state())?.0)
    }

    fn simulated_steps(&self) -> u64 {
        self.model.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deep::method::one_hot;
    use crate::env::Env;
    use crate::reacher::config::FEATURES;

    /// Against a brute force by a fresh environment per action (not the model): the chosen
    /// action's reward is the largest of the 9, and no lower index reaches it.
    #[test]
    fn it_picks_the_best_next_reward_lowest_index_first() {
        let cfg = ReacherConfig::default();
        let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
        for (seed, target) in [(1u64, 4usize), (2, 8), (3, 11)] {
            let w = one_hot(target);
            let mut g = OneStepGreedy::new(&cfg, &w).unwrap_or_else(|e| panic!("{e}"));
            env.reset(seed);
            let mut phi = [0.0; FEATURES];
            for t in 0..25 {
                let s = env.state();
                let rewards: Vec<f64> = (0..ACTIONS)
                    .map(|k| {
                        let mut e = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
                        e.set_state(s);
                        let mut p = [0.0; FEATURES];
                        e.step(k, &mut p);
                        p[target]
                    })
                    .collect();
                let (k, r) = g.best(s).unwrap_or_else(|e| panic!("{e}"));
                let top = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                assert_eq!(r, top, "seed {seed} t {t}");
                assert_eq!(k, rewards.iter().position(|&x| x == top).unwrap_or(usize::MAX));
                env.step((t * 4) % ACTIONS, &mut phi);
            }
            assert_eq!(g.simulated_steps(), 25 * 9);
        }
    }

    /// On a task that rewards nothing every action ties, and the lowest index wins.
    #[test]
    fn ties_go_to_the_lower_index() {
        let cfg = ReacherConfig::default();
        let mut g = OneStepGreedy::new(&cfg, &[0.0; FEATURES]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(g.best([0.3, 0.4, 0.0, 0.0]).unwrap_or_else(|e| panic!("{e}")), (0, 0.0));
    }
}
