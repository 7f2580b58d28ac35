//! The interquartile mean (IQM) of Agarwal et al. 2021, as rliable computes it.
//!
//! rliable's `metrics.aggregate_iqm` is `scipy.stats.trim_mean(scores, proportiontocut=0.25,
//! axis=None)` over the pooled run × task scores. SciPy's `trim_mean` has no fractional
//! weights: it sorts, cuts `int(0.25·n)` values (rounded down) from each end and averages the
//! rest. That is followed here exactly, so for n not divisible by 4 the IQM is a plain mean of
//! `n − 2·⌊n/4⌋` middle values (for n = 5: the middle 3), not a weighted 50 %.

/// SciPy's `trim_mean(xs, proportion)`: the mean of the sorted values after cutting
/// `⌊proportion·n⌋` from each end; NaN for no values or a proportion outside [0, 0.5).
pub fn trim_mean(xs: &[f64], proportion: f64) -> f64 {
    if xs.is_empty() || !(0.0..0.5).contains(&proportion) {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    // SciPy: `lowercut = int(proportiontocut * nobs)`, then `v[lowercut:nobs - lowercut]`.
    let cut = (proportion * v.len() as f64) as usize;
    let kept = &v[cut..v.len() - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// The IQM: [`trim_mean`] at 0.25.
pub fn iqm(xs: &[f64]) -> f64 {
    trim_mean(xs, 0.25)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_values_keep_the_middle_four() {
        // Sorted: 1 2 3 4 5 6 7 100; cut 2 each end: (3 + 4 + 5 + 6) / 4.
        let xs = [7.0, 1.0, 100.0, 3.0, 5.0, 2.0, 6.0, 4.0];
        assert_eq!(iqm(&xs), 4.5);
    }

    /// n not divisible by 4, against `scipy.stats.trim_mean(x, 0.25)` by hand: n = 10 cuts
    /// int(2.5) = 2 from each end, n = 5 cuts 1, n = 3 cuts none.
    #[test]
    fn other_sizes_cut_as_scipy_does() {
        let ten = [10.0, 0.0, 9.0, 1.0, 8.0, 2.0, 7.0, 3.0, 6.0, -50.0];
        // Sorted −50 0 1 2 3 6 7 8 9 10 → 1 2 3 6 7 8: 27 / 6.
        assert_eq!(iqm(&ten), 4.5);
        assert_eq!(iqm(&[5.0, 1.0, 4.0, 2.0, 3.0]), 3.0);
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
        // scipy.stats.trim_mean([0.1, 0.9, 0.3, 0.7, 0.5, 2.0, -1.0], 0.25) = 0.5 (cuts 1).
        assert!((iqm(&[0.1, 0.9, 0.3, 0.7, 0.5, 2.0, -1.0]) - 0.5).abs() < 1e-15);
        assert!(iqm(&[]).is_nan());
        assert!(trim_mean(&[1.0], 0.5).is_nan());
    }

    /// 40 values (5 seeds × 8 targets, the tables' size): the mean of the sorted 11th–30th.
    #[test]
    fn forty_values_by_brute_force() {
        let xs: Vec<f64> =
            (0..40).map(|i| ((i * 17) % 40) as f64 * 0.1 + if i == 3 { 9.0 } else { 0.0 }).collect();
        let mut s = xs.clone();
        s.sort_by(f64::total_cmp);
        let want = s[10..30].iter().sum::<f64>() / 20.0;
        assert_eq!(iqm(&xs), want);
    }
}
