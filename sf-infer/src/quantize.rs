//! Host-side conversion from reals to the fixed-point formats of [`crate::fixed`] (feature `std`).
//!
//! The trainer and the tests use these, so float → fixed rounding is defined once, here.

use crate::error::{Error, Result};
use crate::fixed::{MAX_FRAC_BITS, SHIFT_MAX, SHIFT_MIN};

/// Rounds `x · 2^frac_bits` to the nearest int16 (ties away from zero).
///
/// Error: ≤ `2^-(frac_bits+1)` when in range. Out of range values **saturate** to
/// `i16::MIN`/`i16::MAX` (pick `frac_bits` with [`frac_bits_for`] to avoid that).
/// NaN or ±∞ gives [`Error::NonFinite`].
pub fn to_fixed_i16(x: f64, frac_bits: u8) -> Result<i16> {
    if !x.is_finite() {
        return Err(Error::NonFinite);
    }
    let scaled = (x * f64::from(1u32 << frac_bits.min(MAX_FRAC_BITS))).round();
    Ok(scaled.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16)
}

/// The real value of a raw fixed-point number with `frac_bits` fractional bits.
pub fn from_fixed(raw: i64, frac_bits: u8) -> f64 {
    raw as f64 / (1u64 << frac_bits.min(62)) as f64
}

/// The most fractional bits (at most 15) for which every value of magnitude ≤ `max_abs` fits an
/// int16 without saturation. Returns 0 when even that saturates, and for NaN.
pub fn frac_bits_for(max_abs: f64) -> u8 {
    (0..=MAX_FRAC_BITS)
        .rev()
        .find(|&f| (max_abs.abs() * f64::from(1u32 << f)).round() <= f64::from(i16::MAX))
        .unwrap_or(0)
}

/// Encodes a positive real multiplier `M` as `(multiplier, shift)` with
/// `M ≈ multiplier · 2^(shift − 31)` and `multiplier ∈ [2^30, 2^31)`: TFLite's
/// `QuantizeMultiplier`.
///
/// Relative error ≤ `2^-31`. Errors: [`Error::NonFinite`] for NaN/∞, and
/// [`Error::InvalidRequantization`] for `M ≤ 0` or a shift outside
/// [`SHIFT_MIN`]`..=`[`SHIFT_MAX`].
pub fn quantize_multiplier(real: f64) -> Result<(i32, i8)> {
    if !real.is_finite() {
        return Err(Error::NonFinite);
    }
    if real <= 0.0 {
        return Err(Error::InvalidRequantization);
    }
    // real = q · 2^e with q in [0.5, 1).
    let mut e = real.log2().floor() as i32 + 1;
    let mut q = real / 2f64.powi(e);
    // log2 can be off by one ulp at powers of two; normalize.
    while q >= 1.0 {
        q /= 2.0;
        e += 1;
    }
    while q < 0.5 {
        q *= 2.0;
        e -= 1;
    }
    let mut m = (q * 2f64.powi(31)).round() as i64;
    if m == 1i64 << 31 {
        m /= 2;
        e += 1;
    }
    if e < i32::from(SHIFT_MIN) || e > i32::from(SHIFT_MAX) {
        return Err(Error::InvalidRequantization);
    }
    Ok((m as i32, e as i8))
}

/// The real value of an encoded multiplier: `multiplier · 2^(shift − 31)`.
pub fn multiplier_value(multiplier: i32, shift: i8) -> f64 {
    f64::from(multiplier) * 2f64.powi(i32::from(shift) - 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_roundtrip_within_half_lsb() {
        for &x in &[0.0, 1.0, -1.0, 0.73, 1.47, -3.999, 11.64] {
            let f = 11;
            let r = to_fixed_i16(x, f).unwrap_or(0);
            assert!((from_fixed(r.into(), f) - x).abs() <= 2f64.powi(-(i32::from(f) + 1)));
        }
    }

    #[test]
    fn saturates_and_rejects_nan() {
        assert_eq!(to_fixed_i16(1e9, 4), Ok(i16::MAX));
        assert_eq!(to_fixed_i16(-1e9, 4), Ok(i16::MIN));
        assert_eq!(to_fixed_i16(f64::NAN, 4), Err(Error::NonFinite));
    }

    #[test]
    fn frac_bits_are_maximal() {
        assert_eq!(frac_bits_for(0.9), 15);
        assert_eq!(frac_bits_for(1.0), 14); // 1.0 · 2^15 = 32768 overflows
        assert_eq!(frac_bits_for(10.0), 11);
        assert_eq!(frac_bits_for(40_000.0), 0);
    }

    #[test]
    fn multiplier_encoding_is_accurate() {
        for &real in &[1e-9, 0.001, 0.25, 0.5, 0.75, 1.0, 3.3, 1000.0] {
            let (m, s) = quantize_multiplier(real).unwrap_or((0, 0));
            assert!(m >= 1 << 30);
            let back = multiplier_value(m, s);
            assert!(((back - real) / real).abs() <= 2f64.powi(-31), "{real} -> {back}");
        }
        assert_eq!(quantize_multiplier(0.0), Err(Error::InvalidRequantization));
        assert_eq!(quantize_multiplier(f64::INFINITY), Err(Error::NonFinite));
    }
}
