//! SFQL with KTD-SF against SFQL with TD-SF on four rooms, and the coverage of KTD's
//! posterior bounds against the exact SFs of the policies SFQL ends with.
//!
//! **Inputs.** A dense covariance over the 6656 × 4 state-action pairs would take 5.7 GB, so
//! KTD-SF here is linear in one-hot *(cell, action)* inputs, D = 104·4 = 416: ψ̂ ignores which
//! objects are already picked (the state aliasing is the price of a D² covariance), while TD-SF
//! keeps its full tabular state. Both use the same ε-greedy GPI, episode cap and task sequence
//! as [`super::fourroom::compare`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::env::TabularEnv;
use super::eval::evaluate_sf;
use super::fourroom::{task_sequence, FourRoom, FourRoomConfig, FEATURES};
use super::ktd::{normal_two_sided, Ktd, KtdParams};
use super::learn::sfql;
use super::mdp::{dot, norm, Mdp};
use crate::env::Env;

/// KTD-SF's parameters in four rooms, fixed before the first run: the defaults, except a
/// process noise, because SFQL's greedy target policy changes as ψ̂ improves (with `q = 0` the
/// gain falls as 1/n and the filter stops following it).
pub const FOURROOM_KTD: KtdParams = KtdParams { prior_var: 100.0, obs_noise: 1.0, process_noise: 1e-3 };

/// One-hot (cell, action) input of state `s`.
fn input(env: &FourRoom, s: usize, a: usize) -> usize {
    (s >> env.objects()) * 4 + a
}

fn q(env: &FourRoom, f: &Ktd, s: usize, a: usize, w: &[f64]) -> f64 {
    let mut psi = [0.0; FEATURES];
    f.predict(&[(input(env, s, a), 1.0)], &mut psi);
    dot(&psi, w)
}

fn greedy(env: &FourRoom, f: &Ktd, s: usize, w: &[f64]) -> usize {
    (0..4).fold(0, |b, a| if q(env, f, s, a, w) > q(env, f, s, b, w) { a } else { b })
}

fn ktd_step(
    env: &FourRoom,
    f: &mut Ktd,
    s: usize,
    a: usize,
    phi: &[f64],
    gamma: f64,
    next: Option<(usize, usize)>,
) {
    let i = input(env, s, a);
    let h = match next.map(|(s2, a2)| input(env, s2, a2)) {
        Some(j) if j == i => vec![(i, 1.0 - gamma)],
        Some(j) => vec![(i, 1.0), (j, -gamma)],
        None => vec![(i, 1.0)],
    };
    f.update(&h, phi);
}

/// SFQL (as [`sfql`]) with a KTD-SF filter per task over (cell, action) inputs; returns the
/// filters and the reward collected in each task.
pub fn sfql_ktd(
    env: &mut FourRoom,
    tasks: &[Vec<f64>],
    cfg: &FourRoomConfig,
    params: KtdParams,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Ktd>, Vec<f64>), super::ktd::KtdParamError> {
    let g = env.gamma();
    let dim = env.cells() * 4;
    let mut filters: Vec<Ktd> = Vec::new();
    let mut totals = Vec::new();
    let mut phi = vec![0.0; FEATURES];
    for w in tasks {
        filters.push(Ktd::new(dim, FEATURES, params)?);
        let i = filters.len() - 1;
        let mut total = 0.0;
        let mut s = env.reset(rng.random());
        let mut t = 0;
        for _ in 0..cfg.steps_per_task {
            let (c, a) = if rng.random::<f64>() < cfg.epsilon {
                (i, rng.random_range(0..4))
            } else {
                let mut best = (0, 0, f64::NEG_INFINITY);
                for (j, f) in filters.iter().enumerate() {
                    for a in 0..4 {
                        let v = q(env, f, s, a, w);
                        if v > best.2 {
                            best = (j, a, v);
                        }
                    }
                }
                (best.0, best.1)
            };
            let (s2, done) = env.step(a, &mut phi);
            total += dot(&phi, w);
            let next_i = (!done).then(|| (s2, greedy(env, &filters[i], s2, w)));
            ktd_step(env, &mut filters[i], s, a, &phi, g, next_i);
            if c != i {
                let next_c = (!done).then(|| (s2, greedy(env, &filters[c], s2, &tasks[c])));
                ktd_step(env, &mut filters[c], s, a, &phi, g, next_c);
            }
            t += 1;
            s = if done || t >= cfg.max_episode_steps {
                t = 0;
                env.reset(rng.random())
            } else {
                s2
            };
        }
        totals.push(total);
    }
    Ok((filters, totals))
}

/// Four rooms as an [`Mdp`]: every (cell, objects) state, plus one absorbing state after the
/// goal; the exact SFs of a policy come from [`evaluate_sf`] on it.
pub fn fourroom_mdp(env: &FourRoom) -> Mdp {
    let n = env.states();
    let absorbing = n;
    let mut e = env.clone();
    let (mut rows, mut phi) = (Vec::with_capacity((n + 1) * 4), Vec::with_capacity((n + 1) * 4 * FEATURES));
    let mut f = vec![0.0; FEATURES];
    for s in 0..n {
        for a in 0..4 {
            e.set_state(s);
            let (s2, done) = e.step(a, &mut f);
            rows.push(vec![(if done { absorbing } else { s2 }, 1.0)]);
            phi.extend_from_slice(&f);
        }
    }
    for _ in 0..4 {
        rows.push(vec![(absorbing, 1.0)]);
        phi.extend_from_slice(&[0.0; FEATURES]);
    }
    Mdp::from_parts(env.gamma, n + 1, 4, rows, FEATURES, phi, vec![vec![0.0; FEATURES]], vec![])
        .expect("four rooms is a valid MDP")
}

/// One seed of the comparison.
#[derive(Debug, Clone, Serialize)]
pub struct FourRoomKtdRun {
    /// The seed.
    pub seed: u64,
    /// SFQL with TD-SF (tabular): reward collected in each task.
    pub sfql_td: Vec<f64>,
    /// SFQL with KTD-SF ((cell, action) inputs): reward collected in each task.
    pub sfql_ktd: Vec<f64>,
    /// Per task: the fraction of state-action pairs whose true error `|ψ̂ᵀw − ψᵀw|` (ψ: the
    /// exact SFs of the final greedy policy of ψ̂) is inside KTD's 95 % pointwise bound.
    pub coverage: Vec<f64>,
    /// Per task: the mean over pairs of that bound, `z·‖w‖·σ(s, a)`.
    pub bound_mean: Vec<f64>,
    /// Per task: the mean over pairs of the true error `|ψ̂ᵀw − ψᵀw|`.
    pub error_mean: Vec<f64>,
}

/// The comparison over seeds `cfg.seed, cfg.seed + 1, …`.
#[derive(Debug, Clone, Serialize)]
pub struct FourRoomKtdSummary {
    /// KTD-SF's parameters.
    pub params: KtdParams,
    /// Tasks per sequence.
    pub tasks: usize,
    /// Steps per task.
    pub steps_per_task: usize,
    /// One entry per seed.
    pub runs: Vec<FourRoomKtdRun>,
    /// Mean over seeds and tasks of the reward per task, TD-SF.
    pub mean_reward_td: f64,
    /// The same, KTD-SF.
    pub mean_reward_ktd: f64,
    /// Mean coverage over seeds and tasks.
    pub coverage_mean: f64,
}

/// Runs both SFQL variants on `seeds` seeds.
pub fn compare_ktd(
    cfg: &FourRoomConfig,
    seeds: usize,
    params: KtdParams,
    mut progress: impl FnMut(usize),
) -> Result<FourRoomKtdSummary, super::ktd::KtdParamError> {
    let z = normal_two_sided(0.05);
    let mut runs = Vec::new();
    for k in 0..seeds as u64 {
        progress(k as usize);
        let seed = cfg.seed + k;
        let tasks = task_sequence(cfg.tasks, seed);
        let mut env = FourRoom::new();
        let mdp = fourroom_mdp(&env);
        // The same seeds as `compare`'s SFQL run, so the TD-SF totals match `demo fourroom`.
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
        let (_, td_runs) =
            sfql(&mut env, &tasks, cfg.steps_per_task, cfg.epsilon, cfg.max_episode_steps, &mut rng);
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(3));
        let (filters, sfql_ktd) = sfql_ktd(&mut env, &tasks, cfg, params, &mut rng)?;
        let (mut coverage, mut bound_mean, mut error_mean) = (Vec::new(), Vec::new(), Vec::new());
        for (f, w) in filters.iter().zip(&tasks) {
            let mut policy: Vec<usize> = (0..env.states()).map(|s| greedy(&env, f, s, w)).collect();
            policy.push(0);
            let exact = evaluate_sf(&mdp, &policy).expect("a deterministic four-room policy evaluates");
            let wn = norm(w);
            let (mut inside, mut all, mut bound_sum, mut err_sum) = (0usize, 0usize, 0.0, 0.0);
            for s in 0..env.states() {
                for a in 0..4 {
                    let x = [(input(&env, s, a), 1.0)];
                    let err =
                        (q(&env, f, s, a, w) - dot(&exact[(s * 4 + a) * FEATURES..][..FEATURES], w)).abs();
                    let bound = z * wn * f.variance(&x).max(0.0).sqrt();
                    inside += usize::from(err <= bound);
                    all += 1;
                    bound_sum += bound;
                    err_sum += err;
                }
            }
            coverage.push(inside as f64 / all as f64);
            bound_mean.push(bound_sum / all as f64);
            error_mean.push(err_sum / all as f64);
        }
        runs.push(FourRoomKtdRun {
            seed,
            sfql_td: td_runs.iter().map(|r| r.total_reward).collect(),
            sfql_ktd,
            coverage,
            bound_mean,
            error_mean,
        });
    }
    let mean = |f: &dyn Fn(&FourRoomKtdRun) -> &Vec<f64>| {
        let all: Vec<f64> = runs.iter().flat_map(|r| f(r).iter().copied()).collect();
        all.iter().sum::<f64>() / all.len().max(1) as f64
    };
    Ok(FourRoomKtdSummary {
        params,
        tasks: cfg.tasks,
        steps_per_task: cfg.steps_per_task,
        mean_reward_td: mean(&|r| &r.sfql_td),
        mean_reward_ktd: mean(&|r| &r.sfql_ktd),
        coverage_mean: mean(&|r| &r.coverage),
        runs,
    })
}
