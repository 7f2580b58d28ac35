//! `sf-train reacher train | eval | dqn`.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use sf_train::deep::config::{Backend, TrainConfig};
use sf_train::deep::eval::evaluate;
use sf_train::deep::method::{one_hot, Objective};
use sf_train::deep::sfdqn::Settle;
use sf_train::deep::trainer::Trainer;
use sf_train::reacher::config::{FEATURES, TEST_TARGETS};

use super::progress::{loss, Progress};
use super::reacher::SpeedBackend;

/// Steps (or updates) between two plain progress lines when stderr is not a terminal: every
/// 10 000, or a twentieth of a shorter run.
fn log_every(total: usize) -> usize {
    (total / 20).clamp(1, 10_000)
}

pub(super) fn load_config(path: &Path, seed: Option<u64>) -> anyhow::Result<TrainConfig> {
    let path = super::resolve_input(path, "--config")?;
    let mut cfg = TrainConfig::from_file(&path)?;
    if let Some(s) = seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

/// candle's CPU matmuls parallelise over `RAYON_NUM_THREADS` threads (default: all cores); for
/// these small matrices the threads cost more than they save (measured 2.3× slower with 2), so
/// training runs on one thread unless the variable says otherwise. This runs before candle or
/// any other thread starts, which is what makes setting the variable sound.
pub(super) fn single_thread() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}

fn run_trainer(mut t: Trainer, quiet: bool) -> anyhow::Result<ExitCode> {
    let (_, line) = train_to_end(&mut t, quiet)?;
    println!("{line}");
    Ok(ExitCode::SUCCESS)
}

/// Trains `t` to the end of its run with the progress output; returns the last checkpoint and
/// a line that says what this process did.
pub(super) fn train_to_end(t: &mut Trainer, quiet: bool) -> anyhow::Result<(std::path::PathBuf, String)> {
    single_thread();
    let mut pb = Progress::new(t.total_steps(), log_every(t.total_steps()), "step", quiet);
    pb.start_at(t.step);
    let started = std::time::Instant::now();
    // A resumed run reports what this process did, not the counters it inherited.
    let (first, first_updates) = (t.step, t.updates);
    let result = t.train(None, |p| {
        pb.update(p.step, || {
            let eval = p.eval_return.map(|r| format!("{r:.1}")).unwrap_or_else(|| "–".into());
            format!("task {} loss {} ε {:.2} eval {}", p.task, loss(p.loss), p.epsilon, eval)
        });
    });
    pb.finish();
    let dir = result?;
    let secs = started.elapsed().as_secs_f64();
    let (steps, updates) = (t.step - first, t.updates - first_updates);
    let line = format!(
        "trained {steps} steps, {updates} updates in {secs:.0} s ({:.0} env steps/s, {:.0} updates/s); checkpoint {}",
        steps as f64 / secs,
        updates as f64 / secs,
        dir.display()
    );
    Ok((dir, line))
}

/// `reacher train`.
pub fn train(
    config: &Path,
    out: &Path,
    resume: bool,
    seed: Option<u64>,
    quiet: bool,
) -> anyhow::Result<ExitCode> {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let t = if resume {
        Trainer::resume(out, command).with_context(|| format!("resuming {}", out.display()))?
    } else {
        anyhow::ensure!(
            !out.join("latest").exists(),
            "{} already holds a run; pass --resume to continue it",
            out.display()
        );
        Trainer::new(load_config(config, seed)?, Objective::train_targets(), out, command)?
    };
    run_trainer(t, quiet)
}

/// `reacher settle`.
pub fn settle(
    run: &Path,
    out: &Path,
    updates: usize,
    targets: Settle,
    quiet: bool,
) -> anyhow::Result<ExitCode> {
    single_thread();
    anyhow::ensure!(!out.exists(), "--out {} exists; settling writes a new run directory", out.display());
    anyhow::ensure!(updates > 0, "--updates 0: give at least 1");
    let dir = sf_train::deep::checkpoint::resolve(run)?;
    let first = sf_train::deep::checkpoint::read_meta(&dir)?.command;
    let command = format!("{first} && {}", std::env::args().collect::<Vec<_>>().join(" "));
    let mut t = Trainer::resume(run, command).with_context(|| format!("reading {}", run.display()))?;
    t.relocate(out);
    let mut pb = Progress::new(updates, log_every(updates), "update", quiet);
    let started = std::time::Instant::now();
    let mut ema = f64::NAN;
    t.settle(updates, targets, |u, l| {
        ema = if ema.is_finite() { 0.99 * ema + 0.01 * l } else { l };
        pb.update(u, || format!("settling, loss {}", loss(ema)));
    })?;
    pb.finish();
    let secs = started.elapsed().as_secs_f64();
    let dir = t.checkpoint(started)?;
    println!("settled {} with {updates} updates in {secs:.0} s; checkpoint {}", run.display(), dir.display());
    Ok(ExitCode::SUCCESS)
}

/// `reacher dqn`.
pub fn dqn(
    task: usize,
    config: &Path,
    out: &Path,
    seed: Option<u64>,
    quiet: bool,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(task < FEATURES, "--target {task}: there are {FEATURES} targets, 0..=11");
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let t = Trainer::new(load_config(config, seed)?, Objective::Dqn(one_hot(task)), out, command)?;
    run_trainer(t, quiet)
}

/// Parses `--w` values: 12 comma-separated numbers.
pub fn parse_w(s: &str) -> anyhow::Result<Vec<f64>> {
    let w: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().with_context(|| format!("--w: {x:?} is not a number")))
        .collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(w.len() == FEATURES, "--w has {} values; the reacher has {FEATURES} features", w.len());
    anyhow::ensure!(w.iter().all(|x| x.is_finite()), "--w values must be finite");
    Ok(w)
}

/// `reacher eval`.
pub fn eval(
    checkpoint: &Path,
    ws: &[String],
    episodes: usize,
    seed: u64,
    json: bool,
    learn_steps: Option<usize>,
    epsilon: Option<f64>,
) -> anyhow::Result<ExitCode> {
    use sf_train::deep::eval::{learn_w, mean_return_of};
    use sf_train::deep::policy::gpi_action;
    anyhow::ensure!(episodes > 0, "--episodes 0: give at least 1");
    if let Some(e) = epsilon {
        sf_train::deep::config::check_epsilon("--epsilon", e).map_err(anyhow::Error::msg)?;
    }
    let checkpoint = &super::resolve_input(checkpoint, "--run")?;
    let (policy, meta) = sf_train::deep::results::load_policy(checkpoint)?;
    anyhow::ensure!(
        meta.kind == "sfdqn" || meta.kind == "usfa",
        "{} is a {} checkpoint; eval needs SF-DQN or USFA",
        checkpoint.display(),
        meta.kind
    );
    let tasks: Vec<Vec<f64>> = if ws.is_empty() {
        TEST_TARGETS.iter().map(|&k| one_hot(k)).collect()
    } else {
        ws.iter().map(|s| parse_w(s)).collect::<anyhow::Result<_>>()?
    };
    let eps = epsilon.unwrap_or(meta.config.epsilon_test);
    let report = evaluate(&policy, &meta.tasks, &meta.config.reacher, &tasks, episodes, seed, eps)?;
    if let Some(steps) = learn_steps {
        let (a, d) = (meta.shape.actions, meta.shape.features);
        let mut out = Vec::new();
        for t in &report.tasks {
            let w_hat = learn_w(&meta.config.reacher, &t.w, steps, seed)?;
            // A universal network acts by GPI over C = {ŵ} ∪ sources.
            let view = if meta.shape.is_universal() {
                policy.with_candidates(&sf_train::deep::usfa::candidates(&w_hat, &meta.tasks))?
            } else {
                policy.clone()
            };
            let p = view.blocks();
            let space = meta.shape.action_space;
            let choose = |psi: &[f32]| gpi_action(space, psi, a, d, &w_hat, 0..p).1;
            let learned = mean_return_of(&view, &meta.config.reacher, &t.w, episodes, seed, eps, choose)?;
            let w_error = w_hat.iter().zip(&t.w).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            out.push(serde_json::json!({
                "w": t.w, "w_hat": w_hat, "w_error_max": w_error, "gpi_return_given_w": t.gpi_return,
                "gpi_return_learned_w": learned, "source_returns": t.source_returns,
                "random_return": t.random_return,
            }));
        }
        let doc =
            serde_json::json!({ "learn_steps": steps, "episodes": episodes, "seed": seed, "tasks": out });
        if json {
            println!("{doc}");
        } else {
            for t in &out {
                let f = |k: &str| t[k].as_f64().unwrap_or(f64::NAN);
                println!(
                    "GPI return with the given w {:>7.2}, with ŵ from {steps} steps {:>7.2} (max |ŵ − w| {:.1e})",
                    f("gpi_return_given_w"),
                    f("gpi_return_learned_w"),
                    f("w_error_max")
                );
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{:>28} {:>9} {:>30} {:>9}", "task w", "GPI", "sources", "random");
        for t in &report.tasks {
            let src: Vec<String> = t.source_returns.iter().map(|r| format!("{r:.1}")).collect();
            let nz: Vec<String> =
                t.w.iter().enumerate().filter(|(_, &x)| x != 0.0).map(|(k, x)| format!("{x}·φ{k}")).collect();
            println!(
                "{:>28} {:>9.2} {:>30} {:>9.2}",
                nz.join("+"),
                t.gpi_return,
                src.join(" "),
                t.random_return
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `reacher results`: the transfer experiment of `runs`, or, when `runs` is a sweep folder
/// (it holds `sweep.json`), the sweep's finished jobs.
pub fn results(
    runs: &Path,
    seeds: Option<&str>,
    episodes: usize,
    epsilon: Option<f64>,
    baselines: Option<&Path>,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    use sf_train::deep::results::{collect, load_policy, transfer_run, Baselines};
    sf_train::outfile::check_dir(out, "--out")?;
    if runs.join(sf_train::sweep::spec::MANIFEST).exists() {
        anyhow::ensure!(
            seeds.is_none(),
            "--seeds: {} is a sweep folder, whose jobs name their own seeds; leave --seeds out",
            runs.display()
        );
        anyhow::ensure!(
            baselines.is_none(),
            "--baselines: a sweep folder's table is not normalized by DQN; leave --baselines out"
        );
        return sweep_results(runs, episodes, epsilon, out);
    }
    let baselines = baselines.map(Baselines::read).transpose()?;
    let seeds: Vec<u64> = seeds
        .unwrap_or(DEFAULT_SEEDS)
        .split(',')
        .map(|s| s.trim().parse().with_context(|| format!("--seeds: {s:?}")))
        .collect::<anyhow::Result<_>>()?;
    let r = collect(runs, &seeds, episodes, epsilon, baselines.as_ref())?;
    std::fs::create_dir_all(out).with_context(|| format!("creating --out {}", out.display()))?;
    std::fs::write(out.join("reacher-transfer.json"), serde_json::to_string_pretty(&r)?)?;
    // The pictures: error bars across seeds; learning curves of the first seed's run.
    let (_, meta) = load_policy(&transfer_run(runs, seeds[0])?)?;
    sf_train::deep::results::plot(&r, &meta.history, meta.tasks.len(), out)?;
    for row in &r.rows {
        println!(
            "seed {} target {:>2}: GPI {:>7.2}  best source {:>7.2}  DQN {:>7.2}  random {:>7.2}  normalized {:.3}",
            row.seed, row.target, row.gpi, row.best_source, row.dqn, row.random, row.normalized_gpi
        );
    }
    println!("mean normalized zero-shot GPI return: {}", over_seeds(r.mean, r.std, seeds.len(), 3));
    let own: Vec<f64> = r.rows.iter().filter_map(|row| row.normalized_own_z).collect();
    let share: Vec<f64> = r.rows.iter().filter_map(|row| row.own_z_share).collect();
    if !own.is_empty() {
        println!(
            "the universal network's own policy (z = w alone): {:.3} mean normalized return; z = w \
             wins {:.1} % of the GPI decisions",
            own.iter().sum::<f64>() / own.len() as f64,
            100.0 * share.iter().sum::<f64>() / share.len().max(1) as f64
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `reacher speed`: updates per second of one backend, on one thread.
pub fn speed(
    config: &Path,
    backend: SpeedBackend,
    updates: usize,
    task: usize,
    fill: usize,
    record: Option<&Path>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    single_thread();
    if let Some(path) = record {
        sf_train::outfile::check(path, "--record")?;
    }
    let mut cfg = load_config(config, None)?;
    cfg.backend = match backend {
        SpeedBackend::Fast => Backend::Fast,
        SpeedBackend::Candle => Backend::Candle,
    };
    anyhow::ensure!(fill >= cfg.batch, "--fill {fill}: at least a batch of {} transitions", cfg.batch);
    // Nothing is written into this directory: no checkpoint is taken.
    let scratch = std::env::temp_dir().join(format!("sf-speed-{}", std::process::id()));
    let mut t = Trainer::new(cfg, Objective::train_targets(), &scratch, String::new())?;
    anyhow::ensure!(task < 4, "--task {task}: the SF-DQN run has tasks 0..=3");
    let used = t.backend();
    t.prefill_random(fill)?;
    if record.is_some() {
        anyhow::ensure!(used == "fast", "--record needs the fast update; this network uses {used}");
    }
    for _ in 0..200 {
        t.update_once(task)?;
    }
    if let Some(path) = record {
        // After 200 updates: Adam's moments are warm and θ⁻ (synced every 1000) differs from θ,
        // so the check sees both networks and the optimizer state at work.
        let rec = t.update_record(task)?;
        sf_train::outfile::write(path, "--record", &serde_json::to_vec(&rec)?)?;
    }
    let started = std::time::Instant::now();
    let cpu_start = thread_cpu_seconds();
    let mut last = 0.0;
    for _ in 0..updates {
        last = t.update_once(task)?;
    }
    let secs = started.elapsed().as_secs_f64();
    let cpu = thread_cpu_seconds().zip(cpu_start).map(|(b, a)| b - a);
    let rate = updates as f64 / secs;
    let cpu_rate = cpu.map(|c| updates as f64 / c);
    if json {
        println!(
            "{}",
            serde_json::json!({"backend": used, "updates": updates, "seconds": secs, "updates_per_s": rate,
                "cpu_seconds": cpu, "updates_per_cpu_s": cpu_rate, "task": task, "last_loss": last})
        );
    } else {
        let per_cpu = cpu_rate.map(|r| format!(", {r:.0} per CPU second")).unwrap_or_default();
        println!(
            "{used}: {updates} updates in {secs:.2} s = {rate:.0} updates/s{per_cpu} (task {task}, last loss {last:.3e})"
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// CPU time of the calling thread from `/proc/thread-self/schedstat` (Linux), which leaves out
/// time the scheduler gave to other processes: on a shared machine it is the steadier measure.
/// `None` where the file is absent.
fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// `reacher results --seeds` when not given (for a transfer experiment).
pub const DEFAULT_SEEDS: &str = "0,1,2";

/// `mean ± std over n seeds` with `digits` decimals; one seed has no spread, so none is shown.
fn over_seeds(mean: f64, std: f64, n: usize, digits: usize) -> String {
    if n == 1 {
        format!("{mean:.digits$} over 1 seed (no spread)")
    } else {
        format!("{mean:.digits$} ± {std:.digits$} over {n} seeds")
    }
}

/// `reacher results --runs SWEEP`: merges the sweep's finished jobs into
/// `out/sweep-results.json` and `out/sweep-returns.png`, and prints a line per job and per
/// variant.
pub fn sweep_results(
    dir: &Path,
    episodes: usize,
    epsilon: Option<f64>,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    use sf_train::deep::results::{collect_sweep, plot_sweep};
    let r = collect_sweep(dir, episodes, epsilon)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating --out {}", out.display()))?;
    sf_train::sweep::spec::write_atomic(
        &out.join("sweep-results.json"),
        serde_json::to_string_pretty(&r)?.as_bytes(),
    )?;
    plot_sweep(&r, out)?;
    let width = r.variants.iter().map(|v| v.variant.len()).max().unwrap_or(0);
    for j in &r.jobs {
        println!(
            "{:<width$} s{:<3} GPI {:>7.2}  best source {:>7.2}  random {:>7.2}  (mean over the 8 test targets)",
            j.variant, j.seed, j.gpi, j.best_source, j.random
        );
    }
    for v in &r.variants {
        println!(
            "{:<width$} GPI {}; best source {:.2}, random {:.2}",
            v.variant,
            over_seeds(v.gpi_mean, v.gpi_std, v.seeds.len(), 2),
            v.best_source_mean,
            v.random_mean
        );
    }
    if !r.unfinished.is_empty() {
        println!("not merged, not finished: {}", r.unfinished.join(", "));
    }
    println!(
        "merged {} of {} jobs of sweep {} into {}",
        r.jobs.len(),
        r.jobs.len() + r.unfinished.len(),
        r.sweep,
        out.join("sweep-results.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_seed_shows_no_spread() {
        assert_eq!(over_seeds(0.8384, 0.0, 1, 3), "0.838 over 1 seed (no spread)");
        assert_eq!(over_seeds(0.8384, 0.0331, 5, 3), "0.838 ± 0.033 over 5 seeds");
    }
}
