//! `tabular learn`: learn the training policies' SFs from samples, measure their error against
//! the exact SFs, and transfer with GPI using the learned SFs, with ε in the bound taken from
//! that error.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::env::MdpEnv;
use super::eval::{evaluate_sf, NotConverged};
use super::learn::{sf_mc, sf_td, sfql, SfTable};
use super::mdp::{dot, Mdp};
use super::transfer::{train_sources, transfer, TransferReport};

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
}

impl Algo {
    /// The name on the command line and in JSON: `td`, `sfql`, `mc`.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Td => "td",
            Algo::Sfql => "sfql",
            Algo::Mc => "mc",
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
}

/// Exploration and episode cap used by `tabular learn --algo sfql`.
pub const SFQL_EPSILON: f64 = 0.2;
/// Episode cap for SFQL on a file MDP (episodes also end in absorbing states).
pub const SFQL_MAX_EPISODE_STEPS: usize = 100;

/// Learns the SFs with `algo` and transfers with them.
pub fn learn_report(mdp: &Mdp, algo: Algo, steps: usize, seed: u64) -> Result<LearnReport, NotConverged> {
    learn_report_with_progress(mdp, algo, steps, seed, |_, _| {})
}

/// [`learn_report`], calling `progress(done, total)` as the stages finish: the exact SFs, then
/// each training policy's learned SFs (SFQL learns them all in one pass, one stage).
pub fn learn_report_with_progress(
    mdp: &Mdp,
    algo: Algo,
    steps: usize,
    seed: u64,
    mut progress: impl FnMut(usize, usize),
) -> Result<LearnReport, NotConverged> {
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
    let learned: Vec<SfTable> = match algo {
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
    })
}
