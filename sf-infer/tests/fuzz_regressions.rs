//! Regression tests for what fuzzing (`fuzz/`, `scripts/fuzz.sh`) found, each reduced to the
//! smallest model that shows it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use sf_infer::mlp::{HeadBits, InputQuant, TrunkLayout};
use sf_infer::writer::{write_mlp, DenseSpec, MlpSpec};
use sf_infer::{FoldedTask, Input, Model, Scratch};

/// One policy, one action, two features, one input and no hidden layer: the head is the only
/// layer, with the given rows.
fn one_layer_mlp(head: DenseSpec) -> Vec<u8> {
    write_mlp(&MlpSpec {
        policies: 1,
        actions: 1,
        features: 2,
        layout: TrunkLayout::Shared,
        obs_frac_bits: 8,
        psi_frac_bits: 8,
        w_frac_bits: 10,
        input_quant: vec![InputQuant { multiplier: 1 << 30, shift: 0, zero_point: 0 }],
        trunks: vec![vec![]],
        heads: vec![head],
        head_bits: HeadBits::Eight,
    })
    .unwrap()
}

/// The folding exponent E comes from the weight columns only. A head whose only weight sits
/// in a row with a tiny requantization scale (shift −31) gets a large E (46 here), and then
/// `c = round(C·2^E)` of a row with a large bias and a large w no longer fits an `i64`: it
/// saturated, and the folded Q came out ≈ 2^17 instead of ≈ 2^22, far outside the bound of
/// the `fold` module (no ψ near its int16 clamp, E not at `EXP_MIN`). Found by the `gpi`
/// fuzz target's folded-versus-unfolded check.
#[test]
fn folded_bias_does_not_saturate_when_a_tiny_row_sets_a_large_exponent() {
    let blob = one_layer_mlp(DenseSpec {
        weights: vec![1, 0],
        bias: vec![0, 1024],
        multiplier: vec![1 << 30, 1 << 30],
        shift: vec![-31, -2],
    });
    let model = Model::from_bytes(&blob).unwrap();
    let w = [1i16, 32767];
    let task = model.task(&w).unwrap();
    let obs = [100i16];
    let input = Input::Observation(&obs);
    let mut scratch = Scratch::<1>::new();

    let mut psi = [0i16; 2];
    let Model::Mlp(m) = model else { unreachable!() };
    m.psi(0, &obs, 0, &mut scratch, &mut psi).unwrap();
    assert_eq!(psi, [0, 128], "no ψ is near the int16 clamp");
    let unfolded = model.gpi(input, &task, &mut scratch).unwrap();
    assert_eq!(unfolded.q, 128 * 32767);

    let mut folded = FoldedTask::<1, 1>::new();
    model.fold_task(&task, &mut folded).unwrap();
    assert_ne!(folded.exponent(0), Some(sf_infer::fold::EXP_MIN));
    let decision = model.gpi_folded(input, &folded, &mut scratch).unwrap();
    let bound = folded.error_bound(0).unwrap() + w.iter().map(|&x| i64::from(x).abs()).sum::<i64>();
    assert!(
        (decision.q - unfolded.q).abs() <= bound,
        "folded Q {} vs unfolded {}: differ by more than the bound {bound} (E = {:?})",
        decision.q,
        unfolded.q,
        folded.exponent(0)
    );
}
