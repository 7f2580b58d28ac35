//! One KTD-SF step (the O(D²) rank-one covariance update and the O(D·d) means) at D = 100 and
//! D = 1000 input features, beside one tabular TD-SF step at the same D: the in-run baseline
//! that makes the ratio, not the absolute time, the number to compare across machines.

use criterion::{criterion_group, criterion_main, Criterion};
use sf_train::tabular::ktd::{tabular_h, Ktd, KtdParams};
use sf_train::tabular::learn::SfTable;
use std::hint::black_box;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Feature dimension d of the cumulants (the seed MDP's).
const D_FEATURES: usize = 6;

fn bench(c: &mut Criterion) {
    for dim in [100usize, 1000] {
        // One action, so the D inputs are D states; a chain s → s + 1 (mod D).
        let phi: Vec<f64> = (0..D_FEATURES).map(|k| k as f64 / D_FEATURES as f64).collect();
        let mut ktd = Ktd::new(dim, D_FEATURES, KtdParams { process_noise: 1e-4, ..KtdParams::default() })
            .expect("valid parameters");
        let mut i = 0usize;
        c.bench_function(&format!("ktd_step_d{dim}"), |b| {
            b.iter(|| {
                i = (i + 7) % dim;
                let h = tabular_h(1, 0.9, i, 0, Some(((i + 1) % dim, 0)));
                ktd.update(black_box(&h), black_box(&phi));
            })
        });
        let mut td = SfTable::zeros(dim, 1, D_FEATURES);
        let mut j = 0usize;
        c.bench_function(&format!("td_step_d{dim}"), |b| {
            b.iter(|| {
                j = (j + 7) % dim;
                td.td_update(black_box(j), 0, black_box(&phi), 0.9, Some(((j + 1) % dim, 0)));
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
