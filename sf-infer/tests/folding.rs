//! Task folding against the unfolded path and against the independent f64 reference.
//!
//! Checked bounds (from `sf_infer::fold`): per (policy, action) row,
//! `|Q_folded − Q_unfolded| ≤ Σ_k |w_k| + error_bound(row)` whenever no unfolded ψ saturates,
//! and `|Q_folded − Q_f64| ≤ reference bound + error_bound(row)`. Decisions may differ only
//! when the unfolded Q of the two choices lie within twice that bound.
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{random_mlp, random_mlp_with, reference_q, MlpDims, Rng};
use proptest::prelude::*;
use sf_infer::mlp::{HeadBits, TrunkLayout};
use sf_infer::quantize::{from_fixed, to_fixed_i16};
use sf_infer::writer::{write_mlp, write_tabular, TabularSpec};
use sf_infer::{Error, FoldedTask, Input, Model, Scratch};

/// Large enough for every random model below: P·A ≤ 3·5, h ≤ 24.
type Folded = FoldedTask<{ 15 * 24 }, 15>;

fn mlp_dims() -> impl Strategy<Value = MlpDims> {
    (1usize..7, prop::collection::vec(1usize..24, 0..3), 1usize..4, 1usize..6, 1usize..6, any::<bool>())
        .prop_map(|(inputs, hidden, policies, actions, features, per_policy)| {
            let layout = if per_policy { TrunkLayout::PerPolicy } else { TrunkLayout::Shared };
            MlpDims { inputs, hidden, policies, actions, features, layout }
        })
}

/// Whether the unfolded ψ of (policy, action) saturates at the int16 range.
fn psi_saturates(model: &Model, policy: usize, action: usize, obs: &[i16]) -> bool {
    let Model::Mlp(m) = model else { return false };
    let mut psi = vec![0i16; m.features()];
    m.psi(policy, obs, action, &mut Scratch::<32>::new(), &mut psi).unwrap();
    psi.iter().any(|&p| p == i16::MIN || p == i16::MAX)
}

proptest! {
    // 256 cases: proptest's default, which the PROPTEST_CASES variable overrides
    // (scripts/miri.sh sets 8: miri is ~100x slower than native code).
    #![proptest_config(ProptestConfig::default())]

    #[test]
    fn folded_matches_unfolded_and_reference(dims in mlp_dims(), wide_heads in any::<bool>(), seed in any::<u64>()) {
        let bits = if wide_heads { HeadBits::Sixteen } else { HeadBits::Eight };
        let spec = random_mlp_with(&dims, seed, bits);
        let blob = write_mlp(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let (a, p) = (dims.actions, dims.policies);
        let mut rng = Rng(seed ^ 0x5EED);
        let w: Vec<f64> = (0..dims.features).map(|_| rng.real(-2.0, 2.0)).collect();
        let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, spec.w_frac_bits).unwrap()).collect();
        let l1: i64 = w_fixed.iter().map(|&x| i64::from(x).abs()).sum();
        let task = model.task(&w_fixed).unwrap();
        let mut folded = Folded::new();
        model.fold_task(&task, &mut folded).unwrap();
        prop_assert_eq!(folded.task(), Some(&task));
        let q_lsb = 2f64.powi(-i32::from(model.q_frac_bits()));
        let mut scratch = Scratch::<32>::new();
        for _ in 0..8 {
            let obs: Vec<i16> = (0..dims.inputs).map(|_| rng.int(-1200, 1200) as i16).collect();
            let input = Input::Observation(&obs);
            let reference = reference_q(&spec, &obs, &w, &w_fixed);
            let mut unfolded = vec![vec![0i64; a]; p];
            let mut fold_q = vec![vec![0i64; a]; p];
            let mut band = 0i64;
            let mut any_saturated = false;
            for j in 0..p {
                model.q_values(j, input, &task, &mut scratch, &mut unfolded[j]).unwrap();
                model.q_values_folded(j, input, &folded, &mut scratch, &mut fold_q[j]).unwrap();
                for act in 0..a {
                    let bound = folded.error_bound(j * a + act).unwrap();
                    let (q64, ref_bound) = reference[j][act];
                    let qf = from_fixed(fold_q[j][act], model.q_frac_bits());
                    if psi_saturates(&model, j, act, &obs) {
                        any_saturated = true;
                        continue;
                    }
                    let diff = (fold_q[j][act] - unfolded[j][act]).abs();
                    prop_assert!(diff <= l1 + bound, "j={j} a={act}: folded {} unfolded {} > {l1}+{bound}",
                        fold_q[j][act], unfolded[j][act]);
                    prop_assert!((qf - q64).abs() <= ref_bound + bound as f64 * q_lsb + 1e-9,
                        "j={j} a={act}: folded {qf} vs f64 {q64}");
                    band = band.max(l1 + bound);
                }
            }
            let dec = model.gpi(input, &task, &mut scratch).unwrap();
            let fdec = model.gpi_folded(input, &folded, &mut scratch).unwrap();
            // The folded decision's q is its own q_values entry, and its choice is optimal for
            // the unfolded values up to twice the band.
            prop_assert_eq!(fold_q[fdec.policy as usize][fdec.action as usize], fdec.q);
            if !any_saturated {
                let gap = dec.q - unfolded[fdec.policy as usize][fdec.action as usize];
                prop_assert!(gap <= 2 * band, "decisions {dec:?} vs {fdec:?}: gap {gap} > 2·{band}");
            }
        }
    }
}

/// The bound-based checks above must compare most rows, not skip them as saturated, and the
/// folded decisions must mostly be identical to the unfolded ones.
#[test]
// 100 random MLPs, each with ψ recomputed per (policy, action, observation): over 10 minutes
// under miri. Safe code, run natively by `cargo test`; miri still runs the folding property
// test above.
#[cfg_attr(miri, ignore)]
fn folding_checks_are_not_vacuous() {
    folding_checks_are_not_vacuous_with(HeadBits::Eight);
    folding_checks_are_not_vacuous_with(HeadBits::Sixteen);
}

fn folding_checks_are_not_vacuous_with(bits: HeadBits) {
    let (mut rows, mut saturated, mut same, mut decisions) = (0, 0, 0, 0);
    for seed in 0..100u64 {
        let dims = MlpDims {
            inputs: 4,
            hidden: vec![16],
            policies: 2,
            actions: 4,
            features: 3,
            layout: TrunkLayout::Shared,
        };
        let spec = random_mlp_with(&dims, seed, bits);
        let blob = write_mlp(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        assert_eq!(model.kind(), bits.kind());
        let mut rng = Rng(seed);
        let w: Vec<i16> =
            (0..3).map(|_| to_fixed_i16(rng.real(-2.0, 2.0), spec.w_frac_bits).unwrap()).collect();
        let task = model.task(&w).unwrap();
        let mut folded = Folded::new();
        model.fold_task(&task, &mut folded).unwrap();
        let mut scratch = Scratch::<32>::new();
        for _ in 0..4 {
            let obs: Vec<i16> = (0..4).map(|_| rng.int(-1200, 1200) as i16).collect();
            let input = Input::Observation(&obs);
            for j in 0..2 {
                for act in 0..4 {
                    rows += 1;
                    saturated += usize::from(psi_saturates(&model, j, act, &obs));
                }
            }
            decisions += 1;
            let d = model.gpi(input, &task, &mut scratch).unwrap();
            let f = model.gpi_folded(input, &folded, &mut scratch).unwrap();
            same += usize::from((d.action, d.policy) == (f.action, f.policy));
        }
    }
    assert!(
        saturated * 4 < rows,
        "{bits:?}: {saturated} of {rows} rows saturate: the bound check is mostly skipped"
    );
    assert!(
        same * 10 >= decisions * 9,
        "{bits:?}: only {same} of {decisions} folded decisions equal the unfolded ones"
    );
}

#[test]
fn tabular_folding_is_the_plain_task() {
    let spec = TabularSpec {
        policies: 2,
        states: 3,
        actions: 2,
        features: 2,
        psi_frac_bits: 8,
        w_frac_bits: 8,
        psi: (0..24).map(|i| (i * 37 % 23) as i16 * 16 - 100).collect(),
    };
    let blob = write_tabular(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    assert_eq!(model.folded_len(), (0, 0));
    let task = model.task(&[256, -128]).unwrap();
    let mut folded = FoldedTask::<0, 0>::new();
    model.fold_task(&task, &mut folded).unwrap();
    let mut scratch = Scratch::<0>::new();
    for s in 0..3 {
        let d = model.gpi(Input::State(s), &task, &mut scratch).unwrap();
        assert_eq!(model.gpi_folded(Input::State(s), &folded, &mut scratch), Ok(d));
    }
}

#[test]
fn folding_errors_are_distinct_and_keep_the_previous_task() {
    let dims = MlpDims {
        inputs: 3,
        hidden: vec![8],
        policies: 2,
        actions: 3,
        features: 2,
        layout: TrunkLayout::Shared,
    };
    let spec = random_mlp(&dims, 7);
    let blob = write_mlp(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    assert_eq!(model.folded_len(), (2 * 3 * 8, 6));
    let obs = [100i16, -200, 300];
    let mut scratch = Scratch::<8>::new();

    let mut empty = Folded::new();
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &empty, &mut scratch), Err(Error::NoTask));

    let good = model.task(&[512, -256]).unwrap();
    model.fold_task(&good, &mut empty).unwrap();
    let before = model.gpi_folded(Input::Observation(&obs), &empty, &mut scratch).unwrap();
    let wrong_len = sf_infer::Task::new(&[1, 2, 3]).unwrap();
    assert_eq!(model.fold_task(&wrong_len, &mut empty), Err(Error::TaskLengthMismatch));
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &empty, &mut scratch), Ok(before));

    let mut small = FoldedTask::<47, 6>::new();
    assert_eq!(model.fold_task(&good, &mut small), Err(Error::FoldBufferTooSmall));
    let mut few_rows = FoldedTask::<48, 5>::new();
    assert_eq!(model.fold_task(&good, &mut few_rows), Err(Error::FoldBufferTooSmall));
    let mut exact = FoldedTask::<48, 6>::new();
    model.fold_task(&good, &mut exact).unwrap();
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &exact, &mut scratch), Ok(before));

    // A buffer folded for another shape is refused, not misread.
    let other = random_mlp(&MlpDims { hidden: vec![4], ..dims }, 8);
    let other_blob = write_mlp(&other).unwrap();
    let other_model = Model::from_bytes(&other_blob).unwrap();
    assert_eq!(
        other_model.gpi_folded(Input::Observation(&obs), &exact, &mut scratch),
        Err(Error::FoldMismatch)
    );
}
