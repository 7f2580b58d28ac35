//! The references file of `sf-train reacher references`: per seed and test target, the returns
//! of the discrete MPC oracle, of one-step greedy and of random, on the episodes of `reacher
//! results` ([`super::protocol`]), so a table's scores can be normalized by an honest top.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::discrete_greedy::OneStepGreedy;
use super::discrete_mpc::{DiscreteCem, DiscreteCemSettings};
use super::protocol::{random_mean, score, Scored};
use crate::deep::method::one_hot;
use crate::reacher::config::ReacherConfig;

/// One seed × test target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRow {
    /// The table's seed: the episodes are those of evaluation seed `1000 + seed`.
    pub seed: u64,
    /// Target index.
    pub target: usize,
    /// The discrete MPC oracle's mean return.
    pub oracle: f64,
    /// One-step greedy's mean return.
    pub greedy: f64,
    /// The random policy's mean return (the tables' `random`).
    pub random: f64,
    /// The oracle's decisions, simulated steps per decision and wall time.
    pub oracle_run: Scored,
    /// The same for one-step greedy.
    pub greedy_run: Scored,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct References {
    /// The command that wrote it.
    pub command: String,
    /// The oracle's CEM settings.
    pub settings: DiscreteCemSettings,
    /// Seed of CEM's sampling (each episode's stream starts from it and the episode's seed).
    pub planner_seed: u64,
    /// Evaluation episodes per entry.
    pub episodes: usize,
    /// ε of the oracle and of greedy (the tables' evaluation ε).
    pub epsilon: f64,
    /// Every seed × target.
    pub rows: Vec<ReferenceRow>,
    /// Wall time of the whole run (s).
    pub wall_seconds: f64,
}

impl References {
    /// Reads a references file, naming `flag` and the path on failure.
    pub fn read(path: &Path, flag: &str) -> anyhow::Result<References> {
        let p = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{flag} {p}: {e}"))?;
        serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{flag} {p}: not a file of `sf-train reacher references`: {e}"))
    }

    /// The row of (seed, target).
    pub fn row(&self, seed: u64, target: usize) -> Option<&ReferenceRow> {
        self.rows.iter().find(|r| r.seed == seed && r.target == target)
    }
}

/// One job's inputs.
#[derive(Debug, Clone, Copy)]
pub struct Job {
    /// The table's seed.
    pub seed: u64,
    /// Target index.
    pub target: usize,
}

/// Runs one job: the oracle, greedy and random on the `episodes` episodes of evaluation seed
/// `1000 + seed`; `each(k, return)` after each of the oracle's episodes.
pub fn run_job(
    cfg: &ReacherConfig,
    settings: DiscreteCemSettings,
    planner_seed: u64,
    episodes: usize,
    epsilon: f64,
    job: Job,
    each: &mut dyn FnMut(usize, f64),
) -> anyhow::Result<ReferenceRow> {
    let w = one_hot(job.target);
    let eval = 1000 + job.seed;
    let mut cem = DiscreteCem::new(cfg, &w, settings, planner_seed)?;
    let oracle_run = score(cfg, &mut cem, &w, episodes, eval, epsilon, each)?;
    let mut greedy = OneStepGreedy::new(cfg, &w)?;
    let greedy_run = score(cfg, &mut greedy, &w, episodes, eval, epsilon, &mut |_, _| {})?;
    Ok(ReferenceRow {
        seed: job.seed,
        target: job.target,
        oracle: oracle_run.mean_return,
        greedy: greedy_run.mean_return,
        random: random_mean(cfg, &w, episodes, eval)?,
        oracle_run,
        greedy_run,
    })
}
