//! `sf-train lq …`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;
use sf_train::lq::report::{gpi_report, GpiReport};
use sf_train::lq::rollout::Estimate;
use sf_train::lq::spec::Spec;

use super::exit_for;

#[derive(Subcommand)]
pub enum Lq {
    /// GPI with exact SFs on a linear–quadratic system: ψ, the GPI action (boxed and unboxed),
    /// rollout values, Q*, the GPI theorem and the transfer bound.
    Gpi {
        /// The spec, TOML (configs/lq-example.toml; the format is in docs/LQ.md).
        #[arg(long)]
        spec: PathBuf,
        /// Rollouts per estimate instead of the spec's `rollouts` (at least 2).
        #[arg(long, value_parser = at_least_two)]
        rollouts: Option<usize>,
        /// Print one JSON object and nothing else on stdout.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: Lq) -> anyhow::Result<ExitCode> {
    match cmd {
        Lq::Gpi { spec, rollouts, json } => {
            let mut spec = Spec::from_file(&super::resolve_input(&spec, "--spec")?)?;
            if let Some(r) = rollouts {
                spec.mc.rollouts = r;
            }
            let start = Instant::now();
            let report = gpi_report(&spec, |done, total| {
                eprintln!("lq gpi: test task {done}/{total} done ({:.1} s)", start.elapsed().as_secs_f64());
            })?;
            eprintln!(
                "lq gpi: {} rollouts × {} steps per estimate, {:.1} s",
                spec.mc.rollouts,
                spec.mc.horizon,
                start.elapsed().as_secs_f64()
            );
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print_report(&report);
            }
            Ok(exit_for(report.all_checks_pass))
        }
    }
}

/// A clap value parser for a rollout count: an interval needs at least 2.
fn at_least_two(s: &str) -> Result<usize, String> {
    match super::positive(s)? {
        1 => Err("must be at least 2 (an interval needs a spread)".into()),
        n => Ok(n),
    }
}

fn vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", parts.join(", "))
}

fn est(e: &Option<Estimate>) -> String {
    match e {
        Some(e) => format!("{:.4} ± {:.4}", e.mean, e.half_width),
        None => "—".into(),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("—".into(), |x| format!("{x:.4}"))
}

fn check(c: Option<bool>) -> &'static str {
    match c {
        Some(true) => "yes",
        Some(false) => "NO",
        None => "—",
    }
}

fn print_report(r: &GpiReport) {
    println!(
        "LQ system: n = {}, m = {}, d = {} features, γ = {}; {} rollouts × {} steps per estimate (γ^H = {:.1e}), seed {}",
        r.n,
        r.m,
        r.features.len(),
        r.gamma,
        r.monte_carlo.rollouts,
        r.monte_carlo.horizon,
        r.gamma_h,
        r.monte_carlo.seed
    );
    println!("features: {}", r.features.join(" "));
    for (j, s) in r.sources.iter().enumerate() {
        let k: Vec<String> = s.k.iter().map(|row| vec(row)).collect();
        println!("source {j} {:?}: K = [{}], ρ(A − BK) = {:.4}", s.name, k.join(", "), s.rho);
        for p in &s.psi {
            println!("  ψ({}, {}) = {}", vec(&p.s), vec(&p.a), vec(&p.psi));
        }
    }
    println!("φ_max = {:.4} ({})", r.phi_max, r.phi_max_meaning);
    for t in &r.tests {
        let kind = match (&t.k_star, t.min_distance, t.bound) {
            (Some(k), Some(d), Some(b)) => {
                let k: Vec<String> = k.iter().map(|row| vec(row)).collect();
                format!(
                    "LQR, K* = [{}]; min_j ‖w_i − w_j‖ = {d:.4} (source {}); bound 2/(1−γ)·φ_max·dist = {b:.4}",
                    k.join(", "),
                    t.nearest_source.unwrap_or(0)
                )
            }
            _ => "not an LQR cost: Q* not defined, the GPI theorem only".into(),
        };
        println!("test task {:?}: {kind}", t.name);
        if let Some(why) = &t.unboxed_refused {
            println!("  GPI without a box refused: {why}");
        }
        for q in &t.queries {
            println!("  at s = {}, a = {}:", vec(&q.s), vec(&q.a));
            if let Some(g) = &q.gpi_action_boxed {
                println!(
                    "    GPI action on [−1,1]²: {} (source {}, max_j Q_j = {:.4})",
                    vec(&g.a),
                    g.source,
                    g.value
                );
            }
            if let Some(g) = &q.gpi_action_unboxed {
                println!(
                    "    GPI action unboxed:    {} (source {}, max_j Q_j = {:.4})",
                    vec(&g.a),
                    g.source,
                    g.value
                );
            }
            for (j, (exact, mc)) in q.q_sources.iter().zip(&q.q_sources_mc).enumerate() {
                println!("    Q^π{j} = {exact:.4} exact, {} by rollouts", est(&Some(*mc)));
            }
            let star = match q.q_star {
                Some(v) => format!("{v:.4} exact, {} by rollouts", est(&q.q_star_mc)),
                None => "—".into(),
            };
            println!(
                "    Q^GPI box {} | unboxed {} | max_j Q^πj {:.4} | Q* {star}",
                est(&q.q_gpi_boxed),
                est(&q.q_gpi_unboxed),
                q.q_best_source,
            );
            let mut line = format!(
                "    GPI ≥ max_j Q^πj: box {}, unboxed {}",
                check(q.gpi_theorem_boxed),
                check(q.gpi_theorem_unboxed)
            );
            if q.q_star.is_some() {
                line += &format!(
                    " | Q* − Q^GPI: box {} (bound holds {}), unboxed {} (bound holds {})",
                    opt(q.gap_boxed),
                    check(q.bound_holds_boxed),
                    opt(q.gap_unboxed),
                    check(q.bound_holds_unboxed)
                );
            }
            println!("{line}");
        }
        if r.m == 2 {
            println!(
                "  source actions outside the box along the boxed GPI rollouts: {} steps{}",
                t.sources_outside_box,
                if t.sources_outside_box == 0 { "" } else { " (the box GPI theorem needs 0: NOT MET)" }
            );
        }
        println!("  checks: {}", if t.checks_pass { "all pass" } else { "FAILED" });
    }
    println!("all checks pass: {}", r.all_checks_pass);
}
