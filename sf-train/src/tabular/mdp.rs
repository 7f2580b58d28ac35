//! A finite MDP family `M^φ`: shared dynamics `P`, features `φ(s, a)`, and tasks `w`.
//!
//! The JSON file format (users and tests rely on these exact names):
//!
//! ```text
//! {
//!   "gamma": 0.9,
//!   "transitions": [[[p(s'|s,a) for each s'] for each action] for each state],
//!   "features":    [[[φ_k(s,a) for each k] for each action] for each state],   // optional: one-hot over (s,a)
//!   "train_tasks": [[w_k ...], ...],
//!   "test_tasks":  [[w_k ...], ...]
//! }
//! ```
//! Episodic problems use an absorbing state (a self-loop with zero features). Transitions are
//! stored sparsely (CSR), so policy evaluation costs O(nonzeros) per sweep.

use std::path::Path;

use rand::Rng;
use serde::Deserialize;

/// Tolerance on the sum of a transition row.
pub const ROW_SUM_TOL: f64 = 1e-9;

/// What is wrong with an MDP, and where.
#[derive(Debug, thiserror::Error)]
pub enum MdpError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid JSON of the expected shape.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: String,
        /// The parser's error, with line and column.
        source: serde_json::Error,
    },
    /// A value breaks a rule of the format.
    #[error("{at}: {what}")]
    Invalid {
        /// Where, as a JSON path such as `transitions[2][1]`.
        at: String,
        /// What is wrong.
        what: String,
    },
}

fn invalid(at: impl Into<String>, what: impl Into<String>) -> MdpError {
    MdpError::Invalid { at: at.into(), what: what.into() }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MdpFile {
    gamma: f64,
    transitions: Vec<Vec<Vec<f64>>>,
    #[serde(default)]
    features: Option<Vec<Vec<Vec<f64>>>>,
    train_tasks: Vec<Vec<f64>>,
    #[serde(default)]
    test_tasks: Vec<Vec<f64>>,
}

/// A validated finite MDP with linear task rewards `r(s, a) = φ(s, a)ᵀ w`.
#[derive(Debug, Clone)]
pub struct Mdp {
    /// Discount γ in `[0, 1)`.
    pub gamma: f64,
    /// Number of states S.
    pub states: usize,
    /// Number of actions A.
    pub actions: usize,
    /// Number of features d.
    pub features: usize,
    /// CSR offsets: successors of pair `i = s·A + a` are `next[offsets[i]..offsets[i+1]]`.
    offsets: Vec<usize>,
    next: Vec<(usize, f64)>,
    /// φ flattened as `(s·A + a)·d + k`.
    phi: Vec<f64>,
    /// Tasks whose optimal policies become the GPI sources.
    pub train_tasks: Vec<Vec<f64>>,
    /// Tasks to transfer to.
    pub test_tasks: Vec<Vec<f64>>,
}

impl Mdp {
    /// Reads and validates an MDP JSON file.
    pub fn from_file(path: &Path) -> Result<Mdp, MdpError> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| MdpError::Io { path: name.clone(), source })?;
        Self::from_json_str(&text).map_err(|e| match e {
            MdpError::Json { source, .. } => MdpError::Json { path: name, source },
            other => other,
        })
    }

    /// Parses and validates MDP JSON text.
    pub fn from_json_str(text: &str) -> Result<Mdp, MdpError> {
        let f: MdpFile =
            serde_json::from_str(text).map_err(|source| MdpError::Json { path: "<json>".into(), source })?;
        let states = f.transitions.len();
        if states == 0 {
            return Err(invalid("transitions", "no states"));
        }
        let actions = f.transitions[0].len();
        if actions == 0 {
            return Err(invalid("transitions[0]", "no actions"));
        }
        let mut dense_rows = Vec::with_capacity(states * actions);
        for (s, row) in f.transitions.iter().enumerate() {
            if row.len() != actions {
                return Err(invalid(
                    format!("transitions[{s}]"),
                    format!("has {} actions, expected {actions} (as transitions[0])", row.len()),
                ));
            }
            for (a, p) in row.iter().enumerate() {
                if p.len() != states {
                    return Err(invalid(
                        format!("transitions[{s}][{a}]"),
                        format!("has {} entries, expected one per state ({states})", p.len()),
                    ));
                }
                // Zeros are dropped here; `from_parts` checks the rest (negative, NaN, sums).
                dense_rows.push(p.iter().copied().enumerate().filter(|&(_, x)| x != 0.0).collect::<Vec<_>>());
            }
        }
        let (features, phi) = match &f.features {
            None => {
                let d = states * actions;
                let mut phi = vec![0.0; d * d];
                for i in 0..d {
                    phi[i * d + i] = 1.0;
                }
                (d, phi)
            }
            Some(feat) => {
                if feat.len() != states {
                    return Err(invalid("features", format!("has {} states, expected {states}", feat.len())));
                }
                let d = feat[0].first().map_or(0, Vec::len);
                if d == 0 {
                    return Err(invalid("features[0][0]", "no features"));
                }
                let mut phi = Vec::with_capacity(states * actions * d);
                for (s, row) in feat.iter().enumerate() {
                    if row.len() != actions {
                        return Err(invalid(
                            format!("features[{s}]"),
                            format!("has {} actions, expected {actions}", row.len()),
                        ));
                    }
                    for (a, v) in row.iter().enumerate() {
                        if v.len() != d {
                            return Err(invalid(
                                format!("features[{s}][{a}]"),
                                format!("has {} features, expected {d} (as features[0][0])", v.len()),
                            ));
                        }
                        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                            return Err(invalid(format!("features[{s}][{a}][{k}]"), "is not finite"));
                        }
                        phi.extend_from_slice(v);
                    }
                }
                (d, phi)
            }
        };
        Mdp::from_parts(f.gamma, states, actions, dense_rows, features, phi, f.train_tasks, f.test_tasks)
    }

    /// Builds and validates an MDP from sparse rows: `rows[s·A + a]` lists `(s', p)`.
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        gamma: f64,
        states: usize,
        actions: usize,
        rows: Vec<Vec<(usize, f64)>>,
        features: usize,
        phi: Vec<f64>,
        train_tasks: Vec<Vec<f64>>,
        test_tasks: Vec<Vec<f64>>,
    ) -> Result<Mdp, MdpError> {
        if !(0.0..1.0).contains(&gamma) {
            return Err(invalid("gamma", format!("{gamma} is outside [0, 1)")));
        }
        if rows.len() != states * actions {
            return Err(invalid("transitions", format!("{} rows for {states}×{actions} pairs", rows.len())));
        }
        if phi.len() != states * actions * features {
            return Err(invalid(
                "features",
                format!("{} values for {states}×{actions}×{features}", phi.len()),
            ));
        }
        let mut offsets = Vec::with_capacity(rows.len() + 1);
        let mut next = Vec::new();
        offsets.push(0);
        for (i, row) in rows.into_iter().enumerate() {
            let (s, a) = (i / actions, i % actions);
            let mut sum = 0.0;
            for &(t, p) in &row {
                if t >= states {
                    return Err(invalid(
                        format!("transitions[{s}][{a}]"),
                        format!("successor {t} is not a state"),
                    ));
                }
                if !p.is_finite() || p < 0.0 {
                    return Err(invalid(
                        format!("transitions[{s}][{a}][{t}]"),
                        format!("{p} is not a probability"),
                    ));
                }
                sum += p;
            }
            if (sum - 1.0).abs() > ROW_SUM_TOL {
                return Err(invalid(
                    format!("transitions[{s}][{a}]"),
                    format!("sums to {sum}, not 1 (±{ROW_SUM_TOL:e})"),
                ));
            }
            next.extend(row.into_iter().filter(|&(_, p)| p > 0.0));
            offsets.push(next.len());
        }
        if train_tasks.is_empty() {
            return Err(invalid("train_tasks", "no training task"));
        }
        for (name, tasks) in [("train_tasks", &train_tasks), ("test_tasks", &test_tasks)] {
            for (i, w) in tasks.iter().enumerate() {
                if w.len() != features {
                    return Err(invalid(
                        format!("{name}[{i}]"),
                        format!("has length {}, expected {features} features", w.len()),
                    ));
                }
                if let Some(k) = w.iter().position(|x| !x.is_finite()) {
                    return Err(invalid(format!("{name}[{i}][{k}]"), "is not finite"));
                }
            }
        }
        Ok(Mdp { gamma, states, actions, features, offsets, next, phi, train_tasks, test_tasks })
    }

    /// Number of state-action pairs S·A.
    pub fn pairs(&self) -> usize {
        self.states * self.actions
    }

    /// `(s', P(s'|s,a))` for the nonzero successors of `(s, a)`.
    pub fn successors(&self, s: usize, a: usize) -> &[(usize, f64)] {
        let i = s * self.actions + a;
        &self.next[self.offsets[i]..self.offsets[i + 1]]
    }

    /// φ(s, a).
    pub fn phi(&self, s: usize, a: usize) -> &[f64] {
        let i = (s * self.actions + a) * self.features;
        &self.phi[i..i + self.features]
    }

    /// The reward `r(s, a) = φ(s, a)ᵀ w` of every pair, indexed `s·A + a`.
    pub fn reward(&self, w: &[f64]) -> Vec<f64> {
        self.phi.chunks_exact(self.features).map(|f| dot(f, w)).collect()
    }

    /// `φ_max = max_{s,a} ‖φ(s, a)‖₂`.
    pub fn phi_max(&self) -> f64 {
        self.phi.chunks_exact(self.features).map(norm).fold(0.0, f64::max)
    }

    /// Samples `s' ~ P(·|s, a)`.
    pub fn sample_next(&self, s: usize, a: usize, rng: &mut (impl Rng + ?Sized)) -> usize {
        let succ = self.successors(s, a);
        let u: f64 = rng.random();
        let mut acc = 0.0;
        for &(t, p) in succ {
            acc += p;
            if u < acc {
                return t;
            }
        }
        succ.last().map_or(s, |&(t, _)| t)
    }

    /// True if `s` is absorbing: every action loops to `s` with zero features.
    pub fn is_absorbing(&self, s: usize) -> bool {
        (0..self.actions).all(|a| {
            let succ = self.successors(s, a);
            succ.len() == 1 && succ[0].0 == s && self.phi(s, a).iter().all(|&x| x == 0.0)
        })
    }
}

/// `xᵀ y`.
pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// `‖x‖₂`.
pub fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}
