//! The features φ(s, a) and quadratic forms over x = [s; a].
//!
//! φ(x) lists every monomial of degree ≤ 2 of x ∈ R^p, p = n + m, in this order:
//! `1`, then `x_1 … x_p`, then `x_i x_j` for `i ≤ j` row by row
//! (`x_1x_1, x_1x_2, …, x_1x_p, x_2x_2, …, x_px_p`): d = 1 + p + p(p+1)/2 features, 15 for
//! n = m = 2. A task `w ∈ R^d` is then any quadratic reward `r(x) = φ(x)ᵀw`, held here as a
//! [`QuadForm`] `c + lᵀx + xᵀMx`.

use nalgebra::{DMatrix, DVector};

/// d = 1 + p + p(p+1)/2, the number of features of x ∈ R^p.
pub fn feature_count(p: usize) -> usize {
    1 + p + p * (p + 1) / 2
}

/// φ(x) in the order of the module doc.
pub fn phi(x: &[f64]) -> Vec<f64> {
    let p = x.len();
    let mut out = Vec::with_capacity(feature_count(p));
    out.push(1.0);
    out.extend_from_slice(x);
    for i in 0..p {
        for j in i..p {
            out.push(x[i] * x[j]);
        }
    }
    out
}

/// ‖φ(x)‖₂ without building φ.
pub fn phi_norm(x: &[f64]) -> f64 {
    let mut sq = 1.0;
    for (i, xi) in x.iter().enumerate() {
        sq += xi * xi;
        for xj in &x[i..] {
            sq += (xi * xj) * (xi * xj);
        }
    }
    sq.sqrt()
}

/// The name of each feature, for n states and m actions: `1`, `s1`, …, `a1`, …, `s1*s2`, ….
pub fn feature_names(n: usize, m: usize) -> Vec<String> {
    let var = |i: usize| if i < n { format!("s{}", i + 1) } else { format!("a{}", i - n + 1) };
    let p = n + m;
    let mut out = vec!["1".to_string()];
    out.extend((0..p).map(var));
    for i in 0..p {
        for j in i..p {
            out.push(format!("{}*{}", var(i), var(j)));
        }
    }
    out
}

/// `q(x) = c + lᵀx + xᵀMx` with M symmetric.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadForm {
    /// The constant.
    pub c: f64,
    /// The linear coefficients, p.
    pub l: DVector<f64>,
    /// The symmetric quadratic coefficients, p × p.
    pub m: DMatrix<f64>,
}

impl QuadForm {
    /// The zero form over R^p.
    pub fn zero(p: usize) -> QuadForm {
        QuadForm { c: 0.0, l: DVector::zeros(p), m: DMatrix::zeros(p, p) }
    }

    /// `φ(x)ᵀw` as a form over R^p; `w.len()` must be `feature_count(p)`.
    pub fn from_w(w: &[f64], p: usize) -> QuadForm {
        debug_assert_eq!(w.len(), feature_count(p));
        let mut q = QuadForm::zero(p);
        q.c = w[0];
        for i in 0..p {
            q.l[i] = w[1 + i];
        }
        let mut k = 1 + p;
        for i in 0..p {
            for j in i..p {
                if i == j {
                    q.m[(i, i)] = w[k];
                } else {
                    q.m[(i, j)] = w[k] / 2.0;
                    q.m[(j, i)] = w[k] / 2.0;
                }
                k += 1;
            }
        }
        q
    }

    /// The w with `φ(x)ᵀw = q(x)`: the inverse of [`QuadForm::from_w`].
    pub fn to_w(&self) -> Vec<f64> {
        let p = self.l.len();
        let mut w = Vec::with_capacity(feature_count(p));
        w.push(self.c);
        w.extend(self.l.iter());
        for i in 0..p {
            for j in i..p {
                w.push(if i == j { self.m[(i, i)] } else { self.m[(i, j)] + self.m[(j, i)] });
            }
        }
        w
    }

    /// The LQR reward `−(sᵀQs + 2 sᵀN a + aᵀRa) = −xᵀ[[Q, N], [Nᵀ, R]]x`.
    pub fn lqr_reward(q: &DMatrix<f64>, r: &DMatrix<f64>, n_cross: &DMatrix<f64>) -> QuadForm {
        let (n, m) = (q.nrows(), r.nrows());
        let mut z = DMatrix::zeros(n + m, n + m);
        z.view_mut((0, 0), (n, n)).copy_from(q);
        z.view_mut((n, n), (m, m)).copy_from(r);
        z.view_mut((0, n), (n, m)).copy_from(n_cross);
        z.view_mut((n, 0), (m, n)).copy_from(&n_cross.transpose());
        QuadForm { c: 0.0, l: DVector::zeros(n + m), m: -z }
    }

    /// `q(x)`.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let p = x.len();
        let mut v = self.c;
        for i in 0..p {
            v += self.l[i] * x[i];
            let row: f64 = x.iter().enumerate().map(|(j, xj)| self.m[(i, j)] * xj).sum();
            v += x[i] * row;
        }
        v
    }

    /// `self + k·other`.
    pub fn add_scaled(&mut self, k: f64, other: &QuadForm) {
        self.c += k * other.c;
        self.l += &other.l * k;
        self.m += &other.m * k;
    }

    /// The form restricted to the action at fixed states: x = [s; a] with s ∈ R^n.
    pub fn in_action(&self, n: usize) -> ActionFamily {
        let p = self.l.len();
        let m = p - n;
        let at = |i: usize, j: usize| self.m[(i, j)];
        ActionFamily {
            n,
            m,
            c: self.c,
            l_s: (0..n).map(|i| self.l[i]).collect(),
            m_ss: (0..n * n).map(|k| at(k / n, k % n)).collect(),
            l_a: (0..m).map(|i| self.l[n + i]).collect(),
            m_as: (0..m * n).map(|k| at(n + k / n, k % n)).collect(),
            h: (0..m * m).map(|k| at(n + k / m, n + k % m)).collect(),
        }
    }
}

/// A form over x = [s; a] seen as a quadratic in the action at any fixed state s:
/// `q(a) = const(s) + g(s)ᵀa + aᵀ H a` with `g(s) = l_a + 2 M_as s` and `H = M_aa` (the
/// Hessian in a is 2H). Row-major plain arrays, so the GPI step in a rollout allocates nothing.
#[derive(Debug, Clone)]
pub struct ActionFamily {
    /// State dimension n.
    pub n: usize,
    /// Action dimension m.
    pub m: usize,
    c: f64,
    l_s: Vec<f64>,
    m_ss: Vec<f64>,
    l_a: Vec<f64>,
    m_as: Vec<f64>,
    /// `M_aa`, m × m row-major.
    pub h: Vec<f64>,
}

impl ActionFamily {
    /// `const(s) = c + l_sᵀs + sᵀM_ss s`.
    pub fn constant(&self, s: &[f64]) -> f64 {
        let n = self.n;
        let mut v = self.c;
        for i in 0..n {
            v += self.l_s[i] * s[i];
            for j in 0..n {
                v += s[i] * self.m_ss[i * n + j] * s[j];
            }
        }
        v
    }

    /// `g(s) = l_a + 2 M_as s`.
    pub fn linear(&self, s: &[f64], out: &mut [f64]) {
        let n = self.n;
        for (i, o) in out.iter_mut().enumerate().take(self.m) {
            let row = &self.m_as[i * n..(i + 1) * n];
            *o = self.l_a[i] + 2.0 * row.iter().zip(s).map(|(a, b)| a * b).sum::<f64>();
        }
    }

    /// For m = 2, the coefficients of [`crate::lq::greedy::box_max_quadratic_2d`] at s:
    /// `q(a) = c0 + c1 a1 + c2 a2 + c3 a1² + c4 a1 a2 + c5 a2²`.
    pub fn coeffs_2d(&self, s: &[f64]) -> [f64; 6] {
        debug_assert_eq!(self.m, 2);
        let mut g = [0.0; 2];
        self.linear(s, &mut g);
        [self.constant(s), g[0], g[1], self.h[0], self.h[1] + self.h[2], self.h[3]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn w_and_forms_are_inverse_and_agree_with_phi() {
        let p = 4;
        let w: Vec<f64> = (0..feature_count(p)).map(|k| (k as f64 * 0.37).sin()).collect();
        let q = QuadForm::from_w(&w, p);
        assert_eq!(q.to_w().len(), w.len());
        for (a, b) in q.to_w().iter().zip(&w) {
            assert!((a - b).abs() < 1e-15);
        }
        let x = [0.3, -1.2, 0.7, 2.0];
        let direct: f64 = phi(&x).iter().zip(&w).map(|(f, w)| f * w).sum();
        assert!((q.eval(&x) - direct).abs() < 1e-12);
        let norm = phi(&x).iter().map(|f| f * f).sum::<f64>().sqrt();
        assert!((phi_norm(&x) - norm).abs() < 1e-12);
        assert_eq!(feature_names(2, 2).len(), 15);
        assert_eq!(feature_names(2, 2)[6], "s1*s2");
        assert_eq!(feature_names(2, 2)[14], "a2*a2");
    }

    #[test]
    fn the_action_family_is_the_form_at_fixed_s() {
        let p = 4;
        let w: Vec<f64> = (0..feature_count(p)).map(|k| (k as f64 * 1.1).cos()).collect();
        let q = QuadForm::from_w(&w, p);
        let fam = q.in_action(2);
        let s = [0.4, -0.9];
        let c = fam.coeffs_2d(&s);
        for a in [[0.0, 0.0], [0.5, -0.3], [-1.0, 1.0]] {
            let want = q.eval(&[s[0], s[1], a[0], a[1]]);
            let got = c[0]
                + c[1] * a[0]
                + c[2] * a[1]
                + c[3] * a[0] * a[0]
                + c[4] * a[0] * a[1]
                + c[5] * a[1] * a[1];
            assert!((want - got).abs() < 1e-12, "{want} vs {got}");
        }
    }
}
