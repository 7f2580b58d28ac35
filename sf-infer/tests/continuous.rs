//! The continuous model kind against independent f64 references.
//!
//! Checked, on random models, tasks and observations:
//! - the decision's action is inside the box and its `q` is the integer model's value there;
//! - the certificate: `q ≥ max_{a ∈ box} max_j Q_j(a) − eps_argmax` (−½ LSB for rounding q),
//!   with the maximum found by an independent f64 search on the same integer coefficients;
//! - folded and unfolded decisions agree within the fold's bounds and both certificates;
//! - the int decision's value is within `eps_argmax + ε_quant` of the f64 model's box maximum,
//!   with ε_quant from the f64 reference's own error bounds per coefficient.
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{random_mlp, reference_q, MlpDims, Rng};
use proptest::prelude::*;
use sf_infer::action_box::{maximize, value_at, COEFFICIENTS, FINE_BITS, ONE};
use sf_infer::blob::{ModelKind, HEADER_LEN};
use sf_infer::continuous::ActionBasis;
use sf_infer::mlp::TrunkLayout;
use sf_infer::quantize::{from_fixed, to_fixed_i16};
use sf_infer::writer::{encode_continuous, frame, write_continuous, write_mlp};
use sf_infer::{Error, FoldedTask, Input, Model, Scratch};

type Folded = FoldedTask<{ 4 * 6 * 24 }, { 4 * 6 }>;

/// `q(a)` of coefficients `c` (any scale) at `a`.
fn quad(c: &[f64], x: f64, y: f64) -> f64 {
    c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
}

/// The box maximum by an independent method: exact 1-D maxima by coordinate ascent from every
/// point of a grid (no candidate enumeration).
fn box_max_f64(c: &[f64]) -> f64 {
    let argmax_1d = |a: f64, b: f64| -> f64 {
        let mut best = if a + b > a - b { 1.0 } else { -1.0 };
        if a < 0.0 && (b / (2.0 * a)).abs() < 1.0 {
            let t = -b / (2.0 * a);
            if a * t * t + b * t > a * best * best + b * best {
                best = t;
            }
        }
        best
    };
    let n = 10;
    let mut best = f64::MIN;
    for i in 0..=n {
        for j in 0..=n {
            let (mut x, mut y) = (-1.0 + 2.0 * i as f64 / n as f64, -1.0 + 2.0 * j as f64 / n as f64);
            best = best.max(quad(c, x, y));
            for _ in 0..300 {
                x = argmax_1d(c[3], c[1] + c[4] * y);
                y = argmax_1d(c[5], c[2] + c[4] * x);
            }
            best = best.max(quad(c, x, y));
        }
    }
    best
}

/// A small deterministic generator, so the test needs no dependency.
fn lcg(state: &mut u64) -> i64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*state >> 33) as i64) - (1 << 30)
}

#[test]
fn the_certificate_brackets_the_true_maximum_of_random_quadratics() {
    let to_q = |v: i64| v as f64 / (1u64 << FINE_BITS) as f64;
    let mut st = 7u64;
    for case in 0..1500 {
        let scale = 1i64 << (case % 24);
        let c: [i64; 6] = core::array::from_fn(|_| lcg(&mut st) % (scale * 1000 + 1));
        let m = maximize(&c).unwrap();
        let truth = box_max_f64(&c.map(|k| k as f64));
        let chosen = to_q(m.value);
        let upper = to_q(m.upper);
        // The chosen value is exact at its point, so it cannot exceed the true maximum.
        let tol = 1e-9 * truth.abs().max(1.0);
        assert!(chosen <= truth + tol, "case {case}: chosen {chosen} > max {truth} for {c:?}");
        assert!(upper + tol >= truth, "case {case}: upper {upper} < max {truth} for {c:?}");
        assert!(m.eps_argmax() >= 0);
        assert_eq!(m.value, value_at(&c, m.action[0].into(), m.action[1].into()));
    }
}

fn dims() -> impl Strategy<Value = MlpDims> {
    (1usize..6, prop::collection::vec(1usize..24, 0..3), 1usize..4, 1usize..5, any::<bool>()).prop_map(
        |(inputs, hidden, policies, features, per_policy)| {
            let layout = if per_policy { TrunkLayout::PerPolicy } else { TrunkLayout::Shared };
            MlpDims { inputs, hidden, policies, actions: COEFFICIENTS, features, layout }
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::default())]

    #[test]
    fn decisions_are_certified_and_folding_keeps_them(dims in dims(), seed in any::<u64>()) {
        let spec = random_mlp(&dims, seed);
        let blob = write_continuous(&spec, ActionBasis::Quadratic2).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        prop_assert_eq!(model.kind(), ModelKind::Continuous);
        let p = dims.policies;
        let mut rng = Rng(seed ^ 0xC0FFEE);
        let w: Vec<f64> = (0..dims.features).map(|_| rng.real(-2.0, 2.0)).collect();
        let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, spec.w_frac_bits).unwrap()).collect();
        let l1: i64 = w_fixed.iter().map(|&x| i64::from(x).abs()).sum();
        let task = model.task(&w_fixed).unwrap();
        let mut folded = Folded::new();
        model.fold_task(&task, &mut folded).unwrap();
        let mut scratch = Scratch::<32>::new();
        let fq = model.q_frac_bits();
        for _ in 0..6 {
            let obs: Vec<i16> = (0..dims.inputs).map(|_| rng.int(-1200, 1200) as i16).collect();
            let input = Input::Observation(&obs);
            let d = model.decide_continuous(input, &task, &mut scratch).unwrap();
            let df = model.decide_continuous_folded(input, &folded, &mut scratch).unwrap();
            let (mut best, mut best_f, mut best_ref) = (f64::MIN, f64::MIN, f64::MIN);
            let mut fold_gap = 0i64;
            let mut quant_bound = 0.0f64;
            let reference = reference_q(&spec, &obs, &w, &w_fixed);
            for (j, reference_j) in reference.iter().enumerate().take(p) {
                let mut c = [0i64; COEFFICIENTS];
                let mut cf = [0i64; COEFFICIENTS];
                model.q_values(j, input, &task, &mut scratch, &mut c).unwrap();
                model.q_values_folded(j, input, &folded, &mut scratch, &mut cf).unwrap();
                let c64: Vec<f64> = c.iter().map(|&v| v as f64).collect();
                let cf64: Vec<f64> = cf.iter().map(|&v| v as f64).collect();
                best = best.max(box_max_f64(&c64));
                best_f = best_f.max(box_max_f64(&cf64));
                let r: Vec<f64> = reference_j.iter().map(|&(q, _)| q).collect();
                best_ref = best_ref.max(box_max_f64(&r));
                // |B_k(a)| ≤ 1 on the box, so a coefficient's error bounds Q's error there.
                let gap: i64 = (0..COEFFICIENTS).map(|k| l1 + folded.error_bound(j * COEFFICIENTS + k).unwrap()).sum();
                fold_gap = fold_gap.max(gap);
                let qb: f64 = reference_j.iter().map(|&(_, b)| b).sum();
                quant_bound = quant_bound.max(qb);
                if j == usize::from(d.policy) {
                    let (x, y) = (f64::from(d.action[0]) / f64::from(ONE), f64::from(d.action[1]) / f64::from(ONE));
                    prop_assert!((quad(&c64, x, y) - d.q as f64).abs() <= 0.5 + 1e-6);
                }
            }
            for dec in [d, df] {
                prop_assert!(dec.action.iter().all(|&a| (-ONE..=ONE).contains(&i32::from(a))));
                prop_assert!(dec.eps_argmax >= 0);
            }
            // The certificates, against the independent search (in Q-LSBs; tolerance for f64).
            let tol = 1e-6 * best.abs().max(1.0);
            prop_assert!(d.q as f64 <= best + 0.5 + tol, "q {} above the maximum {best}", d.q);
            prop_assert!(d.q as f64 + d.eps_argmax as f64 + 0.5 + tol >= best,
                "q {} + eps {} below the maximum {best}", d.q, d.eps_argmax);
            prop_assert!(df.q as f64 + df.eps_argmax as f64 + 0.5 + tol >= best_f);
            // Folded against unfolded: the maxima differ by at most the fold's bound.
            let slack = (fold_gap + d.eps_argmax + df.eps_argmax + 1) as f64;
            prop_assert!(((df.q - d.q) as f64).abs() <= slack, "folded {} unfolded {} > {slack}", df.q, d.q);
            // The int decision against the f64 model's maximum, in real units.
            let q_real = from_fixed(d.q, fq);
            let eps_real = from_fixed(d.eps_argmax + 1, fq);
            prop_assert!(q_real <= best_ref + quant_bound + 1e-9);
            prop_assert!(q_real + eps_real + quant_bound + 1e-9 >= best_ref,
                "int {q_real} + eps {eps_real} + quant {quant_bound} < f64 max {best_ref}");
        }
    }
}

fn small_spec(actions: usize) -> sf_infer::writer::MlpSpec {
    let dims = MlpDims {
        inputs: 3,
        hidden: vec![8],
        policies: 2,
        actions,
        features: 2,
        layout: TrunkLayout::Shared,
    };
    random_mlp(&dims, 11)
}

#[test]
fn a_head_that_does_not_match_the_basis_is_refused() {
    assert_eq!(write_continuous(&small_spec(9), ActionBasis::Quadratic2), Err(Error::BasisMismatch));
}

#[test]
fn an_unknown_basis_byte_is_refused() {
    let blob = encode_continuous(&small_spec(6), ActionBasis::Quadratic2).unwrap();
    let mut body = blob[HEADER_LEN..blob.len() - 4].to_vec();
    assert_eq!(body[0], ActionBasis::Quadratic2.code());
    body[0] = 7;
    let patched = frame(ModelKind::Continuous, &body).unwrap();
    assert_eq!(Model::from_bytes(&patched).err(), Some(Error::UnknownActionBasis(7)));
}

#[test]
fn discrete_and_continuous_calls_do_not_cross() {
    let spec = small_spec(6);
    let (cont_blob, disc_blob) =
        (write_continuous(&spec, ActionBasis::Quadratic2).unwrap(), write_mlp(&spec).unwrap());
    let cont = Model::from_bytes(&cont_blob).unwrap();
    let disc = Model::from_bytes(&disc_blob).unwrap();
    let obs = [100i16, -50, 20];
    let input = Input::Observation(&obs);
    let mut scratch = Scratch::<32>::new();
    let task = cont.task(&[256, -128]).unwrap();
    assert_eq!(cont.gpi(input, &task, &mut scratch).err(), Some(Error::ActionSpaceMismatch));
    assert_eq!(disc.decide_continuous(input, &task, &mut scratch).err(), Some(Error::ActionSpaceMismatch));
    assert_eq!(
        cont.decide_continuous(Input::State(0), &task, &mut scratch).err(),
        Some(Error::WrongInputKind)
    );
    // The same network read as the two kinds gives the same head values.
    let (mut a, mut b) = ([0i64; 6], [0i64; 6]);
    cont.q_values(1, input, &task, &mut scratch, &mut a).unwrap();
    disc.q_values(1, input, &task, &mut scratch, &mut b).unwrap();
    assert_eq!(a, b);
    assert_eq!(cont.macs_per_decision_folded(), disc.macs_per_decision_folded());
}
