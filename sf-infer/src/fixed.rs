//! Fixed-point arithmetic: the only numeric kernels of the crate.
//!
//! # Formats
//! - **Q-format int16** (`Qm.f` with `f` fractional bits, `0 ≤ f ≤ 15`): the real value of a raw
//!   `i16` `r` is `r · 2^-f`. Used for tabular ψ, for MLP ψ outputs, for w and for observations.
//! - **Affine int8** (TFLite-micro / CMSIS-NN int8 scheme, see the
//!   [TFLite 8-bit quantization spec](https://www.tensorflow.org/lite/performance/quantization_spec)):
//!   real = `scale · (q − zero_point)`. Weights are symmetric (zero point 0) with one scale per
//!   output channel; activations have one scale and zero point per tensor.
//! - **Requantization**: an int32 accumulator is rescaled by a real multiplier
//!   `M = multiplier · 2^(shift − 31)`, with `multiplier` a Q31 value in `[2^30, 2^31)`, exactly as
//!   TFLite's `MultiplyByQuantizedMultiplier` does it (a saturating rounding doubling high multiply,
//!   then a rounding right shift).
//! - **Q values** are `i64` with `f_ψ + f_w` fractional bits: the exact sum of the int16 × int16
//!   products, so the dot product itself adds no error.
//!
//! # Error bounds (each proved in the doc of its function)
//! | operation | bound on \|result − exact real value\| |
//! |---|---|
//! | [`multiply_by_quantized_multiplier`] | ≤ 1 output LSB (≤ ½ when `shift ≥ 0`), before saturation |
//! | [`requantize_i8`] / [`requantize_i16`] | as above, plus the documented clamp to the output range |
//! | [`dot_q`] | 0: exact in `i64` |
//! | quantizing a real `x` to Q-format (host, module `quantize`) | ≤ ½ LSB = `2^-(f+1)` |

/// The smallest requantization shift a blob may hold.
pub const SHIFT_MIN: i8 = -31;
/// The largest requantization shift a blob may hold.
pub const SHIFT_MAX: i8 = 30;
/// The smallest valid Q31 requantization multiplier, `2^30` (that is, 0.5).
pub const MULTIPLIER_MIN: i32 = 1 << 30;
/// The largest magnitude an int32 bias may have in a blob.
///
/// A dot product of at most 256 terms `w · (x − zp)` with `|w| ≤ 128`, `|x − zp| ≤ 255` stays
/// below `2^23`, so `bias + Σ` can never overflow an `i32` when `|bias| ≤ 2^30`.
pub const BIAS_LIMIT: i32 = 1 << 30;

/// The largest number of fractional bits of a Q-format int16.
pub const MAX_FRAC_BITS: u8 = 15;

/// `round(a · b / 2^31)`, saturated: TFLite's `SaturatingRoundingDoublingHighMul`.
///
/// Error: `|result − a·b/2^31| ≤ ½`; exact ties round up for positive products and toward zero
/// for negative ones, as in the reference. The only saturating case is `a = b = i32::MIN`.
#[inline]
pub fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = i64::from(a) * i64::from(b);
    let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    let x = ab + nudge;
    // Truncating division by 2^31, as in the reference; done with shifts because a 64-bit
    // division is a slow library call on Cortex-M0. |x| < 2^62, so the negation cannot overflow.
    let q = if x >= 0 { x >> 31 } else { -((-x) >> 31) };
    // |q| ≤ 2^31 - 1 except for the excluded MIN·MIN case.
    q as i32
}

/// `x / 2^exponent`, rounded to nearest with ties away from zero: TFLite's
/// `RoundingDivideByPOT`.
///
/// `exponent` is clamped to `0..=31` (documented; blobs never hold a larger one).
/// Error: `|result − x / 2^exponent| ≤ ½`.
#[inline(always)]
pub fn rounding_divide_by_pot(x: i32, exponent: u32) -> i32 {
    // All in i32: `mask < 2^31`, and `x & mask` keeps the same low bits as the reference's
    // sign-extended i64 would.
    let e = exponent.min(31);
    let mask = ((1u32 << e) - 1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1) + i32::from(x < 0);
    (x >> e) + i32::from(remainder > threshold)
}

/// `x · multiplier · 2^(shift − 31)`, rounded: TFLite's `MultiplyByQuantizedMultiplier`.
///
/// `shift` is clamped to `-31..=31` (documented; blobs hold only
/// [`SHIFT_MIN`]`..=`[`SHIFT_MAX`]); a left shift saturates `x` to `i32` first.
///
/// Error bound, with `R = max(−shift, 0)`: the high multiply errs by at most ½ in units of
/// `2^R` output LSBs and the rounding shift by at most ½ LSB, so
/// `|result − x·M| ≤ ½ + 2^-(R+1) ≤ 1` LSB, where `M = multiplier · 2^(shift − 31)`.
#[inline(always)]
pub fn multiply_by_quantized_multiplier(x: i32, multiplier: i32, shift: i8) -> i32 {
    if shift <= 0 && multiplier > 0 {
        // The case every layer of a valid blob takes (multiplier in [2^30, 2^31), M < 1), in
        // one widening multiply: `⌊(a·b + 2^30) / 2^31⌋` equals the reference's
        // nudge-then-truncate for every product but MIN·MIN, which a positive multiplier rules
        // out (for a·b < 0 both round a tie toward +∞ and all else to nearest). So this is
        // bit-exact with TFLite and with CMSIS-NN's `arm_nn_doubling_high_mult_no_sat`.
        // Inline, since it runs once per output row; the general case stays out of line.
        let high = ((mul_wide(x, multiplier) + (1 << 30)) >> 31) as i32;
        return rounding_divide_by_pot(high, u32::from(shift.unsigned_abs()));
    }
    multiply_by_quantized_multiplier_general(x, multiplier, shift)
}

/// [`multiply_by_quantized_multiplier`] for a left shift or a non-positive multiplier: the
/// reference's steps as they are.
#[inline(never)]
fn multiply_by_quantized_multiplier_general(x: i32, multiplier: i32, shift: i8) -> i32 {
    let shift = shift.clamp(-31, 31);
    let left = u32::from(shift.max(0).unsigned_abs());
    let right = u32::from(shift.min(0).unsigned_abs());
    let shifted = saturate_i32(i64::from(x) << left);
    rounding_divide_by_pot(saturating_rounding_doubling_high_mul(shifted, multiplier), right)
}

/// `a·b` as `i64`. On the Cortex-M0, which has no long multiply, a 64-bit product is a call to
/// `__aeabi_lmul`; four 16 × 16-bit multiplies are much cheaper there. Elsewhere it is one
/// `SMULL` (or the host's multiply).
#[inline(always)]
pub(crate) fn mul_wide(a: i32, b: i32) -> i64 {
    #[cfg(sf_v6m)]
    {
        mul_wide_halves(a, b)
    }
    #[cfg(not(sf_v6m))]
    {
        i64::from(a) * i64::from(b)
    }
}

/// `a·b` from 16-bit halves: `a = ah·2^16 + al`, `b = bh·2^16 + bl` with `al, bl` unsigned, so
/// `a·b = ah·bh·2^32 + (ah·bl + al·bh)·2^16 + al·bl`; every partial product fits 32 bits.
#[inline(always)]
#[cfg_attr(not(any(sf_v6m, test)), allow(dead_code))]
pub(crate) fn mul_wide_halves(a: i32, b: i32) -> i64 {
    let (ah, al) = (a >> 16, (a & 0xFFFF) as u32);
    let (bh, bl) = (b >> 16, (b & 0xFFFF) as u32);
    let low = i64::from(al * bl);
    // |ah·bl| < 2^31 and |al·bh| < 2^31, but their sum may not fit i32.
    let mid = i64::from(ah * bl as i32) + i64::from(al as i32 * bh);
    (i64::from(ah * bh) << 32) + (mid << 16) + low
}

/// Requantizes an int32 accumulator to an int8 activation:
/// `clamp(zero_point + x·M, lower, 127)`.
///
/// `lower` is the zero point for a fused ReLU and `-128` otherwise. The clamp is the
/// documented saturation of the int8 scheme. Error before the clamp: ≤ 1 LSB, as
/// [`multiply_by_quantized_multiplier`]; the clamp never increases the distance to a clamped
/// real value.
#[inline]
pub fn requantize_i8(x: i32, multiplier: i32, shift: i8, zero_point: i8, lower: i8) -> i8 {
    let y = multiply_by_quantized_multiplier(x, multiplier, shift).saturating_add(zero_point.into());
    y.clamp(i32::from(lower), i32::from(i8::MAX)) as i8
}

/// Requantizes an int32 accumulator to an int16 Q-format value: `clamp(x·M, −32768, 32767)`.
///
/// Error before the clamp: ≤ 1 LSB, as [`multiply_by_quantized_multiplier`].
#[inline]
pub fn requantize_i16(x: i32, multiplier: i32, shift: i8) -> i16 {
    saturate_i16(multiply_by_quantized_multiplier(x, multiplier, shift))
}

/// The exact dot product `Σ ψ_k · w_k` of a little-endian int16 byte slice with int16 weights.
///
/// Each product fits an `i32` and the sum of at most [`crate::capacity::MAX_FEATURES`] of them
/// fits an `i64` with room to spare, so the result is exact (error 0). Extra elements of the
/// longer input are ignored; callers pass equal lengths.
#[inline]
pub fn dot_q(psi_le: &[u8], w: &[i16]) -> i64 {
    psi_le
        .chunks_exact(2)
        .zip(w)
        .map(|(b, &wk)| {
            let psi = i16::from_le_bytes([first(b), second(b)]);
            i64::from(i32::from(psi) * i32::from(wk))
        })
        .sum()
}

/// Saturates an `i64` to `i32`.
#[inline]
pub fn saturate_i32(x: i64) -> i32 {
    x.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

/// Saturates an `i32` to `i16`.
#[inline]
pub fn saturate_i16(x: i32) -> i16 {
    x.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16
}

/// Reads a little-endian `i32` from a 4-byte chunk (missing bytes read as zero; callers pass
/// chunks from `chunks_exact(4)`).
#[inline(always)]
pub(crate) fn le_i32(b: &[u8]) -> i32 {
    // The slice pattern is one length check and one word load; a byte-copy loop was ~16
    // instructions at the firmware's opt-level "s", paid twice per output row.
    if let [b0, b1, b2, b3, ..] = b {
        return i32::from_le_bytes([*b0, *b1, *b2, *b3]);
    }
    let mut a = [0u8; 4];
    for (dst, src) in a.iter_mut().zip(b) {
        *dst = *src;
    }
    i32::from_le_bytes(a)
}

#[inline]
fn first(b: &[u8]) -> u8 {
    b.first().copied().unwrap_or(0)
}

#[inline]
fn second(b: &[u8]) -> u8 {
    b.get(1).copied().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// f64 reference for the real product `x · m · 2^(s−31)`.
    fn exact(x: i32, m: i32, s: i8) -> f64 {
        f64::from(x) * f64::from(m) * 2f64.powi(i32::from(s) - 31)
    }

    #[test]
    fn mbqm_matches_tflite_examples() {
        // 0.5 · 2^0 = 0.5: 3 → 1.5 → 2. The reference's negative nudge `1 − 2^30` followed by
        // truncation sends the tie −1.5 to −1 (bit-exact with TFLite, asymmetric at ties).
        assert_eq!(multiply_by_quantized_multiplier(3, 1 << 30, 0), 2);
        assert_eq!(multiply_by_quantized_multiplier(-3, 1 << 30, 0), -1);
        assert_eq!(multiply_by_quantized_multiplier(-5, 1 << 30, 0), -2);
        // 0.75 · 2^-2 = 0.1875: 100 → 18.75 → 19.
        assert_eq!(multiply_by_quantized_multiplier(100, 3 << 29, -2), 19);
        // left shift: 0.5 · 2^3 = 4.
        assert_eq!(multiply_by_quantized_multiplier(7, 1 << 30, 3), 28);
    }

    #[test]
    fn mbqm_error_within_one_lsb_on_a_grid() {
        let multipliers = [1 << 30, (1 << 30) + 12345, 0x5a5a_5a5a, i32::MAX];
        for &m in &multipliers {
            for s in -31i8..=8 {
                for x in (-70_000i32..70_000).step_by(997) {
                    let r = multiply_by_quantized_multiplier(x, m, s);
                    let e = exact(x, m, s);
                    if e.abs() < 2.0e9 {
                        assert!((f64::from(r) - e).abs() <= 1.0, "x={x} m={m} s={s} r={r} e={e}");
                        if s >= 0 {
                            assert!((f64::from(r) - e).abs() <= 0.5 + 1e-9);
                        }
                    }
                }
            }
        }
    }

    /// The reference implementation the fast paths must equal: TFLite's, in `i64` throughout.
    fn reference_mbqm(x: i32, multiplier: i32, shift: i8) -> i32 {
        let shift = shift.clamp(-31, 31);
        let left = u32::from(shift.max(0).unsigned_abs());
        let right = u32::from(shift.min(0).unsigned_abs());
        let shifted = saturate_i32(i64::from(x) << left);
        let high = saturating_rounding_doubling_high_mul(shifted, multiplier);
        let e = right.min(31);
        let xx = i64::from(high);
        let mask = (1i64 << e) - 1;
        let remainder = xx & mask;
        let threshold = (mask >> 1) + i64::from(xx < 0);
        ((xx >> e) + i64::from(remainder > threshold)) as i32
    }

    #[test]
    fn fast_requantization_is_bit_exact_with_the_reference() {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let edges = [0, 1, -1, 2, -2, i32::MAX, i32::MIN, i32::MIN + 1, 1 << 30, -(1 << 30), 12345, -12345];
        let mults = [1 << 30, i32::MAX, i32::MIN, -1, 0, 1, (1 << 30) + 1, 0x5a5a_5a5a];
        for shift in -33i8..=33 {
            for &x in &edges {
                for &m in &mults {
                    assert_eq!(multiply_by_quantized_multiplier(x, m, shift), reference_mbqm(x, m, shift));
                }
            }
            for _ in 0..if cfg!(miri) { 20 } else { 20_000 } {
                let (x, m) = ((next() as i32) >> (next() % 32), next() as i32);
                assert_eq!(
                    multiply_by_quantized_multiplier(x, m, shift),
                    reference_mbqm(x, m, shift),
                    "{x} {m} {shift}"
                );
            }
        }
    }

    #[test]
    fn wide_multiply_from_halves_is_exact() {
        let edges = [0, 1, -1, 0xFFFF, 0x10000, -0x10000, i32::MAX, i32::MIN, i32::MIN + 1, 0x7FFF_0001];
        for &a in &edges {
            for &b in &edges {
                assert_eq!(mul_wide_halves(a, b), i64::from(a) * i64::from(b), "{a} {b}");
            }
        }
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..if cfg!(miri) { 100 } else { 100_000 } {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let (a, b) = (s as i32, (s >> 32) as i32);
            assert_eq!(mul_wide_halves(a, b), i64::from(a) * i64::from(b));
        }
    }

    #[test]
    fn rounding_divide_rounds_half_away_from_zero() {
        assert_eq!(rounding_divide_by_pot(5, 1), 3);
        assert_eq!(rounding_divide_by_pot(-5, 1), -3);
        assert_eq!(rounding_divide_by_pot(4, 1), 2);
        assert_eq!(rounding_divide_by_pot(-7, 2), -2);
        assert_eq!(rounding_divide_by_pot(i32::MIN, 31), -1);
        assert_eq!(rounding_divide_by_pot(i32::MAX, 31), 1);
    }

    #[test]
    fn high_mul_saturates_only_at_min_min() {
        assert_eq!(saturating_rounding_doubling_high_mul(i32::MIN, i32::MIN), i32::MAX);
        assert_eq!(saturating_rounding_doubling_high_mul(i32::MIN, i32::MAX), -i32::MAX);
        assert_eq!(saturating_rounding_doubling_high_mul(1 << 30, 1 << 30), 1 << 29);
    }

    #[test]
    fn requantize_clamps_to_documented_ranges() {
        assert_eq!(requantize_i8(1_000_000, 1 << 30, 0, 0, -128), 127);
        assert_eq!(requantize_i8(-1_000_000, 1 << 30, 0, 0, -128), -128);
        // fused ReLU: the lower bound is the zero point
        assert_eq!(requantize_i8(-10, 1 << 30, 0, -100, -100), -100);
        assert_eq!(requantize_i16(1 << 20, 1 << 30, 0), i16::MAX);
        assert_eq!(requantize_i16(-(1 << 20), 1 << 30, 0), i16::MIN);
    }

    #[test]
    fn dot_is_exact() {
        let psi: [i16; 3] = [i16::MIN, i16::MAX, -7];
        let w: [i16; 3] = [i16::MIN, i16::MIN, 3];
        let bytes: std::vec::Vec<u8> = psi.iter().flat_map(|p| p.to_le_bytes()).collect();
        let want = (-32768i64) * -32768 + 32767 * -32768 + -21;
        assert_eq!(dot_q(&bytes, &w), want);
    }
}
