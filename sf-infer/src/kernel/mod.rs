//! The dot-product kernels every layer runs, and the one activation layout they share.
//!
//! # Kernel order
//! A layer's input is centred once, `x̃_i = x_i − zp_i`, and stored as `i16` (|x̃| ≤ 255) in
//! *kernel order*: each full group of four is stored as `[x̃0, x̃2, x̃1, x̃3]`, a tail of fewer
//! than four stays in order ([`kernel_index`]). That is the order in which the Cortex-M4's
//! `SXTB16` unpacks four int8 weights from one word (`w0, w2`, then `w1, w3` after `ROR #8`),
//! so one `SMLAD` pairs each unpacked half-word pair with one 32-bit load of x̃ and the inner
//! loop shuffles nothing. Centring once per layer is also what removes the zero point from the
//! inner loop: CMSIS-NN re-adds it with an `SXTAB16` per four inputs and per pass.
//!
//! The folded task's int16 weights ([`crate::fold`]) are stored in the same order, so the
//! folded heads run the same loop with `i16` weights.
//!
//! # Kernels
//! [`dot3_i8`] and [`dot3_i16`] compute three rows per pass (every x̃ load is shared by three
//! rows; three is what the Cortex-M4 kernel's registers hold), [`dot1_i8`] and [`dot1_i16`] one
//! row. Each is exact in `i32` with wrapping adds: for the bounds of [`crate::dense`] and
//! [`crate::fold`] no partial sum leaves `i32`, and where an intermediate would, wrapping
//! arithmetic still lands on the exact final sum.
//!
//! Rows of at least four inputs run assembly on their full groups of four on two cores (the
//! Rust tail takes the rest): on `thumbv7em` (build script
//! cfg `sf_dsp`) the `SXTB16`/`SMLAD` loops of `dsp`, on `thumbv6m` (cfg `sf_v6m`) the
//! `LDRSB`/`MULS` loops of `v6m`. Everything else (`thumbv7m`, other shapes, every host
//! build) runs the portable twin of `portable`, which the tests compare with an independent
//! reference and the HIL ties to the assembly bit for bit.

use crate::dense::ZeroPoint;

#[cfg(sf_dsp)]
mod dsp;
mod portable;
#[cfg(sf_v6m)]
mod v6m;

/// Rows per pass of the multi-row kernels.
pub(crate) const ROWS: usize = 3;

/// The position of input `i` of a `cols`-wide row in kernel order.
#[inline]
pub(crate) const fn kernel_index(i: usize, cols: usize) -> usize {
    let full = cols - cols % 4;
    if i < full {
        // [0, 1, 2, 3] → [0, 2, 1, 3]: swap the middle pair.
        match i % 4 {
            1 => i + 1,
            2 => i - 1,
            _ => i,
        }
    } else {
        i
    }
}

/// Centres `x` into `out[..x.len()]` in kernel order: `out[kernel_index(i)] = x_i − zp_i`.
#[inline]
pub(crate) fn center(x: &[i8], zp: ZeroPoint<'_>, out: &mut [i16]) {
    match zp {
        ZeroPoint::Tensor(z) => center_with(x, core::iter::repeat(z as u8), out),
        ZeroPoint::PerElement(zs) => center_with(x, zs.iter().copied(), out),
    }
}

/// [`center`] with the zero points as an iterator (a missing one reads as 0).
#[inline(always)]
fn center_with(x: &[i8], mut zp: impl Iterator<Item = u8>, out: &mut [i16]) {
    let mut next = move |x: &i8| i16::from(*x) - i16::from(zp.next().unwrap_or(0) as i8);
    let Some(out) = out.get_mut(..x.len()) else { return };
    let mut groups = out.chunks_exact_mut(4);
    let mut src = x.chunks_exact(4);
    for (o, s) in (&mut groups).zip(&mut src) {
        if let ([o0, o1, o2, o3], [s0, s1, s2, s3]) = (o, s) {
            *o0 = next(s0);
            *o2 = next(s1);
            *o1 = next(s2);
            *o3 = next(s3);
        }
    }
    for (o, s) in groups.into_remainder().iter_mut().zip(src.remainder()) {
        *o = next(s);
    }
}

/// `Σ_i w_ri·x̃_i` for the three int8 rows of `w` (`3·cols` bytes, row-major, blob order),
/// with `xt` in kernel order. Returns zeros if the lengths do not match (callers pass exact
/// slices).
// Out of line: one copy serves every layer kind (flash), and a call costs a few
// instructions against a pass of hundreds.
#[inline(never)]
pub(crate) fn dot3_i8(w: &[u8], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    #[cfg(any(sf_dsp, sf_v6m))]
    if let Some(acc) = asm_dot3_i8(w, cols, xt) {
        return acc;
    }
    portable::dot3_i8(w, cols, xt)
}

/// `Σ_i w_i·x̃_i` for one int8 row `w` of `xt.len()` inputs.
// Out of line: one copy serves every layer kind (flash), and a call costs a few
// instructions against a pass of hundreds.
#[inline(never)]
pub(crate) fn dot1_i8(w: &[u8], xt: &[i16]) -> i32 {
    #[cfg(sf_dsp)]
    {
        let full = w.len() - w.len() % 4;
        if let (Some(a), Some(tw), Some(tx)) =
            (dsp::dot1_i8(w, full, xt), w.get(full..), xt.get(full..w.len()))
        {
            return a.wrapping_add(portable::tail_i8(tw, tx));
        }
    }
    portable::dot1_i8(w, xt)
}

/// `Σ_i v_ri·x̃_i` for the three int16 rows of `v` (`3·cols`, row-major, kernel order), with
/// `xt` in kernel order.
// Out of line: one copy serves every layer kind (flash), and a call costs a few
// instructions against a pass of hundreds.
#[inline(never)]
pub(crate) fn dot3_i16(v: &[i16], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    #[cfg(any(sf_dsp, sf_v6m))]
    if let Some(acc) = asm_dot3_i16(v, cols, xt) {
        return acc;
    }
    portable::dot3_i16(v, cols, xt)
}

/// `Σ_i v_i·x̃_i` for one int16 row, both in kernel order.
// Out of line: one copy serves every layer kind (flash), and a call costs a few
// instructions against a pass of hundreds.
#[inline(never)]
pub(crate) fn dot1_i16(v: &[i16], xt: &[i16]) -> i32 {
    portable::dot1_i16(v, xt)
}

/// `Σ_i w_ri·x̃_i` for the three int16 rows of `w`, stored as `2·cols` little-endian bytes each
/// in kernel order (the 16-bit heads of an [`crate::ModelKind::Mlp16`] blob), with `xt` in
/// kernel order. Returns zeros if the lengths do not match.
// Out of line, as the other kernels.
#[inline(never)]
pub(crate) fn dot3_w16(w: &[u8], cols: usize, xt: &[i16]) -> [i32; ROWS] {
    #[cfg(sf_dsp)]
    {
        let full = cols - cols % 4;
        if let Some(mut acc) = dsp::dot3_w16(w, cols, full, xt) {
            if full < cols {
                let x = xt.get(full..cols).unwrap_or(&[]);
                for (k, a) in acc.iter_mut().enumerate() {
                    let tail = w.get(2 * (k * cols + full)..2 * (k + 1) * cols).unwrap_or(&[]);
                    *a = a.wrapping_add(portable::dot1_w16(tail, x));
                }
            }
            return acc;
        }
    }
    portable::dot3_w16(w, cols, xt)
}

/// `Σ_i w_i·x̃_i` for one int16 row stored as little-endian bytes in kernel order.
#[inline(never)]
pub(crate) fn dot1_w16(w: &[u8], xt: &[i16]) -> i32 {
    portable::dot1_w16(w, xt)
}

/// Requantizes a block of hidden-layer accumulators with fused ReLU into `y`, in assembly where
/// the core has one (`dsp::requantize_relu`, the Cortex-M4); `false`, having written nothing,
/// where it has none or the block's parameters are outside its case, and the caller then runs
/// [`crate::fixed::requantize_i8`], the same arithmetic.
#[inline(always)]
pub(crate) fn requantize_relu(
    acc: &[i32],
    bias: &[u8],
    mult: &[u8],
    shift: &[u8],
    zp: i8,
    y: &mut [i8],
) -> bool {
    #[cfg(sf_dsp)]
    {
        dsp::requantize_relu(acc, bias, mult, shift, zp, y)
    }
    #[cfg(not(sf_dsp))]
    {
        let _ = (acc, bias, mult, shift, zp, y);
        false
    }
}

/// Requantizes a block of head accumulators to int16 ψ into `psi`, in assembly where the core
/// has one (the Cortex-M4); `false`, having written nothing, otherwise, and the caller then runs
/// [`crate::fixed::requantize_i16`], the same arithmetic.
#[inline(always)]
pub(crate) fn requantize_i16(acc: &[i32], bias: &[u8], mult: &[u8], shift: &[u8], psi: &mut [i16]) -> bool {
    #[cfg(sf_dsp)]
    {
        dsp::requantize_i16(acc, bias, mult, shift, psi)
    }
    #[cfg(not(sf_dsp))]
    {
        let _ = (acc, bias, mult, shift, psi);
        false
    }
}

/// The assembly kernel of this core on the full groups of four, the portable tail on the rest
/// (the first layer of the reacher has six inputs). `None` for fewer than four inputs or
/// lengths that do not match.
#[cfg(any(sf_dsp, sf_v6m))]
#[inline(always)]
fn asm_dot3_i8(w: &[u8], cols: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    #[cfg(sf_dsp)]
    use dsp as core_kernels;
    #[cfg(sf_v6m)]
    use v6m as core_kernels;
    let full = cols - cols % 4;
    let [a0, a1, a2] = core_kernels::dot3_i8(w, cols, full, xt)?;
    if full == cols {
        return Some([a0, a1, a2]);
    }
    let x = xt.get(full..cols)?;
    let tail = |k: usize| Some(portable::tail_i8(w.get(k * cols + full..(k + 1) * cols)?, x));
    Some([a0.wrapping_add(tail(0)?), a1.wrapping_add(tail(1)?), a2.wrapping_add(tail(2)?)])
}

/// [`asm_dot3_i8`] for int16 rows.
#[cfg(any(sf_dsp, sf_v6m))]
#[inline(always)]
fn asm_dot3_i16(v: &[i16], cols: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    #[cfg(sf_dsp)]
    use dsp as core_kernels;
    #[cfg(sf_v6m)]
    use v6m as core_kernels;
    let full = cols - cols % 4;
    let mut acc = core_kernels::dot3_i16(v, cols, full, xt)?;
    if full < cols {
        let x = xt.get(full..cols)?;
        for (k, a) in acc.iter_mut().enumerate() {
            let tail = v.get(k * cols + full..(k + 1) * cols)?;
            *a = a.wrapping_add(portable::dot1_i16(tail, x));
        }
    }
    Some(acc)
}

#[cfg(test)]
mod tests;
