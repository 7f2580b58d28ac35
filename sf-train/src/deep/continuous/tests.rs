//! The continuous method against independent references: the contraction by hand, the TD
//! target's actions by the box maximum of the target network's own coefficients, the behaviour
//! inside the box.

use rand::SeedableRng;

use super::*;
use crate::deep::config::Backend;
use crate::deep::method::{one_hot, Objective};
use crate::deep::net::seeded_init;
use crate::deep::policy::SfPolicy;
use crate::deep::trainer::random_replay;
use crate::reacher::config::{FEATURES, OBS_DIM};

fn tiny() -> TrainConfig {
    TrainConfig {
        hidden: vec![16, 16],
        replay: 1000,
        action_space: ActionSpace::Continuous,
        backend: Backend::Candle,
        ..TrainConfig::default()
    }
}

fn close(a: [f64; 2], b: [f64; 2]) -> bool {
    (a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5
}

fn method(cfg: &TrainConfig) -> Continuous {
    Continuous::new(cfg, Objective::Sf((0..4).map(one_hot).collect())).unwrap()
}

/// `B(a)` and `C·B(a)` written out for one point: with `C_k = k + 1` (one feature),
/// `ψ(0.5, −0.25) = 1 + 2·0.5 + 3·(−0.25) + 4·0.25 + 5·(−0.125) + 6·0.0625 = 2`.
#[test]
fn the_contraction_is_the_quadratic_by_hand() {
    assert_eq!(basis([0.5, -0.25]), [1.0, 0.5, -0.25, 0.25, -0.125, 0.0625]);
    assert_eq!(contract(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 1, [0.5, -0.25]), vec![2.0]);
    // Two features, interleaved `k·d + f`: feature 1 has C = [0, 0, 0, 1, 0, −1] → x² − y².
    let c = [1.0, 0.0, 2.0, 0.0, 3.0, 0.0, 4.0, 1.0, 5.0, 0.0, 6.0, -1.0];
    assert_eq!(contract(&c, 2, [0.5, -0.25]), vec![2.0, 0.25 - 0.0625]);
}

/// The loss's ψ̂_j(s, a): the network's head output at each stored torque, contracted in the
/// learner, equals the quadratic `c0 + c1 x + c2 y + c3 x² + c4 x y + c5 y²` written out from the
/// f32 network's coefficients.
#[test]
fn the_loss_reads_the_head_contracted_with_the_stored_torque() {
    let cfg = tiny();
    let m = method(&cfg);
    let (replay, mut rng) = random_replay(&m, &cfg, 200);
    let batch = replay.sample(8, &mut rng);
    let obs = obs_tensor(&batch.obs).unwrap();
    let got: Vec<f32> = m
        .learner
        .at_actions(&m.learner.net.forward(&obs).unwrap(), &batch)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let policy = m.learner.policy().unwrap();
    let (p, d) = (4, FEATURES);
    for r in 0..8 {
        let o: Vec<f64> = batch.obs[r * OBS_DIM..(r + 1) * OBS_DIM].iter().map(|&v| f64::from(v)).collect();
        let psi = policy.psi(&o);
        let (x, y) = (f64::from(batch.action_box[2 * r]), f64::from(batch.action_box[2 * r + 1]));
        assert!(x.abs() <= 1.0 && y.abs() <= 1.0);
        for j in 0..p {
            for f in 0..d {
                let c = |k: usize| f64::from(psi[(j * BASIS + k) * d + f]);
                let want = c(0) + c(1) * x + c(2) * y + c(3) * x * x + c(4) * x * y + c(5) * y * y;
                let g = f64::from(got[(r * p + j) * d + f]);
                assert!(
                    (g - want).abs() < 1e-5 * (1.0 + want.abs()),
                    "sample {r} policy {j} feature {f}: {g} vs {want}"
                );
            }
        }
    }
}

/// `a'_j` of the TD target is the box maximum of the *target* network's coefficients for the
/// policy's own task `w_j` (not the online network's, not the behaviour's task), the bootstrap
/// is the target network's ψ there, and policies not yet active bootstrap nothing. With double
/// targets the online network chooses.
#[test]
fn the_td_target_acts_greedily_by_the_target_network_for_each_policys_own_task() {
    for double_target in [false, true] {
        let cfg = TrainConfig { double_target, ..tiny() };
        let m = method(&cfg);
        // Make the online network differ from the target one.
        seeded_init(&m.learner.online, 99).unwrap();
        let target = SfPolicy::from_vars(&m.learner.target, &m.spec.shape).unwrap();
        let online = m.learner.policy().unwrap();
        let (replay, mut rng) = random_replay(&m, &cfg, 200);
        let batch = replay.sample(16, &mut rng);
        let active = 3;
        let (boot, actions) = m.bootstrap(&obs_tensor(&batch.next_obs).unwrap(), active).unwrap();
        let boot: Vec<f32> = boot.flatten_all().unwrap().to_vec1().unwrap();
        let (p, d) = (4, FEATURES);
        let mut differs = false;
        for r in 0..16 {
            let o: Vec<f64> =
                batch.next_obs[r * OBS_DIM..(r + 1) * OBS_DIM].iter().map(|&v| f64::from(v)).collect();
            let (psi_t, psi_o) = (target.psi(&o), online.psi(&o));
            assert_eq!(actions[r].len(), active);
            for j in 0..p {
                if j >= active {
                    assert!(boot[(r * p + j) * d..(r * p + j + 1) * d].iter().all(|&v| v == 0.0));
                    continue;
                }
                let chooser = if double_target { &psi_o } else { &psi_t };
                let (want, _) = box_max_quadratic_2d(box_coefficients(chooser, d, &one_hot(j), j));
                // candle's matmul and the f32 reference round differently: same point to 1e-5.
                assert!(
                    close(actions[r][j], want),
                    "sample {r} policy {j} (double {double_target}): {:?} vs {want:?}",
                    actions[r][j]
                );
                let other = if double_target { &psi_t } else { &psi_o };
                differs |= !close(box_max_quadratic_2d(box_coefficients(other, d, &one_hot(j), j)).0, want);
                let c = &psi_t[j * BASIS * d..(j + 1) * BASIS * d];
                for (f, v) in contract(c, d, want).iter().enumerate() {
                    let g = f64::from(boot[(r * p + j) * d + f]);
                    assert!((g - v).abs() < 1e-5 * (1.0 + v.abs()), "bootstrap {r} {j} {f}: {g} vs {v}");
                }
            }
        }
        assert!(differs, "the two networks never chose differently, so the test tells them apart nowhere");
    }
}

/// The behaviour: never outside the box, whatever σ (the policy clips), GPI over the box
/// without noise or ε, and uniform in the box at ε = 1.
#[test]
fn the_behaviour_stays_in_the_box_and_is_gpi_without_noise() {
    let obs = [0.6, 0.8, -0.28, 0.96, 0.3, -0.1];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let loud = method(&TrainConfig { action_noise: Some(5.0), ..tiny() });
    let mut clipped = 0;
    for _ in 0..200 {
        let Action::Box(a) = loud.act(&obs, 2, 0.1, &mut rng).unwrap() else { panic!("a discrete action") };
        assert!(a.iter().all(|x| x.abs() <= 1.0), "{a:?}");
        clipped += a.iter().filter(|x| x.abs() == 1.0).count();
    }
    assert!(clipped > 100, "σ = 5 should clip most components, clipped {clipped} of 400");
    let quiet = method(&TrainConfig { action_noise: Some(0.0), ..tiny() });
    let psi = quiet.learner.policy().unwrap().psi(&obs);
    let want = gpi_box(&psi, FEATURES, &one_hot(2), 0..=2).1;
    let Action::Box(got) = quiet.act(&obs, 2, 0.0, &mut rng).unwrap() else { panic!("a discrete action") };
    assert!(close(got, want), "{got:?} vs {want:?}");
    let spread: Vec<[f64; 2]> = (0..400)
        .map(|_| match quiet.act(&obs, 2, 1.0, &mut rng).unwrap() {
            Action::Box(a) => a,
            Action::Index(_) => panic!("a discrete action"),
        })
        .collect();
    let mean = spread.iter().map(|a| a[0]).sum::<f64>() / 400.0;
    assert!(
        mean.abs() < 0.1 && spread.iter().any(|a| a[0] < -0.9) && spread.iter().any(|a| a[0] > 0.9),
        "{mean}"
    );
}
