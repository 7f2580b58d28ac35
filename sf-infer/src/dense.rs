//! The int8 dense layer: `acc = bias + Σ_i W[r][i] · (x_i − zp_i)`, then requantization.
//!
//! One kernel serves the hidden layers (int8 output, fused ReLU) and the ψ heads (int16 output).

use crate::fixed::{le_i32, requantize_i16, requantize_i8};

/// The zero point of a layer's int8 input.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ZeroPoint<'a> {
    /// One zero point for the whole tensor (hidden activations).
    Tensor(i8),
    /// One zero point per element (the quantized observation), as int8 bytes.
    PerElement(&'a [u8]),
}

/// A block of consecutive rows of a dense layer, borrowed from the blob.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dense<'a> {
    /// int8 weights, `rows × cols`, row-major.
    pub weights: &'a [u8],
    /// int32 LE, one per row.
    pub bias: &'a [u8],
    /// int32 LE Q31, one per row.
    pub multiplier: &'a [u8],
    /// int8, one per row.
    pub shift: &'a [u8],
    /// Inputs per row.
    pub cols: usize,
}

impl<'a> Dense<'a> {
    /// Rows `start .. start + n`, or `None` if out of range.
    pub fn rows_range(&self, start: usize, n: usize) -> Option<Dense<'a>> {
        let end = start.checked_add(n)?;
        Some(Dense {
            weights: self.weights.get(start.checked_mul(self.cols)?..end.checked_mul(self.cols)?)?,
            bias: self.bias.get(4 * start..4 * end)?,
            multiplier: self.multiplier.get(4 * start..4 * end)?,
            shift: self.shift.get(start..end)?,
            cols: self.cols,
        })
    }

    /// Iterates `(weights, bias, multiplier, shift)` per row.
    #[inline]
    pub(crate) fn rows(&self) -> impl Iterator<Item = (&'a [u8], i32, i32, i8)> + 'a {
        self.weights
            .chunks_exact(self.cols.max(1))
            .zip(self.bias.chunks_exact(4))
            .zip(self.multiplier.chunks_exact(4).zip(self.shift))
            .map(|((w, b), (m, &s))| (w, le_i32(b), le_i32(m), s as i8))
    }

    /// Hidden layer with fused ReLU: `y_r = clamp(zp_out + acc_r·M_r, zp_out, 127)`.
    ///
    /// Error per output: ≤ 1 LSB against the exact real requantization, then the documented
    /// clamp (see [`crate::fixed::requantize_i8`]).
    #[inline]
    pub fn forward_relu(&self, x: &[i8], zp: ZeroPoint<'_>, zp_out: i8, y: &mut [i8]) {
        for (out, (w, b, m, s)) in y.iter_mut().zip(self.rows()) {
            *out = requantize_i8(accumulate(weights_i32(w), x, zp).saturating_add(b), m, s, zp_out, zp_out);
        }
    }

    /// Head rows as int16 ψ, combined with w on the fly: returns `Σ_r ψ_r · w_r` exactly in
    /// `i64`, where `ψ_r = clamp(acc_r·M_r, i16)` (error ≤ 1 LSB before the clamp).
    #[inline]
    pub fn psi_dot_w(&self, x: &[i8], zp: ZeroPoint<'_>, w: &[i16]) -> i64 {
        self.rows()
            .zip(w)
            .map(|((row, b, m, s), &wk)| {
                let psi = requantize_i16(accumulate(weights_i32(row), x, zp).saturating_add(b), m, s);
                i64::from(i32::from(psi) * i32::from(wk))
            })
            .sum()
    }

    /// Head rows as int16 ψ values, into `out`.
    pub fn psi(&self, x: &[i8], zp: ZeroPoint<'_>, out: &mut [i16]) {
        for (o, (row, b, m, s)) in out.iter_mut().zip(self.rows()) {
            *o = requantize_i16(accumulate(weights_i32(row), x, zp).saturating_add(b), m, s);
        }
    }
}

/// An int8 weight row, stored as bytes, as `i32` values.
#[inline]
fn weights_i32(w: &[u8]) -> impl Iterator<Item = i32> + '_ {
    w.iter().map(|&w| i32::from(w as i8))
}

/// `Σ_i w_i · (x_i − zp_i)`. With int8 weights: at most 256 terms of magnitude ≤ 128·255, so
/// it is exact in `i32`. With the int16 folded weights of [`crate::fold`] (|w| ≤ 32767): at
/// most `32767·255·256 < 2^31`, still exact.
#[inline]
pub(crate) fn accumulate(w: impl Iterator<Item = i32>, x: &[i8], zp: ZeroPoint<'_>) -> i32 {
    match zp {
        ZeroPoint::Tensor(z) => {
            let z = i32::from(z);
            w.zip(x).map(|(w, &x)| w * (i32::from(x) - z)).sum()
        }
        ZeroPoint::PerElement(zs) => {
            w.zip(x).zip(zs).map(|((w, &x), &z)| w * (i32::from(x) - i32::from(z as i8))).sum()
        }
    }
}
