//! The continuous model kind (blob kind 4) through the whole device path: exported from a
//! network whose head gives ψ in the quadratic action basis, served by the firmware's feature
//! `continuous` on every board, with the reacher on the host taking the device's box actions.
//! Every decision (action in Q14, policy, Q and certificate), the golden vectors and every
//! return must equal `sf-infer` on the host bit for bit, and on the M0 the firmware and the
//! blob together must fit 64 KiB of flash and 8 KiB of RAM.
//!
//! The network is untrained (seeded as training starts it): this checks the integers and the
//! link, not the policy. Needs `qemu-system-arm` and the thumb targets.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::time::Duration;

use sf_train::deep::config::{ActionSpace, Head, Layout};
use sf_train::deep::method::one_hot;
use sf_train::deep::net::NetShape;
use sf_train::deep::policy::SfPolicy;
use sf_train::hil::image::Slot;
use sf_train::hil::{firmware_for_blob, run, Board, HilOptions};
use sf_train::quant::calib::{calibration_seed, held_out_seed, rollout_states};
use sf_train::quant::choice::Choice;
use sf_train::quant::golden::{generate, Golden};
use sf_train::quant::ptq::{quantize, PtqOptions};
use sf_train::quant::{obs_fixed, test_tasks, w_fixed};
use sf_train::reacher::config::{ReacherConfig, TRAIN_TARGETS};

/// An untrained continuous reacher network at the shipped width, exported, and its golden
/// vectors: the 8 test tasks × 80 held-out states.
fn untrained_blob() -> (Vec<u8>, Golden) {
    let shape = NetShape {
        inputs: 6,
        hidden: vec![64, 64],
        policies: 4,
        actions: 6,
        features: 12,
        layout: Layout::Shared,
        head: Head::Plain,
        task_inputs: 0,
        action_space: ActionSpace::Continuous,
    };
    let policy = SfPolicy::untrained(&shape, 11).unwrap();
    let cfg = ReacherConfig::default();
    let train: Vec<Vec<f64>> = TRAIN_TARGETS.iter().map(|&k| one_hot(k)).collect();
    let calib = rollout_states(&policy, &train, &cfg, &train, 1000, 0.1, calibration_seed(0)).unwrap();
    let q = quantize(&policy, &calib, &PtqOptions::default()).unwrap();
    let held = rollout_states(&policy, &train, &cfg, &test_tasks(), 80, 0.03, held_out_seed(0)).unwrap();
    let tasks = test_tasks().iter().map(|w| w_fixed(w, q.scheme.w_frac_bits).unwrap()).collect();
    let obs = held.iter().map(|o| obs_fixed(o, q.scheme.obs_frac_bits).unwrap().to_vec()).collect();
    let golden = generate(&q.blob, tasks, obs).unwrap();
    (q.blob, golden)
}

#[test]
fn the_continuous_model_is_bit_exact_on_every_board_and_fits_the_m0() {
    let (blob, golden) = untrained_blob();
    let model = sf_infer::Model::from_bytes(&blob).unwrap();
    assert_eq!(model.kind(), sf_infer::ModelKind::Continuous);
    assert_eq!(sf_train::hil::features_for_blob(&blob), ["continuous"]);
    // The golden decisions are continuous ones, in the box, with a certificate.
    for d in &golden.decisions {
        for c in [d.folded, d.unfolded] {
            let Choice::Continuous(a, _, _, eps) = c else { panic!("{c:?} is not a continuous decision") };
            assert!(a.iter().all(|&x| (-16384..=16384).contains(&x)) && eps >= 0, "{c:?}");
        }
    }
    let distinct: std::collections::BTreeSet<_> = golden
        .decisions
        .iter()
        .filter_map(|d| match d.folded {
            Choice::Continuous(a, ..) => Some(a),
            Choice::Discrete(..) => None,
        })
        .collect();
    assert!(distinct.len() > 10, "the golden actions should span the box, got {distinct:?}");
    for board in Board::ALL {
        let o = HilOptions {
            board,
            elf: firmware_for_blob(board, &blob).unwrap(),
            blob: blob.clone(),
            slot: Some((Slot::A, 1)),
            reacher: Default::default(),
            tasks: test_tasks(),
            episodes: 1,
            seed: 0,
            max_steps: 100,
            golden: Some(golden.clone()),
            faults: Vec::new(),
            timeout: Duration::from_secs(20),
            update: None,
        };
        let r = run(&o).unwrap();
        let name = board.name();
        assert_eq!((r.decisions, r.mismatches), (800, 0), "{name}: device differs from host");
        // Each golden decision is replayed folded and unfolded.
        assert_eq!(
            (r.golden_checked, r.golden_mismatches),
            (2 * golden.decisions.len(), 0),
            "{name}: golden vectors"
        );
        for t in &r.tasks {
            assert_eq!(t.r#return.to_bits(), t.host_return.to_bits(), "{name}: return for {:?}", t.w);
        }
        assert!(r.bit_exact && r.timeouts == 0 && r.errors == 0, "{name}");
        // The trajectory records torques between the signs, not only the 9 corners.
        let torques = &r.trajectories[0].steps;
        assert!(torques.iter().all(|s| s.action.is_none()));
        println!(
            "{name}: continuous firmware {} B flash + blob {} B, RAM {} B; instructions per decision: \
             folded {:.0}, unfolded {:.0}; SetTask {:.0}",
            r.flash_bytes,
            blob.len(),
            r.ram_bytes,
            r.instructions.decision_folded,
            r.instructions.decision_unfolded,
            r.instructions.fold
        );
        if board == Board::Microbit {
            let total = r.flash_bytes + blob.len() as u64;
            assert!(total <= 64 * 1024, "M0 firmware {} B + blob {} B > 64 KiB", r.flash_bytes, blob.len());
            assert!(r.ram_bytes <= 8 * 1024, "M0 RAM {} B (static + stack peak) > 8 KiB", r.ram_bytes);
        }
    }
}
