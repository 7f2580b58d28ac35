//! The spec of `sf-train lq gpi`, in TOML (the format is documented in docs/LQ.md):
//!
//! ```toml
//! gamma = 0.9
//! seed = 0              # optional, 0
//! rollouts = 1000       # per Monte-Carlo estimate, at least 2
//! horizon = 263         # optional: the smallest H with γ^H ≤ 1e-12
//!
//! [system]              # s' = A s + B a + ε, ε ~ N(0, noise_cov)
//! A = [[1.0, 0.1], [0.0, 0.9]]
//! B = [[0.0, 0.1], [0.1, 0.0]]
//! noise_cov = [[1e-4, 0.0], [0.0, 1e-4]]   # optional, zero
//!
//! [[source]]            # an LQR task: K from the Riccati equation …
//! name = "position"
//! Q = [[1.0, 0.0], [0.0, 0.1]]
//! R = [[1.0, 0.0], [0.0, 1.0]]
//! # N = [[…]]         # optional cross term, n × m
//! # … or a plain linear policy a = −K s:  K = [[…]] (m × n)
//!
//! [[test]]              # an LQR task (Q, R, N: Q* exact) or any quadratic reward:
//! w = [ … ]             # d = 1 + p + p(p+1)/2 weights over φ, p = n + m
//!
//! [[query]]             # (s0, a0) points
//! s = [0.5, 0.0]
//! a = [0.0, 0.0]
//! ```

use std::path::Path;

use nalgebra::DMatrix;
use serde::Deserialize;

use super::psi::System;
use super::quad::feature_count;
use super::riccati::{lqr, Lqr, LqrCost};
use super::rollout::MonteCarlo;

/// The largest state or action dimension accepted (the Stein solve is an n² × n² LU).
pub const MAX_DIM: usize = 16;

/// What is wrong with a spec, and where.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not TOML of the expected shape.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value breaks a rule of the format.
    #[error("{path}: {field}: {what}")]
    Invalid {
        /// The file.
        path: String,
        /// The field, as `source[1].R`.
        field: String,
        /// What is wrong.
        what: String,
    },
}

type Matrix = Vec<Vec<f64>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    gamma: f64,
    #[serde(default)]
    seed: u64,
    rollouts: usize,
    horizon: Option<usize>,
    system: SystemFile,
    #[serde(default)]
    source: Vec<TaskFile>,
    #[serde(default)]
    test: Vec<TaskFile>,
    #[serde(default)]
    query: Vec<QueryFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SystemFile {
    #[serde(rename = "A")]
    a: Matrix,
    #[serde(rename = "B")]
    b: Matrix,
    noise_cov: Option<Matrix>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    name: Option<String>,
    #[serde(rename = "Q")]
    q: Option<Matrix>,
    #[serde(rename = "R")]
    r: Option<Matrix>,
    #[serde(rename = "N")]
    n: Option<Matrix>,
    #[serde(rename = "K")]
    k: Option<Matrix>,
    w: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct QueryFile {
    s: Vec<f64>,
    a: Vec<f64>,
}

/// A task: its weights, and, for an LQR cost, the cost and its exact optimum.
#[derive(Debug, Clone)]
pub struct Task {
    /// Its name (the spec's, or `source[j]` / `test[i]`).
    pub name: String,
    /// w, d weights over φ.
    pub w: Vec<f64>,
    /// The LQR cost and the Riccati solution, when the task is one.
    pub lqr: Option<(LqrCost, Lqr)>,
}

/// A GPI source: a linear policy `a = −K s`, optimal for its task when it has one.
#[derive(Debug, Clone)]
pub struct Source {
    /// Its name.
    pub name: String,
    /// K, m × n.
    pub k: DMatrix<f64>,
    /// The LQR task it is optimal for (absent for a source given by K alone).
    pub task: Option<Task>,
}

/// An `(s0, a0)` query point.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// s0, n values.
    pub s: Vec<f64>,
    /// a0, m values.
    pub a: Vec<f64>,
}

/// A validated spec.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The system and γ.
    pub system: System,
    /// Rollouts, horizon, seed.
    pub mc: MonteCarlo,
    /// The GPI sources.
    pub sources: Vec<Source>,
    /// The tasks to transfer to.
    pub tests: Vec<Task>,
    /// The `(s0, a0)` points everything is reported and checked at.
    pub queries: Vec<Query>,
}

/// The smallest H with γ^H ≤ 1e-12.
pub fn default_horizon(gamma: f64) -> usize {
    ((1e-12f64).ln() / gamma.ln()).ceil().max(1.0) as usize
}

struct Check<'a> {
    path: &'a str,
}

impl Check<'_> {
    fn bad(&self, field: impl Into<String>, what: impl Into<String>) -> SpecError {
        SpecError::Invalid { path: self.path.to_string(), field: field.into(), what: what.into() }
    }

    /// A finite `rows × cols` matrix (`None`: any size, but rectangular and non-empty).
    fn matrix(
        &self,
        field: &str,
        v: &Matrix,
        rows: Option<(usize, &str)>,
        cols: Option<(usize, &str)>,
    ) -> Result<DMatrix<f64>, SpecError> {
        if v.is_empty() || v[0].is_empty() {
            return Err(self.bad(field, "is empty"));
        }
        if let Some((r, what)) = rows {
            if v.len() != r {
                return Err(self.bad(field, format!("has {} rows, expected {r} ({what})", v.len())));
            }
        }
        let c = v[0].len();
        for (i, row) in v.iter().enumerate() {
            if row.len() != c {
                return Err(self.bad(field, format!("row {i} has {} entries, row 0 has {c}", row.len())));
            }
            if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                return Err(self.bad(format!("{field}[{i}][{j}]"), format!("{} is not finite", row[j])));
            }
        }
        if let Some((want, what)) = cols {
            if c != want {
                return Err(self.bad(field, format!("has {c} columns, expected {want} ({what})")));
            }
        }
        Ok(DMatrix::from_fn(v.len(), c, |i, j| v[i][j]))
    }

    fn symmetric(&self, field: &str, m: &DMatrix<f64>) -> Result<(), SpecError> {
        let asym = (m - m.transpose()).amax();
        if asym > 1e-12 * (1.0 + m.amax()) {
            return Err(self.bad(field, format!("is not symmetric (max |M − Mᵀ| = {asym:.3e})")));
        }
        Ok(())
    }

    /// The smallest eigenvalue of a symmetric matrix.
    fn min_eigen(m: &DMatrix<f64>) -> f64 {
        m.clone().symmetric_eigen().eigenvalues.iter().copied().fold(f64::INFINITY, f64::min)
    }

    fn psd(&self, field: &str, m: &DMatrix<f64>, what: &str) -> Result<(), SpecError> {
        let low = Self::min_eigen(m);
        if low < -1e-12 * (1.0 + m.amax()) {
            return Err(
                self.bad(field, format!("is not positive semi-definite{what} (eigenvalue {low:.3e})"))
            );
        }
        Ok(())
    }

    fn vector(&self, field: &str, v: &[f64], len: usize, what: &str) -> Result<Vec<f64>, SpecError> {
        if v.len() != len {
            return Err(self.bad(field, format!("has {} entries, expected {len} ({what})", v.len())));
        }
        if let Some(j) = v.iter().position(|x| !x.is_finite()) {
            return Err(self.bad(format!("{field}[{j}]"), format!("{} is not finite", v[j])));
        }
        Ok(v.to_vec())
    }

    fn lqr_cost(&self, at: &str, t: &TaskFile, n: usize, m: usize) -> Result<LqrCost, SpecError> {
        let (Some(q), Some(r)) = (&t.q, &t.r) else {
            return Err(self.bad(at, "an LQR task needs both Q and R"));
        };
        let q = self.matrix(&format!("{at}.Q"), q, Some((n, "n, the rows of A")), Some((n, "n")))?;
        let r = self.matrix(&format!("{at}.R"), r, Some((m, "m, the columns of B")), Some((m, "m")))?;
        let nc = match &t.n {
            Some(v) => self.matrix(&format!("{at}.N"), v, Some((n, "n")), Some((m, "m")))?,
            None => DMatrix::zeros(n, m),
        };
        self.symmetric(&format!("{at}.Q"), &q)?;
        self.symmetric(&format!("{at}.R"), &r)?;
        if r.clone().cholesky().is_none() || Self::min_eigen(&r) <= 0.0 {
            return Err(self.bad(format!("{at}.R"), "is not positive definite"));
        }
        let cost = LqrCost { q, r, n: nc };
        let field = if t.n.is_some() { format!("{at}.N") } else { format!("{at}.Q") };
        self.psd(&field, &-cost.reward().m, " as the cost [[Q, N], [Nᵀ, R]]")?;
        Ok(cost)
    }

    fn lqr_task(&self, at: &str, name: String, t: &TaskFile, sys: &System) -> Result<Task, SpecError> {
        let cost = self.lqr_cost(at, t, sys.n(), sys.m())?;
        let sol = lqr(sys, &cost).map_err(|e| self.bad(at, e.to_string()))?;
        Ok(Task { name, w: cost.reward().to_w(), lqr: Some((cost, sol)) })
    }
}

impl Spec {
    /// Reads and validates a spec file.
    pub fn from_file(path: &Path) -> Result<Spec, SpecError> {
        let p = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| SpecError::Io { path: p.clone(), source })?;
        Self::parse(&text, &p)
    }

    /// Parses and validates spec text; `path` names it in messages.
    pub fn parse(text: &str, path: &str) -> Result<Spec, SpecError> {
        let f: SpecFile = toml::from_str(text).map_err(|e| SpecError::Parse {
            path: path.to_string(),
            message: e.to_string().trim().to_string(),
        })?;
        let c = Check { path };
        if !(f.gamma.is_finite() && f.gamma > 0.0 && f.gamma < 1.0) {
            return Err(c.bad("gamma", format!("{} is outside (0, 1)", f.gamma)));
        }
        let a = c.matrix("system.A", &f.system.a, None, None)?;
        let n = a.nrows();
        if a.ncols() != n {
            return Err(c.bad("system.A", format!("is {n} × {}; A must be square (n × n)", a.ncols())));
        }
        if n > MAX_DIM {
            return Err(c.bad("system.A", format!("n = {n} states; at most {MAX_DIM}")));
        }
        let b = c.matrix("system.B", &f.system.b, Some((n, "n, the rows of A")), None)?;
        let m = b.ncols();
        if m > MAX_DIM {
            return Err(c.bad("system.B", format!("m = {m} actions; at most {MAX_DIM}")));
        }
        let noise_cov = match &f.system.noise_cov {
            Some(v) => {
                let s = c.matrix("system.noise_cov", v, Some((n, "n")), Some((n, "n")))?;
                c.symmetric("system.noise_cov", &s)?;
                c.psd("system.noise_cov", &s, "")?;
                s
            }
            None => DMatrix::zeros(n, n),
        };
        let system = System { a, b, noise_cov, gamma: f.gamma };
        if f.rollouts < 2 {
            return Err(c.bad("rollouts", format!("{} is below 2 (an interval needs a spread)", f.rollouts)));
        }
        let horizon = f.horizon.unwrap_or_else(|| default_horizon(f.gamma));
        if horizon == 0 {
            return Err(c.bad("horizon", "must be at least 1"));
        }
        let mc = MonteCarlo { rollouts: f.rollouts, horizon, seed: f.seed };
        if f.source.is_empty() {
            return Err(c.bad("source", "no [[source]]; GPI needs at least one source policy"));
        }
        let mut sources = Vec::new();
        for (j, t) in f.source.iter().enumerate() {
            let at = format!("source[{j}]");
            let name = t.name.clone().unwrap_or_else(|| at.clone());
            if t.w.is_some() {
                return Err(c.bad(format!("{at}.w"), "a source is an LQR task (Q, R, N) or a gain K, not w"));
            }
            let source = match &t.k {
                Some(k) => {
                    if t.q.is_some() || t.r.is_some() || t.n.is_some() {
                        return Err(c.bad(at, "give either K or an LQR task (Q, R, N), not both"));
                    }
                    let k =
                        c.matrix(&format!("{at}.K"), k, Some((m, "m, the columns of B")), Some((n, "n")))?;
                    system.check_policy(&k).map_err(|e| c.bad(format!("{at}.K"), e.to_string()))?;
                    Source { name, k, task: None }
                }
                None => {
                    let task = c.lqr_task(&at, name.clone(), t, &system)?;
                    let k =
                        task.lqr.as_ref().map(|(_, s)| s.k.clone()).unwrap_or_else(|| DMatrix::zeros(m, n));
                    Source { name, k, task: Some(task) }
                }
            };
            sources.push(source);
        }
        if f.test.is_empty() {
            return Err(c.bad("test", "no [[test]]; GPI transfers to the test tasks, so give at least one"));
        }
        let d = feature_count(n + m);
        let mut tests = Vec::new();
        for (i, t) in f.test.iter().enumerate() {
            let at = format!("test[{i}]");
            let name = t.name.clone().unwrap_or_else(|| at.clone());
            if t.k.is_some() {
                return Err(c.bad(format!("{at}.K"), "a test task is a reward (w, or Q, R, N), not a policy"));
            }
            let task = match &t.w {
                Some(w) => {
                    if t.q.is_some() || t.r.is_some() || t.n.is_some() {
                        return Err(c.bad(at, "give either w or an LQR cost (Q, R, N), not both"));
                    }
                    let what = format!("d = 1 + p + p(p+1)/2 = {d} features for p = n + m = {}", n + m);
                    Task { name, w: c.vector(&format!("{at}.w"), w, d, &what)?, lqr: None }
                }
                None => c.lqr_task(&at, name, t, &system)?,
            };
            tests.push(task);
        }
        if f.query.is_empty() {
            return Err(c.bad("query", "no [[query]]; give at least one (s, a) point"));
        }
        let queries = f
            .query
            .iter()
            .enumerate()
            .map(|(i, q)| {
                Ok(Query {
                    s: c.vector(&format!("query[{i}].s"), &q.s, n, "n")?,
                    a: c.vector(&format!("query[{i}].a"), &q.a, m, "m")?,
                })
            })
            .collect::<Result<_, SpecError>>()?;
        Ok(Spec { system, mc, sources, tests, queries })
    }
}
