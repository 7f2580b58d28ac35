//! GPI transfer to new tasks and the seed's guarantee
//! `Q*_i − Q^π ≤ 2/(1−γ)·(φ_max·min_j‖w_i − w_j‖₂ + ε)`.

use serde::Serialize;

use super::eval::{evaluate_q, greedy, optimal, value_scale, NotConverged, Policy, TIE_TOL};
use super::mdp::{norm, Mdp};

/// A source policy: optimal for its training task.
#[derive(Debug, Clone)]
pub struct Source {
    /// The training task it is optimal for.
    pub w: Vec<f64>,
    /// π_j*, ties to the lowest action.
    pub policy: Policy,
}

/// π_j* for every training task, by value iteration + policy iteration.
pub fn train_sources(mdp: &Mdp) -> Result<Vec<Source>, NotConverged> {
    mdp.train_tasks
        .iter()
        .map(|w| Ok(Source { w: w.clone(), policy: optimal(mdp, &mdp.reward(w))?.0 }))
        .collect()
}

/// `Q_i^{π_j}(s, a) = ψ^{π_j}(s, a)ᵀ w_i` for every source: the value of each source policy on
/// task w_i. Computed by evaluating π_j on the reward `φᵀw_i`, which equals `ψ^{π_j}ᵀ w_i` by
/// linearity of expectation and needs O(S) memory instead of O(S·d).
pub fn source_values(mdp: &Mdp, sources: &[Source], w: &[f64]) -> Result<Vec<Vec<f64>>, NotConverged> {
    let r = mdp.reward(w);
    sources.iter().map(|src| evaluate_q(mdp, &src.policy, &r)).collect()
}

/// `π(s) = argmax_a max_j Q̂_j(s, a)`, ties (within `tie`) to the lowest action.
pub fn gpi_policy(q_hat: &[Vec<f64>], actions: usize, tie: f64) -> Policy {
    greedy(&pointwise_max(q_hat), actions, tie)
}

/// `max_j Q_j(s, a)` for every pair.
pub fn pointwise_max(qs: &[Vec<f64>]) -> Vec<f64> {
    let n = qs.first().map_or(0, Vec::len);
    (0..n).map(|i| qs.iter().map(|q| q[i]).fold(f64::NEG_INFINITY, f64::max)).collect()
}

/// The seed's bound `2/(1−γ)·(φ_max·min_j ‖w_i − w_j‖₂ + ε)`.
pub fn transfer_bound(gamma: f64, phi_max: f64, w_i: &[f64], sources: &[Vec<f64>], eps: f64) -> f64 {
    let dist = sources
        .iter()
        .map(|w_j| norm(&w_i.iter().zip(w_j).map(|(a, b)| a - b).collect::<Vec<_>>()))
        .fold(f64::INFINITY, f64::min);
    2.0 / (1.0 - gamma) * (phi_max * dist + eps)
}

/// The exact outcome of transferring to one test task.
#[derive(Debug, Clone, Serialize)]
pub struct TransferReport {
    /// Index of the test task.
    pub index: usize,
    /// Its weights.
    pub w: Vec<f64>,
    /// `Q*_i`, S × A.
    pub q_star: Vec<Vec<f64>>,
    /// `max_j Q_i^{π_j*}`, S × A.
    pub q_best_source: Vec<Vec<f64>>,
    /// Exact action values of the GPI policy, S × A.
    pub q_gpi: Vec<Vec<f64>>,
    /// The GPI policy, one action per state.
    pub gpi_policy: Vec<usize>,
    /// `max_{s,a} (Q* − max_j Q^{π_j})`.
    pub representation_gap: f64,
    /// `max_{s,a} (max_j Q^{π_j} − Q^π)`.
    pub transfer_gap: f64,
    /// `max_{s,a} (Q* − Q^π)`.
    pub total_gap: f64,
    /// The ε used in the bound.
    pub eps: f64,
    /// `2/(1−γ)·(φ_max·min_j‖w_i − w_j‖ + ε)`.
    pub bound: f64,
    /// `total_gap ≤ bound` (with 1e-9 slack for the evaluation error).
    pub bound_holds: bool,
}

fn rows(q: &[f64], actions: usize) -> Vec<Vec<f64>> {
    q.chunks_exact(actions).map(<[f64]>::to_vec).collect()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x - y).fold(f64::NEG_INFINITY, f64::max)
}

/// Transfers to test task `w` with GPI over `q_hat` (the exact `Q_i^{π_j}`, or learned or
/// quantized estimates within `eps` of them) and measures the result exactly. `q_sources` are
/// the exact `Q_i^{π_j}` of the sources (from [`source_values`]), which give the best source.
pub fn transfer(
    mdp: &Mdp,
    sources: &[Source],
    q_sources: &[Vec<f64>],
    q_hat: &[Vec<f64>],
    index: usize,
    w: &[f64],
    eps: f64,
) -> Result<TransferReport, NotConverged> {
    let r = mdp.reward(w);
    let tie = TIE_TOL * value_scale(mdp, &r);
    let (_, q_star) = optimal(mdp, &r)?;
    let q_best = pointwise_max(q_sources);
    let policy = gpi_policy(q_hat, mdp.actions, tie);
    let q_gpi = evaluate_q(mdp, &policy, &r)?;
    let total_gap = max_diff(&q_star, &q_gpi);
    let ws: Vec<Vec<f64>> = sources.iter().map(|s| s.w.clone()).collect();
    let bound = transfer_bound(mdp.gamma, mdp.phi_max(), w, &ws, eps);
    Ok(TransferReport {
        index,
        w: w.to_vec(),
        representation_gap: max_diff(&q_star, &q_best),
        transfer_gap: max_diff(&q_best, &q_gpi),
        total_gap,
        eps,
        bound,
        bound_holds: total_gap <= bound + 1e-9,
        q_star: rows(&q_star, mdp.actions),
        q_best_source: rows(&q_best, mdp.actions),
        q_gpi: rows(&q_gpi, mdp.actions),
        gpi_policy: policy,
    })
}

/// The `tabular gpi` output: the train policies and one report per test task.
#[derive(Debug, Clone, Serialize)]
pub struct GpiOutput {
    /// π_j*, one action per state, per training task.
    pub train_policies: Vec<Policy>,
    /// One report per test task.
    pub test_tasks: Vec<TransferReport>,
}

/// Exact GPI transfer from the training tasks to every test task (ε = 0).
pub fn gpi_exact(mdp: &Mdp) -> Result<GpiOutput, NotConverged> {
    gpi_with_eps(mdp, 0.0)
}

/// [`gpi_exact`] with `eps` in the bound: the exact SFs choose the actions, and the bound is
/// the one GPI with SFs within `eps` of them (e.g. KTD's posterior ε) is guaranteed.
pub fn gpi_with_eps(mdp: &Mdp, eps: f64) -> Result<GpiOutput, NotConverged> {
    let sources = train_sources(mdp)?;
    let test_tasks = mdp
        .test_tasks
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let q_hat = source_values(mdp, &sources, w)?;
            transfer(mdp, &sources, &q_hat, &q_hat, i, w, eps)
        })
        .collect::<Result<_, _>>()?;
    Ok(GpiOutput { train_policies: sources.into_iter().map(|s| s.policy).collect(), test_tasks })
}
