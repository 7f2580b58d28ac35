//! Sample-based SF learning, w regression and learned φ, checked against exact solutions.

mod common;

use common::random_mdp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::tabular::mdp::{dot, Mdp};
use sf_train::tabular::regress::{fit_w, learn_phi, RegressError};
use sf_train::tabular::report::{learn_report, Algo};
use sf_train::tabular::transfer::gpi_exact;

fn seed_mdp() -> Mdp {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/seed.json");
    Mdp::from_file(std::path::Path::new(path)).unwrap()
}

#[test]
fn every_learner_converges_toward_the_exact_sfs_and_the_bound_holds() {
    let mdp = seed_mdp();
    for algo in [Algo::Td, Algo::Mc, Algo::Sfql] {
        let short = learn_report(&mdp, algo, 2_000, 3).unwrap();
        let long = learn_report(&mdp, algo, 200_000, 3).unwrap();
        assert!(long.psi_error_max < 0.1, "{algo:?}: error {} after 200k steps", long.psi_error_max);
        assert!(
            long.psi_error_max < short.psi_error_max,
            "{algo:?}: error did not fall ({} → {})",
            short.psi_error_max,
            long.psi_error_max
        );
        for t in long.test_tasks.iter().chain(&short.test_tasks) {
            // ε is the measured error of ψ̂·w, so the theorem applies exactly.
            assert!(t.bound_holds, "{algo:?} task {}: {} > {}", t.index, t.total_gap, t.bound);
            assert!(t.eps > 0.0);
        }
    }
}

#[test]
fn learning_is_deterministic_for_a_seed() {
    let mdp = seed_mdp();
    let a = learn_report(&mdp, Algo::Sfql, 5_000, 9).unwrap();
    let b = learn_report(&mdp, Algo::Sfql, 5_000, 9).unwrap();
    assert_eq!(a.psi_error, b.psi_error);
}

#[test]
fn reward_regression_recovers_w_from_noisy_samples() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let w = [0.5, -1.2, 2.0, 0.0, 0.3];
    let phis: Vec<Vec<f64>> =
        (0..4000).map(|_| (0..5).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    // Uniform noise of standard deviation 0.1.
    let noise = 0.1 * 3f64.sqrt();
    let r: Vec<f64> = phis.iter().map(|p| dot(p, &w) + rng.random_range(-noise..noise)).collect();
    let w_hat = fit_w(&phis, &r).unwrap();
    for (a, b) in w_hat.iter().zip(w) {
        // Standard error ≈ 0.1 / sqrt(4000/3) ≈ 0.003; allow 5σ.
        assert!((a - b).abs() < 0.015, "{w_hat:?}");
    }
    assert_eq!(fit_w(&[], &[]), Err(RegressError::Shape));
    assert_eq!(fit_w(&[vec![f64::NAN]], &[1.0]), Err(RegressError::NonFinite));
}

#[test]
fn learned_phi_recovers_held_out_rewards_in_the_span_and_gpi_transfers() {
    // True features d = 3; six base tasks and two held-out tasks in their span.
    let mdp = random_mdp(11);
    let d = mdp.features;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let task = |rng: &mut ChaCha8Rng| (0..d).map(|_| rng.random_range(-1.0..1.0)).collect::<Vec<f64>>();
    let base: Vec<Vec<f64>> = (0..d + 3).map(|_| task(&mut rng)).collect();
    let held_out: Vec<Vec<f64>> = (0..2).map(|_| task(&mut rng)).collect();
    let rewards: Vec<Vec<f64>> = base.iter().map(|w| mdp.reward(w)).collect();
    let learned = learn_phi(&rewards, d).unwrap();
    assert!(learned.max_residual < 1e-9, "base tasks lie in a rank-{d} span: {}", learned.max_residual);

    // Held-out tasks: fit ŵ on (φ̂, r) and recover their rewards.
    let phi_rows: Vec<Vec<f64>> = learned.phi.chunks_exact(d).map(<[f64]>::to_vec).collect();
    let w_held: Vec<Vec<f64>> = held_out.iter().map(|w| fit_w(&phi_rows, &mdp.reward(w)).unwrap()).collect();
    for (w, wh) in held_out.iter().zip(&w_held) {
        let r = mdp.reward(w);
        for (p, &ri) in phi_rows.iter().zip(&r) {
            assert!((dot(p, wh) - ri).abs() < 1e-9);
        }
    }

    // GPI with the SFs of φ̂: the same dynamics, learned features, ŵ of the base tasks.
    let rows = (0..mdp.states).flat_map(|s| (0..mdp.actions).map(move |a| (s, a)));
    let rows: Vec<Vec<(usize, f64)>> = rows.map(|(s, a)| mdp.successors(s, a).to_vec()).collect();
    let learned_mdp = Mdp::from_parts(
        mdp.gamma,
        mdp.states,
        mdp.actions,
        rows,
        d,
        learned.phi.clone(),
        learned.w.clone(),
        w_held.clone(),
    )
    .unwrap();
    let out = gpi_exact(&learned_mdp).unwrap();
    let mut original = mdp.clone();
    original.train_tasks = base.clone();
    original.test_tasks = held_out.clone();
    let reference = gpi_exact(&original).unwrap();
    for (t, r) in out.test_tasks.iter().zip(&reference.test_tasks) {
        assert!(t.bound_holds);
        // Rewards agree, so the transfer under φ̂ is the transfer under the true φ.
        for (a, b) in t.q_gpi.iter().flatten().zip(r.q_gpi.iter().flatten()) {
            assert!((a - b).abs() < 1e-7, "{a} vs {b}");
        }
    }
}
