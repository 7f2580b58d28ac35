//! The greedy step over a continuous action box, in integers, with a certificate.
//!
//! A continuous model's folded heads give, for each policy j, the coefficients of a quadratic
//! in the action `a = (x, y) ∈ [−1, 1]²`:
//!
//! ```text
//! q(a) = c0 + c1·x + c2·y + c3·x² + c4·x·y + c5·y²      (c_k in Q-LSBs)
//! ```
//!
//! The maximum of a quadratic over a box is attained at one of a fixed set of points: the
//! 4 corners, the vertex of each of the 4 edges (a 1-D quadratic) when it lies inside the edge,
//! and the interior critical point when q is strictly concave and the point lies inside. So
//! [`maximize`] evaluates at most 9 candidates, always in the same order: its cost is fixed,
//! with no iteration and no tolerance.
//!
//! # Fixed point
//! Actions are Q12 (`±4096` is `±1`, so the corners are exact). A candidate that is a quotient
//! (an edge vertex or the critical point) is rounded to the nearest Q12 value. Values are
//! compared in *fine units*, `2^-24` Q-LSB, where `q` at a Q12 point is an exact integer:
//!
//! ```text
//! V(x, y) = c0·2^24 + (c1·x + c2·y)·2^12 + c3·x² + c4·x·y + c5·y²        (exact, i64)
//! ```
//!
//! Everything is `i64`, which the Cortex-M0 multiplies in a few instructions: 128-bit
//! arithmetic would cost it about 12 KiB of flash for the library routines. So the *search*
//! (which candidates, where they are) runs on the coefficients rounded to 23 bits,
//! `c'_k = round(c_k / 2^s)` with the smallest such shift s, where every product fits; each
//! candidate found is then *evaluated* exactly, with the full coefficients.
//!
//! # The certificate
//! Rounding moves a candidate by at most ½ Q12 LSB per coordinate, `δ`. At an edge vertex the
//! quadratic is flat to first order, so the value lost is exactly `|α|·δ²` (α the edge's x² or
//! y² coefficient), computed from the division's remainder; at the critical point it is
//! `½·δᵀ(−H)δ ≤ (|c3| + |c4| + |c5|)/4` fine units, or 0 when the division is exact. Corners
//! lose nothing. For the rounded coefficients, the maximum over the box is therefore at most
//! `U' = max over candidates of (V'(rounded) + its loss bound)`. On the box `|B_k(a)| ≤ 1`, so
//! rounding the coefficients moves q by at most `Σ_k |c_k − 2^s·c'_k| ≤ 3·2^s` Q-LSBs, and
//!
//! ```text
//! max_{a ∈ box} q(a) ≤ U = 2^s·U' + 3·2^s·2^24     (the last term only when s > 0)
//! ```
//!
//! The chosen action is the candidate with the largest exact value `V*`, and
//! [`BoxMax::eps_argmax`] is `U − V*` in fine units, so
//! `q(a_chosen) ≥ max_{a ∈ box} q(a) − eps_argmax` holds for the quadratic with these
//! coefficients — computed per decision, not assumed. With coefficients below `2^23` Q-LSBs
//! (s = 0) the search is exact and only the rounding of the point remains.
//!
//! # Range
//! Coefficients must satisfy `|c_k| < 2^34` ([`MAX_COEFFICIENT`]): then the exact value fits an
//! `i64`. That is `2^10` in value at 24 fractional bits, about 50 times the largest Q of the
//! reacher; a coefficient beyond it is refused with [`Error::CoefficientOutOfRange`], never
//! clamped.

use crate::error::{Error, Result};

/// The number of quadratic coefficients per policy: `[c0, c1, c2, c3, c4, c5]`.
pub const COEFFICIENTS: usize = 6;
/// The dimension of the action box.
pub const ACTION_DIMS: usize = 2;
/// Fractional bits of an action: `ONE` = 2^12 is 1.0.
pub const ACTION_FRAC_BITS: u32 = 12;
/// The Q12 value of 1.0, the box's upper corner.
pub const ONE: i32 = 1 << ACTION_FRAC_BITS;
/// Fractional bits of a fine unit below a Q-LSB: `2·ACTION_FRAC_BITS`.
pub const FINE_BITS: u32 = 2 * ACTION_FRAC_BITS;
/// The largest coefficient magnitude (exclusive) that [`maximize`] accepts.
pub const MAX_COEFFICIENT: i64 = 1 << 34;
/// The most candidates one maximization evaluates: 4 corners, 4 edge vertices, 1 critical point.
pub const MAX_CANDIDATES: usize = 9;
/// Bits of the rounded coefficients the search runs on: every product below fits an `i64`
/// (the largest, the critical point's numerator, is under `2^60`).
const SEARCH_BITS: u32 = 23;

/// The maximum of one policy's quadratic over the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxMax {
    /// The chosen action, Q12 per dimension, each in `[−ONE, ONE]`.
    pub action: [i16; ACTION_DIMS],
    /// `V` at the chosen action, exact, in fine units (`2^-24` Q-LSB).
    pub value: i64,
    /// An upper bound on the maximum over the whole box, in fine units; `≥ value`.
    pub upper: i64,
    /// How many candidates were evaluated (corners included), at most [`MAX_CANDIDATES`].
    pub candidates: u8,
}

impl BoxMax {
    /// `upper − value`: the certified shortfall of the chosen action, in fine units.
    pub fn eps_argmax(&self) -> i64 {
        self.upper - self.value
    }
}

/// `V(x, y)` in fine units, exact for `|c_k| < 2^34` and `|x|, |y| ≤ ONE`: see the module doc.
pub fn value_at(c: &[i64; COEFFICIENTS], x: i32, y: i32) -> i64 {
    let [c0, c1, c2, c3, c4, c5] = *c;
    let (x, y) = (i64::from(x), i64::from(y));
    (c0 << FINE_BITS) + ((c1 * x + c2 * y) << ACTION_FRAC_BITS) + c3 * x * x + c4 * x * y + c5 * y * y
}

/// `n / d` rounded to the nearest integer (ties away from zero), for `d > 0`. `None` only
/// for a `d` the callers never pass (checked division, so the no-panic proof holds without
/// knowing the callers' ranges).
fn div_round(n: i64, d: i64) -> Option<i64> {
    let q = (2 * n.abs() + d).checked_div(2 * d)?;
    Some(if n < 0 { -q } else { q })
}

/// `x / 2^s` rounded to nearest, ties away from zero.
fn shift_round(x: i64, s: u32) -> i64 {
    if s == 0 {
        return x;
    }
    let q = (x.abs() + (1 << (s - 1))) >> s;
    if x < 0 {
        -q
    } else {
        q
    }
}

/// The running best of the candidates, in a fixed order; ties keep the earlier candidate.
struct Search<'c> {
    /// The full coefficients: candidates are evaluated with these.
    exact: &'c [i64; COEFFICIENTS],
    /// The rounded ones the search runs on.
    rounded: [i64; COEFFICIENTS],
    best: (i32, i32, i64),
    /// `U'` of the rounded quadratic.
    upper: i64,
    candidates: u8,
}

impl Search<'_> {
    fn offer(&mut self, x: i32, y: i32, loss_bound: i64) {
        self.candidates += 1;
        let v = value_at(self.exact, x, y);
        if v > self.best.2 {
            self.best = (x, y, v);
        }
        self.upper = self.upper.max(value_at(&self.rounded, x, y) + loss_bound);
    }
}

/// The maximum of `q` over `[−1, 1]²` and its certificate; see the module doc.
///
/// Candidates are offered in a fixed order (corners `(−,−), (−,+), (+,−), (+,+)`; the edges
/// `x = −1, x = +1, y = −1, y = +1`; the critical point), and ties keep the earlier one.
///
/// Errors: [`Error::CoefficientOutOfRange`] if some `|c_k| ≥ 2^34`.
pub fn maximize(c: &[i64; COEFFICIENTS]) -> Result<BoxMax> {
    let largest = c.iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
    if largest >= MAX_COEFFICIENT.unsigned_abs() {
        return Err(Error::CoefficientOutOfRange);
    }
    // The smallest shift that brings every coefficient under 2^23 (rounding may reach 2^23
    // itself, which the bounds below allow).
    let s = (u64::BITS - largest.leading_zeros()).saturating_sub(SEARCH_BITS);
    let rounded = c.map(|k| shift_round(k, s));
    let [_, c1, c2, c3, c4, c5] = rounded;
    let one = i64::from(ONE);
    let mut search = Search {
        exact: c,
        rounded,
        best: (-ONE, -ONE, value_at(c, -ONE, -ONE)),
        upper: i64::MIN,
        candidates: 0,
    };
    for (x, y) in [(-ONE, -ONE), (-ONE, ONE), (ONE, -ONE), (ONE, ONE)] {
        search.offer(x, y, 0);
    }
    // Along an edge the quadratic is `α·t² + β·t + const` in the free coordinate t (Q12 LSBs,
    // fine units); its vertex `−β / 2α` is a maximum when α < 0.
    for side in [-one, one] {
        // x fixed: α = c5, β = c2·2^12 + c4·x.
        if let Some((y, loss)) = edge_vertex(c5, (c2 << ACTION_FRAC_BITS) + c4 * side) {
            search.offer(side as i32, y, loss);
        }
    }
    for side in [-one, one] {
        // y fixed: α = c3, β = c1·2^12 + c4·y.
        if let Some((x, loss)) = edge_vertex(c3, (c1 << ACTION_FRAC_BITS) + c4 * side) {
            search.offer(x, side as i32, loss);
        }
    }
    // The critical point solves H·a = −g with H = [[2c3, c4], [c4, 2c5]] and
    // g = (c1, c2)·2^12; it is the unique maximum when H is negative definite.
    let det = 4 * c3 * c5 - c4 * c4;
    if c3 < 0 && det > 0 {
        let (gx, gy) = (c1 << ACTION_FRAC_BITS, c2 << ACTION_FRAC_BITS);
        let (nx, ny) = (c4 * gy - 2 * c5 * gx, c4 * gx - 2 * c3 * gy);
        // Strictly inside: |n| < ONE·det. (On the boundary an edge or corner covers it.)
        if let (true, Some(x), Some(y)) =
            (nx.abs() < one * det && ny.abs() < one * det, div_round(nx, det), div_round(ny, det))
        {
            let exact = x * det == nx && y * det == ny;
            let loss = if exact { 0 } else { (c3.abs() + c4.abs() + c5.abs() + 3) >> 2 };
            search.offer(x as i32, y as i32, loss);
        }
    }
    let (x, y, value) = search.best;
    // Back to the full coefficients' scale, plus what rounding them can move q on the box.
    let coefficient_error = if s == 0 { 0 } else { 3i64 << (s + FINE_BITS) };
    let upper = (search.upper << s) + coefficient_error;
    Ok(BoxMax { action: [x as i16, y as i16], value, upper, candidates: search.candidates })
}

/// The rounded vertex of `α·t² + β·t` when it is a maximum strictly inside `(−ONE, ONE)`, and
/// the value lost by rounding it, exactly and rounded up: with `t* = β/d`, `d = 2|α|` and
/// `r = t·d − β`, the loss is `|α|·(t − t*)² = r²/(4|α|)` fine units.
fn edge_vertex(alpha: i64, beta: i64) -> Option<(i32, i64)> {
    if alpha >= 0 {
        return None;
    }
    // t* = −β / 2α = β / 2|α|.
    let d = 2 * alpha.abs();
    if beta.abs() >= i64::from(ONE) * d {
        return None;
    }
    let t = div_round(beta, d)?;
    // |r| ≤ d/2 = |α| ≤ 2^23, so r² fits.
    let r = t * d - beta;
    let four_alpha = 2 * d;
    Some((t as i32, (r * r + four_alpha - 1).checked_div(four_alpha)?))
}

// The certificate against an independent f64 maximum on random quadratics is in
// `tests/continuous.rs`, beside the same reference's use on whole networks.
#[cfg(test)]
mod tests {
    #![allow(clippy::indexing_slicing, clippy::unwrap_used)]
    use super::*;

    fn to_q(v: i64) -> f64 {
        v as f64 / (1u64 << FINE_BITS) as f64
    }

    #[test]
    fn a_concave_bowl_inside_the_box_is_found_at_its_centre() {
        // q = −(x − 0.25)² − 2(y + 0.5)², times 2^20: max 0 at (0.25, −0.5).
        let s = 1i64 << 20;
        let c = [-(s / 16 + s / 2), s / 2, -2 * s, -s, 0, -2 * s];
        let m = maximize(&c).unwrap();
        assert_eq!(m.action, [ONE as i16 / 4, -ONE as i16 / 2]);
        assert_eq!(m.value, 0);
        // Every edge's vertex is inside its edge here, so all 9 candidates are evaluated.
        assert_eq!(m.candidates, 9);
    }

    #[test]
    fn a_saddle_takes_its_maximum_on_the_boundary() {
        // q = x² − y²: max 1 at x = ±1, y = 0 (edge vertices); the first in order is x = −1.
        let s = 1i64 << 20;
        let m = maximize(&[0, 0, 0, s, 0, -s]).unwrap();
        assert_eq!(m.action, [-ONE as i16, 0]);
        assert_eq!(to_q(m.value), s as f64);
        assert_eq!(m.eps_argmax(), 0, "the vertex is exact, so nothing is lost");
    }

    #[test]
    fn linear_values_pick_the_corner_of_the_gradient() {
        let m = maximize(&[5, 3, -2, 0, 0, 0]).unwrap();
        assert_eq!(m.action, [ONE as i16, -ONE as i16]);
        assert_eq!(m.candidates, 4);
        assert_eq!(to_q(m.value), 10.0);
    }

    #[test]
    fn a_rounded_vertex_reports_a_positive_certificate_within_its_bound() {
        // q = −3x² + x: vertex x = 1/6, not a Q12 point.
        let c = [0, 1 << 20, 0, -3 << 20, 0, -(1 << 20)];
        let m = maximize(&c).unwrap();
        assert!(m.eps_argmax() > 0);
        assert!(m.eps_argmax() <= ((3i64 << 20) + (1 << 20) + 3) / 4);
    }

    #[test]
    fn coefficients_past_the_range_are_refused() {
        assert_eq!(maximize(&[0, 0, 0, 0, 0, MAX_COEFFICIENT]), Err(Error::CoefficientOutOfRange));
        assert_eq!(maximize(&[i64::MIN, 0, 0, 0, 0, 0]), Err(Error::CoefficientOutOfRange));
        assert!(maximize(&[MAX_COEFFICIENT - 1; 6]).is_ok());
        assert!(maximize(&[-(MAX_COEFFICIENT - 1); 6]).is_ok());
    }
}
