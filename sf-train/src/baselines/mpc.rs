//! Model-predictive control on the true simulator: the cross-entropy method (CEM) over a short
//! horizon of box actions, replanned at every step.
//!
//! At each decision, from the current raw state, CEM searches sequences `a_0 … a_{H−1}` for the
//! largest `Σ_t γ^t φ(s_{t+1})ᵀw` ([`TrueModel::discounted_return`]). A Gaussian per step and
//! component, mean μ and deviation σ, starts at the previous decision's best plan shifted one
//! step (its last action repeated; zeros at an episode's start) and σ = `init_std`. Each of
//! `iterations` rounds draws `population` sequences `clip(μ + σ·z)` (the first is μ itself, so
//! the warm start is always scored), and refits μ, σ to the `elites` best. The first action of
//! the best sequence seen in any round is applied. Near the episode's end the horizon is cut to
//! the steps left. Cost per decision: `population · iterations · H` simulated steps.
//!
//! Randomness comes from a ChaCha8 stream restarted at each episode from `seed` and the
//! episode's seed, so a run repeats exactly and each episode on its own.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::episodes::Controller;
use super::gaussian;
use super::model::TrueModel;
use crate::reacher::config::ReacherConfig;
use crate::reacher::env::Reacher;

/// CEM's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MpcSettings {
    /// Planning horizon H (steps).
    pub horizon: usize,
    /// Sequences per round.
    pub population: usize,
    /// Rounds per decision.
    pub iterations: usize,
    /// Sequences the refit keeps.
    pub elites: usize,
    /// σ at the start of each decision.
    pub init_std: f64,
    /// Discount γ of the planned return.
    pub gamma: f64,
}

impl Default for MpcSettings {
    fn default() -> Self {
        MpcSettings { horizon: 15, population: 64, iterations: 5, elites: 6, init_std: 0.5, gamma: 0.9 }
    }
}

impl MpcSettings {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        if self.horizon == 0 || self.population == 0 || self.iterations == 0 {
            return Err("horizon, population and iterations must be at least 1".into());
        }
        if self.elites == 0 || self.elites > self.population {
            return Err(format!("elites = {} must be in 1..={}", self.elites, self.population));
        }
        if !(self.init_std.is_finite() && self.init_std > 0.0) {
            return Err(format!("init_std = {} must be positive", self.init_std));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!("gamma = {} is outside [0, 1]", self.gamma));
        }
        Ok(())
    }

    /// Simulated steps per decision (fewer in the episode's last `H − 1` steps).
    pub fn steps_per_decision(&self) -> usize {
        self.population * self.iterations * self.horizon
    }
}

/// A plan: one box action per step.
pub type Plan = Vec<[f64; 2]>;

/// CEM-MPC on the true model.
pub struct Mpc {
    model: TrueModel,
    w: Vec<f64>,
    settings: MpcSettings,
    episode_steps: usize,
    seed: u64,
    rng: ChaCha8Rng,
    plan: Plan,
}

impl Mpc {
    /// A controller for task `w`, its randomness from `seed`.
    pub fn new(cfg: &ReacherConfig, w: &[f64], settings: MpcSettings, seed: u64) -> anyhow::Result<Mpc> {
        settings.validate().map_err(anyhow::Error::msg)?;
        Ok(Mpc {
            model: TrueModel::new(cfg).map_err(anyhow::Error::msg)?,
            w: w.to_vec(),
            settings,
            episode_steps: cfg.episode_steps,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            plan: vec![[0.0; 2]; settings.horizon],
        })
    }

    /// Simulated steps so far.
    pub fn simulated_steps(&self) -> u64 {
        self.model.steps
    }

    /// CEM from raw state `state` over `len` steps, from the mean `warm`: the best sequence
    /// seen and its planned return.
    pub fn plan(&mut self, state: [f64; 4], warm: &[[f64; 2]], len: usize) -> anyhow::Result<(Plan, f64)> {
        let s = self.settings;
        let mut mean: Plan = warm[..len].to_vec();
        let mut std = vec![[s.init_std; 2]; len];
        let mut best: (Plan, f64) = (mean.clone(), f64::NEG_INFINITY);
        let mut scored: Vec<(f64, Plan)> = Vec::with_capacity(s.population);
        for _ in 0..s.iterations {
            scored.clear();
            for p in 0..s.population {
                let seq: Plan = if p == 0 {
                    mean.iter().map(|a| [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)]).collect()
                } else {
                    (0..len)
                        .map(|t| {
                            let mut a = [0.0; 2];
                            for (k, x) in a.iter_mut().enumerate() {
                                *x = (mean[t][k] + std[t][k] * gaussian(&mut self.rng)).clamp(-1.0, 1.0);
                            }
                            a
                        })
                        .collect()
                };
                let v = self.model.discounted_return(state, &seq, &self.w, s.gamma)?;
                if v > best.1 {
                    best = (seq.clone(), v);
                }
                scored.push((v, seq));
            }
            // Best first; equal values keep their sampling order.
            scored.sort_by(|a, b| b.0.total_cmp(&a.0));
            let elites = &scored[..s.elites];
            let n = s.elites as f64;
            for t in 0..len {
                for k in 0..2 {
                    let m = elites.iter().map(|e| e.1[t][k]).sum::<f64>() / n;
                    let var = elites.iter().map(|e| (e.1[t][k] - m).powi(2)).sum::<f64>() / n;
                    mean[t][k] = m;
                    std[t][k] = var.sqrt();
                }
            }
        }
        Ok(best)
    }
}

impl Controller for Mpc {
    fn begin(&mut self, episode_seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed ^ episode_seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
        self.plan = vec![[0.0; 2]; self.settings.horizon];
    }

    fn act(&mut self, env: &Reacher) -> anyhow::Result<[f64; 2]> {
        let len = self.settings.horizon.min(self.episode_steps.saturating_sub(env.t())).max(1);
        // The previous plan shifted one step, its last action repeated.
        let mut warm: Plan = self.plan.iter().skip(1).copied().collect();
        let last = warm.last().copied().unwrap_or([0.0; 2]);
        warm.resize(self.settings.horizon, last);
        let (best, _) = self.plan(env.state(), &warm, len)?;
        let first = best[0];
        self.plan = best;
        self.plan.resize(self.settings.horizon, *self.plan.last().unwrap_or(&[0.0; 2]));
        Ok(first)
    }
}

#[cfg(test)]
mod tests {
    use rand::Rng;

    use super::*;
    use crate::deep::method::one_hot;

    /// A small budget. With σ₀ = 0.5 around a zero mean, the first rounds rarely reach the box's
    /// edges, and at this budget the best of 128 uniform sequences can beat CEM (measured on the
    /// first state below: 5.7118 against 5.7089); σ₀ = 1 clips a third of each draw to the edge.
    fn small() -> MpcSettings {
        MpcSettings {
            horizon: 10,
            population: 32,
            iterations: 4,
            elites: 4,
            init_std: 1.0,
            ..MpcSettings::default()
        }
    }

    /// On a fixed state, CEM's plan beats the best of as many uniformly random sequences as it
    /// simulated, each scored by the model independently of CEM.
    #[test]
    fn cem_beats_random_sequences_of_the_same_budget() {
        let cfg = ReacherConfig::default();
        for (state, target) in [([0.5, -1.0, 0.2, 0.1], 8usize), ([2.5, 0.3, -0.4, 0.0], 5)] {
            let w = one_hot(target);
            let s = small();
            let mut mpc = Mpc::new(&cfg, &w, s, 7).unwrap_or_else(|e| panic!("{e}"));
            let (plan, v) =
                mpc.plan(state, &vec![[0.0; 2]; s.horizon], s.horizon).unwrap_or_else(|e| panic!("{e}"));
            let mut model = TrueModel::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
            let again = model.discounted_return(state, &plan, &w, s.gamma).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(v, again, "the plan's value is its simulated return");
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            let budget = s.population * s.iterations;
            let random: Vec<f64> = (0..budget)
                .map(|_| {
                    let seq: Plan = (0..s.horizon)
                        .map(|_| [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)])
                        .collect();
                    model.discounted_return(state, &seq, &w, s.gamma).unwrap_or_else(|e| panic!("{e}"))
                })
                .collect();
            let best_random = random.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mean_random = random.iter().sum::<f64>() / budget as f64;
            assert!(v > best_random, "target {target}: CEM {v}, best of {budget} random {best_random}");
            assert!(v > mean_random);
        }
    }

    #[test]
    fn cem_is_deterministic_given_the_seed() {
        let cfg = ReacherConfig::default();
        let w = one_hot(10);
        let state = [-1.0, 0.7, 0.0, 0.3];
        let s = small();
        let run = |seed: u64| {
            let mut mpc = Mpc::new(&cfg, &w, s, seed).unwrap_or_else(|e| panic!("{e}"));
            mpc.plan(state, &vec![[0.0; 2]; s.horizon], s.horizon).unwrap_or_else(|e| panic!("{e}"))
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3).0, run(4).0);
        // A whole episode repeats too.
        let episode = |seed: u64| {
            let mut mpc = Mpc::new(
                &cfg,
                &w,
                MpcSettings { horizon: 5, population: 8, iterations: 2, elites: 2, ..s },
                seed,
            )
            .unwrap_or_else(|e| panic!("{e}"));
            super::super::episodes::run_episodes(&cfg, 0, 1, &w, 10, &mut mpc, |_, _| {})
                .unwrap_or_else(|e| panic!("{e}"))
        };
        assert_eq!(episode(1), episode(1));
    }

    #[test]
    fn bad_settings_are_named() {
        let e = MpcSettings { elites: 65, ..MpcSettings::default() }.validate().unwrap_err();
        assert!(e.contains("elites = 65"), "{e}");
        assert!(MpcSettings { horizon: 0, ..MpcSettings::default() }.validate().is_err());
    }
}
