//! Kalman temporal differences (KTD; Geist & Pietquin 2010) for successor features: a Gaussian
//! posterior over the SF weights of one policy, after Geerts, Stachenfeld & Burgess (2019).
//!
//! **Model.** `ψ(s, a) = Θᵀ x(s, a)` with input features `x ∈ R^D` (one-hot over the pairs in
//! the tabular case) and weights `Θ ∈ R^{D×d}`. A transition `(s, a, s')` gives the observation
//! `φ(s, a) = Θᵀ h + n` with `h = x(s, a) − γ x(s', π(s'))` (`h = x(s, a)` when `s'` is
//! terminal) and noise `n ~ N(0, r·I_d)`; between observations `Θ` takes a random-walk step
//! with covariance `q·I` per column.
//!
//! **One covariance for all d columns.** The observation matrix of column `θ_k` is the same
//! `hᵀ` for every k, the noises are independent with the same variance `r`, and the prior is
//! `θ_k ~ N(m_k, P₀)` for every k. Then the joint covariance of `vec(Θ)` is `P ⊗ I_d`, and the
//! Kalman step keeps that form: the gain `g = P h / (hᵀ P h + r)` and the update
//! `P ← P − g hᵀ P` do not involve `φ`, so they are the same for every column, and only the
//! means differ, `m_k ← m_k + g (φ_k − hᵀ m_k)`. One D×D matrix serves all d features, and a
//! step costs O(D²) (the rank-one covariance update) plus O(D·d) (the means).
//!
//! **The identity the tests check.** With `q = 0` and `P₀ = c·I`, the filter is recursive
//! least squares on the rows `hᵀ`, so after any samples its mean is exactly the ridge solution
//! `(Σ h hᵀ + (r/c) I)⁻¹ Σ h φᵀ`, and its covariance is `(Σ h hᵀ / r + I / c)⁻¹`. As `c → ∞`
//! (a flat prior) the mean tends to the least-squares Bellman-residual solution, which is
//! LSTD's `(Σ x hᵀ)⁻¹ Σ x φᵀ` whenever the sampled TD equations are consistent (deterministic
//! transitions); under stochastic transitions the two differ, the residual method's known bias
//! (Geist & Pietquin 2010 correct it with coloured noise, which this module does not do).

use rand::Rng;

use super::env::MdpEnv;
use super::mdp::Mdp;

/// The filter's noise model and prior. Defaults: see [`KtdParams::default`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct KtdParams {
    /// Prior variance `c` of each weight, `P₀ = c·I` (finite, > 0).
    pub prior_var: f64,
    /// Observation-noise variance `r` per feature dimension (finite, > 0).
    pub obs_noise: f64,
    /// Process-noise variance `q` added to each weight's variance before a step (finite, ≥ 0).
    pub process_noise: f64,
}

impl Default for KtdParams {
    /// `c = 100` (ψ of a [0, 1] feature is at most 1/(1−γ) = 10 at γ = 0.9, so a prior standard
    /// deviation of 10 is weak), `r = 1` (the variance of a TD target is at most of the order of
    /// `φ_max²/(1−γ)²` times the transition noise; 1 is conservative for unit features), and
    /// `q = 0` (a fixed policy's SFs do not drift).
    fn default() -> Self {
        KtdParams { prior_var: 100.0, obs_noise: 1.0, process_noise: 0.0 }
    }
}

/// A noise parameter out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {value}: {rule}")]
pub struct KtdParamError {
    /// The parameter's name (as the CLI flag).
    pub name: &'static str,
    /// The value given.
    pub value: f64,
    /// The rule it breaks.
    pub rule: &'static str,
}

impl KtdParams {
    /// Checks each parameter's range, naming the first that is out of it.
    pub fn validate(&self) -> Result<(), KtdParamError> {
        let check = |name, value: f64, zero_ok: bool| {
            let ok = value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0));
            let rule = if zero_ok { "must be finite and ≥ 0" } else { "must be finite and > 0" };
            if ok {
                Ok(())
            } else {
                Err(KtdParamError { name, value, rule })
            }
        };
        check("--prior-var", self.prior_var, false)?;
        check("--obs-noise", self.obs_noise, false)?;
        check("--process-noise", self.process_noise, true)
    }
}

/// A sparse vector: `(index, value)` pairs, indices below the filter's D.
pub type Sparse<'a> = &'a [(usize, f64)];

/// The Gaussian posterior `vec(Θ) ~ N(vec(M), P ⊗ I_d)`.
#[derive(Debug, Clone)]
pub struct Ktd {
    dim: usize,
    features: usize,
    /// `M`, D × d row-major.
    mean: Vec<f64>,
    /// `P`, D × D row-major, symmetric.
    cov: Vec<f64>,
    params: KtdParams,
    /// Scratch `P h`.
    ph: Vec<f64>,
}

impl Ktd {
    /// The prior `M = 0`, `P = c·I` over D inputs and d features.
    pub fn new(dim: usize, features: usize, params: KtdParams) -> Result<Ktd, KtdParamError> {
        params.validate()?;
        let mut cov = vec![0.0; dim * dim];
        for i in 0..dim {
            cov[i * dim + i] = params.prior_var;
        }
        Ok(Ktd { dim, features, mean: vec![0.0; dim * features], cov, params, ph: vec![0.0; dim] })
    }

    /// D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The parameters.
    pub fn params(&self) -> KtdParams {
        self.params
    }

    /// The posterior mean `M`, D × d row-major.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The posterior covariance `P` shared by the d columns, D × D row-major.
    pub fn cov(&self) -> &[f64] {
        &self.cov
    }

    /// One Kalman step on the observation `target = Θᵀ h + n` (the cumulant `φ`).
    pub fn update(&mut self, h: Sparse<'_>, target: &[f64]) {
        let (n, d) = (self.dim, self.features);
        if self.params.process_noise > 0.0 {
            for i in 0..n {
                self.cov[i * n + i] += self.params.process_noise;
            }
        }
        // P h from the columns h touches (P is symmetric, so from its rows): O(D·nnz(h)).
        self.ph.iter_mut().for_each(|x| *x = 0.0);
        for &(j, hj) in h {
            for (p, &c) in self.ph.iter_mut().zip(&self.cov[j * n..(j + 1) * n]) {
                *p += hj * c;
            }
        }
        let innovation_var = h.iter().map(|&(j, hj)| hj * self.ph[j]).sum::<f64>() + self.params.obs_noise;
        // The residual φ − Mᵀh of each feature, before the means move.
        let mut residual = target[..d].to_vec();
        for &(j, hj) in h {
            for (e, m) in residual.iter_mut().zip(&self.mean[j * d..(j + 1) * d]) {
                *e -= hj * m;
            }
        }
        for (i, &p) in self.ph.iter().enumerate() {
            let g = p / innovation_var;
            if g != 0.0 {
                for (m, e) in self.mean[i * d..(i + 1) * d].iter_mut().zip(&residual) {
                    *m += g * e;
                }
            }
        }
        // P ← P − (P h)(P h)ᵀ / s: the O(D²) part. ph_i·ph_l is commutative in floating point,
        // so P stays exactly symmetric.
        for i in 0..n {
            let a = self.ph[i] / innovation_var;
            if a != 0.0 {
                for (c, &p) in self.cov[i * n..(i + 1) * n].iter_mut().zip(&self.ph) {
                    *c -= a * p;
                }
            }
        }
    }

    /// The posterior mean of `ψ = Θᵀ x` into `out` (length d).
    pub fn predict(&self, x: Sparse<'_>, out: &mut [f64]) {
        let d = self.features;
        out.iter_mut().for_each(|o| *o = 0.0);
        for &(j, xj) in x {
            for (o, m) in out.iter_mut().zip(&self.mean[j * d..(j + 1) * d]) {
                *o += xj * m;
            }
        }
    }

    /// `xᵀ P x`: the posterior variance of each component of `Θᵀ x`; that of `ψᵀ w` is
    /// `‖w‖² xᵀ P x`.
    pub fn variance(&self, x: Sparse<'_>) -> f64 {
        let n = self.dim;
        x.iter().map(|&(i, xi)| x.iter().map(|&(j, xj)| xi * xj * self.cov[i * n + j]).sum::<f64>()).sum()
    }
}

/// The tabular KTD-SF of a fixed policy and the samples it saw.
#[derive(Debug, Clone)]
pub struct KtdSf {
    /// The filter over one-hot pair features, D = S·A.
    pub filter: Ktd,
    /// The mean ψ̂, flattened `(s·A + a)·d + k` as [`super::learn::SfTable::psi`].
    pub psi: Vec<f64>,
}

impl KtdSf {
    /// The posterior standard deviation of `ψ̂(s, a)ᵀ w` for every pair, indexed `s·A + a`.
    pub fn q_std(&self, w: &[f64]) -> Vec<f64> {
        let wn = super::mdp::norm(w);
        (0..self.filter.dim()).map(|i| wn * self.filter.variance(&[(i, 1.0)]).max(0.0).sqrt()).collect()
    }
}

/// `h = x(s, a) − γ x(s', a')` for one-hot pair features; without `next` (a terminal `s'`),
/// `h = x(s, a)`. A self-loop `(s', a') = (s, a)` gives the single entry `1 − γ`.
pub fn tabular_h(
    actions: usize,
    gamma: f64,
    s: usize,
    a: usize,
    next: Option<(usize, usize)>,
) -> Vec<(usize, f64)> {
    let i = s * actions + a;
    match next {
        Some((s2, a2)) if s2 * actions + a2 == i => vec![(i, 1.0 - gamma)],
        Some((s2, a2)) => vec![(i, 1.0), (s2 * actions + a2, -gamma)],
        None => vec![(i, 1.0)],
    }
}

/// The transitions KTD-SF learns from: `(s, a, s')` at uniformly sampled pairs, `s' ~ P`, the
/// same generative-model sampling as [`super::learn::sf_td`].
pub fn sample_transitions(mdp: &Mdp, steps: usize, rng: &mut impl Rng) -> Vec<(usize, usize, usize)> {
    (0..steps)
        .map(|_| {
            let (s, a) = (rng.random_range(0..mdp.states), rng.random_range(0..mdp.actions));
            (s, a, mdp.sample_next(s, a, rng))
        })
        .collect()
}

/// KTD-SF for a fixed policy π on the given transitions (absorbing successors are terminal).
pub fn ktd_sf_on(
    mdp: &Mdp,
    policy: &[usize],
    transitions: &[(usize, usize, usize)],
    params: KtdParams,
) -> Result<KtdSf, KtdParamError> {
    let env = MdpEnv::new(mdp);
    let mut filter = Ktd::new(mdp.pairs(), mdp.features, params)?;
    for &(s, a, s2) in transitions {
        let next = (!env.is_absorbing(s2)).then(|| (s2, policy[s2]));
        filter.update(&tabular_h(mdp.actions, mdp.gamma, s, a, next), mdp.phi(s, a));
    }
    let mut psi = vec![0.0; mdp.pairs() * mdp.features];
    for (i, out) in psi.chunks_exact_mut(mdp.features).enumerate() {
        filter.predict(&[(i, 1.0)], out);
    }
    Ok(KtdSf { filter, psi })
}

/// KTD-SF for π from `steps` sampled transitions.
pub fn ktd_sf(
    mdp: &Mdp,
    policy: &[usize],
    steps: usize,
    params: KtdParams,
    rng: &mut impl Rng,
) -> Result<KtdSf, KtdParamError> {
    let transitions = sample_transitions(mdp, steps, rng);
    ktd_sf_on(mdp, policy, &transitions, params)
}

/// The two-sided standard normal quantile `z` with `P(|Z| ≤ z) = 1 − δ`, by bisection on
/// `erfc` (no statistics crate; accurate to 1e-12 over δ ∈ [1e-12, 1)).
pub fn normal_two_sided(delta: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        // P(|Z| > z) = erfc(z/√2).
        if erfc(mid / std::f64::consts::SQRT_2) > delta {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The complementary error function, from its continued fraction for large x and the Taylor
/// series of erf for small x (both to about 1e-15 relative).
pub fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        // erf(x) = 2/√π Σ (−1)ⁿ x^{2n+1} / (n! (2n+1)).
        let (mut term, mut sum, x2) = (x, x, x * x);
        for n in 1..200 {
            term *= -x2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        1.0 - 2.0 / std::f64::consts::PI.sqrt() * sum
    } else {
        // Lentz's continued fraction: erfc(x) = e^{−x²}/√π · 1/(x + 1/2/(x + 1/(x + 3/2/(x + …)))).
        let mut f = x;
        for k in (1..120).rev() {
            f = x + (k as f64 / 2.0) / f;
        }
        (-x * x).exp() / std::f64::consts::PI.sqrt() / f
    }
}
