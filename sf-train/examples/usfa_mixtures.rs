//! Held-out mixed tasks: USFA-GPI against SF-GPI on signed task vectors that are neither training
//! nor test one-hots.
//!
//! The tasks: 12 vectors w, each 12 independent standard normal entries (Box–Muller on
//! `ChaCha8Rng::seed_from_u64(MIX_SEED)`, drawn in order) scaled to unit norm, so every target is
//! in every task, rewarded or penalized. They were fixed before any return was looked at. A
//! greedy policy depends on w's direction only, so the norm changes nothing but the return's scale.
//!
//! Per task, on paired episodes (episode starts and ε stream `eval_seed(EVAL_BASE, k)`, the same
//! for every policy, through `episode_return`), ε = the runs' `epsilon_test`:
//!
//! - SF-GPI: GPI over the 4 source policies of the SF-DQN checkpoint SF;
//! - USFA-GPI of each USFA seed: GPI over C = {w} ∪ the 4 training tasks (as `evaluate` builds C),
//!   and that network's π_w alone (z = w, greedy on `ψ̂(s, a, w)ᵀw`);
//! - the random policy, for scale.
//!
//! The comparison is the paired difference `USFA-GPI − SF-GPI` per episode, for each seed and for
//! the mean over seeds, with its standard error over episodes (`sd / √n`): "≥ within 2 SE" when
//! `mean + 2 SE ≥ 0`. Returns are raw, undiscounted over the 100-step episode: no DQN was trained
//! on these tasks, so nothing is normalized.
//!
//! `cargo run --release -p sf-train --example usfa_mixtures -- [RUNS] [SEEDS] [SF] [EPISODES]
//! [OUT]` (defaults `runs-usfa/headline 0,1,2 models/reacher-ckpt 30 results/usfa-mixtures`);
//! it writes OUT/mixtures.json and OUT/README.md.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use sf_train::deep::eval::{episode_return, eval_seed};
use sf_train::deep::policy::{gpi_argmax, SfPolicy};
use sf_train::deep::results::load_policy;
use sf_train::deep::usfa::candidates;
use sf_train::reacher::config::{ReacherConfig, ACTIONS, FEATURES};
use sf_train::reacher::env::Reacher;

/// Seed of the 12 task vectors.
const MIX_SEED: u64 = 0x5EED_2026;
/// Number of mixed tasks.
const TASKS: usize = 12;
/// Seed of the evaluation episodes, shared by every policy (`reacher results` uses 1000 + seed).
const EVAL_BASE: u64 = 2000;

/// The 12 unit task vectors (see the module doc).
fn mixture_tasks() -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(MIX_SEED);
    (0..TASKS)
        .map(|_| {
            let w: Vec<f64> = (0..FEATURES)
                .map(|_| {
                    // Box–Muller; 1 − u keeps the logarithm finite.
                    let (u, v): (f64, f64) = (rng.random(), rng.random());
                    (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
                })
                .collect();
            let n = w.iter().map(|x| x * x).sum::<f64>().sqrt();
            w.iter().map(|x| x / n).collect()
        })
        .collect()
}

/// Per-episode returns of GPI over blocks `blocks` of `policy` (ε = 1 gives the random policy).
fn returns(
    policy: &SfPolicy,
    cfg: &ReacherConfig,
    w: &[f64],
    blocks: std::ops::Range<usize>,
    episodes: usize,
    epsilon: f64,
) -> Vec<f64> {
    let mut env = Reacher::new(cfg.clone()).unwrap();
    let mut choose = |psi: &[f32], _: &Reacher| gpi_argmax(psi, ACTIONS, FEATURES, w, blocks.clone()).1;
    (0..episodes)
        .map(|k| episode_return(policy, &mut env, w, eval_seed(EVAL_BASE, k), epsilon, &mut choose))
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean of `a − b` and its standard error.
fn paired(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let m = mean(&d);
    let var = d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (d.len() as f64 - 1.0).max(1.0);
    (m, (var / d.len() as f64).sqrt())
}

fn verdict((m, se): (f64, f64)) -> &'static str {
    if m - 2.0 * se > 0.0 {
        "yes (above)"
    } else if m + 2.0 * se >= 0.0 {
        "yes (tie)"
    } else {
        "no (below)"
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, default: &str| args.get(i).map_or(default, String::as_str).to_string();
    let runs = arg(1, "runs-usfa/headline");
    let seeds: Vec<u64> = arg(2, "0,1,2").split(',').map(|s| s.parse().expect("SEEDS")).collect();
    let sf_path = arg(3, "models/reacher-ckpt");
    let episodes: usize = arg(4, "30").parse().expect("EPISODES");
    let out = std::path::PathBuf::from(arg(5, "results/usfa-mixtures"));
    let command =
        format!("cargo run --release -p sf-train --example usfa_mixtures -- {}", args[1..].join(" "));
    let t0 = std::time::Instant::now();
    let (sf, sf_meta) = load_policy(Path::new(&sf_path)).unwrap();
    assert!(!sf.shape.is_universal(), "SF must be an SF-DQN checkpoint");
    let usfa: Vec<_> = seeds
        .iter()
        .map(|s| {
            let (p, meta) = load_policy(&Path::new(&runs).join(format!("usfa-s{s}"))).unwrap();
            assert!(meta.step >= meta.total_steps(), "usfa-s{s} has not finished training");
            (p, meta)
        })
        .collect();
    let cfg = &sf_meta.config;
    let mut rows = Vec::new();
    let mut md_rows = String::new();
    let mut w_rows = String::new();
    let (mut diffs, mut wins) = (Vec::new(), 0);
    for (i, w) in mixture_tasks().iter().enumerate() {
        let sf_r = returns(&sf, &cfg.reacher, w, 0..sf.blocks(), episodes, cfg.epsilon_test);
        let random = mean(&returns(&sf, &cfg.reacher, w, 0..1, episodes, 1.0));
        let mut per_seed = Vec::new();
        let mut usfa_eps = vec![0.0; episodes];
        for (&seed, (p, meta)) in seeds.iter().zip(&usfa) {
            let view = p.with_candidates(&candidates(w, &meta.tasks)).unwrap();
            let c = &meta.config;
            let r = returns(&view, &c.reacher, w, 0..view.blocks(), episodes, c.epsilon_test);
            let own = mean(&returns(&view, &c.reacher, w, 0..1, episodes, c.epsilon_test));
            for (acc, x) in usfa_eps.iter_mut().zip(&r) {
                *acc += x / seeds.len() as f64;
            }
            let d = paired(&r, &sf_r);
            per_seed.push(json!({
                "seed": seed, "usfa_gpi": mean(&r), "usfa_own": own, "diff": d.0, "diff_se": d.1,
                "verdict": verdict(d),
            }));
        }
        let d = paired(&usfa_eps, &sf_r);
        diffs.push(d.0);
        wins += usize::from(d.0 + 2.0 * d.1 >= 0.0);
        let list = |key: &str| {
            per_seed.iter().map(|s| format!("{:.2}", s[key].as_f64().unwrap())).collect::<Vec<_>>().join(", ")
        };
        md_rows += &format!(
            "| {i} | {random:.2} | {:.2} | {:.2} | {} | {} | {:+.2} ± {:.2} | {} | {} |\n",
            mean(&sf_r),
            mean(&usfa_eps),
            list("usfa_gpi"),
            list("usfa_own"),
            d.0,
            d.1,
            per_seed
                .iter()
                .map(|s| format!(
                    "{:+.2} ± {:.2}",
                    s["diff"].as_f64().unwrap(),
                    s["diff_se"].as_f64().unwrap()
                ))
                .collect::<Vec<_>>()
                .join(", "),
            verdict(d),
        );
        w_rows +=
            &format!("| {i} | {} |\n", w.iter().map(|x| format!("{x:+.2}")).collect::<Vec<_>>().join(" "));
        eprintln!(
            "task {i}: SF-GPI {:.2}, USFA-GPI {:.2} ({:.0} s)",
            mean(&sf_r),
            mean(&usfa_eps),
            t0.elapsed().as_secs_f64()
        );
        rows.push(json!({
            "task": i, "w": w, "random": random, "sf_gpi": mean(&sf_r), "usfa_gpi_mean_over_seeds": mean(&usfa_eps),
            "diff": d.0, "diff_se": d.1, "verdict": verdict(d), "per_seed": per_seed,
        }));
    }
    let secs = t0.elapsed().as_secs_f64();
    let seed_list = seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ");
    let md = format!(
        "# Held-out signed mixtures: USFA-GPI against SF-GPI\n\n`{command}`\n\n12 unit task vectors \
         (standard normal entries, seed {MIX_SEED:#x}, normalized; listed below), {episodes} paired \
         episodes per task (`eval_seed({EVAL_BASE}, k)`, ε {eps}), raw undiscounted returns. SF-GPI: \
         `{sf_path}` (SF-DQN seed {sf_seed}), GPI over its 4 sources. USFA-GPI: `{runs}/usfa-s{{{seed_list}}}`, \
         GPI over C = {{w}} ∪ training tasks; \"π_w\" is z = w alone. The difference is USFA-GPI (mean over \
         seeds, per episode) − SF-GPI, ± its standard error over episodes. {secs:.0} s.\n\n\
         | task | random | SF-GPI | USFA-GPI (seed mean) | USFA-GPI per seed | USFA π_w per seed | \
         diff ± SE | diff ± SE per seed | USFA ≥ SF within 2 SE |\n|---:|---:|---:|---:|---|---|---:|---|---|\n\
         {md_rows}\nMean difference over the 12 tasks {:+.3}; USFA-GPI ≥ SF-GPI within 2 SE on {wins} of 12.\n\n\
         | task | w (features 0–11) |\n|---:|---|\n{w_rows}",
        mean(&diffs),
        eps = cfg.epsilon_test,
        sf_seed = cfg.seed,
    );
    let json = json!({
        "command": command, "episodes": episodes, "eval_base": EVAL_BASE, "mix_seed": MIX_SEED,
        "epsilon": cfg.epsilon_test, "sf": sf_path, "usfa_runs": runs, "seeds": seeds, "seconds": secs,
        "mean_diff": mean(&diffs), "tasks_usfa_at_least_sf_within_2se": wins, "rows": rows,
    });
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("mixtures.json"), serde_json::to_string_pretty(&json).unwrap() + "\n").unwrap();
    std::fs::write(out.join("README.md"), &md).unwrap();
    print!("{md}");
}
