//! D_z, the distribution a universal network's training draws its task vectors z from.
//!
//! **D_z**, fixed before any test result was looked at: with probability `p_train` (½) one of
//! the four training one-hots; otherwise a sparse signed unit vector: a support of 1 to
//! `max_support` (4) of the 12 features drawn uniformly, standard normal entries on it, scaled
//! to unit length. Why: the training tasks keep the source policies' SFs as good as SF-DQN's
//! (GPI over C ⊇ {w_j} then cannot fall below the sources), and sparse signed mixtures cover
//! what a reacher task is — reach some targets, avoid others — including single targets, since
//! a greedy policy depends on z's direction only. The **clean variant**
//! (`exclude_test_cosine = 0.9`) redraws every z within cosine 0.9 of a test one-hot, so no
//! test task is trained under another name.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::behaviour::{default_around_std, default_p_behaviour_train, Behaviour};
use crate::reacher::config::{FEATURES, TEST_TARGETS};

/// The `[usfa]` table of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UsfaConfig {
    /// Task vectors drawn for each transition of a minibatch.
    #[serde(default = "default_z_per_sample")]
    pub z_per_sample: usize,
    /// Probability that a drawn z is one of the training tasks.
    #[serde(default = "default_p_train")]
    pub p_train: f64,
    /// The most nonzero entries of a sparse z.
    #[serde(default = "default_max_support")]
    pub max_support: usize,
    /// Redraw any sparse z whose cosine with a test one-hot exceeds this (the clean variant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exclude_test_cosine: Option<f64>,
    /// The task the data are collected on ([`super::behaviour`]).
    #[serde(default, skip_serializing_if = "Behaviour::is_train")]
    pub behaviour: Behaviour,
    /// With a drawn behaviour: the share of episodes on the current training task.
    #[serde(default = "default_p_behaviour_train")]
    pub p_behaviour_train: f64,
    /// σ of [`Behaviour::Around`]'s draws.
    #[serde(default = "default_around_std")]
    pub around_std: f64,
}

fn default_z_per_sample() -> usize {
    4
}

fn default_p_train() -> f64 {
    0.5
}

fn default_max_support() -> usize {
    4
}

impl Default for UsfaConfig {
    fn default() -> Self {
        UsfaConfig {
            z_per_sample: default_z_per_sample(),
            p_train: default_p_train(),
            max_support: default_max_support(),
            exclude_test_cosine: None,
            behaviour: Behaviour::Train,
            p_behaviour_train: default_p_behaviour_train(),
            around_std: default_around_std(),
        }
    }
}

impl UsfaConfig {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if self.z_per_sample == 0 {
            return Err("usfa.z_per_sample must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.p_train) {
            return Err(format!("usfa.p_train = {} is outside [0, 1]", self.p_train));
        }
        if !(1..=FEATURES).contains(&self.max_support) {
            return Err(format!("usfa.max_support = {} is outside 1..={FEATURES}", self.max_support));
        }
        self.validate_behaviour()?;
        if let Some(c) = self.exclude_test_cosine {
            // Below 1/√12 every direction is within reach of some one-hot and nothing is left.
            if !(0.3..1.0).contains(&c) {
                return Err(format!("usfa.exclude_test_cosine = {c} is outside [0.3, 1)"));
            }
        }
        Ok(())
    }

    /// One task vector from D_z; `train` are the training tasks.
    pub fn sample(&self, train: &[Vec<f64>], rng: &mut impl Rng) -> Vec<f64> {
        if !train.is_empty() && rng.random::<f64>() < self.p_train {
            return train[rng.random_range(0..train.len())].clone();
        }
        self.sample_sparse(rng)
    }

    /// A task vector from D_z's sparse signed part (with the clean variant's exclusion).
    pub fn sample_sparse(&self, rng: &mut impl Rng) -> Vec<f64> {
        loop {
            let z = sparse_unit(self.max_support, rng);
            match self.exclude_test_cosine {
                Some(c) if max_test_cosine(&z) > c => continue,
                _ => return z,
            }
        }
    }
}

/// A unit vector with a uniformly drawn support of 1..=`max_support` features and standard
/// normal entries on it.
fn sparse_unit(max_support: usize, rng: &mut impl Rng) -> Vec<f64> {
    let k = rng.random_range(1..=max_support);
    let mut z = [0.0; FEATURES];
    let mut chosen = 0;
    while chosen < k {
        let i = rng.random_range(0..FEATURES);
        if z[i] == 0.0 {
            z[i] = normal(rng);
            chosen += 1;
        }
    }
    let norm = z.iter().map(|v| v * v).sum::<f64>().sqrt();
    z.iter().map(|v| v / norm).collect()
}

/// A standard normal draw (Box–Muller), never exactly 0.
pub(super) fn normal(rng: &mut impl Rng) -> f64 {
    loop {
        let u1: f64 = rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        let v = (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        if v != 0.0 {
            return v;
        }
    }
}

/// The largest cosine between `z` and a (positive) test one-hot.
pub fn max_test_cosine(z: &[f64]) -> f64 {
    let norm = z.iter().map(|v| v * v).sum::<f64>().sqrt();
    TEST_TARGETS.iter().map(|&k| z[k] / norm).fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::deep::method::one_hot;
    use crate::reacher::config::TRAIN_TARGETS;

    fn train() -> Vec<Vec<f64>> {
        TRAIN_TARGETS.iter().map(|&k| one_hot(k)).collect()
    }

    #[test]
    fn the_draws_follow_the_documented_mixture() {
        let cfg = UsfaConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let (mut trained, mut supports) = (0, [0usize; FEATURES + 1]);
        let mut single_test = 0;
        for _ in 0..n {
            let z = cfg.sample(&train(), &mut rng);
            let norm: f64 = z.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-12, "every z has unit length, {norm}");
            if train().contains(&z) {
                trained += 1;
                continue;
            }
            let support = z.iter().filter(|v| **v != 0.0).count();
            supports[support] += 1;
            if support == 1 && max_test_cosine(&z) > 0.99 {
                single_test += 1;
            }
        }
        // ½ training one-hots (plus the rare sparse draw equal to one: a positive single
        // support on a training target, 1/4 · 1/2 · 4/12 of the sparse half).
        let p = trained as f64 / n as f64;
        assert!((p - (0.5 + 0.5 * 0.25 * 0.5 * 4.0 / 12.0)).abs() < 0.015, "trained share {p}");
        // Supports 1..4 equally likely (the single supports on training targets counted above).
        for (k, &count) in supports.iter().enumerate().skip(2).take(3) {
            let share = count as f64 / n as f64;
            assert!((share - 0.125).abs() < 0.012, "support {k}: {share}");
        }
        assert_eq!(supports[5..].iter().sum::<usize>(), 0, "no support above max_support");
        // The headline D_z does hold the test one-hots (a positive single support on one of the
        // 8 test targets: 1/2 · 1/4 · 1/2 · 8/12 of all draws).
        let share = single_test as f64 / n as f64;
        assert!((share - 0.5 * 0.25 * 0.5 * 8.0 / 12.0).abs() < 0.01, "test one-hots {share}");
    }

    #[test]
    fn the_clean_variant_never_draws_near_a_test_one_hot() {
        let cfg = UsfaConfig { exclude_test_cosine: Some(0.9), ..UsfaConfig::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut nearest: f64 = -1.0;
        for _ in 0..20_000 {
            let z = cfg.sample(&train(), &mut rng);
            let c = max_test_cosine(&z);
            assert!(c <= 0.9, "{z:?} is within cosine {c} of a test one-hot");
            nearest = nearest.max(c);
        }
        // It excludes only what it says: draws come right up to the limit.
        assert!(nearest > 0.85, "the closest draw has cosine {nearest}");
    }

    #[test]
    fn bad_fields_are_named() {
        let bad = [
            (UsfaConfig { z_per_sample: 0, ..UsfaConfig::default() }, "usfa.z_per_sample"),
            (UsfaConfig { p_train: 1.5, ..UsfaConfig::default() }, "usfa.p_train = 1.5"),
            (UsfaConfig { max_support: 13, ..UsfaConfig::default() }, "usfa.max_support = 13"),
            (
                UsfaConfig { exclude_test_cosine: Some(0.1), ..UsfaConfig::default() },
                "exclude_test_cosine = 0.1",
            ),
        ];
        for (cfg, want) in bad {
            let err = cfg.validate().unwrap_err();
            assert!(err.contains(want), "{err}");
        }
    }
}
