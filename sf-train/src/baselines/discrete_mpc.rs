//! A discrete-action MPC oracle on the true simulator: the cross-entropy method (CEM) over
//! sequences of the reacher's 9 actions, replanned at every decision.
//!
//! The SF methods and DQN choose among the 9 sign torques, so the honest top of their scale is
//! the best a planner can do with the same 9 actions and the exact simulator. At each decision
//! CEM searches sequences `k_0 … k_{H−1}` for the largest `Σ_t γ^t φ(s_{t+1})ᵀw`
//! ([`TrueModel::discounted_return`] of the box points [`action_signs`]`(k_t)`, which the
//! environment steps bit for bit as `step(k_t)`).
//!
//! - **Distribution:** one categorical over the 9 actions per plan step.
//! - **Warm start:** the previous decision's best plan, shifted by the steps taken since (more
//!   than one when ε-random steps came between), its last action repeated to fill the
//!   horizon; each step's categorical is `warm_weight` on the warm action plus the rest spread
//!   uniformly (`warm_weight` 0.5: the warm plan is the mode, yet every action keeps 1/18 of
//!   the mass, so one round can still leave it). At an episode's start: uniform.
//! - **Rounds:** each of `iterations` rounds scores `population` sequences; the first is the
//!   distribution's mode (ties to the lower index), so the warm plan is always scored, the
//!   others are drawn from it (one uniform per step, inverse CDF). The categorical is then
//!   refit to the action frequencies among the `elites` best, blended with the old one:
//!   `p ← (1 − smoothing)·freq + smoothing·p` (smoothing 0.1 keeps a floor under actions the
//!   elites dropped, so a lucky early round cannot freeze the search).
//! - **Choice:** the first action of the best sequence seen in any round (the earliest on
//!   ties); the horizon is cut to the steps left in the episode.
//!
//! Cost: `population · iterations · H` simulated steps per decision. Randomness comes from a
//! ChaCha8 stream restarted at each episode from `seed` and the episode's seed, as
//! [`super::mpc`]'s, so a run repeats exactly and each episode on its own.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::model::TrueModel;
use super::protocol::DiscretePlanner;
use crate::reacher::config::{action_signs, ReacherConfig, ACTIONS};
use crate::reacher::env::Reacher;

/// CEM's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiscreteCemSettings {
    /// Planning horizon H (steps).
    pub horizon: usize,
    /// Sequences per round.
    pub population: usize,
    /// Rounds per decision.
    pub iterations: usize,
    /// Sequences each refit keeps.
    pub elites: usize,
    /// Weight of the old categorical in each refit, in [0, 1).
    pub smoothing: f64,
    /// Weight of the warm plan's action in each step's first categorical, in [0, 1].
    pub warm_weight: f64,
    /// Discount γ of the planned return (the tables' γ).
    pub gamma: f64,
}

impl Default for DiscreteCemSettings {
    /// The settings `reacher references` runs with: at about 2 400 simulated steps per
    /// decision, horizon 20 scored highest of 5, 10, 20, 30 and 40 in the measured sweep
    /// (`results/references/horizon-sweep.md`); elites are an eighth of the population.
    fn default() -> Self {
        DiscreteCemSettings {
            horizon: 20,
            population: 24,
            iterations: 5,
            elites: 3,
            smoothing: 0.1,
            warm_weight: 0.5,
            gamma: 0.9,
        }
    }
}

impl DiscreteCemSettings {
    /// Checks the settings, naming the bad one by its flag.
    pub fn validate(&self) -> Result<(), String> {
        for (flag, v) in [
            ("--horizon", self.horizon),
            ("--population", self.population),
            ("--iterations", self.iterations),
        ] {
            if v == 0 {
                return Err(format!("{flag} {v}: must be at least 1"));
            }
        }
        if self.elites == 0 || self.elites > self.population {
            return Err(format!(
                "--elites {}: must be in 1..={} (the population)",
                self.elites, self.population
            ));
        }
        if !(0.0..1.0).contains(&self.smoothing) {
            return Err(format!("smoothing = {}: must be in [0, 1)", self.smoothing));
        }
        if !(0.0..=1.0).contains(&self.warm_weight) {
            return Err(format!("warm_weight = {}: must be in [0, 1]", self.warm_weight));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!("gamma = {}: must be in [0, 1]", self.gamma));
        }
        Ok(())
    }

    /// Simulated steps per decision (fewer in the episode's last `H − 1` steps).
    pub fn steps_per_decision(&self) -> usize {
        self.population * self.iterations * self.horizon
    }
}

/// A plan: one action index per step.
pub type Plan = Vec<usize>;

/// One categorical per plan step.
type Categoricals = Vec<[f64; ACTIONS]>;

/// The most likely action of `p`, the lower index on ties.
fn mode(p: &[f64; ACTIONS]) -> usize {
    (1..ACTIONS).fold(0, |best, k| if p[k] > p[best] { k } else { best })
}

/// An action drawn from `p` by one uniform (inverse CDF; the last action takes any rounding
/// remainder, so a draw is always an index).
fn draw(p: &[f64; ACTIONS], rng: &mut impl Rng) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (k, &pk) in p.iter().enumerate() {
        acc += pk;
        if u < acc {
            return k;
        }
    }
    ACTIONS - 1
}

/// Discrete CEM-MPC on the true model.
pub struct DiscreteCem {
    model: TrueModel,
    w: Vec<f64>,
    settings: DiscreteCemSettings,
    episode_steps: usize,
    seed: u64,
    rng: ChaCha8Rng,
    /// The last decision's best plan and the clock it was made at.
    last: Option<(Plan, usize)>,
}

impl DiscreteCem {
    /// A planner for task `w`, its randomness from `seed`.
    pub fn new(
        cfg: &ReacherConfig,
        w: &[f64],
        settings: DiscreteCemSettings,
        seed: u64,
    ) -> anyhow::Result<Self> {
        settings.validate().map_err(anyhow::Error::msg)?;
        Ok(DiscreteCem {
            model: TrueModel::new(cfg).map_err(anyhow::Error::msg)?,
            w: w.to_vec(),
            settings,
            episode_steps: cfg.episode_steps,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            last: None,
        })
    }

    /// The planned return of `plan` from raw state `state`.
    pub fn value(&mut self, state: [f64; 4], plan: &[usize]) -> anyhow::Result<f64> {
        let actions: Vec<[f64; 2]> = plan.iter().map(|&k| action_signs(k)).collect();
        Ok(self.model.discounted_return(state, &actions, &self.w, self.settings.gamma)?)
    }

    /// CEM from raw state `state` over `len` steps, warm-started from `warm` (`None`: uniform):
    /// the best sequence seen and its planned return. `visit` sees every scored sequence.
    pub fn plan_with(
        &mut self,
        state: [f64; 4],
        warm: Option<&[usize]>,
        len: usize,
        visit: &mut dyn FnMut(&[usize], f64),
    ) -> anyhow::Result<(Plan, f64)> {
        let s = self.settings;
        let uniform = [1.0 / ACTIONS as f64; ACTIONS];
        let mut p: Categoricals = (0..len)
            .map(|t| match warm.and_then(|w| w.get(t)) {
                Some(&k) => {
                    let mut q = [(1.0 - s.warm_weight) / ACTIONS as f64; ACTIONS];
                    q[k] += s.warm_weight;
                    q
                }
                None => uniform,
            })
            .collect();
        let mut best: (Plan, f64) = (Vec::new(), f64::NEG_INFINITY);
        let mut scored: Vec<(f64, Plan)> = Vec::with_capacity(s.population);
        for _ in 0..s.iterations {
            scored.clear();
            for member in 0..s.population {
                let seq: Plan = if member == 0 {
                    p.iter().map(mode).collect()
                } else {
                    p.iter().map(|q| draw(q, &mut self.rng)).collect()
                };
                let v = self.value(state, &seq)?;
                visit(&seq, v);
                if v > best.1 {
                    best = (seq.clone(), v);
                }
                scored.push((v, seq));
            }
            // Best first; equal values keep their sampling order (a stable sort).
            scored.sort_by(|a, b| b.0.total_cmp(&a.0));
            let share = 1.0 / s.elites as f64;
            for (t, q) in p.iter_mut().enumerate() {
                let mut freq = [0.0; ACTIONS];
                for e in &scored[..s.elites] {
                    freq[e.1[t]] += share;
                }
                for (qk, fk) in q.iter_mut().zip(freq) {
                    *qk = (1.0 - s.smoothing) * fk + s.smoothing * *qk;
                }
            }
        }
        Ok(best)
    }

    /// [`Self::plan_with`] without a visitor.
    pub fn plan(
        &mut self,
        state: [f64; 4],
        warm: Option<&[usize]>,
        len: usize,
    ) -> anyhow::Result<(Plan, f64)> {
        self.plan_with(state, warm, len, &mut |_, _| {})
    }
}

impl DiscretePlanner for DiscreteCem {
    fn begin(&mut self, episode_seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed ^ episode_seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
        self.last = None;
    }

    fn choose(&mut self, env: &Reacher) -> anyhow::Result<usize> {
        let now = env.t();
        let len = self.settings.horizon.min(self.episode_steps.saturating_sub(now)).max(1);
        // The last plan shifted by the steps taken since it was made, its last action repeated.
        let warm: Option<Plan> = self.last.as_ref().and_then(|(plan, at)| {
            let rest: Plan = plan.iter().skip(now.saturating_sub(*at)).copied().collect();
            let fill = *rest.last().or(plan.last())?;
            Some(rest.into_iter().chain(std::iter::repeat(fill)).take(len).collect())
        });
        let (best, _) = self.plan(env.state(), warm.as_deref(), len)?;
        let first = best[0];
        self.last = Some((best, now));
        Ok(first)
    }

    fn simulated_steps(&self) -> u64 {
        self.model.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::discrete_greedy::OneStepGreedy;
    use crate::deep::method::one_hot;

    /// A small budget for the tests: 24 × 3 rounds of 8 steps.
    fn small() -> DiscreteCemSettings {
        DiscreteCemSettings {
            horizon: 8,
            population: 24,
            iterations: 3,
            elites: 4,
            ..DiscreteCemSettings::default()
        }
    }

    fn states() -> [([f64; 4], usize); 3] {
        [([0.5, -1.0, 0.2, 0.1], 8), ([2.5, 0.3, -0.4, 0.0], 5), ([-1.2, 1.9, 0.8, -0.6], 11)]
    }

    #[test]
    fn the_plan_value_is_its_resimulated_return() {
        let cfg = ReacherConfig::default();
        for (state, target) in states() {
            let w = one_hot(target);
            let mut cem = DiscreteCem::new(&cfg, &w, small(), 1).unwrap_or_else(|e| panic!("{e}"));
            let (plan, v) = cem.plan(state, None, 8).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(plan.len(), 8);
            // An independent environment stepping the discrete actions, not the model.
            let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
            env.set_state(state);
            let mut phi = [0.0; crate::reacher::config::FEATURES];
            let (mut ret, mut disc) = (0.0, 1.0);
            for &k in &plan {
                crate::env::Env::step(&mut env, k, &mut phi);
                ret += disc * phi[target];
                disc *= 0.9;
            }
            assert_eq!(v, ret, "target {target}");
        }
    }

    /// On fixed states CEM's plan beats the best of as many uniformly random 9-action
    /// sequences as it simulated, each scored by the model independently of CEM.
    #[test]
    fn cem_beats_random_sequences_of_the_same_budget() {
        let cfg = ReacherConfig::default();
        let s = small();
        for (state, target) in states() {
            let w = one_hot(target);
            let mut cem = DiscreteCem::new(&cfg, &w, s, 7).unwrap_or_else(|e| panic!("{e}"));
            let (_, v) = cem.plan(state, None, s.horizon).unwrap_or_else(|e| panic!("{e}"));
            let mut scorer = DiscreteCem::new(&cfg, &w, s, 0).unwrap_or_else(|e| panic!("{e}"));
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            let budget = s.population * s.iterations;
            let best_random = (0..budget)
                .map(|_| {
                    let seq: Plan = (0..s.horizon).map(|_| rng.random_range(0..ACTIONS)).collect();
                    scorer.value(state, &seq).unwrap_or_else(|e| panic!("{e}"))
                })
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(v > best_random, "target {target}: CEM {v}, best of {budget} random {best_random}");
        }
    }

    /// With horizon 1 the planned return is the one-step reward, so a population that scores
    /// all 9 actions must choose as one-step greedy does.
    #[test]
    fn at_horizon_one_with_every_action_scored_it_chooses_as_greedy() {
        let cfg = ReacherConfig::default();
        let s = DiscreteCemSettings { horizon: 1, population: 120, iterations: 1, elites: 4, ..small() };
        let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
        for (episode, target) in [(3u64, 4usize), (4, 9)] {
            let w = one_hot(target);
            let mut cem = DiscreteCem::new(&cfg, &w, s, 5).unwrap_or_else(|e| panic!("{e}"));
            let mut greedy = OneStepGreedy::new(&cfg, &w).unwrap_or_else(|e| panic!("{e}"));
            crate::env::Env::reset(&mut env, episode);
            let mut phi = [0.0; crate::reacher::config::FEATURES];
            for t in 0..20 {
                let mut seen = [false; ACTIONS];
                let (plan, _) = cem
                    .plan_with(env.state(), None, 1, &mut |seq, _| seen[seq[0]] = true)
                    .unwrap_or_else(|e| panic!("{e}"));
                assert!(seen.iter().all(|&x| x), "t {t}: the population missed an action");
                let g = greedy.choose(&env).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(plan[0], g, "episode {episode}, t {t}");
                crate::env::Env::step(&mut env, (t * 5) % ACTIONS, &mut phi);
            }
        }
    }

    #[test]
    fn it_is_deterministic_given_the_seed() {
        let cfg = ReacherConfig::default();
        let w = one_hot(10);
        let run = |seed: u64| {
            let mut cem = DiscreteCem::new(&cfg, &w, small(), seed).unwrap_or_else(|e| panic!("{e}"));
            cem.plan([-1.0, 0.7, 0.0, 0.3], None, 8).unwrap_or_else(|e| panic!("{e}"))
        };
        assert_eq!(run(3), run(3));
        let visited = |seed: u64| {
            let mut cem = DiscreteCem::new(&cfg, &w, small(), seed).unwrap_or_else(|e| panic!("{e}"));
            let mut all = Vec::new();
            cem.plan_with([-1.0, 0.7, 0.0, 0.3], None, 8, &mut |seq, _| all.push(seq.to_vec()))
                .unwrap_or_else(|e| panic!("{e}"));
            all
        };
        assert_ne!(visited(3), visited(4), "another seed draws other sequences");
        // A whole episode repeats too, and restarting the stream per episode makes it
        // independent of the episodes before it.
        let episode = |cem: &mut DiscreteCem, seed: u64| {
            let mut env = Reacher::new(cfg.clone()).unwrap_or_else(|e| panic!("{e}"));
            crate::env::Env::reset(&mut env, seed);
            cem.begin(seed);
            let mut phi = [0.0; crate::reacher::config::FEATURES];
            let mut taken = Vec::new();
            for _ in 0..10 {
                let k = cem.choose(&env).unwrap_or_else(|e| panic!("{e}"));
                taken.push(k);
                crate::env::Env::step(&mut env, k, &mut phi);
            }
            taken
        };
        let s = DiscreteCemSettings { horizon: 4, population: 8, iterations: 2, elites: 2, ..small() };
        let mut a = DiscreteCem::new(&cfg, &w, s, 1).unwrap_or_else(|e| panic!("{e}"));
        let mut b = DiscreteCem::new(&cfg, &w, s, 1).unwrap_or_else(|e| panic!("{e}"));
        let first = episode(&mut a, 21);
        let _ = episode(&mut b, 22);
        assert_eq!(first, episode(&mut b, 21));
    }

    #[test]
    fn the_warm_plan_is_scored_first() {
        let cfg = ReacherConfig::default();
        let w = one_hot(6);
        let mut cem = DiscreteCem::new(&cfg, &w, small(), 2).unwrap_or_else(|e| panic!("{e}"));
        let warm = [3usize, 3, 8, 0, 1, 7, 7, 4];
        let mut first = None;
        cem.plan_with([0.1, 0.2, 0.0, 0.0], Some(&warm), 8, &mut |seq, _| {
            first.get_or_insert(seq.to_vec());
        })
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(first.as_deref(), Some(&warm[..]));
    }

    #[test]
    fn draws_follow_the_categorical() {
        let mut p = [0.0; ACTIONS];
        p[2] = 0.25;
        p[7] = 0.75;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 40_000;
        let sevens = (0..n).filter(|_| draw(&p, &mut rng) == 7).count() as f64 / n as f64;
        assert!((sevens - 0.75).abs() < 0.01, "{sevens}");
        assert_eq!(mode(&p), 7);
        assert_eq!(mode(&[1.0 / 9.0; ACTIONS]), 0, "ties go to the lower index");
    }

    #[test]
    fn bad_settings_are_named() {
        let d = DiscreteCemSettings::default();
        let e = DiscreteCemSettings { elites: 25, ..d }.validate().unwrap_err();
        assert!(e.contains("--elites 25") && e.contains("1..=24"), "{e}");
        let e = DiscreteCemSettings { horizon: 0, ..d }.validate().unwrap_err();
        assert!(e.contains("--horizon 0"), "{e}");
        let e = DiscreteCemSettings { population: 0, ..d }.validate().unwrap_err();
        assert!(e.contains("--population 0"), "{e}");
        assert!(DiscreteCemSettings { smoothing: 1.0, ..d }.validate().is_err());
        assert!(DiscreteCemSettings { gamma: 1.5, ..d }.validate().is_err());
        assert!(DiscreteCem::new(
            &ReacherConfig::default(),
            &one_hot(4),
            DiscreteCemSettings { iterations: 0, ..d },
            0
        )
        .is_err());
        assert_eq!(d.steps_per_decision(), 24 * 5 * 20);
    }
}
