//! One-step greedy on the true model: `a = argmax_{a ∈ C} φ(s')ᵀw`, s' one simulated step of
//! `a` from the current state.
//!
//! The candidate set C is fixed: a `grid × grid` lattice of the box (corners included), then
//! `refine` rounds of a 5 × 5 lattice centred on the best point so far, its spacing a quarter
//! of the previous round's (the first round's is half the grid's), clipped to the box. Every
//! candidate costs one simulated step, so a decision costs at most `grid² + 24·refine` steps
//! (169 for the default 11 × 11 and 2 rounds). Ties keep the earlier candidate, so the choice
//! is a deterministic function of the state.

use serde::Serialize;

use super::episodes::Controller;
use super::model::TrueModel;
use crate::reacher::config::ReacherConfig;
use crate::reacher::env::Reacher;

/// The candidate set's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GreedySettings {
    /// Points per axis of the first lattice (≥ 2: it includes both ends).
    pub grid: usize,
    /// Rounds of local refinement.
    pub refine: usize,
}

impl Default for GreedySettings {
    fn default() -> Self {
        GreedySettings { grid: 11, refine: 2 }
    }
}

impl GreedySettings {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        if self.grid < 2 {
            return Err(format!("grid = {}: the lattice needs at least 2 points per axis", self.grid));
        }
        Ok(())
    }

    /// Simulated steps per decision, at most.
    pub fn steps_per_decision(&self) -> usize {
        self.grid * self.grid + 24 * self.refine
    }
}

/// The `grid × grid` lattice of `[−1, 1]²`, row-major in the first component.
pub fn lattice(grid: usize) -> Vec<[f64; 2]> {
    let x = |i: usize| -1.0 + 2.0 * i as f64 / (grid - 1) as f64;
    (0..grid).flat_map(|i| (0..grid).map(move |j| [x(i), x(j)])).collect()
}

/// One-step greedy on the true model.
pub struct Greedy {
    model: TrueModel,
    w: Vec<f64>,
    settings: GreedySettings,
    grid: Vec<[f64; 2]>,
}

impl Greedy {
    /// A greedy controller for task `w`.
    pub fn new(cfg: &ReacherConfig, w: &[f64], settings: GreedySettings) -> anyhow::Result<Greedy> {
        settings.validate().map_err(anyhow::Error::msg)?;
        let model = TrueModel::new(cfg).map_err(anyhow::Error::msg)?;
        Ok(Greedy { model, w: w.to_vec(), settings, grid: lattice(settings.grid) })
    }

    /// Simulated steps so far.
    pub fn simulated_steps(&self) -> u64 {
        self.model.steps
    }

    /// The chosen action at raw state `state` and its one-step reward.
    pub fn choose(&mut self, state: [f64; 4]) -> anyhow::Result<([f64; 2], f64)> {
        let mut best = ([0.0, 0.0], f64::NEG_INFINITY);
        for &a in &self.grid {
            let r = self.model.next_reward(state, a, &self.w)?;
            if r > best.1 {
                best = (a, r);
            }
        }
        let mut h = 1.0 / (self.settings.grid - 1) as f64;
        for _ in 0..self.settings.refine {
            let centre = best.0;
            for i in -2..=2 {
                for j in -2..=2 {
                    if i == 0 && j == 0 {
                        continue;
                    }
                    let a = [
                        (centre[0] + f64::from(i) * h).clamp(-1.0, 1.0),
                        (centre[1] + f64::from(j) * h).clamp(-1.0, 1.0),
                    ];
                    let r = self.model.next_reward(state, a, &self.w)?;
                    if r > best.1 {
                        best = (a, r);
                    }
                }
            }
            h /= 4.0;
        }
        Ok(best)
    }
}

impl Controller for Greedy {
    fn act(&mut self, env: &Reacher) -> anyhow::Result<[f64; 2]> {
        Ok(self.choose(env.state())?.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deep::method::one_hot;
    use crate::env::Env;
    use crate::reacher::config::FEATURES;

    /// The reward of one step of `a` from `state`, by a fresh environment (not the model).
    fn direct(state: [f64; 4], a: [f64; 2], w: &[f64]) -> f64 {
        let mut env = Reacher::new(ReacherConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        env.set_state(state);
        let mut phi = [0.0; FEATURES];
        env.step_continuous(a, &mut phi).unwrap_or_else(|e| panic!("{e}"));
        phi.iter().zip(w).map(|(p, w)| p * w).sum()
    }

    #[test]
    fn the_choice_is_at_least_as_good_as_every_grid_point() {
        let cfg = ReacherConfig::default();
        let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
        for (seed, target) in [(1u64, 4usize), (2, 8), (3, 11)] {
            let w = one_hot(target);
            let mut g = Greedy::new(&cfg, &w, GreedySettings::default()).unwrap_or_else(|e| panic!("{e}"));
            env.reset(seed);
            let mut phi = [0.0; FEATURES];
            for t in 0..30 {
                let s = env.state();
                let (a, r) = g.choose(s).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(r, direct(s, a, &w), "the reported reward is the simulated one");
                for b in lattice(11) {
                    let rb = direct(s, b, &w);
                    assert!(r >= rb, "seed {seed} t {t}: {a:?} gives {r}, grid point {b:?} {rb}");
                }
                env.step_continuous(a, &mut phi).unwrap_or_else(|e| panic!("{e}"));
            }
        }
    }

    #[test]
    fn refinement_never_loses_and_the_cost_is_as_stated() {
        let cfg = ReacherConfig::default();
        let w = one_hot(9);
        let state = [0.4, -1.2, 0.5, -0.3];
        let mut coarse =
            Greedy::new(&cfg, &w, GreedySettings { grid: 11, refine: 0 }).unwrap_or_else(|e| panic!("{e}"));
        let mut fine = Greedy::new(&cfg, &w, GreedySettings::default()).unwrap_or_else(|e| panic!("{e}"));
        let (_, rc) = coarse.choose(state).unwrap_or_else(|e| panic!("{e}"));
        let (_, rf) = fine.choose(state).unwrap_or_else(|e| panic!("{e}"));
        assert!(rf >= rc);
        assert_eq!(coarse.simulated_steps(), 121);
        assert_eq!(fine.simulated_steps() as usize, 121 + 2 * 24);
        assert!(fine.simulated_steps() as usize <= GreedySettings::default().steps_per_decision());
        assert!(GreedySettings { grid: 1, refine: 0 }.validate().is_err());
    }
}
