//! Adaptation curves on the 8 test targets (Barreto et al. 2017, Fig. 3): `reacher adapt` of a
//! finished SF-DQN run against DQN from scratch, both scored on the same evaluation episodes.
//!
//! ```text
//! cargo run --release -p sf-train --example adapt_curves -- RUNS SEEDS STEPS OUT
//! ```
//!
//! RUNS holds `adapt-t{k}-s{s}` (`reacher adapt --target k --seed s --steps STEPS`) and
//! `dqn-t{k}-s{s}` (`reacher dqn --target k --seed s --config configs/reacher-dqn-curve.toml`)
//! for every test target k and seed s of SEEDS (bench/adapt_curves.sh makes them). It writes
//! `OUT/curves.json`, `OUT/curves.md` and `OUT/curves.png`.
//!
//! Statistics: at each evaluation point, the mean over seeds with a 95 % Student-t interval
//! (n = seeds, the unit that varies). "DQN's final return" is DQN from scratch after STEPS
//! steps, the same budget as the adaptation; the steps to reach it are the first evaluation
//! point at which a mean curve is at or above it. DQN's run goes on to 4 × STEPS, the 4×
//! baseline, whose return is reported beside it.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use sf_train::deep::checkpoint::{read_meta, resolve};
use sf_train::plot::bands::{band_panels, Band, Panel};
use sf_train::tabular::revaluation::student_t_975;

const TARGETS: [usize; 8] = [4, 5, 6, 7, 8, 9, 10, 11];

/// A run's learning curve on its last task, x counted from that task's start.
fn curve(run: &Path) -> anyhow::Result<Vec<(usize, f64)>> {
    let meta = read_meta(&resolve(run)?)?;
    anyhow::ensure!(
        meta.step >= meta.total_steps(),
        "{} stopped at step {} of {}: finish it first",
        run.display(),
        meta.step,
        meta.total_steps()
    );
    let task = meta.tasks.len() - 1;
    let start = task * meta.config.steps_per_task;
    Ok(meta.history.iter().filter(|h| h.task == task).map(|h| (h.step - start, h.eval_return)).collect())
}

/// The value of `c` at step `x`.
fn at(c: &[(usize, f64)], x: usize) -> anyhow::Result<f64> {
    c.iter().find(|p| p.0 == x).map(|p| p.1).ok_or_else(|| anyhow::anyhow!("no evaluation at step {x}"))
}

/// Mean and 95 % t-interval half-width.
fn mean_ci(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (mean, student_t_975(xs.len() - 1) * sd / n.sqrt())
}

/// The first x of the mean curve `m` at or above `level`.
fn first_reach(m: &[(usize, f64)], level: f64) -> Option<usize> {
    m.iter().find(|p| p.1 >= level).map(|p| p.0)
}

/// A learning curve: (step, mean return).
type Curve = Vec<(usize, f64)>;

struct TargetCurves {
    target: usize,
    /// Per seed: adaptation's and DQN's curves.
    adapt: Vec<Curve>,
    dqn: Vec<Curve>,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() == 5, "usage: adapt_curves RUNS SEEDS STEPS OUT");
    let runs = PathBuf::from(&args[1]);
    let seeds: Vec<u64> = args[2].split(',').map(|s| s.parse()).collect::<Result<_, _>>()?;
    let steps: usize = args[3].parse()?;
    let out = PathBuf::from(&args[4]);
    std::fs::create_dir_all(&out)?;
    let mut all = Vec::new();
    for &k in &TARGETS {
        let mut t = TargetCurves { target: k, adapt: Vec::new(), dqn: Vec::new() };
        for &s in &seeds {
            t.adapt.push(curve(&runs.join(format!("adapt-t{k}-s{s}")))?);
            t.dqn.push(curve(&runs.join(format!("dqn-t{k}-s{s}")))?);
        }
        all.push(t);
    }
    // The evaluation points: adaptation's, 0..=steps; DQN's from its first point on.
    let xs: Vec<usize> = all[0].adapt[0].iter().map(|p| p.0).filter(|&x| x <= steps).collect();
    // DQN's points within the same budget, which every seed has; its 4x end, which only the
    // seeds trained that long have.
    let dqn_xs: Vec<usize> = all[0].dqn[0].iter().map(|p| p.0).filter(|&x| x <= steps).collect();
    let dqn_end =
        all.iter().flat_map(|t| t.dqn.iter()).filter_map(|c| c.last().map(|p| p.0)).max().unwrap_or(steps);
    let long_seeds: Vec<usize> = (0..seeds.len())
        .filter(|&si| all.iter().all(|t| t.dqn[si].last().map(|p| p.0) == Some(dqn_end)))
        .collect();
    let band = |curves: &[Vec<(usize, f64)>], points: &[usize]| -> anyhow::Result<Vec<(usize, f64, f64)>> {
        points
            .iter()
            .map(|&x| {
                let v: Vec<f64> = curves.iter().map(|c| at(c, x)).collect::<anyhow::Result<_>>()?;
                let (m, h) = mean_ci(&v);
                Ok((x, m, h))
            })
            .collect()
    };
    // The mean over the 8 targets, per seed: one more "target".
    let mean_over = |pick: &dyn Fn(&TargetCurves) -> &Vec<Curve>, points: &[usize]| {
        (0..seeds.len())
            .map(|si| {
                points
                    .iter()
                    .map(|&x| {
                        let v: anyhow::Result<Vec<f64>> = all.iter().map(|t| at(&pick(t)[si], x)).collect();
                        Ok((x, v?.iter().sum::<f64>() / TARGETS.len() as f64))
                    })
                    .collect::<anyhow::Result<Vec<_>>>()
            })
            .collect::<anyhow::Result<Vec<_>>>()
    };
    let mean_adapt = mean_over(&|t| &t.adapt, &xs)?;
    let mean_dqn = mean_over(&|t| &t.dqn, &dqn_xs)?;
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    let mut json_targets = Vec::new();
    let groups: Vec<(String, &Vec<Curve>, &Vec<Curve>)> = all
        .iter()
        .map(|t| (format!("target {}", t.target), &t.adapt, &t.dqn))
        .chain(std::iter::once(("mean of the 8 targets".to_string(), &mean_adapt, &mean_dqn)))
        .collect();
    // The 4x return of each target: the mean over the seeds trained that long; the mean
    // target's is the mean of the 8 (the same seeds throughout).
    let mut fourx: Vec<Option<f64>> = all
        .iter()
        .map(|t| {
            let v: Vec<f64> = long_seeds.iter().filter_map(|&si| at(&t.dqn[si], dqn_end).ok()).collect();
            (!v.is_empty() && dqn_end > steps).then(|| v.iter().sum::<f64>() / v.len() as f64)
        })
        .collect();
    let known: Vec<f64> = fourx.iter().flatten().copied().collect();
    fourx.push((known.len() == all.len()).then(|| known.iter().sum::<f64>() / known.len() as f64));
    let (mut points_ok, mut points_all) = (0, 0);
    let long: Vec<String> = long_seeds.iter().map(|&si| seeds[si].to_string()).collect();
    let four_x_label =
        format!("DQN from scratch after {}k steps (seeds {})", dqn_end / 1000, long.join(", "));
    for ((name, adapt, dqn), dqn_4x) in groups.iter().zip(&fourx) {
        let a = band(adapt, &xs)?;
        let d = band(dqn, &dqn_xs)?;
        let am: Vec<(usize, f64)> = a.iter().map(|p| (p.0, p.1)).collect();
        let dm: Vec<(usize, f64)> = d.iter().map(|p| (p.0, p.1)).collect();
        let dqn_final = at(&dm, steps)?;
        let dqn_4x = *dqn_4x;
        let adapt_reach = first_reach(&am, dqn_final);
        let dqn_reach = first_reach(&dm, dqn_final);
        // Every evaluation point both curves have, within the same budget.
        let shared: Vec<usize> = xs.iter().copied().filter(|x| *x > 0 && dqn_xs.contains(x)).collect();
        let above = shared
            .iter()
            .filter(|&&x| at(&am, x).unwrap_or(f64::NAN) >= at(&dm, x).unwrap_or(f64::NAN))
            .count();
        if !name.starts_with("mean") {
            points_ok += above;
            points_all += shared.len();
        }
        let worst = shared
            .iter()
            .map(|&x| (x, at(&am, x).unwrap_or(f64::NAN) - at(&dm, x).unwrap_or(f64::NAN)))
            .fold((0, f64::INFINITY), |b, p| if p.1 < b.1 { p } else { b });
        let ratio = match (adapt_reach, dqn_reach) {
            (Some(a), Some(d)) if d > 0 => Some(a as f64 / d as f64),
            _ => None,
        };
        rows.push(format!(
            "| {name} | {:.2} | {:.2} | {:.2} | {} | {:.2} | {} | {} | {} | {above} of {} | {:+.2} at {}k |",
            a[0].1,
            at(&am, steps)?,
            dqn_final,
            dqn_4x.map_or("–".into(), |v| format!("{v:.2}")),
            a.iter().find(|p| p.0 == 20_000.min(steps)).map_or(f64::NAN, |p| p.1),
            adapt_reach.map_or("not reached".into(), |x| format!("{}k", x / 1000)),
            dqn_reach.map_or("–".into(), |x| format!("{}k", x / 1000)),
            ratio.map_or("–".into(), |r| format!("{r:.2}")),
            shared.len(),
            worst.1,
            worst.0 / 1000,
        ));
        let to_band = |v: &[(usize, f64, f64)], upto: usize| -> Vec<(f64, f64, f64, f64)> {
            v.iter().filter(|p| p.0 <= upto).map(|p| (p.0 as f64, p.1, p.1 - p.2, p.1 + p.2)).collect()
        };
        let level = |y: f64| vec![(0.0, y, y, y), (steps as f64, y, y, y)];
        let mut bands = vec![
            Band { label: "SFDQN adapting from GPI zero-shot", points: to_band(&a, steps), dashed: false },
            Band { label: "DQN from scratch", points: to_band(&d, steps), dashed: false },
        ];
        if let Some(y) = dqn_4x {
            bands.push(Band { label: four_x_label.as_str(), points: level(y), dashed: true });
        }
        panels.push(Panel { title: name.clone(), bands });
        json_targets.push(json!({
            "name": name,
            "adapt": a,
            "dqn": d,
            "zero_shot": a[0].1,
            "adapt_final": at(&am, steps)?,
            "dqn_final": dqn_final,
            "dqn_4x": dqn_4x,
            "adapt_steps_to_dqn_final": adapt_reach,
            "dqn_steps_to_dqn_final": dqn_reach,
            "ratio": ratio,
            "points_at_or_above_dqn": above,
            "points": shared.len(),
            "worst_difference": worst.1,
            "worst_at": worst.0,
        }));
    }
    let per_seed: Vec<Value> = seeds
        .iter()
        .zip(all[0].adapt.iter().enumerate())
        .map(|(s, (si, _))| {
            json!({
                "seed": s,
                "targets": all.iter().map(|t| json!({"target": t.target, "adapt": t.adapt[si], "dqn": t.dqn[si]})).collect::<Vec<_>>(),
            })
        })
        .collect();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    std::fs::write(
        out.join("curves.json"),
        serde_json::to_string_pretty(&json!({
            "command": command,
            "seeds": seeds,
            "steps": steps,
            "dqn_steps": dqn_end,
            "dqn_4x_seeds": long_seeds.iter().map(|&si| seeds[si]).collect::<Vec<_>>(),
            "interval": "95 % Student t over seeds",
            "points_at_or_above_dqn": points_ok,
            "points": points_all,
            "groups": json_targets,
            "runs": per_seed,
        }))?,
    )?;
    let md = format!(
        "# Adaptation on the test targets against DQN from scratch\n\n`{command}`\n\n\
         {} seeds; returns of 100-step episodes, the mean over seeds of 20 evaluation episodes per \
         point (ε = 0.03, the run's seed), every 5 000 steps. Adaptation: `reacher adapt` of the \
         finished SF-DQN run, {steps} steps. DQN: from scratch on the task, the same episodes; \
         \"final\" is after {steps} steps (the same budget), \"4×\" after {dqn_end}, over seeds {}. Steps to reach \
         DQN's final return: the first point at which the mean curve is at or above it. Points at or \
         above DQN: evaluation points 5k..{}k where adaptation's mean ≥ DQN's.\n\n\
         | task | zero-shot | adapted, final | DQN, final | DQN, 4× | adapted at 20k | adapted reaches DQN's final | DQN reaches its final | ratio | points at or above DQN | worst adapted − DQN |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n{}\n\n\
         Over the 8 targets: adaptation at or above DQN at {points_ok} of {points_all} evaluation points.\n",
        seeds.len(),
        long.join(", "),
        steps / 1000,
        rows.join("\n")
    );
    std::fs::write(out.join("curves.md"), md)?;
    band_panels(
        &out.join("curves.png"),
        &format!(
            "Learning a new task: SFDQN from GPI zero-shot vs DQN from scratch ({} seeds, mean and 95 % interval)",
            seeds.len()
        ),
        "environment steps",
        "return",
        &panels,
        3,
    )?;
    println!("{}", std::fs::read_to_string(out.join("curves.md"))?);
    Ok(())
}
