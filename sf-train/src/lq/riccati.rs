//! The optimal policy of an LQR-cost task, `r = −(sᵀQs + 2sᵀN a + aᵀRa)`, by the discounted
//! Riccati equation, so that `Q*` is exact and the source policies are optimal for their tasks.
//!
//! `V*(s) = −sᵀPs − c` with
//! `P = Q + γAᵀPA − (γAᵀPB + N)(R + γBᵀPB)⁻¹(γBᵀPA + Nᵀ)`, `c = γ tr(PΣ)/(1 − γ)`, and the
//! optimal action is `a = −K s`, `K = (R + γBᵀPB)⁻¹(γBᵀPA + Nᵀ)`. The noise changes only `c`
//! (certainty equivalence). `P` comes from value iteration from 0, polished by Hewer's policy
//! iteration (each step one Stein solve) to machine precision.

use nalgebra::DMatrix;

use super::psi::{stein, System};
use super::quad::QuadForm;

/// An LQR cost: `sᵀQs + 2sᵀN a + aᵀRa`, with `[[Q, N], [Nᵀ, R]] ⪰ 0` and `R ≻ 0`.
#[derive(Debug, Clone)]
pub struct LqrCost {
    /// Q, n × n.
    pub q: DMatrix<f64>,
    /// R, m × m.
    pub r: DMatrix<f64>,
    /// N, n × m (zero when absent).
    pub n: DMatrix<f64>,
}

impl LqrCost {
    /// The reward `−cost` as a form over x = [s; a].
    pub fn reward(&self) -> QuadForm {
        QuadForm::lqr_reward(&self.q, &self.r, &self.n)
    }
}

/// The solution of the discounted Riccati equation.
#[derive(Debug, Clone)]
pub struct Lqr {
    /// The cost-to-go matrix P (`V*(s) = −sᵀPs − c`).
    pub p: DMatrix<f64>,
    /// The optimal gain, `a = −K s`.
    pub k: DMatrix<f64>,
    /// `Q*(x)` as a form over x = [s; a].
    pub q_star: QuadForm,
    /// Value-iteration sweeps before the policy-iteration polish.
    pub sweeps: usize,
}

/// The Riccati iteration did not settle: `(√γ A, B)` is not stabilizable for this cost, or the
/// cost is degenerate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the discounted Riccati equation has no stabilizing solution ({0})")]
pub struct NoSolution(pub String);

const MAX_SWEEPS: usize = 200_000;

fn gain(sys: &System, cost: &LqrCost, p: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let g = sys.gamma;
    let bt_p = sys.b.transpose() * p;
    let lhs = &cost.r + &bt_p * &sys.b * g;
    let rhs = &bt_p * &sys.a * g + cost.n.transpose();
    lhs.cholesky().map(|c| c.solve(&rhs))
}

/// The cost-to-go of `a = −Ks`: `P = LᵀZL + γFᵀPF` with `L = [I; −K]`.
fn evaluate(sys: &System, cost: &LqrCost, k: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    sys.check_policy(k).ok()?;
    let (n, m) = (sys.n(), sys.m());
    let mut l = DMatrix::zeros(n + m, n);
    l.view_mut((0, 0), (n, n)).fill_with_identity();
    l.view_mut((n, 0), (m, n)).copy_from(&(-k));
    let z = -cost.reward().m;
    stein(&sys.closed_loop(k), sys.gamma, &(l.transpose() * z * &l))
}

/// Solves the discounted Riccati equation for `cost` on `sys`.
pub fn lqr(sys: &System, cost: &LqrCost) -> Result<Lqr, NoSolution> {
    let n = sys.n();
    let g = sys.gamma;
    let mut p = DMatrix::zeros(n, n);
    let mut sweeps = 0;
    loop {
        let k = gain(sys, cost, &p).ok_or_else(|| NoSolution("R + γBᵀPB is not positive definite".into()))?;
        let next = &cost.q + sys.a.transpose() * &p * &sys.a * g
            - (sys.a.transpose() * &p * &sys.b * g + &cost.n) * &k;
        let next = (&next + next.transpose()) * 0.5;
        let change = (&next - &p).amax();
        p = next;
        sweeps += 1;
        if !p.amax().is_finite() || sweeps >= MAX_SWEEPS {
            return Err(NoSolution(format!("value iteration did not settle in {sweeps} sweeps")));
        }
        if change <= 1e-10 * (1.0 + p.amax()) {
            break;
        }
    }
    // Hewer: evaluate the current gain exactly, improve, until P stops changing.
    let mut k = gain(sys, cost, &p).ok_or_else(|| NoSolution("R + γBᵀPB is not positive definite".into()))?;
    for _ in 0..50 {
        let Some(next) = evaluate(sys, cost, &k) else { break };
        let change = (&next - &p).amax();
        p = next;
        k = gain(sys, cost, &p).ok_or_else(|| NoSolution("R + γBᵀPB is not positive definite".into()))?;
        if change <= 4.0 * f64::EPSILON * (1.0 + p.amax()) {
            break;
        }
    }
    sys.check_policy(&k).map_err(|e| NoSolution(format!("its gain does not stabilize: {e}")))?;
    let tr = (&p * &sys.noise_cov).trace();
    let gm = sys.g();
    let qm = cost.reward().m - gm.transpose() * &p * &gm * g;
    let q_star = QuadForm {
        c: -g * tr / (1.0 - g),
        l: nalgebra::DVector::zeros(n + sys.m()),
        m: (&qm + qm.transpose()) * 0.5,
    };
    Ok(Lqr { p, k, q_star, sweeps })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn system() -> System {
        System {
            a: DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 0.9]),
            b: DMatrix::from_row_slice(2, 2, &[0.0, 0.1, 0.1, 0.0]),
            noise_cov: DMatrix::identity(2, 2) * 1e-3,
            gamma: 0.9,
        }
    }

    fn cost() -> LqrCost {
        LqrCost {
            q: DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.2, 0.5]),
            r: DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, 2.0]),
            n: DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, -0.1]),
        }
    }

    #[test]
    fn q_star_is_the_value_of_its_own_gain_and_no_perturbed_gain_does_better() {
        let (sys, cost) = (system(), cost());
        let sol = lqr(&sys, &cost).unwrap();
        // The Riccati Q* against the Stein evaluation of its gain (two different routes).
        let q_k = sys.q_of_reward(&sol.k, &cost.reward()).unwrap();
        assert!((q_k.c - sol.q_star.c).abs() < 1e-9);
        assert!((&q_k.m - &sol.q_star.m).amax() < 1e-9);
        assert!(q_k.l.amax() < 1e-12);
        // Optimality: every small perturbation of K lowers the value at every test point.
        let xs = [[0.5, -0.3, 0.1, 0.2], [-1.0, 0.4, 0.0, 0.0], [0.2, 0.9, -0.5, 0.7]];
        for i in 0..4 {
            for h in [1e-3, -1e-3] {
                let mut k = sol.k.clone();
                k[(i / 2, i % 2)] += h;
                let q = sys.q_of_reward(&k, &cost.reward()).unwrap();
                for x in &xs {
                    assert!(q.eval(x) < sol.q_star.eval(x) + 1e-12);
                }
            }
        }
    }

    #[test]
    fn the_greedy_action_of_q_star_is_its_gain() {
        let (sys, cost) = (system(), cost());
        let sol = lqr(&sys, &cost).unwrap();
        let fam = sol.q_star.in_action(2);
        let s = [0.7, -0.4];
        let c = fam.coeffs_2d(&s);
        // ∇_a q = 0 at a = −K s.
        let a =
            [-(sol.k[(0, 0)] * s[0] + sol.k[(0, 1)] * s[1]), -(sol.k[(1, 0)] * s[0] + sol.k[(1, 1)] * s[1])];
        let g1 = c[1] + 2.0 * c[3] * a[0] + c[4] * a[1];
        let g2 = c[2] + c[4] * a[0] + 2.0 * c[5] * a[1];
        assert!(g1.abs() < 1e-12 && g2.abs() < 1e-12, "{g1} {g2}");
    }
}
