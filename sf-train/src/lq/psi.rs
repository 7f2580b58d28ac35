//! Exact successor features of a linear policy `a = −K s` on `s' = A s + B a + ε`,
//! `ε ~ N(0, Σ)`, by the Stein (discrete Lyapunov) equation.
//!
//! With `F = A − BK`, `L = [I; −K]` (so x = L s after the first step) and `G = [A B]`
//! (so `E s' = G x`), a reward form `r(x) = c + lᵀx + xᵀMx` has the value
//! `V(s) = sᵀPs + vᵀs + c_V` under the policy, where
//!
//! - `P = LᵀML + γ FᵀPF` (the Stein equation),
//! - `v = (I − γFᵀ)⁻¹ Lᵀl`,
//! - `c_V = (c + γ tr(PΣ)) / (1 − γ)`,
//!
//! and `Q(x) = r(x) + γ E V(Gx + ε) = r(x) + γ (xᵀGᵀPGx + vᵀGx + tr(PΣ) + c_V)`. ψ_k is this Q
//! for the reward `φ_k` (w = e_k); it exists iff `γ·ρ(F)² < 1` (the second moments' discounted
//! sum converges). The derivation is in docs/LQ.md.

use nalgebra::{DMatrix, DVector};

use super::quad::{feature_count, QuadForm};

/// `s' = A s + B a + ε`, `ε ~ N(0, Σ)`, discount γ.
#[derive(Debug, Clone)]
pub struct System {
    /// A, n × n.
    pub a: DMatrix<f64>,
    /// B, n × m.
    pub b: DMatrix<f64>,
    /// Σ, n × n, symmetric positive semi-definite (zero: deterministic).
    pub noise_cov: DMatrix<f64>,
    /// γ in (0, 1).
    pub gamma: f64,
}

/// The closed loop diverges: ψ has no finite value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the closed loop A − BK has γ·ρ(A − BK)² = {value:.6} ≥ 1 (ρ = {rho:.6}), so ψ diverges")]
pub struct Diverges {
    /// ρ(A − BK).
    pub rho: f64,
    /// γ·ρ².
    pub value: f64,
}

/// The largest |λ| of a square matrix; `None` if the Schur iteration does not converge.
pub fn spectral_radius(f: &DMatrix<f64>) -> Option<f64> {
    let schur = nalgebra::linalg::Schur::try_new(f.clone(), f64::EPSILON, 100_000)?;
    Some(schur.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Solves the Stein equation `P = M + γ FᵀPF` directly: `(I − γ Fᵀ⊗Fᵀ) vec P = vec M`, one
/// LU of an n² × n² matrix. `None` when that matrix is singular (some `γλ_iλ_j = 1`).
pub fn stein(f: &DMatrix<f64>, gamma: f64, m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = f.nrows();
    let ft = f.transpose();
    // vec is column-major: vec(Fᵀ P F) = (Fᵀ ⊗ Fᵀ) vec(P).
    let op = DMatrix::identity(n * n, n * n) - ft.kronecker(&ft) * gamma;
    let rhs = DVector::from_column_slice(m.as_slice());
    let x = op.lu().solve(&rhs)?;
    let p = DMatrix::from_column_slice(n, n, x.as_slice());
    Some((&p + p.transpose()) * 0.5)
}

impl System {
    /// n, the state dimension.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    /// m, the action dimension.
    pub fn m(&self) -> usize {
        self.b.ncols()
    }

    /// `F = A − BK`.
    pub fn closed_loop(&self, k: &DMatrix<f64>) -> DMatrix<f64> {
        &self.a - &self.b * k
    }

    /// `G = [A B]`, so that `E[s' | x] = G x`.
    pub fn g(&self) -> DMatrix<f64> {
        let (n, m) = (self.n(), self.m());
        let mut g = DMatrix::zeros(n, n + m);
        g.view_mut((0, 0), (n, n)).copy_from(&self.a);
        g.view_mut((0, n), (n, m)).copy_from(&self.b);
        g
    }

    /// ρ(A − BK) when `γ·ρ² < 1`, so that ψ of `a = −Ks` is finite.
    pub fn check_policy(&self, k: &DMatrix<f64>) -> Result<f64, Diverges> {
        let rho = spectral_radius(&self.closed_loop(k)).unwrap_or(f64::INFINITY);
        let value = self.gamma * rho * rho;
        if value.is_finite() && value < 1.0 {
            Ok(rho)
        } else {
            Err(Diverges { rho, value })
        }
    }

    /// `Q^π(x)` of the reward form `r` under `a = −Ks` (see the module doc).
    pub fn q_of_reward(&self, k: &DMatrix<f64>, r: &QuadForm) -> Result<QuadForm, Diverges> {
        self.check_policy(k)?;
        let (n, m) = (self.n(), self.m());
        let gamma = self.gamma;
        let f = self.closed_loop(k);
        let mut l = DMatrix::zeros(n + m, n);
        l.view_mut((0, 0), (n, n)).fill_with_identity();
        l.view_mut((n, 0), (m, n)).copy_from(&(-k));
        let diverges = || Diverges { rho: f64::NAN, value: f64::NAN };
        let p = stein(&f, gamma, &(l.transpose() * &r.m * &l)).ok_or_else(diverges)?;
        let v = (DMatrix::identity(n, n) - f.transpose() * gamma)
            .lu()
            .solve(&(l.transpose() * &r.l))
            .ok_or_else(diverges)?;
        let tr = (&p * &self.noise_cov).trace();
        let c_v = (r.c + gamma * tr) / (1.0 - gamma);
        let g = self.g();
        let qm = &r.m + g.transpose() * &p * &g * gamma;
        Ok(QuadForm {
            c: r.c + gamma * (tr + c_v),
            l: &r.l + g.transpose() * v * gamma,
            m: (&qm + qm.transpose()) * 0.5,
        })
    }

    /// ψ^π of `a = −Ks`: one exact quadratic form per feature.
    pub fn psi(&self, k: &DMatrix<f64>) -> Result<Psi, Diverges> {
        let p = self.n() + self.m();
        let d = feature_count(p);
        let forms = (0..d)
            .map(|i| {
                let mut e = vec![0.0; d];
                e[i] = 1.0;
                self.q_of_reward(k, &QuadForm::from_w(&e, p))
            })
            .collect::<Result<_, _>>()?;
        Ok(Psi { forms })
    }
}

/// `ψ^π(x)`, one quadratic form per feature: `ψ_k(x) = E Σ_t γ^t φ_k(x_t)` from `x_0 = x`.
#[derive(Debug, Clone)]
pub struct Psi {
    /// `ψ_k` as a form over x, k = 0 … d − 1.
    pub forms: Vec<QuadForm>,
}

impl Psi {
    /// `ψ(x)`, d values.
    pub fn at(&self, x: &[f64]) -> Vec<f64> {
        self.forms.iter().map(|f| f.eval(x)).collect()
    }

    /// `Q_w(x) = ψ(x)ᵀw` as one form over x.
    pub fn q(&self, w: &[f64]) -> QuadForm {
        let p = self.forms.first().map_or(0, |f| f.l.len());
        let mut q = QuadForm::zero(p);
        for (f, &wk) in self.forms.iter().zip(w) {
            q.add_scaled(wk, f);
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn system(noise: f64) -> System {
        System {
            a: DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 0.9]),
            b: DMatrix::from_row_slice(2, 2, &[0.0, 0.1, 0.1, 0.0]),
            noise_cov: DMatrix::identity(2, 2) * noise,
            gamma: 0.9,
        }
    }

    #[test]
    fn stein_solves_its_equation() {
        let f = DMatrix::from_row_slice(3, 3, &[0.5, 0.2, -0.1, 0.0, 0.7, 0.3, 0.1, -0.2, 0.4]);
        let m = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.1, 0.5, 1.0, -0.3, 0.1, -0.3, 3.0]);
        let p = stein(&f, 0.95, &m).unwrap();
        let resid = &m + f.transpose() * &p * &f * 0.95 - &p;
        assert!(resid.amax() < 1e-12, "residual {resid}");
    }

    #[test]
    fn psi_is_linear_in_w() {
        let sys = system(0.01);
        let k = DMatrix::from_row_slice(2, 2, &[0.8, 1.5, 1.2, 0.3]);
        let psi = sys.psi(&k).unwrap();
        let w: Vec<f64> = (0..15).map(|i| (i as f64).sin()).collect();
        let a = psi.q(&w);
        let b = sys.q_of_reward(&k, &QuadForm::from_w(&w, 4)).unwrap();
        assert!((a.c - b.c).abs() < 1e-10 && (&a.l - &b.l).amax() < 1e-10 && (&a.m - &b.m).amax() < 1e-10);
    }

    #[test]
    fn a_diverging_closed_loop_is_refused() {
        let sys = system(0.0);
        // K = 0: ρ(A) = 1, and γ·1² < 1, so ψ is finite although the states do not decay.
        assert!((sys.check_policy(&DMatrix::zeros(2, 2)).unwrap() - 1.0).abs() < 1e-12);
        // F = [[1, 0.1], [0, 1.1]]: γ·1.21 ≥ 1.
        let k = DMatrix::from_row_slice(2, 2, &[0.0, -2.0, 0.0, 0.0]);
        let e = sys.check_policy(&k).unwrap_err();
        assert!((e.rho - 1.1).abs() < 1e-12, "{e}");
        assert!(e.to_string().contains("≥ 1"));
    }
}
