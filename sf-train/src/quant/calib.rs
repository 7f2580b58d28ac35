//! Observation sets from seeded rollouts of the f32 GPI policy.
//!
//! Calibration uses the **training** tasks with the training ε (where the policies were
//! learned); the held-out set of the report uses the test tasks with the test ε and different
//! episode seeds, so no state is in both.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::deep::config::ActionSpace;
use crate::deep::policy::{gpi_argmax, gpi_box, SfPolicy};
use crate::env::Env;
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES};
use crate::reacher::env::{Observation, Reacher};

/// `n` observations from episodes that cycle through `tasks`, acting by GPI over all policies
/// (over the action box for a continuous network, exploring uniformly in it)
/// (sources `sources`; a universal network over `C = {w} ∪ sources`, [`super::gpi_view`]) with
/// probability 1 − ε. Episode `k` starts from `reset(seed_base ^ k)`.
pub fn rollout_states(
    policy: &SfPolicy,
    sources: &[Vec<f64>],
    cfg: &ReacherConfig,
    tasks: &[Vec<f64>],
    n: usize,
    epsilon: f64,
    seed_base: u64,
) -> anyhow::Result<Vec<Observation>> {
    anyhow::ensure!(!tasks.is_empty(), "no tasks to roll out");
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed_base);
    let (a, d) = (policy.shape.actions, policy.shape.features);
    let views =
        tasks.iter().map(|w| super::gpi_view(policy, w, sources)).collect::<anyhow::Result<Vec<_>>>()?;
    let mut out = Vec::with_capacity(n);
    let mut phi = [0.0; FEATURES];
    let mut episode = 0u64;
    while out.len() < n {
        let w = &tasks[episode as usize % tasks.len()];
        let view = &views[episode as usize % tasks.len()];
        let mut obs = env.reset(seed_base ^ episode.wrapping_mul(0x9E37_79B9));
        loop {
            out.push(obs);
            let explore = rng.random::<f64>() < epsilon;
            let (next, done) = match policy.shape.action_space {
                ActionSpace::Discrete => {
                    let act = if explore {
                        rng.random_range(0..ACTIONS)
                    } else {
                        gpi_argmax(&view.psi(&obs), a, d, w, 0..view.blocks()).1
                    };
                    env.step(act, &mut phi)
                }
                ActionSpace::Continuous => {
                    let act = if explore {
                        [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)]
                    } else {
                        gpi_box(&view.psi(&obs), d, w, 0..view.blocks()).1
                    };
                    env.step_continuous(act, &mut phi)?
                }
            };
            if done || out.len() >= n {
                break;
            }
            obs = next;
        }
        episode += 1;
    }
    Ok(out)
}

/// Seed base of the calibration rollouts for a given `--seed`.
pub fn calibration_seed(seed: u64) -> u64 {
    0xCA11_B000_0000_0000 ^ seed
}

/// Seed base of the held-out rollouts for a given `--seed`.
pub fn held_out_seed(seed: u64) -> u64 {
    0x4E1D_0000_0000_0000 ^ seed
}
