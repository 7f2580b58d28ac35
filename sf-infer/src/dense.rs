//! The int8 dense layer: `acc = bias + Σ_i W[r][i] · (x_i − zp_i)`, then requantization.
//!
//! The zero point leaves the inner loop: the caller centres the input once per layer into
//! `x̃ = x − zp` in kernel order ([`crate::kernel::center`]), and the rows run through
//! [`crate::kernel`]'s three-row dot products.
//!
//! One kernel serves the hidden layers (int8 output, fused ReLU) and the ψ heads (int16 output).

use crate::fixed::{le_i32, requantize_i16, requantize_i8};
use crate::kernel;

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
    /// `rows × cols` weights, row-major: int8, or int16 little-endian in kernel order when it
    /// holds two bytes per weight ([`Dense::wide`]).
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
        let stride = self.stride();
        Some(Dense {
            weights: self.weights.get(start.checked_mul(stride)?..end.checked_mul(stride)?)?,
            bias: self.bias.get(4 * start..4 * end)?,
            multiplier: self.multiplier.get(4 * start..4 * end)?,
            shift: self.shift.get(start..end)?,
            cols: self.cols,
        })
    }

    /// Whether the weights are int16 (the heads of [`crate::ModelKind::Mlp16`]): two bytes per
    /// weight. Read off the lengths rather than stored, so the struct the int8 layers pass
    /// around stays as small as it was (a larger one is copied by `memcpy` on the Cortex-M0).
    ///
    /// Always false on the Cortex-M0 (cfg `sf_v6m`), whose builds refuse int16-head blobs
    /// ([`crate::Error::WideHeadsUnsupported`]), so the int16 paths compile away there.
    #[inline]
    pub(crate) fn wide(&self) -> bool {
        !cfg!(sf_v6m) && self.weights.len() != self.shift.len() * self.cols
    }

    /// Bytes per row of weights.
    #[inline]
    pub(crate) fn stride(&self) -> usize {
        if self.wide() {
            2 * self.cols
        } else {
            self.cols
        }
    }

    /// The weight of input `i` (natural order) in row `row`, or 0 out of range.
    #[inline]
    pub(crate) fn weight(&self, row: usize, i: usize) -> i32 {
        if self.wide() {
            let at = 2 * (row * self.cols + kernel::kernel_index(i, self.cols));
            match self.weights.get(at..at + 2) {
                Some(&[lo, hi]) => i32::from(i16::from_le_bytes([lo, hi])),
                _ => 0,
            }
        } else {
            self.weights.get(row * self.cols + i).map_or(0, |&b| i32::from(b as i8))
        }
    }

    /// Iterates `(weights, bias, multiplier, shift)` per row (`shift.len()` rows; the parser
    /// has checked the other arrays' lengths, and a row past them would read as zeros).
    ///
    /// Indexed rather than a `zip` of `chunks_exact`: at opt-level "s" LLVM keeps `Zip::new`
    /// out of line, where the chunk size is no longer a known non-zero constant, and its
    /// division-by-zero check was the one panic path of sf-infer's own code that the
    /// link-time proof (`scripts/no-panic.sh`) could not discharge at the firmware's setting.
    #[inline]
    pub(crate) fn rows(&self) -> impl Iterator<Item = (&'a [u8], i32, i32, i8)> + 'a {
        let (weights, bias, multiplier, shift, stride) =
            (self.weights, self.bias, self.multiplier, self.shift, self.stride());
        (0..shift.len()).map(move |r| {
            let word = |a: &[u8]| a.get(4 * r..4 * r + 4).map_or(0, le_i32);
            (
                weights.get(r * stride..(r + 1) * stride).unwrap_or(&[]),
                word(bias),
                word(multiplier),
                shift.get(r).map_or(0, |&s| s as i8),
            )
        })
    }

    /// Runs `f(r, acc, bias, multiplier, shift)` for each block of rows `r .. r + acc.len()` in
    /// order, where `acc` holds `Σ_i W_ri·x̃_i` (`xt` the centred input in kernel order,
    /// [`crate::kernel`]) and the other three are those rows' requantization parameters as the
    /// blob stores them. Rows run three at a time through [`kernel::dot3_i8`] (`WIDE`:
    /// [`kernel::dot3_w16`]), the one or two left one at a time. `WIDE` is a constant so that
    /// the int8 layers compile to the loop they had before int16 heads existed; the caller
    /// passes `self.wide()`.
    #[inline]
    fn for_each_block<const WIDE: bool>(
        &self,
        xt: &[i16],
        mut f: impl FnMut(usize, &[i32], &[u8], &[u8], &[u8]),
    ) {
        // Index loops rather than iterator adaptors: at the firmware's opt-level "s" LLVM left
        // `Zip::new` and `Map::next` out of line, a call per row on the Cortex-M0.
        let cols = self.cols;
        let stride = if WIDE { 2 * cols } else { cols };
        let rows = self.shift.len();
        let mut r = 0;
        while r < rows {
            // One call site of `f`, so it stays inline.
            let n = if r + kernel::ROWS <= rows { kernel::ROWS } else { 1 };
            let Some(block) = self.weights.get(r * stride..(r + n) * stride) else { return };
            let acc = match (n == kernel::ROWS, WIDE) {
                (true, false) => kernel::dot3_i8(block, cols, xt),
                (false, false) => [kernel::dot1_i8(block, xt), 0, 0],
                (true, true) => kernel::dot3_w16(block, cols, xt),
                (false, true) => [kernel::dot1_w16(block, xt), 0, 0],
            };
            // One bounds check per block for the rows' requantization parameters.
            let (Some(acc), Some(bias), Some(mult), Some(shift)) = (
                acc.get(..n),
                self.bias.get(4 * r..4 * (r + n)),
                self.multiplier.get(4 * r..4 * (r + n)),
                self.shift.get(r..r + n),
            ) else {
                return;
            };
            f(r, acc, bias, mult, shift);
            r += n;
        }
    }

    /// Runs `f(acc_r, multiplier_r, shift_r)` for every row in order, where
    /// `acc_r = bias_r + Σ_i W_ri·x̃_i` (saturating the bias add, which the bias limit of
    /// [`crate::fixed::BIAS_LIMIT`] keeps exact).
    #[inline]
    fn for_each_acc(&self, xt: &[i16], mut f: impl FnMut(i32, i32, i8)) {
        let block = |_, acc: &[i32], bias: &[u8], mult: &[u8], shift: &[u8]| {
            for (((&a, b), m), &s) in
                acc.iter().zip(bias.chunks_exact(4)).zip(mult.chunks_exact(4)).zip(shift)
            {
                f(a.saturating_add(le_i32(b)), le_i32(m), s as i8);
            }
        };
        // One closure for both widths, moved into one branch: the M4F's smallest and fastest
        // of the variants measured (a copy per width cost 580 B of flash and 1 % of an unfolded
        // decision; the closure by reference 3 %).
        if self.wide() {
            self.for_each_block::<true>(xt, block);
        } else {
            self.for_each_block::<false>(xt, block);
        }
    }

    /// Hidden layer with fused ReLU: `y_r = clamp(zp_out + acc_r·M_r, zp_out, 127)`.
    ///
    /// Error per output: ≤ 1 LSB against the exact real requantization, then the documented
    /// clamp (see [`crate::fixed::requantize_i8`]). On the Cortex-M4 each block's
    /// requantization runs as assembly ([`kernel::requantize_relu`]), the same arithmetic.
    /// Hidden layers are int8 in every blob kind.
    ///
    /// With `offset`, `offset(r)` is added to row r's accumulator before the bias: the
    /// universal kind's first layer, whose task columns are folded into per-row int32 offsets
    /// ([`crate::universal`]). Exact: `|offset| ≤ 32·128·255`, far inside the int32 bound of
    /// [`crate::fixed::BIAS_LIMIT`]. A `dyn` closure rather than a type parameter, so one copy
    /// of the layer serves both kinds (flash on the Cortex-M0); it costs one branch per three
    /// rows when absent.
    #[inline]
    pub fn forward_relu(&self, xt: &[i16], zp_out: i8, y: &mut [i8], offset: Option<&dyn Fn(usize) -> i32>) {
        self.for_each_block::<false>(xt, |r, acc, bias, mult, shift| {
            let Some(y) = y.get_mut(r..r + acc.len()) else { return };
            let mut shifted = [0i32; kernel::ROWS];
            let acc: &[i32] = match offset {
                Some(offset) => {
                    for (j, (s, &a)) in shifted.iter_mut().zip(acc).enumerate() {
                        *s = a.wrapping_add(offset(r + j));
                    }
                    shifted.get(..acc.len()).unwrap_or(&[])
                }
                None => acc,
            };
            if kernel::requantize_relu(acc, bias, mult, shift, zp_out, y) {
                return;
            }
            for ((((o, &a), b), m), &s) in
                y.iter_mut().zip(acc).zip(bias.chunks_exact(4)).zip(mult.chunks_exact(4)).zip(shift)
            {
                *o = requantize_i8(a.saturating_add(le_i32(b)), le_i32(m), s as i8, zp_out, zp_out);
            }
        });
    }

    /// Head rows as int16 ψ, combined with w on the fly: returns `Σ_r ψ_r · w_r` exactly in
    /// `i64`, where `ψ_r = clamp(acc_r·M_r, i16)` (error ≤ 1 LSB before the clamp). On the
    /// Cortex-M4 each block's requantization runs as assembly ([`kernel::requantize_i16`]).
    #[inline]
    pub fn psi_dot_w(&self, xt: &[i16], w: &[i16]) -> i64 {
        let mut q = 0i64;
        let block = |r: usize, acc: &[i32], bias: &[u8], mult: &[u8], shift: &[u8]| {
            let mut psi = [0i16; kernel::ROWS];
            let Some(psi) = psi.get_mut(..acc.len()) else { return };
            if !kernel::requantize_i16(acc, bias, mult, shift, psi) {
                for ((((p, &a), b), m), &s) in
                    psi.iter_mut().zip(acc).zip(bias.chunks_exact(4)).zip(mult.chunks_exact(4)).zip(shift)
                {
                    *p = requantize_i16(a.saturating_add(le_i32(b)), le_i32(m), s as i8);
                }
            }
            let w = w.get(r..).unwrap_or(&[]);
            for (&p, &wk) in psi.iter().zip(w) {
                q += i64::from(i32::from(p) * i32::from(wk));
            }
        };
        // As in `for_each_acc`.
        if self.wide() {
            self.for_each_block::<true>(xt, block);
        } else {
            self.for_each_block::<false>(xt, block);
        }
        q
    }

    /// Head rows as int16 ψ values, into `out`.
    pub fn psi(&self, xt: &[i16], out: &mut [i16]) {
        let mut out = out.iter_mut();
        self.for_each_acc(xt, |acc, m, s| {
            if let Some(o) = out.next() {
                *o = requantize_i16(acc, m, s);
            }
        });
    }
}
