//! `sf-train reacher references` and `sf-train reacher report` as a user runs them: a tiny
//! references file, its refusals, and a report that refuses a table of other episodes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).output().expect("sf-train runs")
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sf-references-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_tiny_reference_run_writes_its_command_and_refuses_to_overwrite() {
    let dir = tmp("tiny");
    let out = dir.join("refs.json");
    let o = out.to_str().unwrap();
    let args = [
        "reacher",
        "references",
        "--seeds",
        "0",
        "--targets",
        "4",
        "--episodes",
        "1",
        "--horizon",
        "3",
        "--population",
        "4",
        "--iterations",
        "2",
        "--elites",
        "2",
        "--jobs",
        "1",
        "--out",
        o,
    ];
    let first = run(&args);
    assert!(first.status.success(), "{}", stderr(&first));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(doc["command"].as_str().unwrap().ends_with(&args.join(" ")), "{}", doc["command"]);
    let row = &doc["rows"][0];
    assert_eq!((row["seed"].as_u64(), row["target"].as_u64()), (Some(0), Some(4)));
    // 4 × 2 × 3 steps per decision, fewer in the last two steps of the episode.
    let spd = row["oracle_run"]["steps_per_decision"].as_f64().unwrap();
    assert!(spd <= 24.0 && spd > 23.0, "{spd}");
    assert_eq!(row["greedy_run"]["steps_per_decision"].as_f64(), Some(9.0));
    let again = run(&args);
    assert_eq!(again.status.code(), Some(1));
    assert!(stderr(&again).contains("exists; references are not overwritten"), "{}", stderr(&again));
    // A table of 30 episodes per entry is not normalized by references of 1.
    let table = concat!(env!("CARGO_MANIFEST_DIR"), "/../results/plain-5seeds/reacher-transfer.json");
    let rep = run(&[
        "reacher",
        "report",
        "--table",
        &format!("plain={table}"),
        "--references",
        o,
        "--out",
        dir.join("report").to_str().unwrap(),
    ]);
    assert_eq!(rep.status.code(), Some(1));
    assert!(
        stderr(&rep).contains("30 episodes per entry") && stderr(&rep).contains("the episodes differ"),
        "{}",
        stderr(&rep)
    );
    assert!(!dir.join("report").join("report.md").exists(), "nothing written on a refusal");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_settings_are_refused_naming_the_flag() {
    let dir = tmp("bad");
    let o = dir.join("r.json");
    let o = o.to_str().unwrap();
    for (extra, want) in [
        (vec!["--elites", "30"], "--elites 30: must be in 1..=24"),
        (vec!["--targets", "4,12"], "--targets 4,12: target 12"),
        (vec!["--seeds", "0,a"], "--seeds 0,a: \"a\" is not a number"),
        (vec!["--epsilon", "1.5"], "--epsilon"),
    ] {
        let mut args = vec!["reacher", "references", "--out", o];
        args.extend(extra);
        let r = run(&args);
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        assert!(stderr(&r).contains(want), "{args:?}: {}", stderr(&r));
    }
    let r = run(&["reacher", "report", "--table", "no-label.json", "--references", o, "--out", o]);
    assert!(stderr(&r).contains("--table no-label.json: give LABEL=PATH"), "{}", stderr(&r));
    assert!(!std::path::Path::new(o).exists());
    let _ = std::fs::remove_dir_all(&dir);
}
