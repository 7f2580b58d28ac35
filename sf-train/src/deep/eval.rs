//! Evaluation: returns of GPI, of each source policy alone, and of a random policy, from episode
//! starts fixed by a seed, so results repeat.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::policy::{gpi_argmax, SfPolicy};
use crate::env::Env;
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES};
use crate::reacher::env::Reacher;

/// Seed of evaluation episode `k`: disjoint from training episodes.
pub fn eval_seed(seed: u64, k: usize) -> u64 {
    0xE7A1_0000_0000_0000 ^ (seed << 20) ^ k as u64
}

/// Undiscounted return `Σ_t φ_tᵀ w` of one episode, acting by `choose(Ψ̂(s), env)` with
/// probability 1 − ε and uniformly otherwise (`env` lets a chooser read the raw state).
pub fn episode_return(
    policy: &SfPolicy,
    env: &mut Reacher,
    w: &[f64],
    seed: u64,
    epsilon: f64,
    choose: &mut dyn FnMut(&[f32], &Reacher) -> usize,
) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xACE);
    let mut obs = env.reset(seed);
    let mut phi = [0.0; FEATURES];
    let mut ret = 0.0;
    loop {
        let a = if rng.random::<f64>() < epsilon {
            rng.random_range(0..ACTIONS)
        } else {
            choose(&policy.psi(&obs), env)
        };
        let (next, done) = env.step(a, &mut phi);
        ret += phi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>();
        if done {
            return ret;
        }
        obs = next;
    }
}

/// Mean return over `episodes` evaluation episodes.
pub fn mean_return(
    policy: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    episodes: usize,
    seed: u64,
    epsilon: f64,
    mut choose: impl FnMut(&[f32]) -> usize,
) -> f64 {
    let Ok(mut env) = Reacher::new(cfg.clone()) else { return f64::NAN };
    (0..episodes)
        .map(|k| episode_return(policy, &mut env, w, eval_seed(seed, k), epsilon, &mut |psi, _| choose(psi)))
        .sum::<f64>()
        / episodes as f64
}

/// One task's evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct TaskEval {
    /// The task.
    pub w: Vec<f64>,
    /// GPI over every source policy.
    pub gpi_return: f64,
    /// Each source policy alone, acting greedily on its own task.
    pub source_returns: Vec<f64>,
    /// Uniformly random actions.
    pub random_return: f64,
    /// A universal network's own policy for the task, greedy for ψ̂(s, a, w)ᵀw alone (GPI over
    /// C = {w} without the sources); absent for SF-DQN.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_z_return: Option<f64>,
    /// A universal network's share of GPI decisions (the ε-random ones aside) won by the
    /// candidate z = w; absent for SF-DQN.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_z_share: Option<f64>,
}

/// The `reacher eval` output.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Episodes per task.
    pub episodes: usize,
    /// The seed of the episode starts.
    pub seed: u64,
    /// ε of the evaluated policies.
    pub epsilon: f64,
    /// One entry per task.
    pub tasks: Vec<TaskEval>,
}

/// Evaluates GPI, each source and random on every task in `ws`. For a universal network GPI is
/// over C = {w} ∪ `sources` (candidate 0 is w), and each source is the network at z = w_j.
pub fn evaluate(
    policy: &SfPolicy,
    sources: &[Vec<f64>],
    cfg: &ReacherConfig,
    ws: &[Vec<f64>],
    episodes: usize,
    seed: u64,
    epsilon: f64,
) -> anyhow::Result<EvalReport> {
    let (a, d) = (policy.shape.actions, policy.shape.features);
    let p = sources.len();
    let universal = policy.shape.is_universal();
    let tasks = ws
        .iter()
        .map(|w| {
            // A universal network's view at C = {w} ∪ sources: block 0 is z = w, block j + 1 is
            // source j; an SF network's blocks are its sources.
            let view;
            let (policy, first_source) = if universal {
                view = policy.with_candidates(&super::usfa::candidates(w, sources))?;
                (&view, 1)
            } else {
                (policy, 0)
            };
            let blocks = policy.blocks();
            let (mut decisions, mut own_wins) = (0usize, 0usize);
            let gpi_return = mean_return(policy, cfg, w, episodes, seed, epsilon, |psi| {
                let (j, action, _) = gpi_argmax(psi, a, d, w, 0..blocks);
                decisions += 1;
                own_wins += usize::from(j == 0);
                action
            });
            let own_z_share = universal.then(|| own_wins as f64 / decisions.max(1) as f64);
            let source_returns = (0..p)
                .map(|j| {
                    let b = first_source + j;
                    mean_return(policy, cfg, w, episodes, seed, epsilon, |psi| {
                        gpi_argmax(psi, a, d, &sources[j], b..=b).1
                    })
                })
                .collect();
            let own_z_return = universal.then(|| {
                mean_return(policy, cfg, w, episodes, seed, epsilon, |psi| gpi_argmax(psi, a, d, w, 0..1).1)
            });
            let random_return = mean_return(policy, cfg, w, episodes, seed, 1.0, |_| 0);
            Ok(TaskEval {
                w: w.clone(),
                gpi_return,
                source_returns,
                random_return,
                own_z_return,
                own_z_share,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(EvalReport { episodes, seed, epsilon, tasks })
}

/// `--learn-w`: regresses ŵ from `steps` transitions of the random policy, observing φ and the
/// scalar reward `φᵀw` only (the seed's `L^w`), from episodes seeded by `seed`.
pub fn learn_w(cfg: &ReacherConfig, w: &[f64], steps: usize, seed: u64) -> anyhow::Result<Vec<f64>> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1EA2);
    env.reset(seed);
    let mut phi = [0.0; FEATURES];
    let (mut phis, mut rewards) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for t in 0..steps {
        let (_, done) = env.step(rng.random_range(0..ACTIONS), &mut phi);
        phis.push(phi.to_vec());
        rewards.push(phi.iter().zip(w).map(|(p, w)| p * w).sum());
        if done {
            env.reset(seed.wrapping_add(t as u64 + 1));
        }
    }
    Ok(crate::tabular::regress::fit_w(&phis, &rewards)?)
}
