//! The transfer experiment's table: for each seed and test task, the zero-shot GPI return, the
//! best single source, DQN trained on that task alone, and random, normalized so that random is
//! 0 and DQN is 1.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::checkpoint::{read_meta, resolve};
use super::config::check_epsilon;
use super::eval::{evaluate, mean_return};
use super::method::one_hot;
use super::net::SfNet;
use super::policy::{gpi_argmax, SfPolicy};
use crate::reacher::config::{ACTIONS, TEST_TARGETS};

/// Loads a checkpoint's f32 policy and metadata.
pub fn load_policy(path: &Path) -> anyhow::Result<(SfPolicy, super::checkpoint::Meta)> {
    let dir = resolve(path)?;
    let meta = read_meta(&dir)?;
    let mut vars = candle_nn::VarMap::new();
    let _net = SfNet::new(&vars, meta.shape.clone())?;
    vars.load(dir.join("online.safetensors"))?;
    Ok((SfPolicy::from_vars(&vars, &meta.shape)?, meta))
}

/// [`load_policy`] for a run that must have finished: the table compares final policies, and a
/// run still training (or stopped early) would enter it silently with fewer steps.
fn load_finished(run: &Path) -> anyhow::Result<(SfPolicy, super::checkpoint::Meta)> {
    let (policy, meta) = load_policy(run)?;
    anyhow::ensure!(
        meta.step >= meta.total_steps(),
        "{} stopped at step {} of {}: let it finish, or continue it with `--resume`",
        run.display(),
        meta.step,
        meta.total_steps()
    );
    Ok((policy, meta))
}

/// One seed × test task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// Seed.
    pub seed: u64,
    /// Target index.
    pub target: usize,
    /// Zero-shot GPI return.
    pub gpi: f64,
    /// Best single source policy's return.
    pub best_source: f64,
    /// DQN trained on this task alone, same budget and width.
    pub dqn: f64,
    /// Random policy.
    pub random: f64,
    /// `(gpi − random) / (dqn − random)`.
    pub normalized_gpi: f64,
    /// `(best_source − random) / (dqn − random)`.
    pub normalized_best_source: f64,
    /// A universal network's own policy for the task (z = w alone), normalized like GPI;
    /// absent for SF-DQN.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normalized_own_z: Option<f64>,
    /// A universal network's share of GPI decisions won by z = w.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_z_share: Option<f64>,
}

/// The whole table with its summary.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransferResults {
    /// Evaluation episodes per entry.
    pub episodes: usize,
    /// The evaluation ε given to `reacher results --epsilon`, which every policy (GPI, the
    /// sources and DQN) then acted with; `None` when each run used its config's `epsilon_test`.
    pub epsilon_override: Option<f64>,
    /// Every seed × task.
    pub rows: Vec<Row>,
    /// Per seed: mean normalized GPI over the 8 test tasks.
    pub per_seed_mean: Vec<(u64, f64)>,
    /// Mean over seeds of the per-seed means.
    pub mean: f64,
    /// Sample standard deviation over seeds.
    pub std: f64,
    /// Training wall time of each SF-DQN run (s).
    pub sfdqn_wall_seconds: Vec<f64>,
}

/// The transfer run of `seed` in `runs`: `sfdqn-s{seed}` (SF-DQN) or `usfa-s{seed}` (a universal
/// network), exactly one of which must exist.
pub fn transfer_run(runs: &Path, seed: u64) -> anyhow::Result<std::path::PathBuf> {
    let found: Vec<_> =
        ["sfdqn", "usfa"].iter().map(|m| runs.join(format!("{m}-s{seed}"))).filter(|p| p.exists()).collect();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        [] => anyhow::bail!(
            "{} holds neither sfdqn-s{seed} nor usfa-s{seed}: train seed {seed} first",
            runs.display()
        ),
        _ => anyhow::bail!(
            "{} holds both sfdqn-s{seed} and usfa-s{seed}; keep one method per folder",
            runs.display()
        ),
    }
}

/// DQN returns taken from an earlier table (`--baselines`) instead of from `dqn-t{k}-s{seed}` runs,
/// so that a new method is normalized by exactly the baselines of a published table.
#[derive(Debug, Clone)]
pub struct Baselines {
    /// The table's file, for error messages.
    pub path: std::path::PathBuf,
    /// Its contents.
    pub table: TransferResults,
}

impl Baselines {
    /// Reads a `reacher-transfer.json`.
    pub fn read(path: &Path) -> anyhow::Result<Baselines> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("--baselines {}: {e}", path.display()))?;
        let table = serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!("--baselines {}: not a reacher-transfer.json: {e}", path.display())
        })?;
        Ok(Baselines { path: path.to_path_buf(), table })
    }

    /// The DQN return of (seed, target). The table must have been evaluated as this one is (the
    /// same episodes and ε): its random return, which depends only on the episode starts, must
    /// equal `random` to rounding.
    fn dqn(
        &self,
        seed: u64,
        target: usize,
        episodes: usize,
        eps: Option<f64>,
        random: f64,
    ) -> anyhow::Result<f64> {
        let p = self.path.display();
        anyhow::ensure!(
            self.table.episodes == episodes && self.table.epsilon_override == eps,
            "--baselines {p} was evaluated with {} episodes and ε override {:?}, this table with {episodes} and {eps:?}",
            self.table.episodes,
            self.table.epsilon_override
        );
        let row = self.table.rows.iter().find(|r| r.seed == seed && r.target == target).ok_or_else(|| {
            anyhow::anyhow!("--baselines {p} has no entry for seed {seed}, target {target}")
        })?;
        anyhow::ensure!(
            (row.random - random).abs() <= 1e-9 * random.abs().max(1.0),
            "--baselines {p}: seed {seed}, target {target} has random return {}, this evaluation {random}: \
             the episodes differ, so its DQN returns are not comparable",
            row.random
        );
        Ok(row.dqn)
    }
}

/// Per test target, the mean over a table's seeds of the random policy's and the per-task DQN's
/// return: the two references against which a bare return on the reacher reads (random scores
/// 73–84 on these tasks, DQN 88–97).
#[derive(Debug, Clone)]
pub struct TargetBaselines {
    /// The table's file.
    pub path: std::path::PathBuf,
    /// Seeds the means are over.
    pub seeds: usize,
    /// Evaluation episodes per entry of the table.
    pub episodes: usize,
    /// Mean random return per target of [`TEST_TARGETS`].
    pub random: Vec<f64>,
    /// Mean DQN return per target of [`TEST_TARGETS`].
    pub dqn: Vec<f64>,
}

impl TargetBaselines {
    /// Reads a `reacher-transfer.json` that holds every test target.
    pub fn read(path: &Path) -> anyhow::Result<TargetBaselines> {
        let p = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("reading {p}: {e}"))?;
        let table: TransferResults = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{p}: not a reacher-transfer.json: {e}"))?;
        let mut random = Vec::new();
        let mut dqn = Vec::new();
        for k in TEST_TARGETS {
            let rows: Vec<&Row> = table.rows.iter().filter(|r| r.target == k).collect();
            anyhow::ensure!(!rows.is_empty(), "{p} has no entry for test target {k}");
            let n = rows.len() as f64;
            random.push(rows.iter().map(|r| r.random).sum::<f64>() / n);
            dqn.push(rows.iter().map(|r| r.dqn).sum::<f64>() / n);
        }
        Ok(TargetBaselines {
            path: path.to_path_buf(),
            seeds: table.per_seed_mean.len(),
            episodes: table.episodes,
            random,
            dqn,
        })
    }
}

/// Draws `path`: the return of each of `series` on each test target as dots, against the random
/// policy's and the per-task DQN's returns of `baselines` as lines, on a y axis that spans just
/// those (no bar from 0 to suggest that 90 of 100 is 90 % of something).
pub fn plot_returns(
    path: &Path,
    title: &str,
    series: &[crate::plot::Bars<'_>],
    baselines: &TargetBaselines,
) -> anyhow::Result<()> {
    use crate::plot::{dots_with_references, Reference};
    use plotters::style::RGBColor;
    let cats: Vec<String> = TEST_TARGETS.iter().map(|k| format!("target {k}")).collect();
    let from = format!(
        "mean of {} seeds, {} episodes, {}",
        baselines.seeds,
        baselines.episodes,
        baselines
            .path
            .parent()
            .and_then(|d| d.file_name())
            .map_or("".into(), |d| format!("results/{}", d.to_string_lossy()))
    );
    let random = format!("random policy ({from})");
    let dqn = format!("DQN trained on the task ({from})");
    dots_with_references(
        path,
        title,
        "return of a 100-step episode (sum of the reward φ·w)",
        &cats,
        series,
        &[
            Reference { label: &dqn, values: baselines.dqn.clone(), color: RGBColor(0, 0, 0) },
            Reference { label: &random, values: baselines.random.clone(), color: RGBColor(150, 150, 150) },
        ],
    )
}

/// Evaluates the transfer run of each seed ([`transfer_run`]) and the DQN baselines
/// `runs/dqn-t{k}-s{seed}` (or those of `baselines`), each of which must have finished, with each
/// run's `epsilon_test`, or with `epsilon` (in [0, 1]) for all of them when given.
pub fn collect(
    runs: &Path,
    seeds: &[u64],
    episodes: usize,
    epsilon: Option<f64>,
    baselines: Option<&Baselines>,
) -> anyhow::Result<TransferResults> {
    if let Some(e) = epsilon {
        check_epsilon("the evaluation ε", e).map_err(anyhow::Error::msg)?;
    }
    // Every run is found and finished before any is evaluated, so a missing seed is named in
    // the first second, not after the others' evaluations.
    for &seed in seeds {
        load_finished(&transfer_run(runs, seed)?)?;
        if baselines.is_none() {
            for &k in TEST_TARGETS.iter() {
                load_finished(&runs.join(format!("dqn-t{k}-s{seed}")))?;
            }
        }
    }
    let mut rows = Vec::new();
    let mut walls = Vec::new();
    for &seed in seeds {
        let (policy, meta) = load_finished(&transfer_run(runs, seed)?)?;
        walls.push(meta.wall_seconds);
        let ws: Vec<Vec<f64>> = TEST_TARGETS.iter().map(|&k| one_hot(k)).collect();
        // Episode starts fixed by a seed distinct from training.
        let eval_seed = 1000 + seed;
        let report = evaluate(
            &policy,
            &meta.tasks,
            &meta.config.reacher,
            &ws,
            episodes,
            eval_seed,
            epsilon.unwrap_or(meta.config.epsilon_test),
        )?;
        for (t, &k) in report.tasks.iter().zip(TEST_TARGETS.iter()) {
            let dqn = match baselines {
                Some(b) => b.dqn(seed, k, episodes, epsilon, t.random_return)?,
                None => {
                    let (q, qm) = load_finished(&runs.join(format!("dqn-t{k}-s{seed}")))?;
                    mean_return(
                        &q,
                        &qm.config.reacher,
                        &t.w,
                        episodes,
                        eval_seed,
                        epsilon.unwrap_or(qm.config.epsilon_test),
                        |psi| gpi_argmax(psi, ACTIONS, 1, &[1.0], 0..1).1,
                    )
                }
            };
            let best = t.source_returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let norm = |x: f64| (x - t.random_return) / (dqn - t.random_return);
            rows.push(Row {
                seed,
                target: k,
                gpi: t.gpi_return,
                best_source: best,
                dqn,
                random: t.random_return,
                normalized_gpi: norm(t.gpi_return),
                normalized_best_source: norm(best),
                normalized_own_z: t.own_z_return.map(norm),
                own_z_share: t.own_z_share,
            });
        }
    }
    let per_seed_mean: Vec<(u64, f64)> = seeds
        .iter()
        .map(|&s| {
            let v: Vec<f64> = rows.iter().filter(|r| r.seed == s).map(|r| r.normalized_gpi).collect();
            (s, v.iter().sum::<f64>() / v.len() as f64)
        })
        .collect();
    let n = per_seed_mean.len() as f64;
    let mean = per_seed_mean.iter().map(|x| x.1).sum::<f64>() / n;
    let std = (per_seed_mean.iter().map(|x| (x.1 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    Ok(TransferResults {
        episodes,
        epsilon_override: epsilon,
        rows,
        per_seed_mean,
        mean,
        std,
        sfdqn_wall_seconds: walls,
    })
}

/// Draws the table's two pictures into `out`: `reacher-zero-shot.png` ([`plot_zero_shot`]) and
/// `reacher-learning-curves.png`, the evaluation curve of each training task in `history` (one
/// run's, e.g. seed 0's).
pub fn plot(
    r: &TransferResults,
    history: &[super::checkpoint::EvalPoint],
    tasks: usize,
    out: &Path,
) -> anyhow::Result<()> {
    use crate::plot::{line_chart, Series};
    plot_zero_shot(r, out)?;
    let labels: Vec<String> = (0..tasks).map(|j| format!("task {j} (target {j})")).collect();
    let series: Vec<Series> = labels
        .iter()
        .enumerate()
        .map(|(j, label)| Series {
            label,
            points: history.iter().filter(|h| h.task == j).map(|h| (h.step as f64, h.eval_return)).collect(),
        })
        .collect();
    line_chart(
        &out.join("reacher-learning-curves.png"),
        "SF-DQN learning curves (GPI return on the current training task)",
        "environment steps",
        "return (100 steps)",
        &series,
    )
}

/// Draws `out/reacher-zero-shot.png`: the mean normalized return per test target over the
/// seeds, with their standard deviation as error bars.
pub fn plot_zero_shot(r: &TransferResults, out: &Path) -> anyhow::Result<()> {
    use crate::plot::{grouped_bars, Bars};
    let seeds = r.per_seed_mean.len();
    let cats: Vec<String> = TEST_TARGETS.iter().map(|k| format!("target {k}")).collect();
    let stats_of = |f: &dyn Fn(&Row) -> f64| -> (Vec<f64>, Vec<f64>) {
        TEST_TARGETS
            .iter()
            .map(|&k| {
                let v: Vec<f64> = r.rows.iter().filter(|x| x.target == k).map(f).collect();
                let n = v.len().max(1) as f64;
                let mean = v.iter().sum::<f64>() / n;
                let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
                (mean, var.sqrt())
            })
            .unzip()
    };
    let (gpi, gpi_sd) = stats_of(&|x| x.normalized_gpi);
    let (src, src_sd) = stats_of(&|x| x.normalized_best_source);
    let spread = |sd: Vec<f64>| (seeds > 1).then_some(sd);
    grouped_bars(
        &out.join("reacher-zero-shot.png"),
        &format!("Zero-shot return on the test targets, normalized (random 0, DQN 1), {seeds} seeds"),
        "normalized return",
        &cats,
        &[
            Bars { label: "SF-DQN + GPI (zero-shot)", values: gpi, errors: spread(gpi_sd) },
            Bars { label: "best single source", values: src, errors: spread(src_sd) },
            Bars { label: "DQN on the task", values: vec![1.0; TEST_TARGETS.len()], errors: None },
        ],
    )
}

/// One finished job of a sweep, on the 8 test tasks.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepJobResult {
    /// The job's array index.
    pub index: usize,
    /// Its variant.
    pub variant: String,
    /// The variant's varied values (`lr = 0.001`).
    pub values: Vec<String>,
    /// Seed.
    pub seed: u64,
    /// Run directory, relative to the sweep folder.
    pub run: std::path::PathBuf,
    /// Per test target: zero-shot GPI, best single source and random returns.
    pub targets: Vec<TargetReturns>,
    /// Means over the test targets.
    pub gpi: f64,
    /// Mean best single source.
    pub best_source: f64,
    /// Mean random.
    pub random: f64,
    /// Training wall time (s).
    pub wall_seconds: f64,
}

/// One test target of one job.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TargetReturns {
    /// Target index.
    pub target: usize,
    /// Zero-shot GPI return.
    pub gpi: f64,
    /// Best single source's return.
    pub best_source: f64,
    /// Random policy's return.
    pub random: f64,
}

/// One variant over its seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepVariantSummary {
    /// Variant name.
    pub variant: String,
    /// Its varied values.
    pub values: Vec<String>,
    /// Finished seeds.
    pub seeds: Vec<u64>,
    /// Mean over seeds of the mean GPI return over the test targets.
    pub gpi_mean: f64,
    /// Sample standard deviation over seeds (0 with one seed).
    pub gpi_std: f64,
    /// Mean best single source over seeds.
    pub best_source_mean: f64,
    /// Mean random over seeds.
    pub random_mean: f64,
}

/// A sweep's merged results (`sweep-results.json`). Returns are raw (undiscounted, 100
/// steps): a sweep trains no DQN baselines, so nothing is normalized.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepResults {
    /// The sweep's name.
    pub sweep: String,
    /// Evaluation episodes per entry.
    pub episodes: usize,
    /// As [`TransferResults::epsilon_override`].
    pub epsilon_override: Option<f64>,
    /// Every finished job, in index order.
    pub jobs: Vec<SweepJobResult>,
    /// Jobs left out because they have not finished (`VARIANT sSEED`).
    pub unfinished: Vec<String>,
    /// One entry per variant with at least one finished job, in the sweep's order.
    pub variants: Vec<SweepVariantSummary>,
}

/// Merges the finished jobs of the sweep folder `dir` (it holds `sweep.json`): each is
/// evaluated on the 8 test targets as [`collect`] does, with episode starts fixed by
/// `1000 + seed`. A job that has not finished is listed in `unfinished`, not evaluated.
pub fn collect_sweep(dir: &Path, episodes: usize, epsilon: Option<f64>) -> anyhow::Result<SweepResults> {
    if let Some(e) = epsilon {
        check_epsilon("the evaluation ε", e).map_err(anyhow::Error::msg)?;
    }
    let manifest = crate::sweep::spec::read_manifest(dir)?;
    let ws: Vec<Vec<f64>> = TEST_TARGETS.iter().map(|&k| one_hot(k)).collect();
    let mut jobs = Vec::new();
    let mut unfinished = Vec::new();
    for j in &manifest.jobs {
        let run = dir.join(&j.run);
        let label = format!("{} s{}", j.variant, j.seed);
        if !run.join("latest").exists() {
            unfinished.push(label);
            continue;
        }
        let (policy, meta) = load_policy(&run)?;
        if meta.step < meta.total_steps() {
            unfinished.push(label);
            continue;
        }
        let report = evaluate(
            &policy,
            &meta.tasks,
            &meta.config.reacher,
            &ws,
            episodes,
            1000 + j.seed,
            epsilon.unwrap_or(meta.config.epsilon_test),
        )?;
        let targets: Vec<TargetReturns> = report
            .tasks
            .iter()
            .zip(TEST_TARGETS.iter())
            .map(|(t, &k)| TargetReturns {
                target: k,
                gpi: t.gpi_return,
                best_source: t.source_returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                random: t.random_return,
            })
            .collect();
        let mean =
            |f: &dyn Fn(&TargetReturns) -> f64| targets.iter().map(f).sum::<f64>() / targets.len() as f64;
        jobs.push(SweepJobResult {
            index: j.index,
            variant: j.variant.clone(),
            values: j.values.clone(),
            seed: j.seed,
            run: j.run.clone(),
            gpi: mean(&|t| t.gpi),
            best_source: mean(&|t| t.best_source),
            random: mean(&|t| t.random),
            targets,
            wall_seconds: meta.wall_seconds,
        });
    }
    anyhow::ensure!(
        !jobs.is_empty(),
        "{}: none of the sweep's {} jobs has finished",
        dir.display(),
        manifest.jobs.len()
    );
    let mut variants: Vec<SweepVariantSummary> = Vec::new();
    for j in &manifest.jobs {
        if variants.iter().any(|v| v.variant == j.variant) {
            continue;
        }
        let done: Vec<&SweepJobResult> = jobs.iter().filter(|r| r.variant == j.variant).collect();
        if done.is_empty() {
            continue;
        }
        let n = done.len() as f64;
        let gpi_mean = done.iter().map(|r| r.gpi).sum::<f64>() / n;
        let var = done.iter().map(|r| (r.gpi - gpi_mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        variants.push(SweepVariantSummary {
            variant: j.variant.clone(),
            values: j.values.clone(),
            seeds: done.iter().map(|r| r.seed).collect(),
            gpi_mean,
            gpi_std: var.sqrt(),
            best_source_mean: done.iter().map(|r| r.best_source).sum::<f64>() / n,
            random_mean: done.iter().map(|r| r.random).sum::<f64>() / n,
        });
    }
    Ok(SweepResults { sweep: manifest.name, episodes, epsilon_override: epsilon, jobs, unfinished, variants })
}

/// `sweep-returns.png` in `out`: per variant, the mean zero-shot GPI return over the test
/// targets (error bars: sd over seeds), the best single source and random.
pub fn plot_sweep(r: &SweepResults, out: &Path) -> anyhow::Result<()> {
    use crate::plot::{grouped_bars, Bars};
    let cats: Vec<String> = r.variants.iter().map(|v| v.variant.clone()).collect();
    let spread = r.variants.iter().any(|v| v.seeds.len() > 1);
    grouped_bars(
        &out.join("sweep-returns.png"),
        &format!("Sweep {}: mean return on the 8 test targets", r.sweep),
        "return (100 steps)",
        &cats,
        &[
            Bars {
                label: "SF-DQN + GPI (zero-shot)",
                values: r.variants.iter().map(|v| v.gpi_mean).collect(),
                errors: spread.then(|| r.variants.iter().map(|v| v.gpi_std).collect()),
            },
            Bars {
                label: "best single source",
                values: r.variants.iter().map(|v| v.best_source_mean).collect(),
                errors: None,
            },
            Bars {
                label: "random",
                values: r.variants.iter().map(|v| v.random_mean).collect(),
                errors: None,
            },
        ],
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn headline() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../results/fast-5seeds/reacher-transfer.json")
    }

    #[test]
    fn the_demo_plot_reads_its_references_from_the_headline_table() {
        let b = TargetBaselines::read(&headline()).unwrap();
        assert_eq!((b.seeds, b.episodes, b.random.len(), b.dqn.len()), (5, 30, 8, 8));
        for (r, d) in b.random.iter().zip(&b.dqn) {
            assert!((70.0..85.0).contains(r) && (88.0..98.0).contains(d) && d > r, "random {r}, DQN {d}");
        }
        // The demo's four series, about where the shipped checkpoint's returns sit.
        let gpi: Vec<f64> = b.dqn.iter().map(|d| d - 2.5).collect();
        let series = [
            crate::plot::Bars { label: "f32 (host)", values: gpi.clone(), errors: None },
            crate::plot::Bars { label: "int8 sf-infer (host)", values: gpi.clone(), errors: None },
            crate::plot::Bars { label: "int8 firmware (mps2-an386)", values: gpi.clone(), errors: None },
            crate::plot::Bars {
                label: "USFA-GPI f32 (host)",
                values: gpi.iter().map(|g| g - 1.0).collect(),
                errors: None,
            },
        ];
        let png = std::env::temp_dir().join(format!("sf-demo-returns-{}.png", std::process::id()));
        plot_returns(&png, "Zero-shot GPI return on the 8 test tasks (2 episodes each)", &series, &b)
            .unwrap();
        assert_eq!(std::fs::read(&png).map(|b| b[..4].to_vec()).unwrap_or_default(), b"\x89PNG");
        if std::env::var_os("SF_KEEP_PLOT").is_none() {
            let _ = std::fs::remove_file(&png);
        }
        let missing = std::env::temp_dir().join("sf-no-such-table.json");
        let e = TargetBaselines::read(&missing).unwrap_err().to_string();
        assert!(e.contains("sf-no-such-table.json"), "{e}");
    }
}
