//! Discrete planners scored exactly as `reacher results` scores every method in its tables.
//!
//! `reacher results` evaluates on the starts of evaluation seed `1000 + seed`
//! ([`crate::deep::eval::eval_seed`]) and acts ε-randomly from the per-episode stream of
//! [`crate::deep::eval::episode`]. A planner here is run through the same loop
//! ([`crate::deep::eval::episode_by`]), with a chooser that plans from the raw state
//! `env.state()`: its ε-random steps are then the very steps (and actions) every method in the
//! tables takes, and its random reference (ε = 1) is the tables' `random` entry.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::deep::config::ActionSpace;
use crate::deep::eval::{episode_by, eval_seed};
use crate::deep::method::Action;
use crate::reacher::config::ReacherConfig;
use crate::reacher::env::Reacher;

/// A policy over the 9 discrete actions that plans from the environment's raw state.
pub trait DiscretePlanner {
    /// Called before each episode with its seed, so a stochastic planner can restart its
    /// stream there and every episode repeats on its own.
    fn begin(&mut self, _episode_seed: u64) {}
    /// The action index at `env`'s current state.
    fn choose(&mut self, env: &Reacher) -> anyhow::Result<usize>;
    /// Simulated steps so far (the compute it spends).
    fn simulated_steps(&self) -> u64;
}

/// A planner's mean over the evaluation episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scored {
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Decisions the planner made (the ε-random steps aside).
    pub decisions: u64,
    /// Simulated steps per decision it made.
    pub steps_per_decision: f64,
    /// Wall time of the episodes (s).
    pub seconds: f64,
}

/// Episodes `0..episodes` of evaluation seed `eval` on task `w`, acting by `planner` with
/// probability 1 − ε; `each(k, return)` after each episode.
pub fn score(
    cfg: &ReacherConfig,
    planner: &mut dyn DiscretePlanner,
    w: &[f64],
    episodes: usize,
    eval: u64,
    epsilon: f64,
    each: &mut dyn FnMut(usize, f64),
) -> anyhow::Result<Scored> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let started = Instant::now();
    let steps_before = planner.simulated_steps();
    let (mut total, mut decisions) = (0.0, 0u64);
    for k in 0..episodes {
        let seed = eval_seed(eval, k);
        planner.begin(seed);
        let mut choose = |_: &_, env: &Reacher| {
            decisions += 1;
            Ok(Action::Index(planner.choose(env)?))
        };
        let e = episode_by(&mut env, w, None, seed, epsilon, ActionSpace::Discrete, &mut choose)
            .map_err(|e| e.context(format!("episode {k} of evaluation seed {eval}")))?;
        total += e.ret;
        each(k, e.ret);
    }
    let steps = planner.simulated_steps() - steps_before;
    Ok(Scored {
        mean_return: total / episodes.max(1) as f64,
        decisions,
        steps_per_decision: steps as f64 / decisions.max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The tables' random reference on the same episodes: [`score`] at ε = 1, so every action is
/// drawn from the episode's stream and the planner is never asked.
pub fn random_mean(cfg: &ReacherConfig, w: &[f64], episodes: usize, eval: u64) -> anyhow::Result<f64> {
    struct Never;
    impl DiscretePlanner for Never {
        fn choose(&mut self, _: &Reacher) -> anyhow::Result<usize> {
            anyhow::bail!("the random policy never plans")
        }
        fn simulated_steps(&self) -> u64 {
            0
        }
    }
    Ok(score(cfg, &mut Never, w, episodes, eval, 1.0, &mut |_, _| {})?.mean_return)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::deep::method::one_hot;
    use crate::reacher::config::ACTIONS;

    /// The table row of `results/plain-5seeds/reacher-transfer.json` for (seed, target).
    fn table_random(seed: u64, target: usize) -> f64 {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../results/plain-5seeds/reacher-transfer.json");
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        let rows = doc["rows"].as_array().unwrap_or_else(|| panic!("no rows"));
        let row = rows
            .iter()
            .find(|r| r["seed"] == seed && r["target"] == target)
            .unwrap_or_else(|| panic!("no seed {seed}, target {target}"));
        row["random"].as_f64().unwrap_or(f64::NAN)
    }

    /// The random reference equals the table's `random` entries (30 episodes of evaluation
    /// seed 1000 + s), for two seeds: the episodes are the tables' episodes.
    #[test]
    fn the_random_reference_matches_the_plain_table() {
        let cfg = ReacherConfig::default();
        for (seed, target) in [(0u64, 4usize), (3, 9)] {
            let got = random_mean(&cfg, &one_hot(target), 30, 1000 + seed).unwrap_or_else(|e| panic!("{e}"));
            let want = table_random(seed, target);
            assert!((got - want).abs() < 1e-9, "seed {seed}, target {target}: {got} vs the table's {want}");
        }
    }

    /// Records the clock of each decision it is asked for.
    struct Recorder(Vec<usize>);
    impl DiscretePlanner for Recorder {
        fn choose(&mut self, env: &Reacher) -> anyhow::Result<usize> {
            self.0.push(env.t());
            Ok(4)
        }
        fn simulated_steps(&self) -> u64 {
            0
        }
    }

    /// The steps a planner is not asked about are exactly those where the episode stream's
    /// uniform falls below ε, replayed here from `seed ^ 0xACE` independently of
    /// `deep::eval::episode` (one uniform per step, then an action index when it fires).
    #[test]
    fn the_epsilon_steps_are_the_episode_streams() {
        let cfg = ReacherConfig::default();
        let mut rec = Recorder(Vec::new());
        let eps = 0.2;
        score(&cfg, &mut rec, &one_hot(5), 1, 1002, eps, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        let mut rng = ChaCha8Rng::seed_from_u64(eval_seed(1002, 0) ^ 0xACE);
        let mut want = Vec::new();
        for t in 0..cfg.episode_steps {
            if rng.random::<f64>() < eps {
                let _action: usize = rng.random_range(0..ACTIONS);
            } else {
                want.push(t);
            }
        }
        assert!(want.len() < cfg.episode_steps && want.len() > cfg.episode_steps / 2);
        assert_eq!(rec.0, want);
    }

    struct Failing;
    impl DiscretePlanner for Failing {
        fn choose(&mut self, _: &Reacher) -> anyhow::Result<usize> {
            anyhow::bail!("no plan")
        }
        fn simulated_steps(&self) -> u64 {
            0
        }
    }

    #[test]
    fn a_planner_error_is_raised_with_its_episode() {
        let e = score(&ReacherConfig::default(), &mut Failing, &one_hot(4), 2, 1000, 0.0, &mut |_, _| {})
            .unwrap_err();
        let text = format!("{e:#}");
        assert!(text.contains("episode 0 of evaluation seed 1000") && text.contains("no plan"), "{text}");
    }
}
