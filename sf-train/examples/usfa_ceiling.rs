//! Exact-value USFA-GPI: how much of the USFA transfer gap is ψ̂(s, a, z)'s approximation, and how
//! much is GPI over the candidate policies themselves?
//!
//! A USFA network acts on task w by GPI over C = {w} ∪ {w_j} (the 4 training tasks, as
//! `evaluate` builds it): `a = argmax_a max_{z∈C} ψ̂(s, a, z)ᵀw`. Each candidate z names a policy
//! π_z, greedy on `ψ̂(s, a, z)ᵀz` (the policy the USFA target bootstraps through). This example
//! replaces every `ψ̂(s, a, z)ᵀw` by the exact discounted value `Q^{π_z}(s, a)` on w, measured as
//! `gpi_ceiling` measures it for SF-DQN: the deterministic simulator steps `a` from the current
//! state, then follows π_z for HORIZON more steps. It reports, per seed and test target, on the
//! same episode starts and ε stream as `reacher results` (`eval_seed(1000 + seed, ·)`):
//!
//! - `learned`: USFA-GPI over C with the network's values (the headline's policy);
//! - `learned_own`: π_w alone, greedy on `ψ̂(s, a, w)ᵀw`;
//! - `exact_c`: GPI over C with exact values;
//! - `exact_sources`: GPI with exact values over the 4 training-task candidates only (what
//!   `gpi_ceiling` measures for SF-DQN's sources);
//! - `exact_own`: GPI with exact values over {w} alone (one exact improvement step of π_w).
//!
//! All are normalized by the DQN and random returns of REFERENCE, as the USFA headline is
//! (`results/usfa/`, normalized with `--baselines results/plain-5seeds/reacher-transfer.json`).
//! With fewer than the reference's 30 episodes, the normalization is the same affine map for
//! every column, so differences between columns stay paired.
//!
//! `cargo run --release -p sf-train --example usfa_ceiling -- [RUNS] [EPISODES] [HORIZON] [SEEDS]
//! [REFERENCE] [OUT] [TARGETS] [PARTS]` (defaults `runs-usfa/headline 30 60 0,1,2
//! results/plain-5seeds/reacher-transfer.json results/usfa-ceiling 4,5,...,11 c,sources,own`).
//! The exact-value jobs (seed × target × part) run on 2 threads, all `c` jobs first; after each
//! job OUT/ceiling.json and OUT/README.md are rewritten, so an interrupted run leaves its
//! finished entries, marked incomplete.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::ops::Range;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use serde_json::json;
use sf_train::deep::eval::{episode_return, eval_seed};
use sf_train::deep::method::one_hot;
use sf_train::deep::policy::{gpi_argmax, SfPolicy};
use sf_train::deep::results::load_policy;
use sf_train::deep::usfa::candidates;
use sf_train::env::Env;
use sf_train::reacher::config::{ReacherConfig, ACTIONS, FEATURES, TEST_TARGETS};
use sf_train::reacher::env::Reacher;

/// The exact-value parts, with the candidates (indices into C = {w} ∪ sources) each maximizes over.
const PARTS: [(&str, Range<usize>); 3] = [("c", 0..5), ("sources", 1..5), ("own", 0..1)];

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Exact `Q^{π_c}(s, a)` on task `w` (to `γ^(horizon+1)`): step `a`, then follow π_c, greedy on
/// `ψ̂(s, ·, z_c)ᵀz_c`.
#[allow(clippy::too_many_arguments)]
fn q_rollout(
    view: &SfPolicy,
    sim: &mut Reacher,
    state: [f64; 4],
    a: usize,
    c: usize,
    w: &[f64],
    gamma: f64,
    horizon: usize,
) -> f64 {
    let zc: Vec<f64> = view.candidates[c].iter().map(|&v| f64::from(v)).collect();
    sim.set_state(state);
    let mut phi = [0.0; FEATURES];
    let (mut obs, _) = sim.step(a, &mut phi);
    let mut q = dot(&phi, w);
    let mut disc = gamma;
    for _ in 0..horizon {
        let act = gpi_argmax(&view.psi_of(c, &obs), ACTIONS, FEATURES, &zc, 0..1).1;
        obs = sim.step(act, &mut phi).0;
        q += disc * dot(&phi, w);
        disc *= gamma;
    }
    q
}

/// Mean return of GPI over the candidates `cs` of `view`, with the network's values
/// (`exact = false`) or exact ones.
#[allow(clippy::too_many_arguments)]
fn gpi_return(
    view: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    cs: Range<usize>,
    exact: bool,
    episodes: usize,
    seed: u64,
    epsilon: f64,
    gamma: f64,
    horizon: usize,
) -> f64 {
    let mut env = Reacher::new(cfg.clone()).unwrap();
    let mut sim = Reacher::new(cfg.clone()).unwrap();
    let mut choose = |psi: &[f32], env: &Reacher| {
        if !exact {
            return gpi_argmax(psi, ACTIONS, FEATURES, w, cs.clone()).1;
        }
        let state = env.state();
        let mut best = (0, f64::NEG_INFINITY);
        for a in 0..ACTIONS {
            for c in cs.clone() {
                let q = q_rollout(view, &mut sim, state, a, c, w, gamma, horizon);
                if q > best.1 {
                    best = (a, q);
                }
            }
        }
        best.0
    };
    (0..episodes)
        .map(|k| episode_return(view, &mut env, w, eval_seed(seed, k), epsilon, &mut choose))
        .sum::<f64>()
        / episodes as f64
}

/// One seed × target: raw returns, `None` while a part has not run.
#[derive(Clone)]
struct Entry {
    seed: u64,
    target: usize,
    dqn: f64,
    random: f64,
    learned: f64,
    learned_own: f64,
    exact: [Option<f64>; 3],
}

impl Entry {
    fn norm(&self, x: f64) -> f64 {
        (x - self.random) / (self.dqn - self.random)
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, default: &str| args.get(i).map_or(default, String::as_str).to_string();
    let runs = arg(1, "runs-usfa/headline");
    let episodes: usize = arg(2, "30").parse().expect("EPISODES");
    let horizon: usize = arg(3, "60").parse().expect("HORIZON");
    let seeds: Vec<u64> = arg(4, "0,1,2").split(',').map(|s| s.parse().expect("SEEDS")).collect();
    let reference = arg(5, "results/plain-5seeds/reacher-transfer.json");
    let out_dir = std::path::PathBuf::from(arg(6, "results/usfa-ceiling"));
    let all_targets = TEST_TARGETS.map(|k| k.to_string()).join(",");
    let targets: Vec<usize> = arg(7, &all_targets).split(',').map(|s| s.parse().expect("TARGETS")).collect();
    let parts: Vec<usize> = arg(8, "c,sources,own")
        .split(',')
        .map(|p| PARTS.iter().position(|q| q.0 == p).expect("PARTS: c, sources or own"))
        .collect();
    let command =
        format!("cargo run --release -p sf-train --example usfa_ceiling -- {}", args[1..].join(" "));
    let table: serde_json::Value =
        serde_json::from_reader(std::fs::File::open(&reference).expect("REFERENCE")).expect("REFERENCE json");
    let rows = table["rows"].as_array().unwrap();
    let policies: Vec<_> = seeds
        .iter()
        .map(|s| {
            let (p, meta) = load_policy(&Path::new(&runs).join(format!("usfa-s{s}"))).unwrap();
            assert!(meta.step >= meta.total_steps(), "usfa-s{s} has not finished training");
            (p, meta)
        })
        .collect();
    let t0 = std::time::Instant::now();
    // The learned columns are cheap: computed first, in order.
    let mut entries = Vec::new();
    let mut views = Vec::new();
    for (&seed, (p, meta)) in seeds.iter().zip(&policies) {
        for &k in &targets {
            let row = rows
                .iter()
                .find(|r| r["seed"].as_u64() == Some(seed) && r["target"].as_u64() == Some(k as u64))
                .expect("REFERENCE lacks this seed and target");
            let w = one_hot(k);
            let view = p.with_candidates(&candidates(&w, &meta.tasks)).unwrap();
            let cfg = &meta.config;
            let learned_of = |cs| {
                gpi_return(
                    &view,
                    &cfg.reacher,
                    &w,
                    cs,
                    false,
                    episodes,
                    1000 + seed,
                    cfg.epsilon_test,
                    cfg.gamma,
                    0,
                )
            };
            entries.push(Entry {
                seed,
                target: k,
                dqn: row["dqn"].as_f64().unwrap(),
                random: row["random"].as_f64().unwrap(),
                learned: learned_of(0..5),
                learned_own: learned_of(0..1),
                exact: [None; 3],
            });
            views.push(view);
        }
    }
    let jobs: Vec<(usize, usize)> =
        parts.iter().flat_map(|&part| (0..entries.len()).map(move |e| (part, e))).collect();
    let next = AtomicUsize::new(0);
    let shared = Mutex::new(entries);
    let write = |entries: &[Entry], done: usize| {
        let cfg = (episodes, horizon, t0.elapsed().as_secs_f64(), done, jobs.len(), command.as_str());
        write_outputs(&out_dir, entries, cfg);
    };
    write(&shared.lock().unwrap(), 0);
    let done = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(part, e)) = jobs.get(i) else { break };
                let (seed, k) = {
                    let g = shared.lock().unwrap();
                    (g[e].seed, g[e].target)
                };
                let meta = &policies[seeds.iter().position(|&s| s == seed).unwrap()].1;
                let cfg = &meta.config;
                let started = std::time::Instant::now();
                let r = gpi_return(
                    &views[e],
                    &cfg.reacher,
                    &one_hot(k),
                    PARTS[part].1.clone(),
                    true,
                    episodes,
                    1000 + seed,
                    cfg.epsilon_test,
                    cfg.gamma,
                    horizon,
                );
                let mut g = shared.lock().unwrap();
                g[e].exact[part] = Some(r);
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                eprintln!(
                    "seed {seed} target {k} exact {}: {r:.2} ({:.0} s; {n}/{} jobs, {:.0} s in all)",
                    PARTS[part].0,
                    started.elapsed().as_secs_f64(),
                    jobs.len(),
                    t0.elapsed().as_secs_f64()
                );
                write(&g, n);
            });
        }
    });
    print!("{}", std::fs::read_to_string(out_dir.join("README.md")).unwrap());
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean and sample standard deviation.
fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = mean(v);
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt())
}

/// One column of the summary: an entry's raw return, `None` while its job has not run.
type Column = dyn Fn(&Entry) -> Option<f64>;

/// `(episodes, horizon, seconds, jobs done, jobs, command)`.
type RunInfo<'a> = (usize, usize, f64, usize, usize, &'a str);

/// Rewrites OUT/ceiling.json and OUT/README.md from the entries so far.
fn write_outputs(out: &Path, entries: &[Entry], (episodes, horizon, secs, done, jobs, command): RunInfo) {
    let complete = done == jobs;
    let fmt = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
    let fmtn = |e: &Entry, x: Option<f64>| x.map_or("–".to_string(), |v| format!("{:.3}", e.norm(v)));
    let mut md = format!(
        "# USFA-GPI with exact candidate values\n\n`{command}`\n\n{episodes} episodes per task (the \
         first {episodes} of `reacher results`' episode starts and ε stream), rollout horizon \
         {horizon}; {done} of {jobs} exact-value jobs done{} after {secs:.0} s. Raw returns, then \
         normalized by the reference's DQN and random returns. Columns: learned USFA-GPI over C = \
         {{w}} ∪ sources, learned π_w alone, exact-value GPI over C, over the 4 sources only, over \
         {{w}} only.\n\n",
        if complete { "" } else { " (**partial**: a dash is a job that had not finished)" }
    );
    md += "| seed | target | learned GPI | learned π_w | exact C | exact sources | exact {w} | DQN | random \
           | norm. learned GPI | norm. learned π_w | norm. exact C | norm. exact sources | norm. exact {w} |\n";
    md += "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for e in entries {
        md += &format!(
            "| {} | {} | {:.2} | {:.2} | {} | {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {} | {} | {} |\n",
            e.seed,
            e.target,
            e.learned,
            e.learned_own,
            fmt(e.exact[0]),
            fmt(e.exact[1]),
            fmt(e.exact[2]),
            e.dqn,
            e.random,
            e.norm(e.learned),
            e.norm(e.learned_own),
            fmtn(e, e.exact[0]),
            fmtn(e, e.exact[1]),
            fmtn(e, e.exact[2]),
        );
    }
    // Summary per column: per seed mean over its finished targets, then over seeds; axis
    // targets (4-7) and diagonal ones (8-11) apart.
    let mut seeds: Vec<u64> = entries.iter().map(|e| e.seed).collect();
    seeds.dedup();
    let columns: [(&str, &Column); 5] = [
        ("learned GPI", &|e| Some(e.learned)),
        ("learned π_w", &|e| Some(e.learned_own)),
        ("exact C", &|e| e.exact[0]),
        ("exact sources", &|e| e.exact[1]),
        ("exact {w}", &|e| e.exact[2]),
    ];
    md += "\n| normalized | mean over seeds ± sd | per seed | axis targets 4–7 per seed | diagonal 8–11 per seed | entries |\n";
    md += "|---|---:|---|---|---|---:|\n";
    let mut summary = Vec::new();
    for (name, get) in columns {
        let per = |s: u64, keep: &dyn Fn(usize) -> bool| -> Option<f64> {
            let v: Vec<f64> = entries
                .iter()
                .filter(|e| e.seed == s && keep(e.target))
                .filter_map(|e| get(e).map(|x| e.norm(x)))
                .collect();
            (!v.is_empty()).then(|| mean(&v))
        };
        let all: Vec<Option<f64>> = seeds.iter().map(|&s| per(s, &|_| true)).collect();
        let axis: Vec<Option<f64>> = seeds.iter().map(|&s| per(s, &|k| k < 8)).collect();
        let diag: Vec<Option<f64>> = seeds.iter().map(|&s| per(s, &|k| k >= 8)).collect();
        let n = entries.iter().filter(|e| get(e).is_some()).count();
        let list = |v: &[Option<f64>]| {
            v.iter().map(|x| x.map_or("–".into(), |x| format!("{x:.3}"))).collect::<Vec<_>>().join(", ")
        };
        let got: Vec<f64> = all.iter().flatten().copied().collect();
        let (m, sd) = if got.is_empty() { (f64::NAN, f64::NAN) } else { mean_std(&got) };
        md += &format!(
            "| {name} | {m:.3} ± {sd:.3} | {} | {} | {} | {n} of {} |\n",
            list(&all),
            list(&axis),
            list(&diag),
            entries.len()
        );
        summary.push(json!({
            "column": name, "mean": m, "std": sd, "per_seed": all, "axis_per_seed": axis,
            "diagonal_per_seed": diag, "entries": n,
        }));
    }
    let json = json!({
        "command": command,
        "episodes": episodes,
        "horizon": horizon,
        "seconds": secs,
        "complete": complete,
        "jobs_done": done,
        "jobs": jobs,
        "rows": entries.iter().map(|e| json!({
            "seed": e.seed, "target": e.target, "dqn": e.dqn, "random": e.random,
            "learned_gpi": e.learned, "learned_own": e.learned_own,
            "exact_c": e.exact[0], "exact_sources": e.exact[1], "exact_own": e.exact[2],
            "normalized_learned_gpi": e.norm(e.learned), "normalized_learned_own": e.norm(e.learned_own),
            "normalized_exact_c": e.exact[0].map(|x| e.norm(x)),
            "normalized_exact_sources": e.exact[1].map(|x| e.norm(x)),
            "normalized_exact_own": e.exact[2].map(|x| e.norm(x)),
        })).collect::<Vec<_>>(),
        "summary": summary,
    });
    std::fs::create_dir_all(out).unwrap();
    std::fs::write(out.join("ceiling.json"), serde_json::to_string_pretty(&json).unwrap() + "\n").unwrap();
    std::fs::write(out.join("README.md"), md).unwrap();
}
