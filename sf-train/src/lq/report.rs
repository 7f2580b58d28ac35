//! What `sf-train lq gpi` computes and checks: exact ψ of every source, the GPI action at the
//! query states (boxed and unboxed), Monte-Carlo values of GPI and of the sources, the exact
//! `Q*` of LQR test tasks, the GPI theorem, and the seed's transfer bound with ε = 0.

use nalgebra::DMatrix;
use serde::Serialize;

use super::greedy::{gpi_boxed, gpi_unboxed, GpiAction};
use super::psi::{Diverges, Psi};
use super::quad::{feature_names, ActionFamily, QuadForm};
use super::rollout::{measure, Estimate, Measured, MonteCarlo, Policy};
use super::spec::{Spec, Task};

/// What `phi_max` is, as written into the report.
pub const PHI_MAX_MEANING: &str = "measured: the largest ‖φ(s_t, a_t)‖₂ over every step t < H of every rollout \
from every query point (every source, every test task's optimal policy, both GPI policies); φ is unbounded on R^n, \
so this is the sup over the region the rollouts visit, not over R^(n+m)";

/// Slack for floating-point comparisons of exact values.
pub const TOL: f64 = 1e-9;

/// ψ of one source at one query point.
#[derive(Debug, Clone, Serialize)]
pub struct PsiAt {
    /// s.
    pub s: Vec<f64>,
    /// a.
    pub a: Vec<f64>,
    /// ψ(s, a), d values in φ's order.
    pub psi: Vec<f64>,
}

/// One source policy.
#[derive(Debug, Clone, Serialize)]
pub struct SourceReport {
    /// Its name.
    pub name: String,
    /// Its task's w (absent for a source given by K alone).
    pub w: Option<Vec<f64>>,
    /// K, rows of m × n (`a = −K s`).
    pub k: Vec<Vec<f64>>,
    /// ρ(A − BK).
    pub rho: f64,
    /// ψ at every query point.
    pub psi: Vec<PsiAt>,
}

/// One test task at one query point.
#[derive(Debug, Clone, Serialize)]
pub struct QueryReport {
    /// s0.
    pub s: Vec<f64>,
    /// a0.
    pub a: Vec<f64>,
    /// `argmax_{a ∈ [−1,1]²} max_j Q_j(s0, a)` (m = 2 only).
    pub gpi_action_boxed: Option<GpiAction>,
    /// `argmax_a max_j Q_j(s0, a)` without a box (absent when some Q_j is not strictly concave).
    pub gpi_action_unboxed: Option<GpiAction>,
    /// Exact `Q_i^{π_j}(s0, a0) = ψ_j(s0, a0)ᵀ w_i`, per source.
    pub q_sources: Vec<f64>,
    /// The same by rollouts, per source.
    pub q_sources_mc: Vec<Estimate>,
    /// Whether each exact value is inside its rollout interval (reported, not checked: a 95 %
    /// interval misses 1 time in 20).
    pub q_sources_in_interval: Vec<bool>,
    /// `max_j Q_i^{π_j}(s0, a0)`.
    pub q_best_source: f64,
    /// `Q_i^{GPI}(s0, a0)` on the box, by rollouts.
    pub q_gpi_boxed: Option<Estimate>,
    /// `Q_i^{GPI}(s0, a0)` without a box, by rollouts.
    pub q_gpi_unboxed: Option<Estimate>,
    /// Exact `Q*_i(s0, a0)` (LQR tasks).
    pub q_star: Option<f64>,
    /// The same by rollouts of `a = −K* s` (on the same noise as the GPI rollouts).
    pub q_star_mc: Option<Estimate>,
    /// `Q*_i − Q^{GPI}` (mean) on the box.
    pub gap_boxed: Option<f64>,
    /// `Q*_i − Q^{GPI}` (mean) without a box.
    pub gap_unboxed: Option<f64>,
    /// `Q^{GPI} + half_width ≥ max_j Q^{π_j}` on the box.
    pub gpi_theorem_boxed: Option<bool>,
    /// The same without a box.
    pub gpi_theorem_unboxed: Option<bool>,
    /// `Q*_i − (Q^{GPI} + half_width) ≤ bound` on the box.
    pub bound_holds_boxed: Option<bool>,
    /// The same without a box.
    pub bound_holds_unboxed: Option<bool>,
}

/// One test task.
#[derive(Debug, Clone, Serialize)]
pub struct TestReport {
    /// Its name.
    pub name: String,
    /// w.
    pub w: Vec<f64>,
    /// Whether it is an LQR cost (so `Q*` is exact and the bound is checked).
    pub lqr: bool,
    /// Its optimal gain K* (LQR tasks).
    pub k_star: Option<Vec<Vec<f64>>>,
    /// `min_j ‖w_i − w_j‖₂` over the sources with a task.
    pub min_distance: Option<f64>,
    /// The source attaining it.
    pub nearest_source: Option<usize>,
    /// `2/(1−γ)·(φ_max·min_j‖w_i − w_j‖ + ε)`, ε = 0 (exact SFs).
    pub bound: Option<f64>,
    /// Why GPI without a box is not defined, when it is not.
    pub unboxed_refused: Option<String>,
    /// Steps t ≥ 1 of the boxed GPI rollouts at which some source's `−K_j s_t` left the box.
    /// The GPI theorem on the box needs every `π_j(s')` inside it, so this must be 0.
    pub sources_outside_box: usize,
    /// Every check of this task passed.
    pub checks_pass: bool,
    /// One entry per query point.
    pub queries: Vec<QueryReport>,
}

/// The whole `lq gpi` report (`--json` prints it).
#[derive(Debug, Clone, Serialize)]
pub struct GpiReport {
    /// State dimension n.
    pub n: usize,
    /// Action dimension m.
    pub m: usize,
    /// The feature names, in φ's order.
    pub features: Vec<String>,
    /// γ.
    pub gamma: f64,
    /// Rollouts, horizon and seed.
    pub monte_carlo: MonteCarlo,
    /// γ^H, the weight of what the horizon leaves out.
    pub gamma_h: f64,
    /// φ_max used in the bound.
    pub phi_max: f64,
    /// What φ_max is.
    pub phi_max_meaning: &'static str,
    /// The sources.
    pub sources: Vec<SourceReport>,
    /// The test tasks.
    pub tests: Vec<TestReport>,
    /// Every check of every task passed.
    pub all_checks_pass: bool,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// The seed's bound `2/(1−γ)·(φ_max·dist + ε)`.
pub fn transfer_bound(gamma: f64, phi_max: f64, dist: f64, eps: f64) -> f64 {
    2.0 / (1.0 - gamma) * (phi_max * dist + eps)
}

/// The GPI theorem at one point: `Q^{GPI} ≥ max_j Q^{π_j}` up to the interval.
pub fn gpi_theorem_holds(q_gpi: &Estimate, q_best_source: f64) -> bool {
    q_gpi.mean + q_gpi.half_width >= q_best_source - TOL * (1.0 + q_best_source.abs())
}

/// The transfer bound at one point: `Q* − Q^{GPI} ≤ bound` up to the interval.
pub fn bound_holds(q_star: f64, q_gpi: &Estimate, bound: f64) -> bool {
    q_star - (q_gpi.mean + q_gpi.half_width) <= bound + TOL * (1.0 + q_star.abs())
}

/// The ψ of every source (exact, by Stein solves).
pub fn source_psi(spec: &Spec) -> Result<Vec<Psi>, Diverges> {
    spec.sources.iter().map(|s| spec.system.psi(&s.k)).collect()
}

/// Runs everything `lq gpi` reports. `progress(done, total)` is called after each task.
/// Fails only if a source's closed loop diverges, which [`Spec::parse`] already refuses.
pub fn gpi_report(spec: &Spec, mut progress: impl FnMut(usize, usize)) -> Result<GpiReport, Diverges> {
    let sys = &spec.system;
    let (n, m) = (sys.n(), sys.m());
    let p = n + m;
    let mc = spec.mc;
    let psis = source_psi(spec)?;
    let gains: Vec<DMatrix<f64>> = spec.sources.iter().map(|s| s.k.clone()).collect();
    let sources: Vec<SourceReport> = spec
        .sources
        .iter()
        .zip(&psis)
        .map(|(s, psi)| SourceReport {
            name: s.name.clone(),
            w: s.task.as_ref().map(|t| t.w.clone()),
            k: rows(&s.k),
            rho: sys.check_policy(&s.k).unwrap_or(f64::NAN),
            psi: spec
                .queries
                .iter()
                .map(|q| PsiAt {
                    s: q.s.clone(),
                    a: q.a.clone(),
                    psi: psi.at(&[q.s.clone(), q.a.clone()].concat()),
                })
                .collect(),
        })
        .collect();
    let mut phi_max = 0.0f64;
    let mut partial: Vec<TestReport> = Vec::new();
    for (ti, task) in spec.tests.iter().enumerate() {
        let reward = QuadForm::from_w(&task.w, p);
        let q_forms: Vec<QuadForm> = psis.iter().map(|psi| psi.q(&task.w)).collect();
        let families: Vec<ActionFamily> = q_forms.iter().map(|q| q.in_action(n)).collect();
        // The Hessian in a does not depend on s, so one state decides for all.
        let unboxed_refused = spec
            .queries
            .first()
            .and_then(|q| gpi_unboxed(&families, &q.s).err())
            .map(|(j, e)| format!("Q_{j} (source {:?}): {e}", spec.sources[j].name));
        let mut outside = 0;
        let mut queries = Vec::new();
        for q in &spec.queries {
            let x: Vec<f64> = [q.s.clone(), q.a.clone()].concat();
            let q_sources: Vec<f64> = q_forms.iter().map(|f| f.eval(&x)).collect();
            let run = |policy: Policy<'_>, watch: &[DMatrix<f64>]| {
                measure(sys, &reward, policy, &q.s, &q.a, &mc, watch).ok()
            };
            let measured: Vec<Measured> = gains.iter().filter_map(|k| run(Policy::Linear(k), &[])).collect();
            let q_gpi_boxed = if m == 2 { run(Policy::GpiBoxed(&families), &gains) } else { None };
            let q_gpi_unboxed =
                if unboxed_refused.is_none() { run(Policy::GpiUnboxed(&families), &[]) } else { None };
            let optimal = task.lqr.as_ref().and_then(|(_, sol)| run(Policy::Linear(&sol.k), &[]));
            for mm in measured.iter().chain(&q_gpi_boxed).chain(&q_gpi_unboxed).chain(&optimal) {
                phi_max = phi_max.max(mm.phi_max);
            }
            outside += q_gpi_boxed.as_ref().map_or(0, |mm| mm.watched_outside_box);
            queries.push(QueryReport {
                s: q.s.clone(),
                a: q.a.clone(),
                gpi_action_boxed: (m == 2).then(|| gpi_boxed(&families, &q.s)),
                gpi_action_unboxed: gpi_unboxed(&families, &q.s).ok(),
                q_best_source: q_sources.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                q_sources_mc: measured.iter().map(|mm| mm.value).collect(),
                q_sources_in_interval: measured
                    .iter()
                    .zip(&q_sources)
                    .map(|(mm, &v)| mm.value.contains(v))
                    .collect(),
                q_sources,
                q_gpi_boxed: q_gpi_boxed.as_ref().map(|mm| mm.value),
                q_gpi_unboxed: q_gpi_unboxed.as_ref().map(|mm| mm.value),
                q_star: task.lqr.as_ref().map(|(_, sol)| sol.q_star.eval(&x)),
                q_star_mc: optimal.as_ref().map(|mm| mm.value),
                gap_boxed: None,
                gap_unboxed: None,
                gpi_theorem_boxed: None,
                gpi_theorem_unboxed: None,
                bound_holds_boxed: None,
                bound_holds_unboxed: None,
            });
        }
        let nearest = spec
            .sources
            .iter()
            .enumerate()
            .filter_map(|(j, s)| s.task.as_ref().map(|t| (j, distance(&task.w, &t.w))))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        partial.push(TestReport {
            name: task.name.clone(),
            w: task.w.clone(),
            lqr: task.lqr.is_some(),
            k_star: task.lqr.as_ref().map(|(_, sol)| rows(&sol.k)),
            min_distance: nearest.map(|(_, d)| d),
            nearest_source: nearest.map(|(j, _)| j),
            bound: None,
            unboxed_refused,
            sources_outside_box: outside,
            checks_pass: false,
            queries,
        });
        progress(ti + 1, spec.tests.len());
    }
    let tests: Vec<TestReport> = partial
        .into_iter()
        .zip(spec.tests.iter())
        .map(|(t, task)| finish(t, task, sys.gamma, phi_max))
        .collect();
    let all_checks_pass = tests.iter().all(|t| t.checks_pass);
    Ok(GpiReport {
        n,
        m,
        features: feature_names(n, m),
        gamma: sys.gamma,
        monte_carlo: mc,
        gamma_h: sys.gamma.powi(mc.horizon.min(i32::MAX as usize) as i32),
        phi_max,
        phi_max_meaning: PHI_MAX_MEANING,
        sources,
        tests,
        all_checks_pass,
    })
}

/// Fills in a test report's bound and checks once φ_max is known.
fn finish(mut t: TestReport, task: &Task, gamma: f64, phi_max: f64) -> TestReport {
    t.bound = match (task.lqr.is_some(), t.min_distance) {
        (true, Some(d)) => Some(transfer_bound(gamma, phi_max, d, 0.0)),
        _ => None,
    };
    let mut ok = t.sources_outside_box == 0;
    for q in &mut t.queries {
        q.gpi_theorem_boxed = q.q_gpi_boxed.as_ref().map(|e| gpi_theorem_holds(e, q.q_best_source));
        q.gpi_theorem_unboxed = q.q_gpi_unboxed.as_ref().map(|e| gpi_theorem_holds(e, q.q_best_source));
        if let Some(star) = q.q_star {
            q.gap_boxed = q.q_gpi_boxed.map(|e| star - e.mean);
            q.gap_unboxed = q.q_gpi_unboxed.map(|e| star - e.mean);
            if let Some(b) = t.bound {
                q.bound_holds_boxed = q.q_gpi_boxed.as_ref().map(|e| bound_holds(star, e, b));
                q.bound_holds_unboxed = q.q_gpi_unboxed.as_ref().map(|e| bound_holds(star, e, b));
            }
        }
        ok &= [q.gpi_theorem_boxed, q.gpi_theorem_unboxed, q.bound_holds_boxed, q.bound_holds_unboxed]
            .iter()
            .all(|c| c.unwrap_or(true));
    }
    t.checks_pass = ok;
    t
}
