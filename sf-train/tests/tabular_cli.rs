//! The `sf-train tabular` commands as a user runs them: file format errors, JSON output,
//! export to an `sf-infer` blob, and the four-room demo.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sf_train::tabular::mdp::{Mdp, MdpError};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sf-train"))
}

fn seed_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/seed.json")
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("sf-train runs")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sf-train-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A small valid MDP as JSON text, to break one field at a time.
const GOOD: &str = r#"{
  "gamma": 0.9,
  "transitions": [[[0.5, 0.5], [1, 0]], [[0, 1], [0, 1]]],
  "features": [[[1, 0], [0, 1]], [[0, 0], [0, 0]]],
  "train_tasks": [[1, 0]],
  "test_tasks": [[0, 1]]
}"#;

fn invalid(text: &str) -> String {
    match Mdp::from_json_str(text) {
        Err(e @ MdpError::Invalid { .. }) | Err(e @ MdpError::Json { .. }) => e.to_string(),
        Err(e) => panic!("unexpected error kind: {e}"),
        Ok(_) => panic!("accepted: {text}"),
    }
}

#[test]
fn malformed_mdp_files_are_rejected_with_what_and_where() {
    assert!(Mdp::from_json_str(GOOD).is_ok());
    let cases = [
        (GOOD.replace("\"gamma\": 0.9", "\"gamma\": 1.0"), "gamma"),
        (GOOD.replace("\"gamma\": 0.9", "\"gamma\": -0.1"), "gamma"),
        (GOOD.replace("[[0.5, 0.5], [1, 0]]", "[[0.5, 0.4], [1, 0]]"), "transitions[0][0]: sums to 0.9"),
        (GOOD.replace("[[0.5, 0.5], [1, 0]]", "[[1.5, -0.5], [1, 0]]"), "transitions[0][0][1]"),
        (GOOD.replace("[[0.5, 0.5], [1, 0]]", "[[0.5, 0.5, 0], [1, 0]]"), "transitions[0][0]: has 3 entries"),
        (GOOD.replace("[[0, 1], [0, 1]]]", "[[0, 1]]]"), "transitions[1]: has 1 actions, expected 2"),
        (GOOD.replace("[[0, 0], [0, 0]]]", "[[0, 0], [0]]]"), "features[1][1]: has 1 features, expected 2"),
        (
            GOOD.replace("\"train_tasks\": [[1, 0]]", "\"train_tasks\": [[1, 0, 0]]"),
            "train_tasks[0]: has length 3",
        ),
        (GOOD.replace("\"test_tasks\": [[0, 1]]", "\"test_tasks\": [[0]]"), "test_tasks[0]: has length 1"),
        (GOOD.replace("\"train_tasks\": [[1, 0]]", "\"train_tasks\": []"), "train_tasks: no training task"),
        (GOOD.replace("\"gamma\"", "\"gama\""), "unknown field `gama`"),
        (GOOD.replace("0.9,", "0.9"), "line 3"),
    ];
    for (text, want) in cases {
        let msg = invalid(&text);
        assert!(msg.contains(want), "message {msg:?} should contain {want:?}");
    }
}

#[test]
fn one_hot_features_are_the_default() {
    let text = GOOD
        .replace("\"features\": [[[1, 0], [0, 1]], [[0, 0], [0, 0]]],\n", "")
        .replace("[[1, 0]]", "[[1, 0, 0, 0]]")
        .replace("[[0, 1]]", "[[0, 1, 0, 0]]");
    let mdp = Mdp::from_json_str(&text).unwrap();
    assert_eq!(mdp.features, 4);
    assert_eq!(mdp.phi(1, 0), &[0.0, 0.0, 1.0, 0.0]);
}

#[test]
fn missing_file_and_bad_file_name_the_path() {
    let out = run(&["tabular", "gpi", "--mdp", "/nonexistent/mdp.json"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read /nonexistent/mdp.json"), "{err}");

    let bad = tmp("bad.json");
    std::fs::write(&bad, GOOD.replace("[[0.5, 0.5], [1, 0]]", "[[0.5, 0.4], [1, 0]]")).unwrap();
    let out = run(&["tabular", "gpi", "--mdp", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("transitions[0][0]: sums to"));
}

#[test]
fn gpi_json_has_the_documented_shape_and_nothing_else() {
    let out = run(&["tabular", "gpi", "--mdp", seed_path().to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON value");
    assert_eq!(v["train_policies"], serde_json::json!([[1, 0, 1, 0], [0, 0, 1, 0]]));
    let tasks = v["test_tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 2);
    for key in [
        "index",
        "q_star",
        "q_best_source",
        "q_gpi",
        "representation_gap",
        "transfer_gap",
        "total_gap",
        "bound",
        "bound_holds",
    ] {
        assert!(tasks[0].get(key).is_some(), "missing {key}");
    }
    assert_eq!(tasks[0]["q_star"].as_array().unwrap().len(), 4);
    assert_eq!(tasks[0]["q_star"][0].as_array().unwrap().len(), 2);
    assert_eq!(tasks[0]["bound_holds"], true);
    // Under the seed's w, the trajectory policy (train policy 0) has Q(s1,a1) = 11.6273, and
    // the best source is at least that.
    let best = tasks[0]["q_best_source"][0][0].as_f64().unwrap();
    assert!(best >= 11.6273 - 1e-9);
}

#[test]
fn learn_reports_error_and_bound() {
    let out = run(&[
        "tabular",
        "learn",
        "--mdp",
        seed_path().to_str().unwrap(),
        "--algo",
        "td",
        "--steps",
        "20000",
        "--seed",
        "1",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["algo"], "td");
    assert!(v["psi_error_max"].as_f64().unwrap() > 0.0);
    assert!(v["test_tasks"]
        .as_array()
        .unwrap()
        .iter()
        .all(|t| t["bound_holds"] == true && t["eps"].as_f64().unwrap() > 0.0));
}

#[test]
fn export_writes_a_blob_that_sf_infer_reads_and_agrees_with_f64() {
    let blob_path = tmp("seed.sfb");
    let out = run(&[
        "tabular",
        "export",
        "--mdp",
        seed_path().to_str().unwrap(),
        "--out",
        blob_path.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let eps = v["eps_quant"].as_f64().unwrap();
    assert!(eps > 0.0 && eps < 1e-3, "ε_quant {eps}");
    assert_eq!(v["all_agree"], true);
    let blob = std::fs::read(&blob_path).unwrap();
    let model = sf_infer::Model::from_bytes(&blob).unwrap();
    assert_eq!((model.policies(), model.actions(), model.features()), (2, 2, 6));
    // Independent f64 check of the seed's number through the blob: Q(s1,a1) of policy 0.
    let w: Vec<i16> = [2.0, 1.0, 5.0, 0.0, 0.0, 3.0]
        .iter()
        .map(|&x| sf_infer::quantize::to_fixed_i16(x, model.w_frac_bits()).unwrap())
        .collect();
    let task = model.task(&w).unwrap();
    let mut q = [0i64; 2];
    model.q_values(0, sf_infer::Input::State(0), &task, &mut sf_infer::Scratch::<0>::new(), &mut q).unwrap();
    let got = sf_infer::quantize::from_fixed(q[0], model.q_frac_bits());
    assert!((got - 11.6273).abs() <= eps, "{got}");
}

#[test]
fn export_rejects_models_beyond_sf_infer_capacity() {
    // One-hot over 6 states × 6 actions = 36 features > 32.
    let n = 6;
    let row: Vec<f64> = (0..n).map(|t| if t == 0 { 1.0 } else { 0.0 }).collect();
    let doc = serde_json::json!({
        "gamma": 0.5,
        "transitions": vec![vec![row.clone(); n]; n],
        "train_tasks": [vec![1.0; n * n]],
    });
    let path = tmp("wide.json");
    std::fs::write(&path, doc.to_string()).unwrap();
    let out = run(&[
        "tabular",
        "export",
        "--mdp",
        path.to_str().unwrap(),
        "--out",
        tmp("wide.sfb").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("Features exceeds"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn fourroom_demo_writes_plot_and_sfql_beats_q_learning() {
    let dir = tmp("fourroom");
    let out = run(&[
        "tabular",
        "demo",
        "fourroom",
        "--tasks",
        "8",
        "--steps",
        "10000",
        "--seeds",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let png = std::fs::read(dir.join("fourroom-sfql-vs-ql.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("fourroom.json")).unwrap()).unwrap();
    assert_eq!(v["runs"].as_array().unwrap().len(), 3);
    let sum = |key: &str| -> f64 {
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r[key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .sum()
    };
    assert!(sum("sfql") > sum("q_learning"), "SFQL {} vs Q-learning {}", sum("sfql"), sum("q_learning"));
}

#[test]
fn revaluation_json_has_every_agent_with_intervals_and_the_seed_count() {
    let out = run(&["tabular", "revaluation", "--json", "--seeds", "20"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["seeds"], 20);
    let names: Vec<&str> =
        v["agents"].as_array().unwrap().iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["td", "ktd", "model"]);
    for a in v["agents"].as_array().unwrap() {
        for kind in ["reward", "transition"] {
            let (m, lo, hi) = (
                a[kind]["mean"].as_f64().unwrap(),
                a[kind]["lo"].as_f64().unwrap(),
                a[kind]["hi"].as_f64().unwrap(),
            );
            assert!(lo <= m && m <= hi, "{a}");
        }
    }
    // The goals: KTD-SF's transition interval excludes 0, TD-SF's contains it, both revalue rewards.
    let agent = |n: &str| v["agents"].as_array().unwrap().iter().find(|a| a["name"] == n).unwrap().clone();
    assert!(agent("ktd")["transition"]["lo"].as_f64().unwrap() > 0.0);
    let td = agent("td");
    assert!(
        td["transition"]["lo"].as_f64().unwrap() <= 0.0 && td["transition"]["hi"].as_f64().unwrap() >= 0.0
    );
    assert!(
        td["reward"]["mean"].as_f64().unwrap() > 0.0
            && agent("ktd")["reward"]["mean"].as_f64().unwrap() > 0.0
    );
}

#[test]
fn ktd_learn_reports_its_posterior_and_a_posterior_eps_per_task() {
    let seed = seed_path();
    let out = run(&[
        "tabular",
        "learn",
        "--mdp",
        seed.to_str().unwrap(),
        "--algo",
        "ktd",
        "--steps",
        "2000",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let k = &v["ktd"];
    assert_eq!(k["policies"].as_array().unwrap().len(), 2);
    // The seed MDP has 4 states × 2 actions: an 8 × 8 covariance and 8 × 6 means.
    assert_eq!(k["policies"][0]["cov"].as_array().unwrap().len(), 64);
    assert_eq!(k["policies"][0]["mean"].as_array().unwrap().len(), 48);
    assert!((k["z"].as_f64().unwrap() - 1.959_963_984_540_054).abs() < 1e-9);
    for t in k["test_tasks"].as_array().unwrap() {
        assert!(t["eps"].as_f64().unwrap() > 0.0);
        for c in t["coverage"].as_array().unwrap() {
            let c = c.as_f64().unwrap();
            assert!((0.0..=1.0).contains(&c));
        }
    }
    // Other learners have no posterior.
    let td = run(&[
        "tabular",
        "learn",
        "--mdp",
        seed.to_str().unwrap(),
        "--algo",
        "td",
        "--steps",
        "200",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&td.stdout).unwrap();
    assert!(v.get("ktd").is_none());
}

#[test]
fn bad_ktd_parameters_are_refused_naming_the_flag_and_value() {
    let seed = seed_path();
    for (flag, value, says) in [
        ("--obs-noise", "-1", "--obs-noise = -1: must be finite and > 0"),
        ("--prior-var", "0", "--prior-var = 0: must be finite and > 0"),
        ("--process-noise", "nan", "--process-noise = NaN: must be finite and ≥ 0"),
        ("--delta", "1.5", "--delta 1.5: must be in (0, 1)"),
    ] {
        let out = run(&["tabular", "learn", "--mdp", seed.to_str().unwrap(), "--algo", "ktd", flag, value]);
        assert!(!out.status.success(), "{flag} {value} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{flag} {value}: {err}");
    }
    let out = run(&["tabular", "gpi", "--mdp", seed.to_str().unwrap(), "--eps", "-0.5"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--eps -0.5: must be finite and ≥ 0"));
}
