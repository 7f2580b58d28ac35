//! rliable's stratified bootstrap: a percentile interval for an aggregate of a run × task
//! score matrix, resampling the runs (here: seeds) with replacement independently within each
//! task (here: test target), the tasks themselves fixed (rliable's `task_bootstrap=False`).
//!
//! rliable draws `np.random.choice(num_runs, (num_runs, num_tasks))`, an independent run index
//! per cell, recomputes the aggregate on each resample, and takes the percentile interval of
//! `arch`'s bootstrap (NumPy's linear interpolation between order statistics). Each replicate
//! here draws, for each task in order, as many run indices as that task has runs, from one
//! seeded ChaCha8 stream, so an interval repeats given its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::baselines::episodes::quantile;

/// A point estimate with its bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The aggregate of the scores themselves.
    pub point: f64,
    /// Lower end of the percentile interval.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// The `confidence` (e.g. 0.95) percentile interval of `aggregate` over the pooled scores of
/// `strata` (one list of run scores per task), from `reps` stratified resamples drawn by a
/// ChaCha8 stream seeded with `seed`. NaN ends for no replicates or an empty task.
pub fn stratified_interval(
    strata: &[Vec<f64>],
    aggregate: impl Fn(&[f64]) -> f64,
    reps: usize,
    confidence: f64,
    seed: u64,
) -> Interval {
    let pooled: Vec<f64> = strata.iter().flatten().copied().collect();
    let point = aggregate(&pooled);
    if reps == 0 || strata.iter().any(|s| s.is_empty()) {
        return Interval { point, lo: f64::NAN, hi: f64::NAN };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sample = Vec::with_capacity(pooled.len());
    let replicates: Vec<f64> = (0..reps)
        .map(|_| {
            sample.clear();
            for runs in strata {
                sample.extend((0..runs.len()).map(|_| runs[rng.random_range(0..runs.len())]));
            }
            aggregate(&sample)
        })
        .collect();
    let tail = (1.0 - confidence) / 2.0;
    Interval { point, lo: quantile(&replicates, tail), hi: quantile(&replicates, 1.0 - tail) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::iqm::iqm;

    fn mean(xs: &[f64]) -> f64 {
        xs.iter().sum::<f64>() / xs.len() as f64
    }

    /// 5 seeds × 8 targets of spread-out scores.
    fn table() -> Vec<Vec<f64>> {
        (0..8)
            .map(|t| (0..5).map(|s| 0.8 + 0.03 * t as f64 + 0.05 * ((s * 7 + t * 3) % 5) as f64).collect())
            .collect()
    }

    #[test]
    fn the_interval_holds_the_point_estimate() {
        for seed in 0..5 {
            for agg in [iqm as fn(&[f64]) -> f64, mean] {
                let i = stratified_interval(&table(), agg, 2000, 0.95, seed);
                assert!(i.lo < i.point && i.point < i.hi, "{i:?}");
                assert!(i.hi - i.lo < 0.2, "{i:?}");
            }
        }
    }

    #[test]
    fn identical_seeds_give_a_zero_width_interval() {
        // Every seed scores the same on each target (targets differ): any resample is the table.
        let strata: Vec<Vec<f64>> = (0..8).map(|t| vec![0.5 + 0.1 * t as f64; 5]).collect();
        let i = stratified_interval(&strata, iqm, 500, 0.95, 3);
        assert_eq!((i.lo, i.hi), (i.point, i.point));
    }

    /// Resampling stays within each target: with one seed per target nothing can move, however
    /// different the targets are.
    #[test]
    fn targets_are_never_mixed() {
        let strata: Vec<Vec<f64>> = (0..8).map(|t| vec![t as f64 * t as f64]).collect();
        let i = stratified_interval(&strata, mean, 200, 0.95, 1);
        assert_eq!((i.lo, i.hi), (i.point, i.point));
    }

    /// The mean's interval against a brute force: with 2 seeds on 1 target every resample is one
    /// of (a, a), (a, b), (b, a), (b, b) with probability 1/4 each, so the 95 % interval spans
    /// [a, b] and about half the replicates are the midpoint.
    #[test]
    fn two_runs_by_enumeration() {
        let i = stratified_interval(&[vec![1.0, 3.0]], mean, 4000, 0.95, 9);
        assert_eq!((i.lo, i.point, i.hi), (1.0, 2.0, 3.0));
        let i = stratified_interval(&[vec![1.0, 3.0]], mean, 4000, 0.40, 9);
        assert_eq!((i.lo, i.hi), (2.0, 2.0), "the middle 40 % are all the midpoint");
    }

    #[test]
    fn it_repeats_given_the_seed() {
        let a = stratified_interval(&table(), iqm, 300, 0.95, 4);
        assert_eq!(a, stratified_interval(&table(), iqm, 300, 0.95, 4));
        assert_ne!(a, stratified_interval(&table(), iqm, 300, 0.95, 5));
        assert!(stratified_interval(&[vec![]], mean, 10, 0.95, 0).lo.is_nan());
    }
}
