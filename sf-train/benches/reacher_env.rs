//! Single-thread reacher steps: one control step (physics, observation, 12 features), with an
//! episode reset every 100 steps as in training. Run through `bench/reacher_steps.sh`, which
//! compares it with Gymnasium's MuJoCo `Reacher-v5` measured in the same run.

use criterion::{criterion_group, criterion_main, Criterion};
use sf_train::env::Env;
use sf_train::reacher::config::ReacherConfig;
use sf_train::reacher::env::Reacher;
use std::hint::black_box;

/// The allocator of the `sf-train` binary, so the bench measures the env as training runs it.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn bench(c: &mut Criterion) {
    for substeps in [1usize, 2, 4] {
        let cfg = ReacherConfig { substeps, physics_dt: 0.02 / substeps as f64, ..ReacherConfig::default() };
        let mut env = Reacher::new(cfg).expect("valid config");
        env.reset(0);
        let mut phi = [0.0; 12];
        let mut i = 0usize;
        c.bench_function(&format!("reacher_step_substeps_{substeps}"), |b| {
            b.iter(|| {
                i += 1;
                let (obs, done) = env.step(black_box(i * 7 % 9), &mut phi);
                if done {
                    env.reset(i as u64);
                }
                black_box(obs)
            })
        });
    }
    let mut env = Reacher::new(ReacherConfig::default()).expect("valid config");
    let mut seed = 0u64;
    c.bench_function("reacher_reset", |b| {
        b.iter(|| {
            seed += 1;
            black_box(env.reset(black_box(seed)))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
