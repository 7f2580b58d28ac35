//! `sf-train reacher baseline` as a user runs it.

use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).output().expect("sf-train runs")
}

#[test]
fn a_bad_method_or_target_is_refused_naming_the_flag() {
    let bad = run(&["reacher", "baseline", "--method", "sac", "--target", "4"]);
    assert_eq!(bad.status.code(), Some(2), "a usage error");
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("'sac'") && err.contains("--method") && err.contains("greedy1, mpc, td3"), "{err}");
    let bad = run(&["reacher", "baseline", "--method", "greedy1", "--target", "12"]);
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.trim(), "error: --target 12: there are 12 targets, 0..=11");
    let bad = run(&["reacher", "baseline", "--method", "td3", "--target", "4"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--method td3 needs --out DIR"));
}

#[test]
fn greedy_json_parses_and_matches_its_own_numbers() {
    let dir = std::env::temp_dir().join(format!("sf-baseline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = run(&[
        "reacher",
        "baseline",
        "--method",
        "greedy1",
        "--target",
        "8",
        "--target",
        "5",
        "--episodes",
        "2",
        "--grid",
        "5",
        "--refine",
        "1",
        "--json",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stderr.is_empty(), "--quiet: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    assert_eq!(v["method"], "greedy1");
    assert_eq!(v["episodes"], 2);
    assert_eq!(v["eval_seed"], 1000);
    let tasks = v["tasks"].as_array().unwrap();
    assert_eq!(tasks.iter().map(|t| t["target"].as_u64().unwrap()).collect::<Vec<_>>(), [8, 5]);
    for t in tasks {
        let r: Vec<f64> = t["returns"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(r.len(), 2);
        assert!((t["mean_return"].as_f64().unwrap() - (r[0] + r[1]) / 2.0).abs() < 1e-9);
        assert!(t["tip_cm_median"].as_f64().unwrap() <= t["tip_cm_p90"].as_f64().unwrap());
        // The greedy controller beats random actions on the same starts.
        assert!(t["mean_return"].as_f64().unwrap() > t["random_return"].as_f64().unwrap());
        assert_eq!(t["simulated_steps_per_decision"], 25.0 + 24.0);
    }
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("baseline.json")).unwrap())
        .expect("baseline.json parses");
    assert_eq!(file["tasks"], v["tasks"], "the file holds what stdout printed");
    std::fs::remove_dir_all(&dir).unwrap();
}
