//! The kernels against an independent reference: `Σ_i w_i·(x_i − zp_i)` in `i64`, from the
//! inputs in natural order, never through kernel order.

#![allow(clippy::indexing_slicing)]
extern crate std;
use super::*;
use proptest::prelude::*;
use std::vec::Vec;

/// The exact dot product of one row with the centred input, natural order.
fn reference(w: &[i32], x: &[i8], zp: &[i8]) -> i64 {
    w.iter().zip(x).zip(zp).map(|((&w, &x), &z)| i64::from(w) * (i64::from(x) - i64::from(z))).sum()
}

fn centred(x: &[i8], zp: &[i8]) -> Vec<i16> {
    let mut xt = std::vec![0i16; x.len()];
    center(x, ZeroPoint::PerElement(bytes(zp).as_slice()), &mut xt);
    xt
}

fn bytes(v: &[i8]) -> Vec<u8> {
    v.iter().map(|&b| b as u8).collect()
}

/// A row of int16 weights in natural order, permuted into kernel order.
fn to_kernel_order(v: &[i16]) -> Vec<i16> {
    (0..v.len()).map(|p| v[kernel_index(p, v.len())]).collect()
}

/// Checks every kernel on three rows of `cols` inputs.
fn check(w8: &[i8], w16: &[i16], x: &[i8], zp: &[i8]) {
    let cols = x.len();
    let xt = centred(x, zp);
    let w8b = bytes(w8);
    let acc = dot3_i8(&w8b, cols, &xt);
    let v: Vec<i16> = w16.chunks(cols.max(1)).flat_map(to_kernel_order).collect();
    let acc16 = dot3_i16(&v, cols, &xt);
    // The same int16 rows as the blob stores 16-bit heads: little-endian bytes in kernel order,
    // at an odd address as well as an even one (blob bytes carry no alignment).
    let mut vb: Vec<u8> = std::vec![0xA5];
    vb.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    let (odd, even) = (&vb[1..], vb[1..].to_vec());
    let acc_w16 = [dot3_w16(odd, cols, &xt), dot3_w16(&even, cols, &xt)];
    for r in 0..ROWS {
        let row8: Vec<i32> = w8[r * cols..(r + 1) * cols].iter().map(|&w| i32::from(w)).collect();
        let want8 = reference(&row8, x, zp);
        assert_eq!(i64::from(acc[r]), want8, "dot3_i8 row {r}, cols {cols}");
        assert_eq!(i64::from(dot1_i8(&w8b[r * cols..(r + 1) * cols], &xt)), want8, "dot1_i8, cols {cols}");
        let row16: Vec<i32> = w16[r * cols..(r + 1) * cols].iter().map(|&w| i32::from(w)).collect();
        let want16 = reference(&row16, x, zp);
        assert_eq!(i64::from(acc16[r]), want16, "dot3_i16 row {r}, cols {cols}");
        assert_eq!(i64::from(dot1_i16(&v[r * cols..(r + 1) * cols], &xt)), want16, "dot1_i16, cols {cols}");
        for acc in &acc_w16 {
            assert_eq!(i64::from(acc[r]), want16, "dot3_w16 row {r}, cols {cols}");
        }
        let row_bytes = &even[2 * r * cols..2 * (r + 1) * cols];
        assert_eq!(i64::from(dot1_w16(row_bytes, &xt)), want16, "dot1_w16, cols {cols}");
    }
}

#[test]
fn kernel_index_is_an_involution_that_only_swaps_within_full_groups() {
    for cols in 0..=13 {
        let mut seen = std::vec![false; cols];
        for i in 0..cols {
            let p = kernel_index(i, cols);
            assert_eq!(kernel_index(p, cols), i);
            assert_eq!(p / 4, i / 4);
            seen[p] = true;
            if i >= cols - cols % 4 {
                assert_eq!(p, i, "the tail stays in order");
            }
        }
        assert!(seen.iter().all(|&s| s));
    }
    assert_eq!([0, 1, 2, 3].map(|i| kernel_index(i, 4)), [0, 2, 1, 3]);
}

/// Every width up to 13 (full groups and every tail), with extreme values: the corners of
/// int8 and int16 weights and of x̃ = x − zp ∈ [−255, 255].
#[test]
fn exhaustive_small_widths_at_the_extremes() {
    let w8s = [i8::MIN, -1, 0, 1, i8::MAX];
    let w16s = [i16::MIN + 1, -1, 0, 1, i16::MAX];
    let xs = [(-128i8, 127i8), (127, -128), (0, 0), (5, -3)];
    for cols in 0..=13 {
        for (k, &(x, z)) in xs.iter().enumerate() {
            let n = ROWS * cols;
            let w8: Vec<i8> = (0..n).map(|i| w8s[(i + k) % w8s.len()]).collect();
            let w16: Vec<i16> = (0..n).map(|i| w16s[(i * 3 + k) % w16s.len()]).collect();
            let xv: Vec<i8> = (0..cols).map(|i| if i % 2 == 0 { x } else { z }).collect();
            let zp: Vec<i8> = (0..cols).map(|i| if i % 2 == 0 { z } else { x }).collect();
            check(&w8, &w16, &xv, &zp);
            // All weights at one extreme, all x̃ at ±255: the largest sums a row can reach.
            check(
                &std::vec![i8::MIN; n],
                &std::vec![i16::MAX; n],
                &std::vec![127; cols],
                &std::vec![-128; cols],
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(if cfg!(miri) { 8 } else { 512 }))]
    #[test]
    fn kernels_match_the_reference(
        cols in 0usize..80,
        seed in any::<u64>(),
    ) {
        let mut s = seed | 1;
        let mut next = move || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
        let n = ROWS * cols;
        let w8: Vec<i8> = (0..n).map(|_| next() as i8).collect();
        let w16: Vec<i16> = (0..n).map(|_| next() as i16).collect();
        let x: Vec<i8> = (0..cols).map(|_| next() as i8).collect();
        let zp: Vec<i8> = (0..cols).map(|_| next() as i8).collect();
        check(&w8, &w16, &x, &zp);
    }

    #[test]
    fn tensor_and_per_element_zero_points_centre_alike(x in proptest::collection::vec(any::<i8>(), 0..40), z in any::<i8>()) {
        let mut a = std::vec![0i16; x.len()];
        let mut b = std::vec![0i16; x.len()];
        center(&x, ZeroPoint::Tensor(z), &mut a);
        center(&x, ZeroPoint::PerElement(&std::vec![z as u8; x.len()]), &mut b);
        prop_assert_eq!(&a, &b);
        for (i, &xi) in x.iter().enumerate() {
            prop_assert_eq!(a[kernel_index(i, x.len())], i16::from(xi) - i16::from(z));
        }
    }
}
