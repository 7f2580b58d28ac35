//! How much of the SF-DQN transfer gap is the SF approximation, and how much is GPI itself?
//!
//! Replaces every learned `ψ̂_j(s,a)ᵀw` by the exact discounted value of source policy π_j
//! (greedy on its own training task, as the SF targets define it), measured by rolling the
//! deterministic simulator forward from the current state: one step of `a`, then π_j for
//! `horizon` more steps. GPI over those Monte-Carlo values is GPI with ε = 0 in the bound, the
//! best that *any* SF approximation of these 4 source policies can do. Episodes start from the
//! same states, with the same ε-greedy stream, as `reacher results`, so the learned-GPI column
//! equals that of `reacher results` on RUNS, and both are normalized by REFERENCE (below).
//!
//! `cargo run --release -p sf-train --example gpi_ceiling -- [RUNS] [EPISODES] [HORIZON] [SEEDS]
//! [REFERENCE]` (defaults `runs 30 60 0,1,2 results/probes/candle-3seeds/reacher-transfer.json`; about 18 min on 2
//! cores). REFERENCE is the `reacher results` file whose DQN and random returns normalize the
//! table; it must hold every seed and test target asked for.
//!
//! With `--errors` first, it profiles the SF error instead: along learned-GPI episodes, how far
//! `ψ̂_j(s,a)ᵀw` is from the exact value, for each source's own greedy action and for the others,
//! and what the learned decisions lose against exact GPI. It also splits off the part of the
//! error that varies across one source's actions (`e_a − mean_a e_a`, the part that can reorder
//! them) and sets it beside how much the exact values themselves vary across those actions.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use sf_train::deep::eval::{episode_return, eval_seed};
use sf_train::deep::method::one_hot;
use sf_train::deep::policy::{gpi_argmax, q_of, SfPolicy};
use sf_train::deep::results::load_policy;
use sf_train::env::Env;
use sf_train::reacher::config::{ACTIONS, FEATURES, TEST_TARGETS};
use sf_train::reacher::env::Reacher;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Exact `Q^{π_j}(s, a)` on task `w` (to `γ^(horizon+1)`): step `a`, then follow π_j greedily.
#[allow(clippy::too_many_arguments)]
fn q_rollout(
    p: &SfPolicy,
    sim: &mut Reacher,
    state: [f64; 4],
    a: usize,
    j: usize,
    wj: &[f64],
    w: &[f64],
    gamma: f64,
    horizon: usize,
) -> f64 {
    sim.set_state(state);
    let mut phi = [0.0; FEATURES];
    let (mut obs, _) = sim.step(a, &mut phi);
    let mut q = dot(&phi, w);
    let mut disc = gamma;
    for _ in 0..horizon {
        let psi = p.psi_of(j, &obs);
        let act = gpi_argmax(&psi, ACTIONS, FEATURES, wj, 0..1).1;
        obs = sim.step(act, &mut phi).0;
        q += disc * dot(&phi, w);
        disc *= gamma;
    }
    q
}

/// Mean return of learned GPI and of Monte-Carlo ("exact-SF") GPI over the same episodes.
#[allow(clippy::too_many_arguments)]
fn task_returns(
    p: &SfPolicy,
    tasks: &[Vec<f64>],
    cfg: &sf_train::reacher::config::ReacherConfig,
    w: &[f64],
    episodes: usize,
    seed: u64,
    epsilon: f64,
    gamma: f64,
    horizon: usize,
) -> (f64, f64) {
    let mut env = Reacher::new(cfg.clone()).unwrap();
    let mut sim = Reacher::new(cfg.clone()).unwrap();
    let mut learned_gpi = |psi: &[f32], _: &Reacher| gpi_argmax(psi, ACTIONS, FEATURES, w, 0..tasks.len()).1;
    let mut exact_gpi = |_: &[f32], env: &Reacher| {
        let state = env.state();
        let mut best = (0, f64::NEG_INFINITY);
        for a in 0..ACTIONS {
            for (j, wj) in tasks.iter().enumerate() {
                let q = q_rollout(p, &mut sim, state, a, j, wj, w, gamma, horizon);
                if q > best.1 {
                    best = (a, q);
                }
            }
        }
        best.0
    };
    let (mut learned, mut exact) = (0.0, 0.0);
    for k in 0..episodes {
        // The same episode starts and ε stream as `reacher results`.
        let s = eval_seed(seed, k);
        learned += episode_return(p, &mut env, w, s, epsilon, &mut learned_gpi);
        exact += episode_return(p, &mut env, w, s, epsilon, &mut exact_gpi);
    }
    (learned / episodes as f64, exact / episodes as f64)
}

fn main() {
    let mut args: Vec<String> = std::env::args().collect();
    let errors = args.get(1).is_some_and(|a| a == "--errors");
    if errors {
        args.remove(1);
    }
    let runs = args.get(1).map_or("runs", String::as_str).to_string();
    let episodes: usize = args.get(2).map_or(30, |s| s.parse().expect("EPISODES"));
    let horizon: usize = args.get(3).map_or(60, |s| s.parse().expect("HORIZON"));
    let seeds: Vec<u64> =
        args.get(4).map_or("0,1,2", String::as_str).split(',').map(|s| s.parse().expect("SEEDS")).collect();
    if errors {
        for &seed in &seeds {
            error_profile(&runs, seed, episodes, horizon);
        }
        return;
    }
    let reference = args.get(5).map_or("results/probes/candle-3seeds/reacher-transfer.json", String::as_str);
    let results: serde_json::Value =
        serde_json::from_reader(std::fs::File::open(reference).expect("REFERENCE")).expect("REFERENCE json");
    let rows = results["rows"].as_array().unwrap().clone();
    let jobs: Vec<(u64, usize)> =
        seeds.iter().flat_map(|&s| TEST_TARGETS.iter().map(move |&k| (s, k))).collect();
    let next = AtomicUsize::new(0);
    let out = Mutex::new(Vec::new());
    let policies: Vec<_> =
        seeds.iter().map(|s| load_policy(&Path::new(&runs).join(format!("sfdqn-s{s}"))).unwrap()).collect();
    let t0 = std::time::Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(seed, k)) = jobs.get(i) else { break };
                let (p, meta) = &policies[seeds.iter().position(|&s| s == seed).unwrap()];
                let (learned, exact) = task_returns(
                    p,
                    &meta.tasks,
                    &meta.config.reacher,
                    &one_hot(k),
                    episodes,
                    1000 + seed,
                    meta.config.epsilon_test,
                    meta.config.gamma,
                    horizon,
                );
                eprintln!(
                    "seed {seed} target {k}: learned {learned:.2}, exact-SF {exact:.2} ({:.0} s)",
                    t0.elapsed().as_secs_f64()
                );
                out.lock().unwrap().push((seed, k, learned, exact));
            });
        }
    });
    let mut out = out.into_inner().unwrap();
    out.sort_by_key(|r| (r.0, r.1));
    println!("| seed | target | learned GPI | exact-SF GPI | DQN | random | normalized learned | normalized exact-SF |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut per_seed: Vec<SeedScores> =
        seeds.iter().map(|&seed| SeedScores { seed, learned: vec![], exact: vec![] }).collect();
    for (seed, k, learned, exact) in out {
        let row = rows
            .iter()
            .find(|r| r["seed"].as_u64() == Some(seed) && r["target"].as_u64() == Some(k as u64))
            .expect("REFERENCE lacks this seed and target");
        let (dqn, random) = (row["dqn"].as_f64().unwrap(), row["random"].as_f64().unwrap());
        let norm = |x: f64| (x - random) / (dqn - random);
        println!(
            "| {seed} | {k} | {learned:.2} | {exact:.2} | {dqn:.2} | {random:.2} | {:.3} | {:.3} |",
            norm(learned),
            norm(exact)
        );
        let e = per_seed.iter_mut().find(|e| e.seed == seed).unwrap();
        e.learned.push(norm(learned));
        e.exact.push(norm(exact));
    }
    let (ml, sl) = mean_std(&per_seed.iter().map(|e| mean(&e.learned)).collect::<Vec<_>>());
    let (me, se) = mean_std(&per_seed.iter().map(|e| mean(&e.exact)).collect::<Vec<_>>());
    println!(
        "\nMean normalized return over seeds: learned GPI {ml:.3} ± {sl:.3}, exact-SF GPI {me:.3} ± {se:.3}."
    );
    for e in &per_seed {
        // TEST_TARGETS lists the 4 axis targets, then the 4 diagonal ones.
        println!(
            "seed {}: axis targets learned {:.3}, exact-SF {:.3}; diagonal learned {:.3}, exact-SF {:.3}",
            e.seed,
            mean(&e.learned[..4]),
            mean(&e.exact[..4]),
            mean(&e.learned[4..]),
            mean(&e.exact[4..])
        );
    }
    println!(
        "({episodes} episodes per task, rollout horizon {horizon}, {:.0} s)",
        t0.elapsed().as_secs_f64()
    );
}

/// One seed's normalized returns, in `TEST_TARGETS` order.
struct SeedScores {
    seed: u64,
    learned: Vec<f64>,
    exact: Vec<f64>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean and sample standard deviation.
fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = mean(v);
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt())
}

/// Sums for one group of test tasks.
#[derive(Default)]
struct ErrorSums {
    own: (f64, f64, usize),
    other: (f64, f64, usize),
    /// Σ|e_a − mean_a e_a| and Σ|Q_a − mean_a Q_a| over (decision, source, action): the part of
    /// the error that reorders one source's actions, against the true spread it must resolve.
    spread: (f64, f64, usize),
    regret: f64,
    differ: usize,
    decisions: usize,
}

/// The `--errors` profile of one seed's run (see the module doc).
fn error_profile(runs: &str, seed: u64, episodes: usize, horizon: usize) {
    let (p, meta) = load_policy(&Path::new(runs).join(format!("sfdqn-s{seed}"))).unwrap();
    let cfg = &meta.config;
    let mut env = Reacher::new(cfg.reacher.clone()).unwrap();
    let mut sim = Reacher::new(cfg.reacher.clone()).unwrap();
    let mut groups = [ErrorSums::default(), ErrorSums::default()];
    for (ti, &k) in TEST_TARGETS.iter().enumerate() {
        let w = one_hot(k);
        let g = &mut groups[usize::from(ti >= 4)];
        let mut profile = |psi: &[f32], env: &Reacher| {
            let learned = gpi_argmax(psi, ACTIONS, FEATURES, &w, 0..meta.tasks.len()).1;
            let state = env.state();
            let mut exact = [f64::NEG_INFINITY; ACTIONS];
            for (j, wj) in meta.tasks.iter().enumerate() {
                let own = gpi_argmax(psi, ACTIONS, FEATURES, wj, j..j + 1).1;
                let (mut errs, mut qs) = ([0.0; ACTIONS], [0.0; ACTIONS]);
                for (a, best) in exact.iter_mut().enumerate() {
                    let q = q_rollout(&p, &mut sim, state, a, j, wj, &w, cfg.gamma, horizon);
                    *best = best.max(q);
                    let err = q_of(psi, ACTIONS, FEATURES, &w, j, a) - q;
                    let sum = if a == own { &mut g.own } else { &mut g.other };
                    *sum = (sum.0 + err, sum.1 + err.abs(), sum.2 + 1);
                    (errs[a], qs[a]) = (err, q);
                }
                let (me, mq) = (mean(&errs), mean(&qs));
                for (e, q) in errs.iter().zip(&qs) {
                    g.spread = (g.spread.0 + (e - me).abs(), g.spread.1 + (q - mq).abs(), g.spread.2 + 1);
                }
            }
            let top = exact.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            g.regret += top - exact[learned];
            g.differ += usize::from(exact[learned] < top);
            g.decisions += 1;
            learned
        };
        for e in 0..episodes {
            episode_return(&p, &mut env, &w, eval_seed(1000 + seed, e), cfg.epsilon_test, &mut profile);
        }
    }
    for (name, g) in ["axis targets 4-7", "diagonal targets 8-11"].iter().zip(&groups) {
        let m = |s: (f64, f64, usize)| (s.0 / s.2 as f64, s.1 / s.2 as f64);
        let ((bo, ao), (bx, ax)) = (m(g.own), m(g.other));
        println!(
            "seed {seed}, {name}: ψ̂ᵀw − Q, source's own action: bias {bo:+.4}, mean |err| {ao:.4}; other actions: \
             bias {bx:+.4}, mean |err| {ax:.4}; learned GPI picks a worse action than exact GPI in {:.1} % \
             of {} decisions, losing {:.4} of Q each on average; across one source's actions, mean \
             |e − mean_a e| {:.4} against the exact Q's own spread mean |Q − mean_a Q| {:.4}",
            100.0 * g.differ as f64 / g.decisions as f64,
            g.decisions,
            g.regret / g.decisions as f64,
            g.spread.0 / g.spread.2 as f64,
            g.spread.1 / g.spread.2 as f64
        );
    }
}
