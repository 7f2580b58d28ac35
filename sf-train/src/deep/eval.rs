//! Evaluation: returns of GPI, of each source policy alone, and of a random policy, from episode
//! starts fixed by a seed, so results repeat.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::config::ActionSpace;
use super::continuous::uniform_box;
use super::method::Action;
use super::policy::{gpi_action, SfPolicy};
use crate::env::Env;
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES, TARGETS};
use crate::reacher::env::{Observation, Reacher};

/// Seed of evaluation episode `k`: disjoint from training episodes.
pub fn eval_seed(seed: u64, k: usize) -> u64 {
    0xE7A1_0000_0000_0000 ^ (seed << 20) ^ k as u64
}

/// Steps at the end of each episode over which [`Episode::tail_distance`] averages.
pub const TAIL_STEPS: usize = 20;

/// One evaluation episode.
#[derive(Debug, Clone, Copy)]
pub struct Episode {
    /// Undiscounted return `Σ_t φ_tᵀ w`.
    pub ret: f64,
    /// The mean distance (m) from the tip, after each step, to the target over the episode's
    /// last [`TAIL_STEPS`] steps; `None` without a target.
    pub tail_distance: Option<f64>,
}

/// A uniformly random action of `space`: an index of the grid, or a torque of the box.
pub fn random_action(space: ActionSpace, rng: &mut impl Rng) -> Action {
    match space {
        ActionSpace::Discrete => Action::Index(rng.random_range(0..ACTIONS)),
        ActionSpace::Continuous => Action::Box(uniform_box(rng)),
    }
}

/// One episode, acting by `choose(Ψ̂(s), env)` with probability 1 − ε and uniformly at random
/// (in the policy's action space) otherwise (`env` lets a chooser read the raw state); the tip's
/// distance to `target` is followed when one is given.
pub fn episode(
    policy: &SfPolicy,
    env: &mut Reacher,
    w: &[f64],
    target: Option<[f64; 2]>,
    seed: u64,
    epsilon: f64,
    choose: &mut dyn FnMut(&[f32], &Reacher) -> Action,
) -> anyhow::Result<Episode> {
    let space = policy.shape.action_space;
    episode_by(env, w, target, seed, epsilon, space, &mut |obs, env| Ok(choose(&policy.psi(obs), env)))
}

/// [`episode`] for any chooser of an action from the observation and the environment (a
/// planner reads the raw state), which may fail: the same starts, the same ε stream and the
/// same uniform actions in `space`, so a chooser scored here takes the very ε-random steps that
/// every policy scored by [`episode`] takes. A chooser's error ends the episode with it.
pub fn episode_by(
    env: &mut Reacher,
    w: &[f64],
    target: Option<[f64; 2]>,
    seed: u64,
    epsilon: f64,
    space: ActionSpace,
    choose: &mut dyn FnMut(&Observation, &Reacher) -> anyhow::Result<Action>,
) -> anyhow::Result<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xACE);
    let mut obs = env.reset(seed);
    let mut phi = [0.0; FEATURES];
    let mut ret = 0.0;
    let mut distances = Vec::new();
    loop {
        let a =
            if rng.random::<f64>() < epsilon { random_action(space, &mut rng) } else { choose(&obs, env)? };
        let (next, done) = match a {
            Action::Index(i) => env.step(i, &mut phi),
            Action::Box(a) => env.step_continuous(a, &mut phi)?,
        };
        ret += phi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>();
        if let Some(t) = target {
            let tip = env.tip();
            distances.push((tip[0] - t[0]).hypot(tip[1] - t[1]));
        }
        if done {
            let tail = &distances[distances.len().saturating_sub(TAIL_STEPS)..];
            let tail_distance = target.map(|_| tail.iter().sum::<f64>() / tail.len().max(1) as f64);
            return Ok(Episode { ret, tail_distance });
        }
        obs = next;
    }
}

/// Undiscounted return `Σ_t φ_tᵀ w` of one episode of a discrete policy, acting by
/// `choose(Ψ̂(s), env)` with probability 1 − ε and uniformly otherwise ([`episode`] with an
/// action index; a discrete step cannot fail).
pub fn episode_return(
    policy: &SfPolicy,
    env: &mut Reacher,
    w: &[f64],
    seed: u64,
    epsilon: f64,
    choose: &mut dyn FnMut(&[f32], &Reacher) -> usize,
) -> f64 {
    let mut index = |psi: &[f32], env: &Reacher| Action::Index(choose(psi, env));
    episode(policy, env, w, None, seed, epsilon, &mut index).map_or(f64::NAN, |e| e.ret)
}

/// The `episodes` evaluation episodes of `seed`, acting by `choose(Ψ̂(s))`.
#[allow(clippy::too_many_arguments)]
pub fn episodes(
    policy: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    target: Option<[f64; 2]>,
    episodes: usize,
    seed: u64,
    epsilon: f64,
    mut choose: impl FnMut(&[f32]) -> Action,
) -> anyhow::Result<Vec<Episode>> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    (0..episodes)
        .map(|k| episode(policy, &mut env, w, target, eval_seed(seed, k), epsilon, &mut |psi, _| choose(psi)))
        .collect()
}

/// Mean return over `episodes` evaluation episodes, acting by `choose(Ψ̂(s))`.
pub fn mean_return_of(
    policy: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    n: usize,
    seed: u64,
    epsilon: f64,
    choose: impl FnMut(&[f32]) -> Action,
) -> anyhow::Result<f64> {
    let runs = episodes(policy, cfg, w, None, n, seed, epsilon, choose)?;
    Ok(runs.iter().map(|e| e.ret).sum::<f64>() / n as f64)
}

/// Mean return over `episodes` evaluation episodes of a discrete policy choosing an action
/// index (NaN if the environment's constants are invalid).
pub fn mean_return(
    policy: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    episodes: usize,
    seed: u64,
    epsilon: f64,
    mut choose: impl FnMut(&[f32]) -> usize,
) -> f64 {
    mean_return_of(policy, cfg, w, episodes, seed, epsilon, |psi| Action::Index(choose(psi)))
        .unwrap_or(f64::NAN)
}

/// The target of a one-hot task (`w = e_k`, target k of [`TARGETS`]); `None` for any other w.
pub fn one_hot_target(w: &[f64]) -> Option<usize> {
    let k = w.iter().position(|&x| x == 1.0)?;
    let rest_zero = w.iter().enumerate().all(|(i, &x)| i == k || x == 0.0);
    (rest_zero && w.len() == TARGETS.len()).then_some(k)
}

/// The spread over episodes of the tip's distance to the task's target, each episode's
/// distance the mean over its last [`TAIL_STEPS`] steps, in cm.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TipDistance {
    /// The target's index in [`TARGETS`].
    pub target: usize,
    /// Median over episodes.
    pub median_cm: f64,
    /// 90th percentile over episodes (linear interpolation between order statistics).
    pub p90_cm: f64,
}

/// The `q`-quantile of `xs` by linear interpolation between order statistics (NumPy's default).
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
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
    /// The uniform policy over the 9 sign torques, for a continuous network too (the reference
    /// every table normalizes by).
    pub random_return: f64,
    /// GPI's tip distance to the task's target over the last [`TAIL_STEPS`] steps of each
    /// episode; null unless w is one-hot.
    pub tip_distance: Option<TipDistance>,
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
    n: usize,
    seed: u64,
    epsilon: f64,
) -> anyhow::Result<EvalReport> {
    let (a, d) = (policy.shape.actions, policy.shape.features);
    let space = policy.shape.action_space;
    let p = sources.len();
    let universal = policy.shape.is_universal();
    // The random reference is the uniform policy over the 9 sign torques for either action
    // space: one for every table, the one `reacher results` and `reacher baseline` normalize by.
    // It never reads ψ (ε = 1), so one copy of the network in the grid's space serves every task.
    let mut grid = policy.clone();
    grid.shape.action_space = ActionSpace::Discrete;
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
            let target = one_hot_target(w);
            let gpi = episodes(policy, cfg, w, target.map(|k| TARGETS[k]), n, seed, epsilon, |psi| {
                let (j, action) = gpi_action(space, psi, a, d, w, 0..blocks);
                decisions += 1;
                own_wins += usize::from(j == 0);
                action
            })?;
            let gpi_return = gpi.iter().map(|e| e.ret).sum::<f64>() / n as f64;
            let tip_distance = target.map(|k| {
                let cm: Vec<f64> = gpi.iter().filter_map(|e| e.tail_distance).map(|m| 100.0 * m).collect();
                TipDistance { target: k, median_cm: quantile(&cm, 0.5), p90_cm: quantile(&cm, 0.9) }
            });
            let own_z_share = universal.then(|| own_wins as f64 / decisions.max(1) as f64);
            let source_returns = (0..p)
                .map(|j| {
                    let b = first_source + j;
                    mean_return_of(policy, cfg, w, n, seed, epsilon, |psi| {
                        gpi_action(space, psi, a, d, &sources[j], b..b + 1).1
                    })
                })
                .collect::<anyhow::Result<_>>()?;
            let own_z_return = match universal {
                true => Some(mean_return_of(policy, cfg, w, n, seed, epsilon, |psi| {
                    gpi_action(space, psi, a, d, w, 0..1).1
                })?),
                false => None,
            };
            let random_return = mean_return_of(&grid, cfg, w, n, seed, 1.0, |_| Action::Index(0))?;
            Ok(TaskEval {
                w: w.clone(),
                gpi_return,
                source_returns,
                random_return,
                tip_distance,
                own_z_return,
                own_z_share,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(EvalReport { episodes: n, seed, epsilon, tasks })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        // Sorted 1, 2, 4, 8: the median sits halfway between 2 and 4; the 90th percentile at
        // position 0.9·3 = 2.7, i.e. 4 + 0.7·(8 − 4).
        let xs = [8.0, 1.0, 4.0, 2.0];
        assert_eq!(quantile(&xs, 0.5), 3.0);
        assert!((quantile(&xs, 0.9) - 6.8).abs() < 1e-12);
        assert_eq!(quantile(&[5.0], 0.9), 5.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn only_a_one_hot_task_has_a_target() {
        let mut w = vec![0.0; TARGETS.len()];
        assert_eq!(one_hot_target(&w), None);
        w[7] = 1.0;
        assert_eq!(one_hot_target(&w), Some(7));
        w[2] = 0.5;
        assert_eq!(one_hot_target(&w), None);
        assert_eq!(one_hot_target(&[1.0, 0.0]), None);
    }

    /// The tail distance is the mean over the last 20 steps of the distance from the tip (as
    /// the environment reports it after each step) to the target, recomputed here by stepping
    /// a second environment with the same actions.
    #[test]
    fn the_tail_distance_is_the_mean_over_the_last_steps() {
        use crate::deep::net::NetShape;
        let shape = NetShape {
            inputs: 6,
            hidden: vec![8],
            policies: 1,
            actions: ACTIONS,
            features: FEATURES,
            layout: crate::deep::config::Layout::Shared,
            head: crate::deep::config::Head::Plain,
            task_inputs: 0,
            action_space: ActionSpace::Discrete,
        };
        let policy = SfPolicy::untrained(&shape, 1).unwrap();
        let cfg = ReacherConfig::default();
        let (mut env, mut twin) = (Reacher::new(cfg.clone()).unwrap(), Reacher::new(cfg).unwrap());
        let target = TARGETS[9];
        let mut t = 0usize;
        let mut taken = Vec::new();
        let mut choose = |_: &[f32], _: &Reacher| {
            t += 1;
            let a = Action::Index((t * 7) % ACTIONS);
            taken.push(a);
            a
        };
        let e = episode(&policy, &mut env, &[0.0; FEATURES], Some(target), 3, 0.0, &mut choose).unwrap();
        twin.reset(3);
        let mut phi = [0.0; FEATURES];
        let mut d = Vec::new();
        for a in &taken {
            let Action::Index(i) = *a else { unreachable!() };
            twin.step(i, &mut phi);
            let tip = twin.tip_from_angles();
            d.push(((tip[0] - target[0]).powi(2) + (tip[1] - target[1]).powi(2)).sqrt());
        }
        assert_eq!(d.len(), 100);
        let want = d[80..].iter().sum::<f64>() / 20.0;
        let got = e.tail_distance.unwrap();
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        assert_eq!(e.ret, 0.0);
    }
}
