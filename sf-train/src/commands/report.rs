//! `sf-train reacher report`: transfer tables normalized by DQN and by the MPC oracle, with
//! IQM and stratified-bootstrap intervals (`report.md`, `report.json`, `report.png`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use sf_train::baselines::references::References;
use sf_train::report::tables::Table;
use sf_train::report::{build, markdown, Inputs};

#[derive(clap::Args, Debug)]
pub struct ReportCli {
    /// A table, `LABEL=PATH` to a reacher-transfer.json; repeat for several. The first one's
    /// DQN is the DQN scale of the reference rows.
    #[arg(long = "table", value_name = "LABEL=PATH", required = true)]
    tables: Vec<String>,
    /// The file of `sf-train reacher references` covering every table's seeds and targets.
    #[arg(long, value_name = "FILE.json")]
    references: PathBuf,
    /// A table whose `dqn` column is a retrained DQN: reported on the first table's DQN scale,
    /// and the first table's mean renormalized by it.
    #[arg(long, value_name = "LABEL=PATH")]
    dqn_table: Option<String>,
    /// A new or empty directory for report.md, report.json and report.png.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Bootstrap replicates per interval.
    #[arg(long, default_value_t = 2000, value_parser = super::positive)]
    bootstrap: usize,
    /// Seed of the bootstrap's stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Refuses an `--out` that holds anything: the report writes three files the user did not
/// name one by one, so it never writes over what is already there.
fn check_out(dir: &Path) -> anyhow::Result<()> {
    let d = dir.display();
    if dir.exists() {
        anyhow::ensure!(dir.is_dir(), "--out {d}: is a file; give a new or empty directory");
        let mut entries = std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("--out {d}: {e}"))?;
        anyhow::ensure!(entries.next().is_none(), "--out {d}: is not empty; give a new or empty directory");
    }
    sf_train::outfile::check_dir(dir, "--out")
}

/// `reacher report`.
pub fn report(a: &ReportCli) -> anyhow::Result<ExitCode> {
    check_out(&a.out)?;
    let tables: Vec<Table> =
        a.tables.iter().map(|t| Table::read("--table", t)).collect::<anyhow::Result<_>>()?;
    for (i, t) in tables.iter().enumerate() {
        if tables[..i].iter().any(|u| u.label == t.label) {
            anyhow::bail!(
                "--table {}: the label {:?} is given twice; give each table its own",
                a.tables[i],
                t.label
            );
        }
    }
    let references = References::read(&a.references, "--references")?;
    let dqn_table = a.dqn_table.as_deref().map(|t| Table::read("--dqn-table", t)).transpose()?;
    let inputs = Inputs {
        tables,
        references,
        references_path: a.references.clone(),
        dqn_table,
        bootstrap: a.bootstrap,
        seed: a.seed,
    };
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let r = build(&inputs, &command)?;
    let md = markdown(&r);
    sf_train::outfile::write(&a.out.join("report.md"), "--out", md.as_bytes())?;
    sf_train::outfile::write(
        &a.out.join("report.json"),
        "--out",
        serde_json::to_string_pretty(&r)?.as_bytes(),
    )?;
    sf_train::report::plot::draw(&a.out.join("report.png"), &r)?;
    print!("{md}");
    println!("\nwrote {}/report.md, report.json, report.png", a.out.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_must_be_new_or_empty() {
        let base = std::env::temp_dir().join(format!("sf-report-out-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        assert!(check_out(&base.join("new")).is_ok(), "a new directory");
        std::fs::create_dir_all(&base).unwrap_or_else(|e| panic!("{e}"));
        assert!(check_out(&base).is_ok(), "an empty one");
        std::fs::write(base.join("report.md"), "kept").unwrap_or_else(|e| panic!("{e}"));
        let e = check_out(&base).unwrap_err().to_string();
        assert!(e.contains("is not empty"), "{e}");
        let e = check_out(&base.join("report.md")).unwrap_err().to_string();
        assert!(e.contains("is a file"), "{e}");
        let _ = std::fs::remove_dir_all(&base);
    }
}
