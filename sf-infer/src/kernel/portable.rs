//! The portable kernels: plain Rust, the host's reference and the twin of the `dsp` assembly.
//!
//! Sums wrap (`wrapping_add`), exactly like `SMLAD`'s 32-bit accumulator, so the two agree on
//! every input, not only on those within the documented bounds.

use super::ROWS;

/// One group of four: int8 weights in blob order, x̃ in kernel order (`[x̃0, x̃2, x̃1, x̃3]`).
#[inline(always)]
fn group_i8(w: &[u8; 4], x: &[i16; 4]) -> i32 {
    let ([w0, w1, w2, w3], [x0, x2, x1, x3]) = (w, x);
    let p = |w: u8, x: i16| i32::from(w as i8) * i32::from(x);
    p(*w0, *x0).wrapping_add(p(*w1, *x1)).wrapping_add(p(*w2, *x2)).wrapping_add(p(*w3, *x3))
}

/// One group of four int16 weights and x̃, both in kernel order.
#[inline(always)]
fn group_i16(v: &[i16], x: &[i16]) -> i32 {
    v.iter().zip(x).fold(0i32, |acc, (&v, &x)| acc.wrapping_add(i32::from(v) * i32::from(x)))
}

/// The tail after the last full group (fewer than four, both in order), as straight-line code
/// per length: a loop here cost the reacher's six-input first layer ~80 instructions a block on
/// the Cortex-M4, more than the assembly pass over its first four inputs.
#[inline(always)]
pub(super) fn tail_i8(w: &[u8], x: &[i16]) -> i32 {
    let p = |w: u8, x: i16| i32::from(w as i8) * i32::from(x);
    match (w, x) {
        ([w0], [x0, ..]) => p(*w0, *x0),
        ([w0, w1], [x0, x1, ..]) => p(*w0, *x0).wrapping_add(p(*w1, *x1)),
        ([w0, w1, w2], [x0, x1, x2, ..]) => p(*w0, *x0).wrapping_add(p(*w1, *x1)).wrapping_add(p(*w2, *x2)),
        _ => w.iter().zip(x).fold(0i32, |acc, (&w, &x)| acc.wrapping_add(p(w, x))),
    }
}

/// Three consecutive `cols`-long rows of `w`, or `None`.
#[inline(always)]
fn rows3<T>(w: &[T], cols: usize) -> Option<(&[T], &[T], &[T])> {
    Some((w.get(..cols)?, w.get(cols..2 * cols)?, w.get(2 * cols..3 * cols)?))
}

/// See [`super::dot3_i8`].
// Where assembly runs the common shapes, this is the fallback: out of line, so it does not
// crowd the registers of the assembly path it sits beside (inline, it cost the M4F's folded
// decision 1 %).
#[cfg_attr(any(sf_dsp, sf_v6m), inline(never))]
#[cfg_attr(not(any(sf_dsp, sf_v6m)), inline)]
pub(super) fn dot3_i8(w: &[u8], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    let (Some((r0, r1, r2)), Some(x)) = (rows3(w, cols), xt.get(..cols)) else {
        return [0; ROWS];
    };
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    // Groups as fixed arrays (`as_chunks`) rather than a `zip` of `chunks_exact`, which at
    // opt-level "s" stays out of line and divides by a chunk size it no longer knows is
    // non-zero: a panic path the link-time proof (`scripts/no-panic.sh`) cannot discharge.
    let ((g0, t0), (g1, t1), (g2, t2), (gx, tx)) =
        (r0.as_chunks::<4>(), r1.as_chunks::<4>(), r2.as_chunks::<4>(), x.as_chunks::<4>());
    for (((w0, w1), w2), x) in g0.iter().zip(g1).zip(g2).zip(gx) {
        a0 = a0.wrapping_add(group_i8(w0, x));
        a1 = a1.wrapping_add(group_i8(w1, x));
        a2 = a2.wrapping_add(group_i8(w2, x));
    }
    [a0.wrapping_add(tail_i8(t0, tx)), a1.wrapping_add(tail_i8(t1, tx)), a2.wrapping_add(tail_i8(t2, tx))]
}

/// See [`super::dot1_i8`].
#[inline(always)]
pub(super) fn dot1_i8(w: &[u8], xt: &[i16]) -> i32 {
    let ((gw, tw), (gx, tx)) = (w.as_chunks::<4>(), xt.as_chunks::<4>());
    let mut acc = tail_i8(tw, tx);
    for i in 0..gw.len().min(gx.len()) {
        let (Some(w), Some(x)) = (gw.get(i), gx.get(i)) else { break };
        acc = acc.wrapping_add(group_i8(w, x));
    }
    acc
}

/// See [`super::dot3_i16`].
#[inline]
pub(super) fn dot3_i16(v: &[i16], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    let (Some((r0, r1, r2)), Some(x)) = (rows3(v, cols), xt.get(..cols)) else {
        return [0; ROWS];
    };
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    for (((&v0, &v1), &v2), &x) in r0.iter().zip(r1).zip(r2).zip(x) {
        let x = i32::from(x);
        a0 = a0.wrapping_add(i32::from(v0) * x);
        a1 = a1.wrapping_add(i32::from(v1) * x);
        a2 = a2.wrapping_add(i32::from(v2) * x);
    }
    [a0, a1, a2]
}

/// One int16 weight stored little-endian at `w[2i..2i + 2]` (a missing byte reads as 0).
#[inline(always)]
fn le16(w: &[u8], i: usize) -> i32 {
    match w.get(2 * i..2 * i + 2) {
        Some(&[lo, hi]) => i32::from(i16::from_le_bytes([lo, hi])),
        _ => 0,
    }
}

/// See [`super::dot3_w16`].
#[inline]
pub(super) fn dot3_w16(w: &[u8], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    let (Some((r0, r1, r2)), Some(x)) = (rows3(w, 2 * cols), xt.get(..cols)) else {
        return [0; ROWS];
    };
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    for (i, &x) in x.iter().enumerate() {
        let x = i32::from(x);
        a0 = a0.wrapping_add(le16(r0, i) * x);
        a1 = a1.wrapping_add(le16(r1, i) * x);
        a2 = a2.wrapping_add(le16(r2, i) * x);
    }
    [a0, a1, a2]
}

/// See [`super::dot1_w16`].
#[inline(always)]
pub(super) fn dot1_w16(w: &[u8], xt: &[i16]) -> i32 {
    xt.iter().enumerate().fold(0i32, |acc, (i, &x)| acc.wrapping_add(le16(w, i) * i32::from(x)))
}

/// See [`super::dot1_i16`].
#[inline(always)]
pub(super) fn dot1_i16(v: &[i16], xt: &[i16]) -> i32 {
    group_i16(v, xt)
}
