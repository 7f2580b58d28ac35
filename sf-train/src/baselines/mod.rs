//! Baselines on the reacher, each on one task `w`: the continuous-action ones scored on the
//! episode starts of `reacher eval` (`sf-train reacher baseline`), the discrete references on
//! those of `reacher results` (`sf-train reacher references`).
//!
//! - [`model`]: the true simulator as a look-ahead: a world rebuilt at a raw state, which the
//!   tests show to be bit-identical to the running one.
//! - [`episodes`]: the evaluation harness: a [`episodes::Controller`] on the torque box, the
//!   evaluation episodes, the tip's distance over each episode's last steps, and `reacher
//!   eval`'s random policy on the same starts.
//! - [`greedy`]: one-step greedy on the true model over a fixed candidate set.
//! - [`mpc`]: CEM over a short horizon on the true model, replanned every step: the top of
//!   the scale.
//! - [`protocol`]: discrete planners scored on `reacher results`' own episodes and ε stream.
//! - [`discrete_mpc`]: CEM over sequences of the 9 discrete actions on the true model,
//!   replanned every step: the top of the discrete scale (`sf-train reacher references`).
//! - [`discrete_greedy`]: one-step greedy over the 9 discrete actions on the true model.
//! - [`references`]: the file `reacher references` writes, and one seed × target of it.
//! - [`td3`]: TD3 trained on the task with the DQN baseline's budget and widths.
//!
//! The planners know the simulator; TD3 and the SF methods learn from samples only.

pub mod discrete_greedy;
pub mod discrete_mpc;
pub mod episodes;
pub mod greedy;
pub mod model;
pub mod mpc;
pub mod protocol;
pub mod references;
pub mod td3;

use rand::Rng;

/// One standard normal draw (Box–Muller on two uniforms of `rng`; the sine half is dropped, so
/// every draw consumes exactly two uniforms and a stream's position is easy to reason about).
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    // 1 − u is in (0, 1], so the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gaussian_draws_have_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| super::gaussian(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let within = xs.iter().filter(|x| x.abs() < 1.0).count() as f64 / n as f64;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.02, "{mean} {var}");
        assert!((within - 0.6827).abs() < 0.005, "{within}");
    }
}
