//! `sf-train reacher rollout|render` as a user runs them.

use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).output().expect("sf-train runs")
}

#[test]
fn rollout_json_has_the_documented_shape() {
    let out = run(&["reacher", "rollout", "--seed", "4", "--steps", "30", "--policy", "random", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    let c = &v["constants"];
    assert_eq!(c["link_lengths"], serde_json::json!([0.1, 0.11]));
    assert_eq!(c["targets"].as_array().unwrap().len(), 12);
    assert_eq!(c["targets"][4], serde_json::json!([0.22, 0.0]));
    assert!(c["dt"].as_f64().unwrap() > 0.0);
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 30);
    for (i, s) in steps.iter().enumerate() {
        assert_eq!(s["t"], i + 1);
        assert_eq!(s["state"].as_array().unwrap().len(), 4);
        assert_eq!(s["phi"].as_array().unwrap().len(), 12);
        let a = s["action"].as_u64().unwrap() as usize;
        let torque: Vec<f64> = s["torque"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let scale = c["torque_scale"].as_f64().unwrap();
        // index = 3·(i1+1) + (i2+1)
        assert_eq!(torque, vec![((a / 3) as f64 - 1.0) * scale, ((a % 3) as f64 - 1.0) * scale]);
        // φ_k = 1 − |tip − target_k| after the step
        let tip: Vec<f64> = s["tip"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        for k in 0..12 {
            let t = &c["targets"][k];
            let d = (tip[0] - t[0].as_f64().unwrap()).hypot(tip[1] - t[1].as_f64().unwrap());
            assert!((s["phi"][k].as_f64().unwrap() - (1.0 - d)).abs() < 1e-12);
        }
    }
    // Deterministic for a seed.
    let again = run(&["reacher", "rollout", "--seed", "4", "--steps", "30", "--policy", "random", "--json"]);
    assert_eq!(out.stdout, again.stdout);
    // The zero policy applies no torque.
    let zero = run(&["reacher", "rollout", "--steps", "3", "--policy", "zero", "--json"]);
    let z: serde_json::Value = serde_json::from_slice(&zero.stdout).unwrap();
    assert!(z["steps"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["action"] == 4 && s["torque"] == serde_json::json!([0.0, 0.0])));
}

#[test]
fn render_writes_a_png_and_bad_targets_are_errors() {
    let path = std::env::temp_dir().join(format!("reacher-{}.png", std::process::id()));
    let out = run(&["reacher", "render", "--steps", "40", "--out", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(&std::fs::read(&path).unwrap()[..4], b"\x89PNG");
    let bad = run(&["reacher", "rollout", "--policy", "reach", "--target", "12"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--target 12"));
    let bad =
        run(&["reacher", "dqn", "--task", "12", "--config", "configs/smoke.toml", "--out", "/tmp/never"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--target 12: there are 12 targets"));
    // A wrong w length is refused before any firmware is built or QEMU started.
    let elf = std::env::temp_dir().join("no-such.elf");
    let bad = run(&["hil", "--elf", elf.to_str().unwrap(), "--w", "1,0,0"]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("--w has 3 values"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}
