//! Recursive LSTD (Bradtke & Barto 1996) for successor features: the same rank-one recursion
//! as KTD ([`super::ktd`]) with the instrument `x(s, a)` in place of `h` on one side, which
//! makes its mean exactly LSTD's on any samples, stochastic transitions included:
//!
//! ```text
//! M = (Σ x hᵀ + (r/c)·I)⁻¹ Σ x φᵀ,   P = (Σ x hᵀ / r + I/c)⁻¹   (P₀ = c·I).
//! ```
//!
//! It is the unbiased counterpart of KTD's residual solution, but `P` is not symmetric and is
//! no posterior covariance, so it gives no ε; it is here to show, on the same samples, where
//! KTD's bias comes from.

use super::ktd::{KtdParamError, KtdParams, Sparse};

/// The recursion's state: `M` (D × d) and `P` (D × D, row-major, not symmetric).
#[derive(Debug, Clone)]
pub struct Rlstd {
    dim: usize,
    features: usize,
    mean: Vec<f64>,
    p: Vec<f64>,
    obs_noise: f64,
    px: Vec<f64>,
    hp: Vec<f64>,
}

impl Rlstd {
    /// `M = 0`, `P = c·I`, with KTD's `c` and `r` (its process noise must be 0).
    pub fn new(dim: usize, features: usize, params: KtdParams) -> Result<Rlstd, KtdParamError> {
        params.validate()?;
        if params.process_noise != 0.0 {
            return Err(KtdParamError {
                name: "--process-noise",
                value: params.process_noise,
                rule: "must be 0 for recursive LSTD",
            });
        }
        let mut p = vec![0.0; dim * dim];
        for i in 0..dim {
            p[i * dim + i] = params.prior_var;
        }
        Ok(Rlstd {
            dim,
            features,
            mean: vec![0.0; dim * features],
            p,
            obs_noise: params.obs_noise,
            px: vec![0.0; dim],
            hp: vec![0.0; dim],
        })
    }

    /// `M`, D × d row-major.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// One step on the sample `(x, h, φ)` (Sherman–Morrison on `Σ x hᵀ`).
    pub fn update(&mut self, x: Sparse<'_>, h: Sparse<'_>, target: &[f64]) {
        let (n, d) = (self.dim, self.features);
        // P x (columns of P) and hᵀ P (rows of P).
        self.px.iter_mut().for_each(|v| *v = 0.0);
        self.hp.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            self.px[i] = x.iter().map(|&(j, xj)| xj * self.p[i * n + j]).sum();
        }
        for &(j, hj) in h {
            for (v, &pj) in self.hp.iter_mut().zip(&self.p[j * n..(j + 1) * n]) {
                *v += hj * pj;
            }
        }
        let s = self.obs_noise + x.iter().map(|&(j, xj)| xj * self.hp[j]).sum::<f64>();
        let mut residual = target[..d].to_vec();
        for &(j, hj) in h {
            for (e, m) in residual.iter_mut().zip(&self.mean[j * d..(j + 1) * d]) {
                *e -= hj * m;
            }
        }
        for i in 0..n {
            let g = self.px[i] / s;
            if g != 0.0 {
                for (m, e) in self.mean[i * d..(i + 1) * d].iter_mut().zip(&residual) {
                    *m += g * e;
                }
                for (pv, &hv) in self.p[i * n..(i + 1) * n].iter_mut().zip(&self.hp) {
                    *pv -= g * hv;
                }
            }
        }
    }
}
