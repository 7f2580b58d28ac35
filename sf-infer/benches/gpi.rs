//! GPI decision cost on the host: int16 table, int8 MLP (shared and per-policy trunk), and a
//! plain f32 implementation of the same MLP shape as the baseline measured in the same run (a
//! cost baseline: same MACs, dequantized weights).
//!
//! Run with `bench/gpi.sh`, which turns criterion's estimates into ns/decision, MACs/decision
//! and ratios against the f32 baseline.
#![allow(
    missing_docs,
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::needless_range_loop
)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::{random_mlp, MlpDims, Rng};
use criterion::{criterion_group, criterion_main, Criterion};
use sf_infer::mlp::TrunkLayout;
use sf_infer::quantize::multiplier_value;
use sf_infer::writer::{write_mlp, write_tabular, MlpSpec, TabularSpec};
use sf_infer::{FoldedTask, Input, Model, Scratch};
use std::hint::black_box;

/// Reacher size: 6 inputs (cos/sin θ1, θ2 and the two velocities), a 64-64 trunk,
/// 4 policies × 9 actions × 12 features.
fn reacher_dims(layout: TrunkLayout) -> MlpDims {
    MlpDims { inputs: 6, hidden: vec![64, 64], policies: 4, actions: 9, features: 12, layout }
}

/// The same network in f32: dequantized weights, real activations, f32 ψ·w.
struct F32Mlp {
    layers: Vec<(Vec<f32>, Vec<f32>, usize)>, // (weights [out][in], bias, in)
    heads: Vec<(Vec<f32>, Vec<f32>)>,         // per policy: weights [A·d][h], bias
    h: usize,
    actions: usize,
    features: usize,
}

impl F32Mlp {
    fn from_spec(spec: &MlpSpec) -> F32Mlp {
        let deq = |d: &sf_infer::writer::DenseSpec| {
            let rows = d.shift.len();
            let cols = d.weights.len() / rows;
            let mut w = vec![0f32; rows * cols];
            let mut b = vec![0f32; rows];
            for r in 0..rows {
                let m = multiplier_value(d.multiplier[r], d.shift[r]) as f32;
                for c in 0..cols {
                    w[r * cols + c] = d.weights[r * cols + c] as f32 * m;
                }
                b[r] = d.bias[r] as f32 * m;
            }
            (w, b, cols)
        };
        let layers = spec.trunks[0].iter().map(|l| deq(&l.dense)).collect();
        let heads = spec.heads.iter().map(deq).map(|(w, b, _)| (w, b)).collect();
        F32Mlp { layers, heads, h: 64, actions: spec.actions, features: spec.features }
    }

    fn gpi(&self, obs: &[f32], w: &[f32]) -> (usize, f32) {
        let mut x = [0f32; 64];
        let mut y = [0f32; 64];
        x[..obs.len()].copy_from_slice(obs);
        let mut n = obs.len();
        for (wt, b, cols) in &self.layers {
            let rows = b.len();
            for r in 0..rows {
                let row = &wt[r * cols..(r + 1) * cols];
                let s: f32 = row.iter().zip(&x[..n]).map(|(a, b)| a * b).sum::<f32>() + b[r];
                y[r] = s.max(0.0);
            }
            std::mem::swap(&mut x, &mut y);
            n = rows;
        }
        let mut best = (0, f32::NEG_INFINITY);
        for (hw, hb) in &self.heads {
            for a in 0..self.actions {
                let mut q = 0f32;
                for k in 0..self.features {
                    let r = a * self.features + k;
                    let row = &hw[r * self.h..(r + 1) * self.h];
                    let psi: f32 = row.iter().zip(&x[..n]).map(|(a, b)| a * b).sum::<f32>() + hb[r];
                    q += psi * w[k];
                }
                if q > best.1 {
                    best = (a, q);
                }
            }
        }
        best
    }
}

fn bench_gpi(c: &mut Criterion) {
    let mut rng = Rng(42);
    let obs: Vec<Vec<i16>> = (0..64).map(|_| (0..6).map(|_| rng.int(-256, 256) as i16).collect()).collect();
    let w_fixed: Vec<i16> = (0..12).map(|k| if k == 5 { 1 << 10 } else { 0 }).collect();

    for (name, layout) in
        [("mlp_shared_int8", TrunkLayout::Shared), ("mlp_per_policy_int8", TrunkLayout::PerPolicy)]
    {
        let spec = random_mlp(&reacher_dims(layout), 1);
        let blob = write_mlp(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let task = model.task(&w_fixed).unwrap();
        let mut scratch = Scratch::<64>::new();
        println!("MACS {name} {}", model.macs_per_decision());
        let mut i = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % obs.len();
                black_box(model.gpi(Input::Observation(black_box(&obs[i])), &task, &mut scratch).unwrap())
            })
        });
        // The same decisions after folding w into the heads once (4·9 rows of 64).
        let mut folded = FoldedTask::<{ 4 * 9 * 64 }, { 4 * 9 }>::new();
        model.fold_task(&task, &mut folded).unwrap();
        let folded_name = format!("{name}_folded");
        println!("MACS {folded_name} {}", model.macs_per_decision_folded());
        c.bench_function(&folded_name, |b| {
            b.iter(|| {
                i = (i + 1) % obs.len();
                black_box(
                    model.gpi_folded(Input::Observation(black_box(&obs[i])), &folded, &mut scratch).unwrap(),
                )
            })
        });
        // Setting a task: the O(P·A·d·h) fold, done once per task switch.
        println!("MACS {name}_fold_task {}", 2 * 4 * 9 * 12 * 64);
        c.bench_function(&format!("{name}_fold_task"), |b| {
            b.iter(|| model.fold_task(black_box(&task), &mut folded).unwrap())
        });
    }

    // f32 baseline of the shared-trunk network. The input quantizer is skipped (the f32 net
    // takes real inputs directly), which only favours the baseline.
    let spec = random_mlp(&reacher_dims(TrunkLayout::Shared), 1);
    let f = F32Mlp::from_spec(&spec);
    let obs_f: Vec<Vec<f32>> = obs.iter().map(|o| o.iter().map(|&x| x as f32 / 256.0).collect()).collect();
    let w_f: Vec<f32> = w_fixed.iter().map(|&x| x as f32 / 1024.0).collect();
    let f32_macs = 6 * 64 + 64 * 64 + 4 * 9 * 12 * 64 + 4 * 9 * 12;
    println!("MACS mlp_shared_f32 {f32_macs}");
    let mut i = 0;
    c.bench_function("mlp_shared_f32", |b| {
        b.iter(|| {
            i = (i + 1) % obs_f.len();
            black_box(f.gpi(black_box(&obs_f[i]), &w_f))
        })
    });

    // Tabular: 4 policies × 1000 states × 9 actions × 12 features (864 KB of int16).
    let (p, s, a, d) = (4, 1000, 9, 12);
    let spec = TabularSpec {
        policies: p,
        states: s,
        actions: a,
        features: d,
        psi_frac_bits: 11,
        w_frac_bits: 10,
        psi: (0..p * s * a * d).map(|_| rng.int(-20000, 20000) as i16).collect(),
    };
    let blob = write_tabular(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let task = model.task(&w_fixed).unwrap();
    println!("MACS tabular_int16 {}", model.macs_per_decision());
    let states: Vec<u32> = (0..64).map(|_| rng.int(0, s as i64 - 1) as u32).collect();
    let mut i = 0;
    let mut scratch = Scratch::<0>::new();
    c.bench_function("tabular_int16", |b| {
        b.iter(|| {
            i = (i + 1) % states.len();
            black_box(model.gpi(Input::State(black_box(states[i])), &task, &mut scratch).unwrap())
        })
    });
}

criterion_group!(benches, bench_gpi);
criterion_main!(benches);
