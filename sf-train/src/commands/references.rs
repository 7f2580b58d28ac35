//! `sf-train reacher references`: the discrete MPC oracle, one-step greedy and random on every
//! seed × test target of `reacher results`' episodes, the references `reacher report`
//! normalizes by.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use sf_train::baselines::discrete_mpc::DiscreteCemSettings;
use sf_train::baselines::references::{run_job, Job, ReferenceRow, References};
use sf_train::deep::config::check_epsilon;
use sf_train::reacher::config::{ReacherConfig, TARGETS};

use super::progress::Progress;

#[derive(clap::Args, Debug)]
pub struct ReferencesCli {
    /// The tables' seeds, comma-separated: seed s is scored on evaluation seed 1000 + s.
    #[arg(long, default_value = "0,1,2,3,4")]
    seeds: String,
    /// Evaluation episodes per seed × target (the tables': 30).
    #[arg(long, default_value_t = 30, value_parser = super::positive)]
    episodes: usize,
    /// Evaluation ε of the oracle and greedy (the tables': 0.03).
    #[arg(long, default_value_t = 0.03)]
    epsilon: f64,
    /// Test targets, comma-separated.
    #[arg(long, default_value = "4,5,6,7,8,9,10,11")]
    targets: String,
    /// The oracle's planning horizon (steps).
    #[arg(long, default_value_t = DiscreteCemSettings::default().horizon)]
    horizon: usize,
    /// Sequences per CEM round.
    #[arg(long, default_value_t = DiscreteCemSettings::default().population)]
    population: usize,
    /// CEM rounds per decision.
    #[arg(long, default_value_t = DiscreteCemSettings::default().iterations)]
    iterations: usize,
    /// Sequences each refit keeps.
    #[arg(long, default_value_t = DiscreteCemSettings::default().elites)]
    elites: usize,
    /// Seed of CEM's sampling.
    #[arg(long, default_value_t = 0)]
    planner_seed: u64,
    /// Worker threads over the seed × target jobs.
    #[arg(long, default_value_t = 2, value_parser = super::positive)]
    jobs: usize,
    /// The JSON file to write (it must not exist).
    #[arg(long, value_name = "FILE.json")]
    out: PathBuf,
    /// Print the file's JSON to stdout too.
    #[arg(long)]
    json: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// A comma-separated list given as `flag`, each item checked by `check`.
fn parse_list<T: std::str::FromStr>(
    flag: &str,
    text: &str,
    check: impl Fn(&T) -> Result<(), String>,
) -> anyhow::Result<Vec<T>>
where
    T::Err: std::fmt::Display,
{
    let items: Vec<T> = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            let v: T = s.parse().map_err(|e| anyhow::anyhow!("{flag} {text}: {s:?} is not a number: {e}"))?;
            check(&v).map_err(|e| anyhow::anyhow!("{flag} {text}: {e}"))?;
            Ok(v)
        })
        .collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(!items.is_empty(), "{flag}: give at least one value");
    Ok(items)
}

/// The settings from the flags, checked.
fn settings(a: &ReferencesCli) -> anyhow::Result<DiscreteCemSettings> {
    let s = DiscreteCemSettings {
        horizon: a.horizon,
        population: a.population,
        iterations: a.iterations,
        elites: a.elites,
        ..DiscreteCemSettings::default()
    };
    s.validate().map_err(anyhow::Error::msg)?;
    Ok(s)
}

/// `reacher references`.
pub fn references(a: &ReferencesCli) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let seeds: Vec<u64> = parse_list("--seeds", &a.seeds, |_| Ok(()))?;
    let targets: Vec<usize> = parse_list("--targets", &a.targets, |&k: &usize| {
        if k < TARGETS.len() {
            Ok(())
        } else {
            Err(format!("target {k}: there are {} targets, 0..={}", TARGETS.len(), TARGETS.len() - 1))
        }
    })?;
    check_epsilon("--epsilon", a.epsilon).map_err(anyhow::Error::msg)?;
    let settings = settings(a)?;
    anyhow::ensure!(
        !a.out.exists(),
        "--out {}: exists; references are not overwritten (give a new file)",
        a.out.display()
    );
    sf_train::outfile::check(&a.out, "--out")?;
    let cfg = ReacherConfig::default();
    let jobs: Vec<Job> =
        seeds.iter().flat_map(|&seed| targets.iter().map(move |&target| Job { seed, target })).collect();
    let total = jobs.len() * a.episodes;
    let progress = Mutex::new(Progress::new(total, (total / 60).max(1), "oracle episode", a.quiet));
    let done = AtomicUsize::new(0);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<ReferenceRow>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..a.jobs.min(jobs.len()) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&job) = jobs.get(i) else { break };
                let mut each = |k: usize, ret: f64| {
                    let pos = done.fetch_add(1, Ordering::SeqCst) + 1;
                    if let Ok(mut p) = progress.lock() {
                        p.update(pos, || {
                            format!(
                                "seed {} target {}: episode {}/{} return {ret:.2}",
                                job.seed,
                                job.target,
                                k + 1,
                                a.episodes
                            )
                        });
                    }
                };
                let r = run_job(&cfg, settings, a.planner_seed, a.episodes, a.epsilon, job, &mut each);
                let failed = r.is_err();
                if let Ok(mut all) = results.lock() {
                    all[i] = Some(r);
                }
                if failed {
                    // The others stop at their next job: the run fails as a whole.
                    next.store(jobs.len(), Ordering::SeqCst);
                    break;
                }
            });
        }
    });
    if let Ok(p) = progress.lock() {
        p.finish();
    }
    let results = results.into_inner().map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    let mut rows = Vec::with_capacity(jobs.len());
    for (job, r) in jobs.iter().zip(results) {
        match r {
            Some(Ok(row)) => rows.push(row),
            Some(Err(e)) => return Err(e.context(format!("seed {}, target {}", job.seed, job.target))),
            None => anyhow::bail!("seed {}, target {}: not run (another job failed)", job.seed, job.target),
        }
    }
    let doc = References {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        settings,
        planner_seed: a.planner_seed,
        episodes: a.episodes,
        epsilon: a.epsilon,
        rows,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    let text = serde_json::to_string_pretty(&doc)?;
    sf_train::outfile::write(&a.out, "--out", text.as_bytes())?;
    if a.json {
        println!("{text}");
    } else {
        println!(
            "{:>4} {:>6} {:>8} {:>8} {:>8} {:>11} {:>9}",
            "seed", "target", "oracle", "greedy", "random", "steps/dec", "oracle s"
        );
        for r in &doc.rows {
            println!(
                "{:>4} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>11.0} {:>9.1}",
                r.seed,
                r.target,
                r.oracle,
                r.greedy,
                r.random,
                r.oracle_run.steps_per_decision,
                r.oracle_run.seconds
            );
        }
        println!("wrote {} ({:.0} s)", a.out.display(), doc.wall_seconds);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sf_train::reacher::config::TEST_TARGETS;

    #[test]
    fn bad_lists_name_the_flag_and_value() {
        let e = parse_list::<u64>("--seeds", "0,x", |_| Ok(())).unwrap_err().to_string();
        assert!(e.contains("--seeds 0,x") && e.contains("\"x\""), "{e}");
        let e = parse_list::<usize>("--targets", "4,12", |&k| {
            if k < 12 {
                Ok(())
            } else {
                Err(format!("target {k}"))
            }
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("--targets 4,12: target 12"), "{e}");
        assert_eq!(parse_list::<u64>("--seeds", " 1, 3", |_| Ok(())).unwrap_or_default(), vec![1, 3]);
    }

    #[test]
    fn the_default_targets_are_the_test_targets() {
        let d: Vec<usize> = parse_list("--targets", "4,5,6,7,8,9,10,11", |_| Ok(())).unwrap_or_default();
        assert_eq!(d, TEST_TARGETS.to_vec());
    }
}
