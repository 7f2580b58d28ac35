//! `tabular learn`: learn the training policies' SFs from samples, measure their error against
//! the exact SFs, and transfer with GPI using the learned SFs, with ε in the bound taken from
//! that error. KTD-SF also reports its posterior and the ε it implies with probability 1 − δ.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::env::MdpEnv;
use super::eval::evaluate_sf;
use super::ktd::{ktd_sf, normal_two_sided, KtdParams, KtdSf};
use super::learn::{sf_mc, sf_td, sfql, SfTable};
use super::mdp::{dot, Mdp};
use super::transfer::{train_sources, transfer, transfer_bound, TransferReport};

/// The sample-based SF learners.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// SF-TD for each training task's optimal policy, from uniformly sampled pairs.
    Td,
    /// SF Q-learning over the training tasks in sequence, acting by GPI.
    Sfql,
    /// Every-visit Monte-Carlo with exploring starts for each optimal policy.
    Mc,
    /// Kalman TD (KTD-SF) for each optimal policy, from uniformly sampled pairs: a Gaussian
    /// posterior over ψ.
    Ktd,
}

impl Algo {
    /// The name on the command line and in JSON: `td`, `sfql`, `mc`.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Td => "td",
            Algo::Sfql => "sfql",
            Algo::Mc => "mc",
            Algo::Ktd => "ktd",
        }
    }
}

/// What `tabular learn` reports.
#[derive(Debug, Clone, Serialize)]
pub struct LearnReport {
    /// The algorithm.
    pub algo: Algo,
    /// Samples per training policy (per task for SFQL).
    pub steps: usize,
    /// The seed.
    pub seed: u64,
    /// `max_{s,a,k} |ψ̂_j − ψ_j|` for each training policy j.
    pub psi_error: Vec<f64>,
    /// The maximum of `psi_error`.
    pub psi_error_max: f64,
    /// GPI with the learned SFs on every test task; `eps` = `max_{j,s,a} |ψ̂_j·w − ψ_j·w|`.
    pub test_tasks: Vec<TransferReport>,
    /// KTD-SF only: the posteriors and the posterior ε.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ktd: Option<KtdReport>,
}

/// KTD-SF's posteriors, and per test task the (1 − δ) posterior bounds on `|ψ̂ᵀw − ψᵀw|`
/// with their coverage against the exact SFs.
#[derive(Debug, Clone, Serialize)]
pub struct KtdReport {
    /// The noise model and prior.
    pub params: KtdParams,
    /// δ of the (1 − δ) bounds.
    pub delta: f64,
    /// `z` with `P(|Z| ≤ z) = 1 − δ`: the pointwise bound is `z·‖w‖·√(xᵀPx)`.
    pub z: f64,
    /// One posterior per training policy.
    pub policies: Vec<KtdPosterior>,
    /// One entry per test task.
    pub test_tasks: Vec<PosteriorEps>,
}

/// One policy's posterior `vec(Θ) ~ N(vec(M), P ⊗ I_d)` over one-hot pair inputs.
#[derive(Debug, Clone, Serialize)]
pub struct KtdPosterior {
    /// `M`, flattened `(s·A + a)·d + k` (ψ̂ itself, as inputs are one-hot).
    pub mean: Vec<f64>,
    /// `P`, (S·A) × (S·A) row-major, shared by the d features.
    pub cov: Vec<f64>,
}

/// The posterior ε of one test task.
#[derive(Debug, Clone, Serialize)]
pub struct PosteriorEps {
    /// Index of the test task.
    pub index: usize,
    /// Per policy: `max_{s,a} z·‖w‖·σ(s, a)`, the largest pointwise (1 − δ) bound.
    pub eps_pointwise: Vec<f64>,
    /// Per policy: the fraction of pairs whose true error `|ψ̂ᵀw − ψᵀw|` is within its own
    /// pointwise bound (the coverage; 1 − δ if the posterior is calibrated).
    pub coverage: Vec<f64>,
    /// The ε for the transfer bound: the pointwise bound at `δ/(J·S·A)` (Bonferroni over every
    /// policy and pair), maximised over them, so that it holds for all at once with posterior
    /// probability ≥ 1 − δ.
    pub eps: f64,
    /// The transfer bound with that ε.
    pub bound: f64,
    /// The exact gap of GPI with the KTD means is within it.
    pub bound_holds: bool,
}

/// The most state-action pairs `--algo ktd` takes: its dense covariance over one-hot pairs is
/// (S·A)² numbers per policy, 134 MB here, and every step touches all of it.
pub const KTD_MAX_PAIRS: usize = 4096;

/// The default δ of `tabular learn --algo ktd`.
pub const DEFAULT_DELTA: f64 = 0.05;

/// Options of [`learn_report_with`] beyond the algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnOptions {
    /// KTD-SF's noise model and prior.
    pub ktd: KtdParams,
    /// δ of KTD-SF's (1 − δ) posterior bounds, in (0, 1).
    pub delta: f64,
}

impl Default for LearnOptions {
    fn default() -> Self {
        LearnOptions { ktd: KtdParams::default(), delta: DEFAULT_DELTA }
    }
}

/// Exploration and episode cap used by `tabular learn --algo sfql`.
pub const SFQL_EPSILON: f64 = 0.2;
/// Episode cap for SFQL on a file MDP (episodes also end in absorbing states).
pub const SFQL_MAX_EPISODE_STEPS: usize = 100;

/// Learns the SFs with `algo` and transfers with them.
pub fn learn_report(mdp: &Mdp, algo: Algo, steps: usize, seed: u64) -> anyhow::Result<LearnReport> {
    learn_report_with(mdp, algo, steps, seed, LearnOptions::default(), |_, _| {})
}

/// [`learn_report`], calling `progress(done, total)` as the stages finish: the exact SFs, then
/// each training policy's learned SFs (SFQL learns them all in one pass, one stage).
pub fn learn_report_with_progress(
    mdp: &Mdp,
    algo: Algo,
    steps: usize,
    seed: u64,
    progress: impl FnMut(usize, usize),
) -> anyhow::Result<LearnReport> {
    learn_report_with(mdp, algo, steps, seed, LearnOptions::default(), progress)
}

/// [`learn_report_with_progress`] with explicit options.
pub fn learn_report_with(
    mdp: &Mdp,
    algo: Algo,
    steps: usize,
    seed: u64,
    options: LearnOptions,
    mut progress: impl FnMut(usize, usize),
) -> anyhow::Result<LearnReport> {
    options.ktd.validate()?;
    anyhow::ensure!(
        options.delta > 0.0 && options.delta < 1.0,
        "--delta {}: must be in (0, 1)",
        options.delta
    );
    anyhow::ensure!(
        algo != Algo::Ktd || mdp.pairs() <= KTD_MAX_PAIRS,
        "--algo ktd: {} state-action pairs need a {0}×{0} covariance per policy ({} MB); the dense \
         filter takes at most {KTD_MAX_PAIRS} pairs",
        mdp.pairs(),
        mdp.pairs() * mdp.pairs() * 8 / 1_000_000
    );
    let sources = train_sources(mdp)?;
    let exact: Vec<Vec<f64>> =
        sources.iter().map(|s| evaluate_sf(mdp, &s.policy)).collect::<Result<_, _>>()?;
    let total = 1 + if algo == Algo::Sfql { 1 } else { sources.len() };
    progress(1, total);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut learn_each = |f: &dyn Fn(&[usize], &mut ChaCha8Rng) -> SfTable| -> Vec<SfTable> {
        sources
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let t = f(&s.policy, &mut rng);
                progress(2 + j, total);
                t
            })
            .collect()
    };
    let mut posteriors: Vec<KtdSf> = Vec::new();
    let learned: Vec<SfTable> = match algo {
        Algo::Ktd => {
            for (j, s) in sources.iter().enumerate() {
                posteriors.push(ktd_sf(mdp, &s.policy, steps, options.ktd, &mut rng)?);
                progress(2 + j, total);
            }
            posteriors
                .iter()
                .map(|k| SfTable::from_psi(mdp.states, mdp.actions, mdp.features, k.psi.clone()))
                .collect()
        }
        Algo::Td => learn_each(&|p, rng| sf_td(mdp, p, steps, rng)),
        Algo::Mc => learn_each(&|p, rng| sf_mc(mdp, p, steps, rng)),
        Algo::Sfql => {
            let mut env = MdpEnv::new(mdp);
            let t = sfql(&mut env, &mdp.train_tasks, steps, SFQL_EPSILON, SFQL_MAX_EPISODE_STEPS, &mut rng).0;
            progress(2, total);
            t
        }
    };
    let psi_error: Vec<f64> = learned
        .iter()
        .zip(&exact)
        .map(|(l, e)| l.psi.iter().zip(e).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
        .collect();
    let d = mdp.features;
    let ktd = (algo == Algo::Ktd).then(|| ktd_report(mdp, &sources, &posteriors, &exact, options.delta));
    let ktd = ktd.transpose()?;
    let mut test_tasks = Vec::new();
    for (i, w) in mdp.test_tasks.iter().enumerate() {
        let q = |psi: &[f64]| psi.chunks_exact(d).map(|p| dot(p, w)).collect::<Vec<f64>>();
        let q_hat: Vec<Vec<f64>> = learned.iter().map(|l| q(&l.psi)).collect();
        let q_exact: Vec<Vec<f64>> = exact.iter().map(|e| q(e)).collect();
        let eps = q_hat
            .iter()
            .zip(&q_exact)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        test_tasks.push(transfer(mdp, &sources, &q_exact, &q_hat, i, w, eps)?);
    }
    Ok(LearnReport {
        algo,
        steps,
        seed,
        psi_error_max: psi_error.iter().copied().fold(0.0, f64::max),
        psi_error,
        test_tasks,
        ktd,
    })
}

/// The posterior ε of every test task, and its coverage against the exact SFs `exact`.
fn ktd_report(
    mdp: &Mdp,
    sources: &[super::transfer::Source],
    posteriors: &[KtdSf],
    exact: &[Vec<f64>],
    delta: f64,
) -> anyhow::Result<KtdReport> {
    let z = normal_two_sided(delta);
    let z_all = normal_two_sided(delta / (posteriors.len() * mdp.pairs()) as f64);
    let d = mdp.features;
    let ws: Vec<Vec<f64>> = sources.iter().map(|s| s.w.clone()).collect();
    let mut test_tasks = Vec::new();
    for (index, w) in mdp.test_tasks.iter().enumerate() {
        let (mut eps_pointwise, mut coverage, mut sd_max) = (Vec::new(), Vec::new(), 0.0f64);
        for (k, e) in posteriors.iter().zip(exact) {
            let sd = k.q_std(w);
            let inside = k
                .psi
                .chunks_exact(d)
                .zip(e.chunks_exact(d))
                .zip(&sd)
                .filter(|((a, b), &s)| (dot(a, w) - dot(b, w)).abs() <= z * s)
                .count();
            coverage.push(inside as f64 / sd.len() as f64);
            let m = sd.iter().copied().fold(0.0, f64::max);
            eps_pointwise.push(z * m);
            sd_max = sd_max.max(m);
        }
        let eps = z_all * sd_max;
        let q_hat: Vec<Vec<f64>> =
            posteriors.iter().map(|k| k.psi.chunks_exact(d).map(|p| dot(p, w)).collect()).collect();
        let q_exact: Vec<Vec<f64>> =
            exact.iter().map(|e| e.chunks_exact(d).map(|p| dot(p, w)).collect()).collect();
        let t = transfer(mdp, sources, &q_exact, &q_hat, index, w, eps)?;
        let bound = transfer_bound(mdp.gamma, mdp.phi_max(), w, &ws, eps);
        test_tasks.push(PosteriorEps {
            index,
            eps_pointwise,
            coverage,
            eps,
            bound,
            bound_holds: t.total_gap <= bound + 1e-9,
        });
    }
    Ok(KtdReport {
        params: posteriors.first().map_or(KtdParams::default(), |k| k.filter.params()),
        delta,
        z,
        policies: posteriors
            .iter()
            .map(|k| KtdPosterior { mean: k.psi.clone(), cov: k.filter.cov().to_vec() })
            .collect(),
        test_tasks,
    })
}
