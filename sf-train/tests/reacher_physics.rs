//! The rapier2d reacher against an independent analytic model, plus its invariants.
//!
//! Tolerance. rapier integrates with symplectic Euler (first order) at `dt/substeps`, the
//! reference with RK4 at 1/40 of the control period, so the gap is rapier's truncation error,
//! which must shrink linearly with the step. The test checks both: the gap at the default step
//! (Gymnasium's 0.01 s) stays below 0.02 rad and 0.2 rad/s over 150 control steps (3 s) of
//! random sign torques from 10 random states (measured: 1.2e-2 rad, 9.2e-2 rad/s; at the task's
//! 0.21 m reach that is a 2.5 mm tip error), and halving the step halves it (ratio in
//! [1.6, 2.6]). A modelling mismatch — a wrong mass, inertia,
//! damping, armature or torque mapping — would leave an error that does not shrink with the
//! step, and fails the ratio check even where it hides under the tolerance.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::env::Env;
use sf_train::reacher::analytic::{tip, AnalyticArm};
use sf_train::reacher::config::{action_signs, wrap_angle, ReacherConfig, TARGETS};
use sf_train::reacher::controller::ReachController;
use sf_train::reacher::env::{features, Reacher};
use sf_train::reacher::sim::ArmSim;

/// Max |Δθ| and |Δθ̇| between rapier and RK4 over 10 random starts × 150 random actions.
fn max_gap(substeps: usize) -> (f64, f64) {
    let cfg = ReacherConfig { substeps, physics_dt: 0.02 / substeps as f64, ..ReacherConfig::default() };
    let arm = AnalyticArm::new(&cfg);
    let mut worst = (0.0f64, 0.0f64);
    for trial in 0..10u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(trial);
        let x0 = [
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        let mut sim = ArmSim::new(&cfg, [x0[0], x0[1]], [x0[2], x0[3]]);
        let mut x = x0;
        for _ in 0..150 {
            let s = action_signs(rng.random_range(0..9));
            let tau = [s[0] * cfg.torque_scale, s[1] * cfg.torque_scale];
            sim.step(tau);
            x = arm.integrate(&x, tau, cfg.control_dt(), 40);
            let y = sim.joint_state();
            worst.0 = worst.0.max((y[0] - x[0]).abs()).max((y[1] - x[1]).abs());
            worst.1 = worst.1.max((y[2] - x[2]).abs()).max((y[3] - x[3]).abs());
        }
    }
    worst
}

#[test]
fn rapier_tracks_the_analytic_model_and_converges_at_first_order() {
    let default = ReacherConfig::default();
    assert_eq!((default.physics_dt, default.substeps), (0.01, 2));
    let (angle, rate) = max_gap(2);
    assert!(angle < 0.02 && rate < 0.2, "gap {angle:.3e} rad, {rate:.3e} rad/s");
    let (angle_half, rate_half) = max_gap(4);
    let (ra, rv) = (angle / angle_half, rate / rate_half);
    assert!((1.6..2.6).contains(&ra) && (1.6..2.6).contains(&rv), "halving the step: ×{ra:.2}, ×{rv:.2}");
}

#[test]
fn the_analytic_reference_is_converged() {
    // RK4 with 40 vs 80 substeps per control period agree far below the tolerance above.
    let cfg = ReacherConfig::default();
    let arm = AnalyticArm::new(&cfg);
    let (mut a, mut b) = ([0.5, -1.0, 2.0, -3.0], [0.5, -1.0, 2.0, -3.0]);
    for k in 0..150 {
        let s = action_signs(k * 7 % 9);
        let tau = [s[0] * cfg.torque_scale, s[1] * cfg.torque_scale];
        a = arm.integrate(&a, tau, cfg.control_dt(), 40);
        b = arm.integrate(&b, tau, cfg.control_dt(), 80);
    }
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9), "{a:?} vs {b:?}");
}

#[test]
fn kinetic_energy_never_increases_without_torque() {
    let cfg = ReacherConfig::default();
    let arm = AnalyticArm::new(&cfg);
    for (i, x0) in [[0.3, 1.0, 8.0, -9.0], [-2.0, 0.1, -4.0, 4.0], [1.0, 3.0, 0.5, 6.0]].iter().enumerate() {
        let mut sim = ArmSim::new(&cfg, [x0[0], x0[1]], [x0[2], x0[3]]);
        let mut last = arm.kinetic_energy(&sim.joint_state());
        let start = last;
        for t in 0..300 {
            sim.step([0.0, 0.0]);
            let e = arm.kinetic_energy(&sim.joint_state());
            assert!(e <= last * (1.0 + 1e-12), "start {i}, step {t}: energy rose {last:.6e} → {e:.6e}");
            last = e;
        }
        assert!(last < 1e-6 * start, "damping should remove the energy: {start:.3e} → {last:.3e}");
    }
}

#[test]
fn angles_wrap_consistently_and_the_tip_matches_forward_kinematics() {
    let mut env = Reacher::new(ReacherConfig::default()).unwrap();
    env.set_state([3.0, -3.0, 0.0, 0.0]);
    let mut phi = [0.0; 12];
    let mut last = env.state();
    let mut turns = 0.0;
    // Full torque, shoulder +, elbow −: both joints spin through ±π many times.
    for _ in 0..400 {
        env.step(6, &mut phi);
        let s = env.state();
        for angle in &s[..2] {
            assert!(*angle > -std::f64::consts::PI && *angle <= std::f64::consts::PI);
        }
        turns += wrap_angle(s[0] - last[0]);
        let fk = env.tip_from_angles();
        let body = env.tip();
        assert!((fk[0] - body[0]).abs() < 1e-9 && (fk[1] - body[1]).abs() < 1e-9);
        last = s;
    }
    assert!(turns > 4.0 * std::f64::consts::PI, "the shoulder should have turned twice: {turns}");
}

#[test]
fn features_are_computed_after_the_step() {
    let mut env = Reacher::new(ReacherConfig::default()).unwrap();
    env.reset(3);
    let before = env.tip();
    let mut phi = [0.0; 12];
    env.step(8, &mut phi);
    let after = env.tip();
    assert_ne!(before, after);
    assert_eq!(phi, features(after, 1.0));
    for (k, t) in TARGETS.iter().enumerate() {
        let d = ((after[0] - t[0]).powi(2) + (after[1] - t[1]).powi(2)).sqrt();
        assert!((phi[k] - (1.0 - d)).abs() < 1e-15);
    }
    // φ scales as 1 − c·δ.
    let cfg = ReacherConfig { feature_scale: 2.0, ..ReacherConfig::default() };
    let mut env2 = Reacher::new(cfg).unwrap();
    env2.reset(3);
    env2.step(8, &mut phi);
    assert_eq!(phi, features(after, 2.0));
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    let run = |seed: u64| {
        let mut env = Reacher::new(ReacherConfig::default()).unwrap();
        let mut out = vec![env.reset(seed).map(f64::to_bits).to_vec()];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut phi = [0.0; 12];
        for _ in 0..200 {
            let (obs, _) = env.step(rng.random_range(0..9), &mut phi);
            out.push(obs.iter().chain(&phi).map(|x| x.to_bits()).collect());
        }
        out
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn episodes_end_at_the_time_limit() {
    let mut env = Reacher::new(ReacherConfig::default()).unwrap();
    env.reset(0);
    let mut phi = [0.0; 12];
    for t in 1..=100 {
        let (_, done) = env.step(4, &mut phi);
        assert_eq!(done, t == 100);
    }
}

#[test]
fn a_scripted_policy_reaches_every_target_well_inside_an_episode() {
    let cfg = ReacherConfig::default();
    for (k, target) in TARGETS.iter().enumerate() {
        let reach = (target[0].hypot(target[1]) - 0.21).max(0.0);
        for seed in 0..3u64 {
            let mut env = Reacher::new(cfg.clone()).unwrap();
            env.reset(seed);
            let ctl = ReachController::new(&cfg, *target);
            let mut phi = [0.0; 12];
            let mut first = None;
            for t in 1..=cfg.episode_steps {
                env.step(ctl.act(&env.state()), &mut phi);
                if first.is_none() && 1.0 - phi[k] < reach + 0.02 {
                    first = Some(t);
                }
            }
            let t = first.unwrap_or(usize::MAX);
            assert!(
                t <= 75,
                "target {k} from seed {seed}: within 2 cm of the reachable point only at step {t}"
            );
        }
    }
    // The 0.22 targets are out of reach: the tip never gets closer than 0.01.
    let l = cfg.link_lengths;
    assert!((tip(l, 0.0, 0.0)[0] - 0.21).abs() < 1e-12);
}
