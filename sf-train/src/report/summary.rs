//! A method's scores over seeds × test targets, and their aggregates: the tables' mean over
//! seeds of the per-seed mean ± sample sd, the per-target means, and the IQM with its
//! stratified-bootstrap interval.

use serde::{Deserialize, Serialize};

use super::bootstrap::{stratified_interval, Interval};
use super::iqm::iqm;

/// One seed × target score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Seed.
    pub seed: u64,
    /// Target index.
    pub target: usize,
    /// The normalized score.
    pub value: f64,
}

/// The aggregates of one method on one scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Per seed (ascending): the mean over its targets.
    pub per_seed: Vec<(u64, f64)>,
    /// Mean of the per-seed means (the tables' `mean`).
    pub mean: f64,
    /// Their sample standard deviation (the tables' `std`; 0 with one seed).
    pub sd: f64,
    /// Per target (ascending): the mean over its seeds.
    pub per_target: Vec<(usize, f64)>,
    /// The IQM of the pooled scores with its 95 % stratified-bootstrap interval.
    pub iqm: Interval,
}

/// The mean of `xs` (NaN for none).
fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// The distinct keys of `scores` in ascending order.
fn keys<K: Ord + Copy>(scores: &[Score], key: impl Fn(&Score) -> K) -> Vec<K> {
    let mut k: Vec<K> = scores.iter().map(key).collect();
    k.sort();
    k.dedup();
    k
}

/// Aggregates `scores`, the interval from `reps` stratified resamples (seeds within each
/// target) of a ChaCha8 stream seeded with `seed`.
pub fn aggregate(scores: &[Score], reps: usize, seed: u64) -> Aggregate {
    let per_seed: Vec<(u64, f64)> = keys(scores, |s| s.seed)
        .into_iter()
        .map(|k| (k, mean(&scores.iter().filter(|s| s.seed == k).map(|s| s.value).collect::<Vec<_>>())))
        .collect();
    let means: Vec<f64> = per_seed.iter().map(|p| p.1).collect();
    let m = mean(&means);
    let n = means.len() as f64;
    // As `reacher results`: the n − 1 denominator, and no spread (0) for one seed.
    let sd = (means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let targets = keys(scores, |s| s.target);
    let strata: Vec<Vec<f64>> =
        targets.iter().map(|&t| scores.iter().filter(|s| s.target == t).map(|s| s.value).collect()).collect();
    let per_target = targets.iter().zip(&strata).map(|(&t, v)| (t, mean(v))).collect();
    Aggregate { per_seed, mean: m, sd, per_target, iqm: stratified_interval(&strata, iqm, reps, 0.95, seed) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two seeds × two targets, by hand: seed 0 scores 1, 3; seed 1 scores 2, 6.
    #[test]
    fn the_means_are_the_tables() {
        let s = |seed, target, value| Score { seed, target, value };
        let scores = [s(0, 4, 1.0), s(0, 5, 3.0), s(1, 4, 2.0), s(1, 5, 6.0)];
        let a = aggregate(&scores, 100, 0);
        assert_eq!(a.per_seed, vec![(0, 2.0), (1, 4.0)]);
        assert_eq!(a.mean, 3.0);
        // sd of {2, 4} with n − 1: √2.
        assert!((a.sd - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(a.per_target, vec![(4, 1.5), (5, 4.5)]);
        // IQM of 1 2 3 6: cut 1 each end → (2 + 3) / 2.
        assert_eq!(a.iqm.point, 2.5);
        assert!(a.iqm.lo <= 2.5 && a.iqm.hi >= 2.5);
        let one = aggregate(&scores[..2], 10, 0);
        assert_eq!((one.mean, one.sd), (2.0, 0.0));
    }

    /// The `mean` and `std` of `results/plain-5seeds/reacher-transfer.json`, recomputed from
    /// its rows' `normalized_gpi`.
    #[test]
    fn it_reproduces_a_published_tables_summary() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../results/plain-5seeds/reacher-transfer.json");
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_default()).unwrap_or_default();
        let scores: Vec<Score> = doc["rows"]
            .as_array()
            .map(|rows| {
                rows.iter()
                    .map(|r| Score {
                        seed: r["seed"].as_u64().unwrap_or(u64::MAX),
                        target: r["target"].as_u64().unwrap_or(0) as usize,
                        value: r["normalized_gpi"].as_f64().unwrap_or(f64::NAN),
                    })
                    .collect()
            })
            .unwrap_or_default();
        assert_eq!(scores.len(), 40);
        let a = aggregate(&scores, 200, 0);
        let want = (doc["mean"].as_f64().unwrap_or(f64::NAN), doc["std"].as_f64().unwrap_or(f64::NAN));
        assert!((a.mean - want.0).abs() < 1e-12 && (a.sd - want.1).abs() < 1e-12, "{a:?} vs {want:?}");
        assert_eq!(a.per_target.len(), 8);
    }
}
