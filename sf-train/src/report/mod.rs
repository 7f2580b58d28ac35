//! `sf-train reacher report`: the transfer tables on two scales, with the aggregates of
//! Agarwal et al. 2021 ("Deep RL at the edge of the statistical precipice").
//!
//! Each table's score per seed s and test target k is normalized twice: by its per-task DQN,
//! `(x − random)/(DQN − random)` as the tables already are, and by the discrete MPC oracle of
//! `reacher references`, `(x − random)/(oracle − random)`, the oracle run on the very episodes
//! and ε stream of the table. The DQN scale has no honest top (one-step greedy on the true
//! model beats it); the oracle's does.
//!
//! - [`iqm`]: the interquartile mean, as rliable (SciPy's `trim_mean(·, 0.25)`).
//! - [`bootstrap`]: rliable's stratified bootstrap percentile interval.
//! - [`summary`]: a method's aggregates on one scale.
//! - [`tables`]: the inputs and their join with the references, with every refusal.
//! - [`plot`]: draws `report.png`.

pub mod bootstrap;
pub mod iqm;
pub mod plot;
pub mod summary;
pub mod tables;

use std::path::PathBuf;

use serde::Serialize;

use crate::baselines::references::References;
use summary::{aggregate, Aggregate, Score};
use tables::{reference_for, Table};

/// One seed × target of a method on both scales.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Entry {
    /// Seed.
    pub seed: u64,
    /// Target index.
    pub target: usize,
    /// The raw return.
    pub raw: f64,
    /// `(raw − random)/(DQN − random)`.
    pub by_dqn: f64,
    /// `(raw − random)/(oracle − random)`.
    pub by_oracle: f64,
}

/// One row of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Method {
    /// Its name in the report.
    pub name: String,
    /// Where its returns and its DQN come from.
    pub source: String,
    /// Every seed × target.
    pub entries: Vec<Entry>,
    /// Aggregates by the DQN.
    pub by_dqn: Aggregate,
    /// Aggregates by the oracle.
    pub by_oracle: Aggregate,
}

/// How the first table's mean moves when its GPI scores are normalized by `--dqn-table`'s DQN.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DqnSwap {
    /// The first table's label.
    pub table: String,
    /// The `--dqn-table` label.
    pub dqn_table: String,
    /// By the first table's own DQN.
    pub before: Aggregate,
    /// By the `--dqn-table` DQN.
    pub after: Aggregate,
}

/// The whole report (`report.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The command that wrote it.
    pub command: String,
    /// The references file, and the command that made it.
    pub references: String,
    /// The references' command.
    pub references_command: String,
    /// Bootstrap replicates per interval.
    pub bootstrap: usize,
    /// Seed of every interval's stream (the same for each method and scale: common random
    /// numbers, so two intervals differ by their scores, not by their draws).
    pub seed: u64,
    /// The tables, the references and the retrained DQN, in that order.
    pub methods: Vec<Method>,
    /// Present with `--dqn-table`.
    pub dqn_swap: Option<DqnSwap>,
}

/// What `reacher report` reads.
pub struct Inputs {
    /// The `--table`s, the first defining the DQN scale of the reference rows.
    pub tables: Vec<Table>,
    /// `--references`.
    pub references: References,
    /// Its path.
    pub references_path: PathBuf,
    /// `--dqn-table`.
    pub dqn_table: Option<Table>,
    /// `--bootstrap`.
    pub bootstrap: usize,
    /// `--seed`.
    pub seed: u64,
}

/// One raw return with the references it is normalized by.
struct Raw {
    seed: u64,
    target: usize,
    raw: f64,
    random: f64,
    dqn: f64,
    oracle: f64,
}

impl Raw {
    /// `x` on the row's seed and target, with the row's random and DQN returns and `oracle`.
    fn of(row: &tables::TableRow, oracle: f64, x: f64) -> Raw {
        Raw { seed: row.seed, target: row.target, raw: x, random: row.random, dqn: row.dqn, oracle }
    }
}

fn method(name: String, source: String, raws: &[Raw], reps: usize, seed: u64) -> Method {
    let entries: Vec<Entry> = raws
        .iter()
        .map(|r| Entry {
            seed: r.seed,
            target: r.target,
            raw: r.raw,
            by_dqn: (r.raw - r.random) / (r.dqn - r.random),
            by_oracle: (r.raw - r.random) / (r.oracle - r.random),
        })
        .collect();
    let scale = |f: fn(&Entry) -> f64| -> Vec<Score> {
        entries.iter().map(|e| Score { seed: e.seed, target: e.target, value: f(e) }).collect()
    };
    Method {
        by_dqn: aggregate(&scale(|e| e.by_dqn), reps, seed),
        by_oracle: aggregate(&scale(|e| e.by_oracle), reps, seed),
        name,
        source,
        entries,
    }
}

/// Builds the report, refusing any row whose references are missing or from other episodes.
pub fn build(inputs: &Inputs, command: &str) -> anyhow::Result<Report> {
    let (refs, rp) = (&inputs.references, &inputs.references_path);
    let (reps, seed) = (inputs.bootstrap, inputs.seed);
    let first = inputs.tables.first().ok_or_else(|| anyhow::anyhow!("--table: give at least one table"))?;
    let mut methods = Vec::new();
    for t in &inputs.tables {
        let mut gpi = Vec::new();
        let mut own = Vec::new();
        for row in &t.file.rows {
            let r = reference_for(refs, rp, t, "--table", row)?;
            let raw = |x| Raw::of(row, r.oracle, x);
            gpi.push(raw(row.gpi));
            // The table keeps the own-z return normalized only; its raw return is recovered.
            if let Some(z) = row.normalized_own_z {
                own.push(raw(row.random + z * (row.dqn - row.random)));
            }
        }
        let source = t.path.display().to_string();
        methods.push(method(t.label.clone(), source.clone(), &gpi, reps, seed));
        if own.len() == t.file.rows.len() {
            methods.push(method(format!("{}, π_w alone", t.label), source.clone(), &own, reps, seed));
        }
    }
    // The reference rows, on the first table's DQN scale.
    let mut dqn = Vec::new();
    let mut greedy = Vec::new();
    let mut oracle = Vec::new();
    for row in &first.file.rows {
        let r = reference_for(refs, rp, first, "--table", row)?;
        let raw = |x| Raw::of(row, r.oracle, x);
        dqn.push(raw(row.dqn));
        greedy.push(raw(r.greedy));
        oracle.push(raw(r.oracle));
    }
    let fp = first.path.display();
    methods.push(method(format!("DQN per task ({})", first.label), fp.to_string(), &dqn, reps, seed));
    let rs = rp.display();
    methods.push(method("one-step greedy (true model)".into(), rs.to_string(), &greedy, reps, seed));
    methods.push(method("MPC oracle (true model)".into(), rs.to_string(), &oracle, reps, seed));
    let mut dqn_swap = None;
    if let Some(d) = &inputs.dqn_table {
        let mut retrained = Vec::new();
        let mut swapped = Vec::new();
        for row in &first.file.rows {
            let other =
                d.file.rows.iter().find(|x| x.seed == row.seed && x.target == row.target).ok_or_else(
                    || {
                        anyhow::anyhow!(
                            "{} has no entry for seed {}, target {} (in {})",
                            d.named("--dqn-table"),
                            row.seed,
                            row.target,
                            first.named("--table")
                        )
                    },
                )?;
            let r = reference_for(refs, rp, d, "--dqn-table", other)?;
            retrained.push(Raw {
                seed: row.seed,
                target: row.target,
                raw: other.dqn,
                random: row.random,
                dqn: row.dqn,
                oracle: r.oracle,
            });
            swapped.push(Raw {
                seed: row.seed,
                target: row.target,
                raw: row.gpi,
                random: row.random,
                dqn: other.dqn,
                oracle: r.oracle,
            });
        }
        methods.push(method(
            format!("DQN per task ({})", d.label),
            d.path.display().to_string(),
            &retrained,
            reps,
            seed,
        ));
        let before = methods[0].by_dqn.clone();
        let after = method(String::new(), String::new(), &swapped, reps, seed).by_dqn;
        dqn_swap = Some(DqnSwap { table: first.label.clone(), dqn_table: d.label.clone(), before, after });
    }
    Ok(Report {
        command: command.to_string(),
        references: rs.to_string(),
        references_command: refs.command.clone(),
        bootstrap: reps,
        seed,
        methods,
        dqn_swap,
    })
}

/// `mean ± sd` to 3 decimals.
fn mean_sd(a: &Aggregate) -> String {
    format!("{:.3} ± {:.3}", a.mean, a.sd)
}

/// `IQM [lo, hi]` to 3 decimals.
fn iqm_ci(a: &Aggregate) -> String {
    format!("{:.3} [{:.3}, {:.3}]", a.iqm.point, a.iqm.lo, a.iqm.hi)
}

/// `report.md`.
pub fn markdown(r: &Report) -> String {
    let mut s = String::from("# Reacher transfer: normalized by DQN and by the MPC oracle\n\n");
    s += &format!(
        "Made by `{}`; references `{}` (made by `{}`).\n\n",
        r.command, r.references, r.references_command
    );
    s += "Per seed s and test target k: by DQN (x − random)/(DQN − random), by oracle (x − random)/(oracle − random). \
          mean ± sd: over seeds of the per-seed mean over targets (sample sd). IQM: the mean of the middle 50 % of \
          the pooled seed × target scores (SciPy's `trim_mean(·, 0.25)`, as rliable), ";
    s += &format!(
        "with a 95 % stratified-bootstrap percentile interval ({} replicates, seeds resampled within each target, seed {}).\n\n",
        r.bootstrap, r.seed
    );
    s += "| method | mean ± sd (DQN = 1) | IQM [95 % CI] (DQN = 1) | mean ± sd (oracle = 1) | IQM [95 % CI] (oracle = 1) |\n";
    s += "|---|---|---|---|---|\n";
    for m in &r.methods {
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            m.name,
            mean_sd(&m.by_dqn),
            iqm_ci(&m.by_dqn),
            mean_sd(&m.by_oracle),
            iqm_ci(&m.by_oracle)
        );
    }
    if let Some(d) = &r.dqn_swap {
        s += &format!(
            "\n{} normalized by the DQN of {} instead of its own: mean {} → {}, IQM {} → {}.\n",
            d.table,
            d.dqn_table,
            mean_sd(&d.before),
            mean_sd(&d.after),
            iqm_ci(&d.before),
            iqm_ci(&d.after)
        );
    }
    for (scale, pick) in
        [("DQN = 1", (|m: &Method| &m.by_dqn) as fn(&Method) -> &Aggregate), ("oracle = 1", |m| &m.by_oracle)]
    {
        let targets: Vec<usize> =
            r.methods.first().map(|m| pick(m).per_target.iter().map(|t| t.0).collect()).unwrap_or_default();
        s += &format!("\nPer-target means over seeds ({scale}):\n\n| method |");
        for t in &targets {
            s += &format!(" {t} |");
        }
        s += "\n|---|";
        s += &"---|".repeat(targets.len());
        s += "\n";
        for m in &r.methods {
            s += &format!("| {} |", m.name);
            for &(_, v) in &pick(m).per_target {
                s += &format!(" {v:.3} |");
            }
            s += "\n";
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::discrete_mpc::DiscreteCemSettings;
    use crate::baselines::protocol::Scored;
    use crate::baselines::references::ReferenceRow;

    fn table(label: &str, folder: &str) -> Table {
        let path = format!("{}/../results/{folder}/reacher-transfer.json", env!("CARGO_MANIFEST_DIR"));
        Table::read("--table", &format!("{label}={path}")).unwrap_or_else(|e| panic!("{e}"))
    }

    /// References for every row of `t`: its random, an oracle 1.5 DQN-gaps above random and a
    /// greedy 1.2 above (made up, so the two scales relate by hand).
    fn references_for(t: &Table) -> References {
        let run = Scored { mean_return: 0.0, decisions: 0, steps_per_decision: 0.0, seconds: 0.0 };
        References {
            command: "fixture".into(),
            settings: DiscreteCemSettings::default(),
            planner_seed: 0,
            episodes: 30,
            epsilon: 0.03,
            rows: t
                .file
                .rows
                .iter()
                .map(|r| ReferenceRow {
                    seed: r.seed,
                    target: r.target,
                    oracle: r.random + 1.5 * (r.dqn - r.random),
                    greedy: r.random + 1.2 * (r.dqn - r.random),
                    random: r.random,
                    oracle_run: run,
                    greedy_run: run,
                })
                .collect(),
            wall_seconds: 0.0,
        }
    }

    fn inputs(tables: Vec<Table>, references: References, dqn_table: Option<Table>) -> Inputs {
        Inputs { tables, references, references_path: "refs.json".into(), dqn_table, bootstrap: 300, seed: 0 }
    }

    #[test]
    fn both_scales_follow_by_hand() {
        let plain = table("plain", "plain-5seeds");
        let refs = references_for(&plain);
        let r = build(&inputs(vec![plain.clone()], refs, None), "test").unwrap_or_else(|e| panic!("{e}"));
        let names: Vec<&str> = r.methods.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            ["plain", "DQN per task (plain)", "one-step greedy (true model)", "MPC oracle (true model)"]
        );
        let gpi = &r.methods[0];
        // By DQN: the table's own normalization and summary.
        assert!((gpi.by_dqn.mean - 0.8486147879057991).abs() < 1e-12, "{}", gpi.by_dqn.mean);
        for (e, row) in gpi.entries.iter().zip(&plain.file.rows) {
            assert!((e.by_dqn - row.normalized_gpi).abs() < 1e-12);
            // The oracle sits 1.5 DQN gaps above random, so its scale is the DQN's over 1.5.
            assert!((e.by_oracle - row.normalized_gpi / 1.5).abs() < 1e-12);
        }
        assert!((gpi.by_oracle.mean - gpi.by_dqn.mean / 1.5).abs() < 1e-12);
        let by = |name: &str| r.methods.iter().find(|m| m.name == name).unwrap_or_else(|| panic!("{name}"));
        let oracle = by("MPC oracle (true model)");
        assert!(oracle.entries.iter().all(|e| e.by_oracle == 1.0), "1 by definition");
        assert_eq!(
            (oracle.by_oracle.iqm.lo, oracle.by_oracle.iqm.point, oracle.by_oracle.iqm.hi),
            (1.0, 1.0, 1.0)
        );
        assert!((oracle.by_dqn.mean - 1.5).abs() < 1e-12);
        let dqn = by("DQN per task (plain)");
        assert!(dqn.entries.iter().all(|e| e.by_dqn == 1.0));
        assert!((dqn.by_oracle.mean - 1.0 / 1.5).abs() < 1e-12);
        let greedy = by("one-step greedy (true model)");
        assert!((greedy.by_dqn.iqm.point - 1.2).abs() < 1e-12 && (greedy.by_oracle.mean - 0.8).abs() < 1e-12);
        let md = markdown(&r);
        assert!(md.contains("| plain | 0.849 ± 0.023 |"), "{md}");
    }

    #[test]
    fn a_universal_tables_own_z_is_a_row_of_its_own() {
        let usfa = table("usfa", "usfa");
        let refs = references_for(&usfa);
        let r = build(&inputs(vec![usfa.clone()], refs, None), "test").unwrap_or_else(|e| panic!("{e}"));
        let own =
            r.methods.iter().find(|m| m.name == "usfa, π_w alone").unwrap_or_else(|| panic!("no π_w row"));
        for (e, row) in own.entries.iter().zip(&usfa.file.rows) {
            let want = row.normalized_own_z.unwrap_or(f64::NAN);
            assert!((e.by_dqn - want).abs() < 1e-12, "{} vs {want}", e.by_dqn);
        }
    }

    #[test]
    fn a_retrained_dqn_moves_the_mean_as_computed() {
        let plain = table("plain", "plain-5seeds");
        let refs = references_for(&plain);
        // The same table as its own retrained DQN: nothing moves, and that DQN scores 1.
        let r = build(&inputs(vec![plain.clone()], refs.clone(), Some(plain.clone())), "t")
            .unwrap_or_else(|e| panic!("{e}"));
        let swap = r.dqn_swap.as_ref().unwrap_or_else(|| panic!("no swap"));
        assert_eq!(swap.before, swap.after);
        assert!(r.methods.last().is_some_and(|m| m.entries.iter().all(|e| e.by_dqn == 1.0)));
        // A DQN whose gap to random is twice as large halves every score.
        let mut doubled = plain.clone();
        for row in &mut doubled.file.rows {
            row.dqn = row.random + 2.0 * (row.dqn - row.random);
        }
        let r =
            build(&inputs(vec![plain.clone()], refs, Some(doubled)), "t").unwrap_or_else(|e| panic!("{e}"));
        let swap = r.dqn_swap.as_ref().unwrap_or_else(|| panic!("no swap"));
        assert!((swap.after.mean - swap.before.mean / 2.0).abs() < 1e-12);
        assert!(r.methods.last().is_some_and(|m| (m.by_dqn.mean - 2.0).abs() < 1e-12));
    }

    #[test]
    fn missing_or_mismatched_references_are_refused() {
        let plain = table("plain", "plain-5seeds");
        let mut refs = references_for(&plain);
        refs.rows.retain(|r| !(r.seed == 3 && r.target == 7));
        let e = build(&inputs(vec![plain.clone()], refs, None), "t").unwrap_err().to_string();
        assert!(e.contains("refs.json has no entry for seed 3, target 7"), "{e}");
        let mut refs = references_for(&plain);
        let row =
            refs.rows.iter_mut().find(|r| r.seed == 1 && r.target == 9).unwrap_or_else(|| panic!("row"));
        let table_random = row.random;
        row.random *= 1.0 + 1e-7;
        let e = build(&inputs(vec![plain.clone()], refs, None), "t").unwrap_err().to_string();
        assert!(
            e.contains("seed 1, target 9 has random return")
                && e.contains(&format!("{table_random}"))
                && e.contains("the episodes differ"),
            "{e}"
        );
        let mut refs = references_for(&plain);
        refs.episodes = 5;
        let e = build(&inputs(vec![plain.clone()], refs, None), "t").unwrap_err().to_string();
        assert!(e.contains("30 episodes per entry") && e.contains("refs.json 5"), "{e}");
        // A --dqn-table that lacks a row of the first table.
        let mut short = plain.clone();
        short.label = "dqn4x".into();
        short.file.rows.retain(|r| r.seed != 4);
        let e = build(&inputs(vec![plain.clone()], references_for(&plain), Some(short)), "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("--dqn-table dqn4x=") && e.contains("no entry for seed 4"), "{e}");
    }

    #[test]
    fn the_png_is_drawn() {
        let plain = table("plain", "plain-5seeds");
        let refs = references_for(&plain);
        let r = build(&inputs(vec![plain], refs, None), "test").unwrap_or_else(|e| panic!("{e}"));
        let png = std::env::temp_dir().join(format!("sf-report-{}.png", std::process::id()));
        plot::draw(&png, &r).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(std::fs::read(&png).map(|b| b[..4].to_vec()).unwrap_or_default(), b"\x89PNG");
        let _ = std::fs::remove_file(&png);
    }
}
