//! The inputs of `reacher report`: transfer tables named `LABEL=PATH`, read leniently (only
//! the columns the report uses), and their rows joined with the references file.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::baselines::references::{ReferenceRow, References};

/// One row of a `reacher-transfer.json`: the columns the report reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TableRow {
    /// Seed.
    pub seed: u64,
    /// Target index.
    pub target: usize,
    /// Zero-shot GPI return.
    pub gpi: f64,
    /// The per-task DQN's return.
    pub dqn: f64,
    /// The random policy's return.
    pub random: f64,
    /// `(gpi − random) / (dqn − random)`.
    pub normalized_gpi: f64,
    /// A universal network's own policy (z = w alone), normalized as GPI; absent for SF-DQN.
    #[serde(default)]
    pub normalized_own_z: Option<f64>,
}

/// A `reacher-transfer.json`, the columns the report reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TableFile {
    /// Evaluation episodes per entry.
    pub episodes: usize,
    /// `reacher results --epsilon`, when given; otherwise each run's `epsilon_test`.
    #[serde(default)]
    pub epsilon_override: Option<f64>,
    /// Every seed × target.
    pub rows: Vec<TableRow>,
}

/// A table with the label the user gave it.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The label (`LABEL=PATH`).
    pub label: String,
    /// The file.
    pub path: PathBuf,
    /// Its contents.
    pub file: TableFile,
}

/// Splits `LABEL=PATH` given as `flag`, naming the flag and value when either half is missing.
pub fn parse_labelled(flag: &str, text: &str) -> anyhow::Result<(String, PathBuf)> {
    match text.split_once('=') {
        Some((label, path)) if !label.trim().is_empty() && !path.is_empty() => {
            Ok((label.trim().to_string(), PathBuf::from(path)))
        }
        _ => anyhow::bail!(
            "{flag} {text}: give LABEL=PATH, e.g. {flag} SF-DQN=results/plain-5seeds/reacher-transfer.json"
        ),
    }
}

impl Table {
    /// Reads the table `LABEL=PATH` given as `flag`.
    pub fn read(flag: &str, text: &str) -> anyhow::Result<Table> {
        let (label, path) = parse_labelled(flag, text)?;
        let p = path.display();
        let body =
            std::fs::read_to_string(&path).map_err(|e| anyhow::anyhow!("{flag} {text}: reading {p}: {e}"))?;
        let file: TableFile = serde_json::from_str(&body)
            .map_err(|e| anyhow::anyhow!("{flag} {text}: {p} is not a reacher-transfer.json: {e}"))?;
        anyhow::ensure!(!file.rows.is_empty(), "{flag} {text}: {p} has no rows");
        Ok(Table { label, path, file })
    }

    /// `flag LABEL=PATH` for messages.
    pub fn named(&self, flag: &str) -> String {
        format!("{flag} {}={}", self.label, self.path.display())
    }
}

/// Whether `a` and `b` differ by more than 1e-9 relative.
fn differs(a: f64, b: f64) -> bool {
    (a - b).abs() > 1e-9 * a.abs().max(b.abs())
}

/// The references row for `row` of table `t` (given as `flag`). Refuses a (seed, target) the
/// references lack, a random return that differs from the references' by more than 1e-9
/// relative (the episodes differ, so the scales would not be comparable), and a table
/// evaluated with another episode count or ε.
pub fn reference_for<'r>(
    refs: &'r References,
    refs_path: &Path,
    t: &Table,
    flag: &str,
    row: &TableRow,
) -> anyhow::Result<&'r ReferenceRow> {
    let (seed, target) = (row.seed, row.target);
    let rp = refs_path.display();
    anyhow::ensure!(
        t.file.episodes == refs.episodes,
        "{}: {} episodes per entry, --references {rp} {}: the episodes differ",
        t.named(flag),
        t.file.episodes,
        refs.episodes
    );
    if let Some(e) = t.file.epsilon_override {
        anyhow::ensure!(
            e == refs.epsilon,
            "{}: evaluated at ε = {e}, --references {rp} at ε = {}",
            t.named(flag),
            refs.epsilon
        );
    }
    let r = refs.row(seed, target).ok_or_else(|| {
        anyhow::anyhow!(
            "--references {rp} has no entry for seed {seed}, target {target} (needed by {})",
            t.named(flag)
        )
    })?;
    anyhow::ensure!(
        !differs(row.random, r.random),
        "{}: seed {seed}, target {target} has random return {}, --references {rp} {}: the episodes differ, \
         so the oracle's scale does not apply",
        t.named(flag),
        row.random,
        r.random
    );
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labelled_paths_need_both_halves() {
        assert_eq!(
            parse_labelled("--table", "USFA=tables/usfa.json").unwrap_or_default(),
            ("USFA".to_string(), PathBuf::from("tables/usfa.json"))
        );
        // A path may hold '=' itself; only the first one splits.
        assert_eq!(parse_labelled("--table", "a=b=c").map(|p| p.1).unwrap_or_default(), PathBuf::from("b=c"));
        for bad in ["tables/usfa.json", "=x.json", "USFA=", " =x"] {
            let e = parse_labelled("--table", bad).unwrap_err().to_string();
            assert!(e.contains(&format!("--table {bad}: give LABEL=PATH")), "{e}");
        }
    }

    #[test]
    fn a_missing_file_or_a_non_table_is_named() {
        let e = Table::read("--table", "X=/no/such/table.json").unwrap_err().to_string();
        assert!(e.contains("--table X=/no/such/table.json") && e.contains("reading"), "{e}");
        let readme = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
        let e = Table::read("--dqn-table", &format!("Y={readme}")).unwrap_err().to_string();
        assert!(e.contains("--dqn-table Y=") && e.contains("not a reacher-transfer.json"), "{e}");
    }

    #[test]
    fn relative_differences_are_judged_at_1e9() {
        assert!(!differs(78.0, 78.0 * (1.0 + 5e-10)));
        assert!(differs(78.0, 78.0 * (1.0 + 2e-9)));
    }
}
