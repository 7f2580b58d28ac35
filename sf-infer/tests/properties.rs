//! Property tests of the fixed-point inference against independent f64 references.
//!
//! Tabular: the reference is ψ and w in f64; the documented bound is
//! `Σ_k |w̃_k|·2^-(fψ+1) + |ψ_k|·2^-(fw+1)` (rounding of ψ and of w; the dot product is exact).
//! MLP: the reference is the same integer network evaluated in exact real arithmetic, and the
//! bound is propagated from the ≤ 1 LSB bound of every requantization (see `common`).
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{f64_gpi, random_mlp, random_mlp_with, reference_q, MlpDims, Rng};
use proptest::prelude::*;
use sf_infer::mlp::{HeadBits, TrunkLayout};
use sf_infer::quantize::{frac_bits_for, from_fixed, to_fixed_i16};
use sf_infer::writer::{write_mlp, write_tabular, TabularSpec};
use sf_infer::{Input, Model, Scratch};

#[derive(Debug, Clone)]
struct Table {
    p: usize,
    s: usize,
    a: usize,
    d: usize,
    psi: Vec<f64>,
    w: Vec<f64>,
}

fn table() -> impl Strategy<Value = Table> {
    (1usize..4, 1usize..5, 1usize..7, 1usize..9, 0.1f64..12.0, 0.1f64..6.0).prop_flat_map(
        |(p, s, a, d, psi_max, w_max)| {
            (prop::collection::vec(-psi_max..psi_max, p * s * a * d), prop::collection::vec(-w_max..w_max, d))
                .prop_map(move |(psi, w)| Table { p, s, a, d, psi, w })
        },
    )
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| f64::max(m, x.abs()))
}

proptest! {
    // 256 cases: proptest's default, which the PROPTEST_CASES variable overrides
    // (scripts/miri.sh sets 8: miri is ~100x slower than native code).
    #![proptest_config(ProptestConfig::default())]

    #[test]
    fn tabular_q_within_bound_and_gpi_agrees(t in table()) {
        let fp = frac_bits_for(max_abs(&t.psi));
        let fw = frac_bits_for(max_abs(&t.w));
        let spec = TabularSpec {
            policies: t.p, states: t.s, actions: t.a, features: t.d,
            psi_frac_bits: fp, w_frac_bits: fw,
            psi: t.psi.iter().map(|&x| to_fixed_i16(x, fp).unwrap()).collect(),
        };
        let blob = write_tabular(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let w_fixed: Vec<i16> = t.w.iter().map(|&x| to_fixed_i16(x, fw).unwrap()).collect();
        let task = model.task(&w_fixed).unwrap();
        let (ep, ew) = (2f64.powi(-(fp as i32) - 1), 2f64.powi(-(fw as i32) - 1));
        let mut scratch = Scratch::<0>::new();
        for s in 0..t.s {
            let mut q_ref = vec![vec![0.0; t.a]; t.p];
            let mut worst = 0.0f64;
            for j in 0..t.p {
                let mut out = vec![0i64; t.a];
                model.q_values(j, Input::State(s as u32), &task, &mut scratch, &mut out).unwrap();
                for a in 0..t.a {
                    let base = ((j * t.s + s) * t.a + a) * t.d;
                    let psi = &t.psi[base..base + t.d];
                    let q64: f64 = psi.iter().zip(&t.w).map(|(p, w)| p * w).sum();
                    let bound: f64 = (0..t.d)
                        .map(|k| from_fixed(w_fixed[k].into(), fw).abs() * ep + psi[k].abs() * ew)
                        .sum();
                    let qf = from_fixed(out[a], model.q_frac_bits());
                    prop_assert!((qf - q64).abs() <= bound + 1e-12, "j={j} s={s} a={a}: {qf} vs {q64}, bound {bound}");
                    q_ref[j][a] = q64;
                    worst = worst.max(bound);
                }
            }
            let dec = model.gpi(Input::State(s as u32), &task, &mut scratch).unwrap();
            let (action, margin) = f64_gpi(&q_ref);
            if margin > 2.0 * worst {
                prop_assert_eq!(dec.action as usize, action);
            }
        }
    }

    #[test]
    fn mlp_q_within_bound_and_gpi_agrees(
        inputs in 1usize..7,
        hidden in prop::collection::vec(1usize..24, 0..3),
        policies in 1usize..4,
        actions in 1usize..6,
        features in 1usize..6,
        per_policy in any::<bool>(),
        wide_heads in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let layout = if per_policy { TrunkLayout::PerPolicy } else { TrunkLayout::Shared };
        let dims = MlpDims { inputs, hidden, policies, actions, features, layout };
        let bits = if wide_heads { HeadBits::Sixteen } else { HeadBits::Eight };
        let spec = random_mlp_with(&dims, seed, bits);
        let blob = write_mlp(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let mut rng = Rng(seed ^ 0xABCD);
        let w: Vec<f64> = (0..features).map(|_| rng.real(-2.0, 2.0)).collect();
        let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, spec.w_frac_bits).unwrap()).collect();
        let task = model.task(&w_fixed).unwrap();
        let mut scratch = Scratch::<32>::new();
        for _ in 0..8 {
            let obs: Vec<i16> = (0..inputs).map(|_| rng.int(-1200, 1200) as i16).collect();
            let reference = reference_q(&spec, &obs, &w, &w_fixed);
            let mut worst = 0.0f64;
            for (j, row) in reference.iter().enumerate() {
                let mut out = vec![0i64; actions];
                model.q_values(j, Input::Observation(&obs), &task, &mut scratch, &mut out).unwrap();
                for (a, &(q64, bound)) in row.iter().enumerate() {
                    let qf = from_fixed(out[a], model.q_frac_bits());
                    prop_assert!((qf - q64).abs() <= bound + 1e-9, "j={j} a={a}: {qf} vs {q64}, bound {bound}");
                    worst = worst.max(bound);
                }
            }
            let q_ref: Vec<Vec<f64>> = reference.iter().map(|r| r.iter().map(|x| x.0).collect()).collect();
            let dec = model.gpi(Input::Observation(&obs), &task, &mut scratch).unwrap();
            let (action, margin) = f64_gpi(&q_ref);
            if margin > 2.0 * worst {
                prop_assert_eq!(dec.action as usize, action);
            }
            // GPI's q is exactly the best q_values entry of its policy and action.
            let mut out = vec![0i64; actions];
            model.q_values(dec.policy as usize, Input::Observation(&obs), &task, &mut scratch, &mut out).unwrap();
            prop_assert_eq!(out[dec.action as usize], dec.q);
        }
    }
}

/// The GPI property checks above must actually compare decisions, not skip nearly all of them.
#[test]
fn margin_condition_is_not_vacuous() {
    let mut compared = 0;
    for seed in 0..200u64 {
        let dims = MlpDims {
            inputs: 4,
            hidden: vec![16],
            policies: 2,
            actions: 4,
            features: 3,
            layout: TrunkLayout::Shared,
        };
        let spec = random_mlp(&dims, seed);
        let mut rng = Rng(seed);
        let w: Vec<f64> = (0..3).map(|_| rng.real(-2.0, 2.0)).collect();
        let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, spec.w_frac_bits).unwrap()).collect();
        let obs: Vec<i16> = (0..4).map(|_| rng.int(-1200, 1200) as i16).collect();
        let r = reference_q(&spec, &obs, &w, &w_fixed);
        let worst = r.iter().flatten().map(|x| x.1).fold(0.0, f64::max);
        let q: Vec<Vec<f64>> = r.iter().map(|row| row.iter().map(|x| x.0).collect()).collect();
        if f64_gpi(&q).1 > 2.0 * worst {
            compared += 1;
        }
    }
    // The bound is a rigorous worst case, so many random decisions are too close to call; a
    // quarter being compared keeps the GPI check meaningful (71 of 200 when written).
    assert!(compared >= 50, "only {compared} of 200 random MLP decisions had a margin above 2·bound");
}
