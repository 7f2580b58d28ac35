//! Monte-Carlo values `Q^π(s0, a0) = E Σ_{t<H} γ^t r(s_t, a_t)` with 95 % intervals, for the
//! policies whose value has no closed form here (GPI is nonlinear in s), and as a check of the
//! closed forms for the linear ones.
//!
//! Rollout `i` of every policy draws its noise from ChaCha8 seeded with the spec's seed on
//! stream `i` (common random numbers: estimates of different policies share their noise, so
//! their differences are less noisy than each one). Gaussian draws are Box–Muller.

use nalgebra::DMatrix;
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::greedy::{gpi_boxed, gpi_unboxed, NotConcave};
use super::psi::System;
use super::quad::{phi_norm, ActionFamily, QuadForm};

/// How many rollouts, how long, from which seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MonteCarlo {
    /// Rollouts per estimate, at least 2.
    pub rollouts: usize,
    /// Steps per rollout H (the spec's default makes γ^H ≤ 1e-12).
    pub horizon: usize,
    /// Seed of the noise.
    pub seed: u64,
}

/// A policy to roll out from `(s0, a0)`: it picks `a_t` for `t ≥ 1`.
#[derive(Debug, Clone, Copy)]
pub enum Policy<'a> {
    /// `a = −K s`.
    Linear(&'a DMatrix<f64>),
    /// GPI over these `Q_j(s, ·)` on the box `[−1, 1]²`.
    GpiBoxed(&'a [ActionFamily]),
    /// GPI over these `Q_j(s, ·)` without a box.
    GpiUnboxed(&'a [ActionFamily]),
}

/// A mean with its 95 % normal interval `mean ± half_width`, `half_width = 1.96·sd/√N`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The sample mean.
    pub mean: f64,
    /// Half the width of the 95 % interval.
    pub half_width: f64,
}

impl Estimate {
    /// The estimate of `samples` (at least 2).
    pub fn of(samples: &[f64]) -> Estimate {
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let var = samples.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0).max(1.0);
        Estimate { mean, half_width: 1.96 * (var / n).sqrt() }
    }

    /// `|x − mean| ≤ half_width` (with rounding slack).
    pub fn contains(&self, x: f64) -> bool {
        (x - self.mean).abs() <= self.half_width + 1e-9 * (1.0 + x.abs())
    }
}

/// What the rollouts of one policy from one `(s0, a0)` measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measured {
    /// The value.
    pub value: Estimate,
    /// `max ‖φ(s_t, a_t)‖₂` over every step t < H of every rollout.
    pub phi_max: f64,
    /// Steps t ≥ 1 (over all rollouts) at which some watched gain's action `−K_j s_t` left the
    /// box `[−1, 1]^m`.
    pub watched_outside_box: usize,
}

/// A square root C of Σ (`C Cᵀ = Σ`), from its symmetric eigen-decomposition (Σ may be singular).
pub fn noise_root(cov: &DMatrix<f64>) -> DMatrix<f64> {
    let e = cov.clone().symmetric_eigen();
    let mut root = e.eigenvectors.clone();
    for (j, &l) in e.eigenvalues.iter().enumerate() {
        let sq = l.max(0.0).sqrt();
        root.column_mut(j).scale_mut(sq);
    }
    root
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

fn mat_vec(m: &[f64], cols: usize, v: &[f64], out: &mut [f64]) {
    for (i, o) in out.iter_mut().enumerate() {
        *o += m[i * cols..(i + 1) * cols].iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
    }
}

fn gaussians(rng: &mut ChaCha8Rng, out: &mut [f64]) {
    for pair in out.chunks_mut(2) {
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let th = std::f64::consts::TAU * u2;
        pair[0] = r * th.cos();
        if let Some(z) = pair.get_mut(1) {
            *z = r * th.sin();
        }
    }
}

/// Rolls `policy` out `mc.rollouts` times from `(s0, a0)` on `reward`, counting the steps at
/// which any of the `watch` gains would act outside the box.
pub fn measure(
    sys: &System,
    reward: &QuadForm,
    policy: Policy<'_>,
    s0: &[f64],
    a0: &[f64],
    mc: &MonteCarlo,
    watch: &[DMatrix<f64>],
) -> Result<Measured, NotConcave> {
    let (n, m) = (sys.n(), sys.m());
    let a = row_major(&sys.a);
    let b = row_major(&sys.b);
    let root = noise_root(&sys.noise_cov);
    let noisy = root.amax() > 0.0;
    let c = row_major(&root);
    let k_lin = match policy {
        Policy::Linear(k) => row_major(k),
        _ => Vec::new(),
    };
    let watch: Vec<Vec<f64>> = watch.iter().map(row_major).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(mc.seed);
    let (mut s, mut act, mut x, mut z, mut next) =
        (vec![0.0; n], vec![0.0; m], vec![0.0; n + m], vec![0.0; n], vec![0.0; n]);
    let mut wa = vec![0.0; m];
    let mut returns = Vec::with_capacity(mc.rollouts);
    let (mut phi_max, mut outside) = (0.0f64, 0usize);
    for i in 0..mc.rollouts {
        rng.set_stream(i as u64);
        rng.set_word_pos(0);
        s.copy_from_slice(s0);
        act.copy_from_slice(a0);
        let (mut ret, mut disc) = (0.0, 1.0);
        for t in 0..mc.horizon {
            if t > 0 {
                match policy {
                    Policy::Linear(_) => {
                        act.iter_mut().for_each(|v| *v = 0.0);
                        mat_vec(&k_lin, n, &s, &mut act);
                        act.iter_mut().for_each(|v| *v = -*v);
                    }
                    Policy::GpiBoxed(f) => act.copy_from_slice(&gpi_boxed(f, &s).a),
                    Policy::GpiUnboxed(f) => act.copy_from_slice(&gpi_unboxed(f, &s).map_err(|(_, e)| e)?.a),
                }
                for k in &watch {
                    wa.iter_mut().for_each(|v| *v = 0.0);
                    mat_vec(k, n, &s, &mut wa);
                    if wa.iter().any(|v| v.abs() > 1.0) {
                        outside += 1;
                        break;
                    }
                }
            }
            x[..n].copy_from_slice(&s);
            x[n..].copy_from_slice(&act);
            ret += disc * reward.eval(&x);
            phi_max = phi_max.max(phi_norm(&x));
            next.iter_mut().for_each(|v| *v = 0.0);
            mat_vec(&a, n, &s, &mut next);
            mat_vec(&b, m, &act, &mut next);
            if noisy {
                gaussians(&mut rng, &mut z);
                mat_vec(&c, n, &z, &mut next);
            }
            s.copy_from_slice(&next);
            disc *= sys.gamma;
        }
        returns.push(ret);
    }
    Ok(Measured { value: Estimate::of(&returns), phi_max, watched_outside_box: outside })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_root_squares_to_the_covariance() {
        let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let r = noise_root(&cov);
        assert!((&r * r.transpose() - &cov).amax() < 1e-12);
        let singular = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let r = noise_root(&singular);
        assert!((&r * r.transpose() - &singular).amax() < 1e-12);
    }

    #[test]
    fn rollouts_of_a_linear_policy_bracket_its_exact_value() {
        let sys = System {
            a: DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 0.9]),
            b: DMatrix::from_row_slice(2, 2, &[0.0, 0.1, 0.1, 0.0]),
            noise_cov: DMatrix::identity(2, 2) * 0.01,
            gamma: 0.9,
        };
        let k = DMatrix::from_row_slice(2, 2, &[0.8, 1.5, 1.2, 0.3]);
        let w: Vec<f64> = (0..15).map(|i| ((i * 7) as f64).sin()).collect();
        let r = QuadForm::from_w(&w, 4);
        let exact = sys.q_of_reward(&k, &r).unwrap().eval(&[0.5, -0.2, 0.1, 0.3]);
        let mc = MonteCarlo { rollouts: 400, horizon: 300, seed: 3 };
        let got = measure(&sys, &r, Policy::Linear(&k), &[0.5, -0.2], &[0.1, 0.3], &mc, &[]).unwrap();
        // 3 half-widths: a 1-in-370 miss for a fixed seed, which this seed does not hit.
        assert!((got.value.mean - exact).abs() < 3.0 * got.value.half_width, "{got:?} vs {exact}");
        assert!(got.value.half_width > 0.0 && got.value.half_width < 0.1);
    }
}
