//! Which task a universal network acts on while it collects data.
//!
//! With the default, [`Behaviour::Train`], every episode acts by ε-greedy GPI over the training
//! tasks seen so far, evaluated at the current training task, as SF-DQN collects. Then no action
//! of π_z is ever taken for a z away from the training one-hots, and ψ̂(·, ·, z) at such a z
//! is learned entirely off-policy.
//!
//! USFA as Borsa et al. (2019) train it acts with its own z. Each episode draws a behaviour
//! task z and acts ε-greedily by GPI over `C = {z} ∪ {w_0 … w_i}` evaluated at z. Every
//! transition stores all 12 features, so every z's reward is known and the replay serves every
//! z alike. The mix was fixed before any test return was looked at:
//!
//! - **p_behaviour_train** (½) of the episodes act on the current training task, as before, so
//!   the training tasks' data and learning curves stay comparable;
//! - the rest act on a drawn z:
//!   - [`Behaviour::Dz`]: z from D_z's sparse signed part, with the clean variant's exclusion
//!     when it is set. Then the data cover the tasks that the updates train on.
//!   - [`Behaviour::Around`] (the paper's variant): `z = w_i + σ·N(0, I)`, normalized to unit
//!     length (a greedy policy depends on z's direction only), σ = `around_std` (the paper's
//!     variance 0.1, σ ≈ 0.32). It is redrawn like D_z's draws when the clean exclusion is set.
//!
//! The draw happens at the episode's first step, from the run's one random stream. A resumed run
//! restarts its episode and draws again, exactly where an uninterrupted run draws, since
//! checkpoints fall on episode boundaries.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::dz::{max_test_cosine, UsfaConfig};
use crate::reacher::config::FEATURES;

/// The behaviour's task distribution (`usfa.behaviour`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Behaviour {
    /// GPI over the training tasks at the current one, every episode (the default).
    #[default]
    Train,
    /// Some episodes on a z from D_z's sparse signed part.
    Dz,
    /// Some episodes on a z drawn around the current training task (Borsa et al.).
    Around,
}

impl Behaviour {
    /// Whether this is the default, which a config omits.
    pub fn is_train(&self) -> bool {
        *self == Behaviour::Train
    }
}

/// The default share of episodes on the current training task.
pub fn default_p_behaviour_train() -> f64 {
    0.5
}

/// The default σ of [`Behaviour::Around`]: the paper's variance 0.1.
pub fn default_around_std() -> f64 {
    0.1f64.sqrt()
}

impl UsfaConfig {
    /// Checks the behaviour's fields, naming the first bad one.
    pub fn validate_behaviour(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.p_behaviour_train) {
            return Err(format!("usfa.p_behaviour_train = {} is outside [0, 1]", self.p_behaviour_train));
        }
        if !(self.around_std.is_finite() && self.around_std > 0.0) {
            return Err(format!("usfa.around_std = {} must be positive", self.around_std));
        }
        Ok(())
    }

    /// The task of the episode that starts now on training task `w_i`: `None` to act on `w_i`
    /// itself, or a drawn z. Draws nothing from `rng` with the default behaviour, so runs of
    /// earlier configs repeat exactly.
    pub fn behaviour_task(&self, w_i: &[f64], rng: &mut impl Rng) -> Option<Vec<f64>> {
        if self.behaviour.is_train() || rng.random::<f64>() < self.p_behaviour_train {
            return None;
        }
        if self.behaviour == Behaviour::Dz {
            return Some(self.sample_sparse(rng));
        }
        loop {
            let z = around(w_i, self.around_std, rng);
            match self.exclude_test_cosine {
                Some(c) if max_test_cosine(&z) > c => continue,
                _ => return Some(z),
            }
        }
    }
}

/// `w + σ·N(0, I)` scaled to unit length (redrawn in the measure-zero case of a zero vector).
fn around(w: &[f64], std: f64, rng: &mut impl Rng) -> Vec<f64> {
    loop {
        let z: Vec<f64> =
            (0..FEATURES).map(|k| w.get(k).copied().unwrap_or(0.0) + std * super::dz::normal(rng)).collect();
        let norm = z.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > 0.0 {
            return z.iter().map(|v| v / norm).collect();
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::deep::method::one_hot;

    fn cfg(behaviour: Behaviour) -> UsfaConfig {
        UsfaConfig { behaviour, ..UsfaConfig::default() }
    }

    #[test]
    fn the_default_behaviour_draws_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let before = rng.get_word_pos();
        for _ in 0..100 {
            assert_eq!(cfg(Behaviour::Train).behaviour_task(&one_hot(0), &mut rng), None);
        }
        assert_eq!(rng.get_word_pos(), before, "the default leaves the stream untouched");
    }

    #[test]
    fn half_the_episodes_act_on_a_drawn_unit_z() {
        for b in [Behaviour::Dz, Behaviour::Around] {
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let n = 10_000;
            let drawn: Vec<Vec<f64>> =
                (0..n).filter_map(|_| cfg(b).behaviour_task(&one_hot(2), &mut rng)).collect();
            let share = drawn.len() as f64 / n as f64;
            assert!((share - 0.5).abs() < 0.02, "{b:?}: {share} of episodes on a drawn z");
            for z in &drawn {
                let norm = z.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!((norm - 1.0).abs() < 1e-12, "{b:?}: |z| = {norm}");
            }
            if b == Behaviour::Around {
                // Around w = e_2 with σ² = 0.1 over 12 features: E[z_2] ≈ 1/√(1 + 1.2) ≈ 0.67
                // (1 + noise, over a norm of about √(1 + 12σ²)); every other mean is 0.
                let m2 = drawn.iter().map(|z| z[2]).sum::<f64>() / drawn.len() as f64;
                let m5 = drawn.iter().map(|z| z[5]).sum::<f64>() / drawn.len() as f64;
                assert!((0.6..0.75).contains(&m2), "mean z_2 = {m2}");
                assert!(m5.abs() < 0.02, "mean z_5 = {m5}");
            } else {
                let support = drawn.iter().map(|z| z.iter().filter(|v| **v != 0.0).count()).max();
                assert!(support <= Some(4), "sparse draws: support {support:?}");
            }
        }
    }

    #[test]
    fn the_clean_exclusion_holds_for_both_draws() {
        for b in [Behaviour::Dz, Behaviour::Around] {
            let c = UsfaConfig { exclude_test_cosine: Some(0.9), p_behaviour_train: 0.0, ..cfg(b) };
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            for _ in 0..5000 {
                // Around a test one-hot (the worst case), every draw must still be redrawn clean.
                let z = c.behaviour_task(&one_hot(8), &mut rng).unwrap_or_default();
                assert!(max_test_cosine(&z) <= 0.9, "{b:?}: {z:?}");
            }
        }
    }

    #[test]
    fn bad_behaviour_fields_are_named() {
        let e =
            UsfaConfig { p_behaviour_train: -0.1, ..UsfaConfig::default() }.validate_behaviour().unwrap_err();
        assert!(e.contains("usfa.p_behaviour_train = -0.1"), "{e}");
        let e = UsfaConfig { around_std: 0.0, ..UsfaConfig::default() }.validate_behaviour().unwrap_err();
        assert!(e.contains("usfa.around_std = 0"), "{e}");
    }
}
