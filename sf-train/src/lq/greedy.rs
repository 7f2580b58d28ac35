//! The GPI step on a continuous action: `a = argmax_a max_j Q_j(s, a)`, where each
//! `Q_j(s, ·) = ψ_j(s, ·)ᵀw` is a quadratic in a at fixed s (an [`ActionFamily`]).
//!
//! `max_a max_j Q_j = max_j max_a Q_j`, so the step is one inner maximization per source and a
//! comparison; ties go to the lowest source index and, inside
//! [`box_max_quadratic_2d`], to the earliest candidate.

use nalgebra::{DMatrix, DVector};

use super::quad::ActionFamily;

/// `q(a) = c0 + c1 a1 + c2 a2 + c3 a1² + c4 a1 a2 + c5 a2²`.
pub fn quadratic_2d(c: &[f64; 6], a: [f64; 2]) -> f64 {
    c[0] + c[1] * a[0] + c[2] * a[1] + c[3] * a[0] * a[0] + c[4] * a[0] * a[1] + c[5] * a[1] * a[1]
}

/// The maximum of `q(a) = c0 + c1 a1 + c2 a2 + c3 a1² + c4 a1 a2 + c5 a2²` over the box
/// `[−1, 1]²`, exactly, and where it is attained.
///
/// A maximum of a quadratic over a box is a stationary point of q restricted to the interior,
/// to an edge, or to a corner, so at most 9 candidates hold it, tried in this order:
/// 1. the interior critical point `a = −H⁻¹(c1, c2)`, `H = [[2c3, c4], [c4, 2c5]]`, when H is
///    negative definite (`c3 < 0`, `4c3c5 − c4² > 0`) and the point lies in the box (a
///    stationary point of an indefinite or semi-definite q is never a strict maximum, and a
///    line of maxima reaches the boundary, where the other candidates find its value);
/// 2. on each edge `a1 = −1, a1 = +1` (then `a2 = −1, a2 = +1`), the vertex of the 1-D
///    quadratic along it when that opens downwards (`c5 < 0`, resp. `c3 < 0`) and the vertex
///    lies strictly inside the edge;
/// 3. the corners `(−1, −1), (1, −1), (−1, 1), (1, 1)`.
///
/// The first candidate with the largest value wins. This is the enumeration the device runs in
/// integers; coefficients must be finite.
pub fn box_max_quadratic_2d(c: [f64; 6]) -> ([f64; 2], f64) {
    let mut best = ([-1.0, -1.0], f64::NEG_INFINITY);
    let mut offer = |a: [f64; 2]| {
        let v = quadratic_2d(&c, a);
        if v > best.1 {
            best = (a, v);
        }
    };
    let det = 4.0 * c[3] * c[5] - c[4] * c[4];
    if c[3] < 0.0 && det > 0.0 {
        let a1 = (c[4] * c[2] - 2.0 * c[5] * c[1]) / det;
        let a2 = (c[4] * c[1] - 2.0 * c[3] * c[2]) / det;
        if a1.abs() <= 1.0 && a2.abs() <= 1.0 {
            offer([a1, a2]);
        }
    }
    for e in [-1.0, 1.0] {
        // a1 = e: (c2 + c4 e) a2 + c5 a2² + const.
        if c[5] < 0.0 {
            let v = -(c[2] + c[4] * e) / (2.0 * c[5]);
            if v.abs() < 1.0 {
                offer([e, v]);
            }
        }
    }
    for e in [-1.0, 1.0] {
        // a2 = e: (c1 + c4 e) a1 + c3 a1² + const.
        if c[3] < 0.0 {
            let v = -(c[1] + c[4] * e) / (2.0 * c[3]);
            if v.abs() < 1.0 {
                offer([v, e]);
            }
        }
    }
    for a in [[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]] {
        offer(a);
    }
    best
}

/// `max_a q(a)` has no finite maximizer: the Hessian in a is not negative definite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("Q is not strictly concave in a (the Hessian in a is not negative definite), so max_a Q is unbounded or has no unique maximizer")]
pub struct NotConcave;

/// The unboxed maximum of `q(a) = const + gᵀa + aᵀHa` (Hessian 2H): `a* = −(2H)⁻¹ g`, value
/// `const + gᵀa*/2`, when H is negative definite.
pub fn argmax_unboxed(constant: f64, g: &[f64], h: &[f64]) -> Result<(Vec<f64>, f64), NotConcave> {
    let m = g.len();
    let neg_hess = DMatrix::from_row_slice(m, m, h) * -2.0;
    let chol = neg_hess.cholesky().ok_or(NotConcave)?;
    // (−2H) a = g.
    let a = chol.solve(&DVector::from_column_slice(g));
    let value = constant + 0.5 * a.dot(&DVector::from_column_slice(g));
    Ok((a.as_slice().to_vec(), value))
}

/// A GPI action and which source's Q attains it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GpiAction {
    /// The action.
    pub a: Vec<f64>,
    /// `max_j Q_j(s, a)` there.
    pub value: f64,
    /// The source j whose Q_j attains it.
    pub source: usize,
}

/// GPI on the box `[−1, 1]²` (m = 2): the best of each source's [`box_max_quadratic_2d`].
pub fn gpi_boxed(families: &[ActionFamily], s: &[f64]) -> GpiAction {
    let mut best = GpiAction { a: vec![0.0, 0.0], value: f64::NEG_INFINITY, source: 0 };
    for (j, f) in families.iter().enumerate() {
        let (a, v) = box_max_quadratic_2d(f.coeffs_2d(s));
        if v > best.value {
            best = GpiAction { a: a.to_vec(), value: v, source: j };
        }
    }
    best
}

/// GPI without a box: the best of each source's closed-form maximizer; refused (naming the
/// first such source) if some `Q_j(s, ·)` is not strictly concave.
pub fn gpi_unboxed(families: &[ActionFamily], s: &[f64]) -> Result<GpiAction, (usize, NotConcave)> {
    let mut best = GpiAction { a: Vec::new(), value: f64::NEG_INFINITY, source: 0 };
    let mut g = vec![0.0; families.first().map_or(0, |f| f.m)];
    for (j, f) in families.iter().enumerate() {
        f.linear(s, &mut g);
        let (a, v) = argmax_unboxed(f.constant(s), &g, &f.h).map_err(|e| (j, e))?;
        if v > best.value {
            best = GpiAction { a, value: v, source: j };
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_candidates_cover_interior_edge_and_corner_maxima() {
        // Interior: −(a1 − 0.3)² − (a2 + 0.2)².
        let (a, v) = box_max_quadratic_2d([-0.13, 0.6, -0.4, -1.0, 0.0, -1.0]);
        assert!((a[0] - 0.3).abs() < 1e-15 && (a[1] + 0.2).abs() < 1e-15 && v.abs() < 1e-15);
        // Edge: −(a1 − 2)² − a2², maximum at (1, 0).
        let (a, v) = box_max_quadratic_2d([-4.0, 4.0, 0.0, -1.0, 0.0, -1.0]);
        assert_eq!(a, [1.0, 0.0]);
        assert!((v + 1.0).abs() < 1e-15);
        // Convex: a1² + a2² + 0.1 a1, maximum at a corner with a1 = 1.
        let (a, _) = box_max_quadratic_2d([0.0, 0.1, 0.0, 1.0, 0.0, 1.0]);
        assert_eq!(a, [1.0, -1.0]);
        // Saddle a1² − a2²: maximum at a1 = ±1, a2 = 0 on an edge.
        let (a, v) = box_max_quadratic_2d([0.0, 0.0, 0.0, 1.0, 0.0, -1.0]);
        assert_eq!(a, [-1.0, 0.0]);
        assert_eq!(v, 1.0);
    }

    #[test]
    fn a_convex_quadratic_is_refused_without_a_box() {
        assert_eq!(argmax_unboxed(0.0, &[1.0, 0.0], &[1.0, 0.0, 0.0, -1.0]), Err(NotConcave));
        let (a, v) = argmax_unboxed(1.0, &[2.0, 0.0], &[-1.0, 0.0, 0.0, -1.0]).unwrap();
        assert!((a[0] - 1.0).abs() < 1e-15 && a[1].abs() < 1e-15 && (v - 2.0).abs() < 1e-15);
    }
}
