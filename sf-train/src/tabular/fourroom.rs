//! The four-room gridworld with collectible objects, after Barreto et al. (2017).
//!
//! Sutton's 13×13 four rooms. Six objects of three classes lie in the rooms; walking onto one
//! picks it up (once per episode). Reaching `G` ends the episode. Features, per transition:
//! `φ = [picked class a, picked class b, picked class c, reached goal]`, so a task
//! `w = [w_a, w_b, w_c, 1]` with `w_c ∈ [−1, 1]` prices the classes and always rewards the goal.
//! The state is `(cell, set of objects already picked)`: 104 cells × 2⁶ = 6656 states.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::env::TabularEnv;
use super::learn::{q_learning, sfql};
use crate::env::Env;

const MAP: [&str; 13] = [
    "#############",
    "#S    #     #",
    "#   a #  b  #",
    "#           #",
    "#  c  #     #",
    "#     #  a  #",
    "## ####     #",
    "#     ### ###",
    "#  b  #     #",
    "#     #  c  #",
    "#           #",
    "#     #    G#",
    "#############",
];

/// Number of object classes.
pub const CLASSES: usize = 3;
/// Features: one per class, plus the goal.
pub const FEATURES: usize = CLASSES + 1;

/// The gridworld.
#[derive(Debug, Clone)]
pub struct FourRoom {
    /// Free cells as (row, col).
    cells: Vec<(usize, usize)>,
    /// For each free cell: the object index on it, if any.
    object_at: Vec<Option<usize>>,
    /// Class of each object.
    object_class: Vec<usize>,
    start: usize,
    goal: usize,
    /// The current state.
    state: usize,
    /// `moves[cell·4 + a]`: the cell reached by action a (up, right, down, left).
    moves: Vec<usize>,
    /// Discount.
    pub gamma: f64,
}

impl Default for FourRoom {
    fn default() -> Self {
        Self::new()
    }
}

impl FourRoom {
    /// The built-in layout with γ = 0.95.
    pub fn new() -> FourRoom {
        let mut cells = Vec::new();
        let mut object_at = Vec::new();
        let mut object_class = Vec::new();
        let (mut start, mut goal) = (0, 0);
        for (r, row) in MAP.iter().enumerate() {
            for (c, ch) in row.chars().enumerate() {
                if ch == '#' {
                    continue;
                }
                let idx = cells.len();
                cells.push((r, c));
                match ch {
                    'a' | 'b' | 'c' => {
                        object_at.push(Some(object_class.len()));
                        object_class.push(ch as usize - 'a' as usize);
                    }
                    _ => object_at.push(None),
                }
                if ch == 'S' {
                    start = idx;
                }
                if ch == 'G' {
                    goal = idx;
                }
            }
        }
        let find = |r: usize, c: usize| cells.iter().position(|&x| x == (r, c));
        let mut moves = Vec::with_capacity(cells.len() * 4);
        for &(r, c) in &cells {
            for (dr, dc) in [(-1i32, 0i32), (0, 1), (1, 0), (0, -1)] {
                let (r2, c2) = ((r as i32 + dr) as usize, (c as i32 + dc) as usize);
                moves.push(find(r2, c2).unwrap_or_else(|| find(r, c).unwrap_or(0)));
            }
        }
        FourRoom { cells, object_at, object_class, start, goal, state: 0, moves, gamma: 0.95 }
    }

    /// Number of free cells.
    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// Number of objects.
    pub fn objects(&self) -> usize {
        self.object_class.len()
    }

    /// Puts the agent at state `s` (cell and picked objects), for tests and planners.
    pub fn set_state(&mut self, s: usize) {
        self.state = s;
    }

    fn state(&self, cell: usize, mask: usize) -> usize {
        cell << self.objects() | mask
    }
}

impl Env for FourRoom {
    type Obs = usize;
    fn actions(&self) -> usize {
        4
    }
    fn features(&self) -> usize {
        FEATURES
    }
    /// Every episode starts at `S` with all objects in place; the world is deterministic.
    fn reset(&mut self, _seed: u64) -> usize {
        self.state = self.state(self.start, 0);
        self.state
    }
    fn step(&mut self, a: usize, phi: &mut [f64]) -> (usize, bool) {
        let n = self.objects();
        let (cell, mut mask) = (self.state >> n, self.state & ((1 << n) - 1));
        let next = self.moves[cell * 4 + a];
        phi.iter_mut().for_each(|x| *x = 0.0);
        if let Some(o) = self.object_at[next] {
            if mask & (1 << o) == 0 {
                mask |= 1 << o;
                phi[self.object_class[o]] = 1.0;
            }
        }
        let done = next == self.goal;
        if done {
            phi[CLASSES] = 1.0;
        }
        self.state = self.state(next, mask);
        (self.state, done)
    }
}

impl TabularEnv for FourRoom {
    fn states(&self) -> usize {
        self.cells.len() << self.objects()
    }
    fn gamma(&self) -> f64 {
        self.gamma
    }
}

/// Settings of the four-room comparison.
#[derive(Debug, Clone)]
pub struct FourRoomConfig {
    /// Tasks in the sequence.
    pub tasks: usize,
    /// Environment steps per task, for each method.
    pub steps_per_task: usize,
    /// ε of ε-greedy exploration.
    pub epsilon: f64,
    /// Episodes end after this many steps if the goal is not reached.
    pub max_episode_steps: usize,
    /// Seed of the task sequence and of both learners.
    pub seed: u64,
}

impl Default for FourRoomConfig {
    fn default() -> Self {
        FourRoomConfig { tasks: 20, steps_per_task: 20_000, epsilon: 0.15, max_episode_steps: 200, seed: 0 }
    }
}

/// Returns per task for SFQL and Q-learning on the same task sequence (one seed).
#[derive(Debug, Clone, serde::Serialize)]
pub struct FourRoomReport {
    /// The seed.
    pub seed: u64,
    /// The task sequence.
    pub tasks: Vec<Vec<f64>>,
    /// SFQL: reward collected during each task's steps.
    pub sfql: Vec<f64>,
    /// Q-learning from scratch: reward collected during each task's steps.
    pub q_learning: Vec<f64>,
    /// Mean reward per task of SFQL minus that of Q-learning: positive when SFQL collects
    /// more, whatever the sign of the rewards (a ratio of means inverts for negative rewards).
    pub advantage: f64,
}

/// The task sequence: `w = [u_a, u_b, u_c, 1]`, `u ~ U[−1, 1]³`.
pub fn task_sequence(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let mut w: Vec<f64> = (0..CLASSES).map(|_| rng.random_range(-1.0..=1.0)).collect();
            w.push(1.0);
            w
        })
        .collect()
}

/// Runs SFQL and Q-learning over the same task sequence.
pub fn compare(cfg: &FourRoomConfig, mut progress: impl FnMut(&str, usize)) -> FourRoomReport {
    let tasks = task_sequence(cfg.tasks, cfg.seed);
    let mut env = FourRoom::new();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(1));
    progress("SFQL", 0);
    let (_, sf_runs) =
        sfql(&mut env, &tasks, cfg.steps_per_task, cfg.epsilon, cfg.max_episode_steps, &mut rng);
    progress("Q-learning", 1);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(2));
    let ql_runs =
        q_learning(&mut env, &tasks, cfg.steps_per_task, cfg.epsilon, cfg.max_episode_steps, &mut rng);
    progress("done", 2);
    let sfql: Vec<f64> = sf_runs.iter().map(|r| r.total_reward).collect();
    let q_learning: Vec<f64> = ql_runs.iter().map(|r| r.total_reward).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let advantage = mean(&sfql) - mean(&q_learning);
    FourRoomReport { seed: cfg.seed, tasks, sfql, q_learning, advantage }
}

/// The comparison repeated over seeds `seed, seed+1, …`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FourRoomSummary {
    /// One report per seed.
    pub runs: Vec<FourRoomReport>,
    /// Mean over seeds of the per-seed [`FourRoomReport::advantage`].
    pub advantage_mean: f64,
    /// Its sample standard deviation over seeds; `None` for a single seed.
    pub advantage_std: Option<f64>,
}

/// Runs [`compare`] for `seeds` consecutive seeds starting at `cfg.seed`.
pub fn compare_seeds(cfg: &FourRoomConfig, seeds: usize, mut progress: impl FnMut(usize)) -> FourRoomSummary {
    let runs: Vec<FourRoomReport> = (0..seeds as u64)
        .map(|k| {
            progress(k as usize);
            compare(&FourRoomConfig { seed: cfg.seed + k, ..cfg.clone() }, |_, _| {})
        })
        .collect();
    let n = runs.len() as f64;
    let advantage_mean = runs.iter().map(|r| r.advantage).sum::<f64>() / n.max(1.0);
    let var = runs.iter().map(|r| (r.advantage - advantage_mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    FourRoomSummary { runs, advantage_mean, advantage_std: (n >= 2.0).then(|| var.sqrt()) }
}
