//! Regression for the reward side of `r = φᵀw`: fitting w from samples (the seed's `L^w`), and
//! learning φ itself from the rewards of several base tasks (the seed's "Learning φ").

use nalgebra::{DMatrix, DVector};

/// Why a regression could not be solved.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RegressError {
    /// No samples, or rows of different lengths.
    #[error("need at least one sample and rows of equal length")]
    Shape,
    /// A NaN or infinite value in the inputs.
    #[error("a feature or reward is NaN or infinite")]
    NonFinite,
    /// The SVD did not converge or the system could not be solved.
    #[error("the least-squares solve failed: {0}")]
    Solve(&'static str),
}

/// `ŵ = argmin_w Σ_n (φ_nᵀ w − r_n)²`: the seed's `L^w`, solved by SVD (the minimum-norm
/// solution when φ does not span R^d).
pub fn fit_w(phis: &[Vec<f64>], rewards: &[f64]) -> Result<Vec<f64>, RegressError> {
    let d = phis.first().map_or(0, Vec::len);
    if d == 0 || phis.len() != rewards.len() || phis.iter().any(|p| p.len() != d) {
        return Err(RegressError::Shape);
    }
    if phis.iter().flatten().chain(rewards).any(|x| !x.is_finite()) {
        return Err(RegressError::NonFinite);
    }
    let x = DMatrix::from_fn(phis.len(), d, |i, j| phis[i][j]);
    let y = DVector::from_column_slice(rewards);
    let svd = x.svd(true, true);
    let w = svd.solve(&y, 1e-12).map_err(RegressError::Solve)?;
    Ok(w.iter().copied().collect())
}

/// Learned features for a family of tasks.
#[derive(Debug, Clone)]
pub struct LearnedPhi {
    /// φ̂(s, a) ∈ R^k for each pair, flattened `pair·k + j`.
    pub phi: Vec<f64>,
    /// ŵ_i ∈ R^k for each base task.
    pub w: Vec<Vec<f64>>,
    /// Feature dimension k.
    pub dim: usize,
    /// `max |φ̂ŵ_i − R_i|` over pairs and base tasks.
    pub max_residual: f64,
}

/// Multi-task regression `φ̂(s,a)ᵀ ŵ_i ≈ R_i(s,a)` for `i = 1..D` base tasks.
///
/// `rewards[i][pair]` is task i's reward. The least-squares problem
/// `min Σ_i ‖Φ̂ ŵ_i − R_i‖²` over rank-k factorizations is solved exactly by the truncated SVD
/// `R ≈ U_k Σ_k V_kᵀ` (Eckart–Young), with `Φ̂ = U_k Σ_k` and `ŵ_i` the rows of `V_k`: the
/// optimum that alternating least squares converges to.
pub fn learn_phi(rewards: &[Vec<f64>], dim: usize) -> Result<LearnedPhi, RegressError> {
    let n = rewards.first().map_or(0, Vec::len);
    let tasks = rewards.len();
    if n == 0 || dim == 0 || dim > tasks.min(n) || rewards.iter().any(|r| r.len() != n) {
        return Err(RegressError::Shape);
    }
    if rewards.iter().flatten().any(|x| !x.is_finite()) {
        return Err(RegressError::NonFinite);
    }
    let r = DMatrix::from_fn(n, tasks, |p, i| rewards[i][p]);
    let svd = r.clone().svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(RegressError::Solve("SVD did not return U and Vᵀ")),
    };
    // nalgebra does not sort singular values; take the k largest.
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let top = &order[..dim];
    let mut phi = vec![0.0; n * dim];
    for p in 0..n {
        for (j, &c) in top.iter().enumerate() {
            phi[p * dim + j] = u[(p, c)] * svd.singular_values[c];
        }
    }
    let w: Vec<Vec<f64>> = (0..tasks).map(|i| top.iter().map(|&c| v_t[(c, i)]).collect()).collect();
    let mut max_residual = 0.0f64;
    for (i, wi) in w.iter().enumerate() {
        for p in 0..n {
            let pred: f64 = (0..dim).map(|j| phi[p * dim + j] * wi[j]).sum();
            max_residual = max_residual.max((pred - r[(p, i)]).abs());
        }
    }
    Ok(LearnedPhi { phi, w, dim, max_residual })
}
