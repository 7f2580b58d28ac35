//! `sf-train reacher q-box` end to end through the binary, on an exported continuous network.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;
use std::process::Command;

use sf_train::deep::method::one_hot;
use sf_train::deep::net::NetShape;
use sf_train::deep::policy::SfPolicy;
use sf_train::quant::calib::rollout_states;
use sf_train::quant::ptq::quantize;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sf-train"))
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// A small untrained continuous network, exported to a kind-4 blob in `dir`.
fn continuous_blob(dir: &std::path::Path) -> PathBuf {
    let shape = NetShape::continuous_reacher(vec![16, 16], 2);
    let policy = SfPolicy::untrained(&shape, 9).unwrap();
    let tasks = vec![one_hot(0), one_hot(1)];
    let calib = rollout_states(&policy, &tasks, &Default::default(), &tasks, 300, 0.1, 2).unwrap();
    let q = quantize(&policy, &calib, &Default::default()).unwrap();
    let path = dir.join("continuous.sfb");
    std::fs::write(&path, &q.blob).unwrap();
    path
}

#[test]
fn q_box_draws_the_surface_at_each_state_and_refuses_a_discrete_blob() {
    let dir = std::env::temp_dir().join(format!("sf-qbox-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let blob = continuous_blob(&dir);
    let png = dir.join("q-box.png");
    let out = bin()
        .args(["reacher", "q-box", "--blob", blob.to_str().unwrap(), "--target", "8", "--states", "3"])
        .args(["--grid", "21", "--out", png.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("(3 states)"));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // Three 360-pixel panels side by side.
    let width = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    assert_eq!(width, 3 * 360);

    let discrete = repo("models/reacher.sfb");
    let out = bin()
        .args(["reacher", "q-box", "--blob", discrete.to_str().unwrap(), "--target", "8"])
        .args(["--out", dir.join("no.png").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is a Mlp model; q-box plots a continuous one (kind 4)"), "{err}");
    assert!(!dir.join("no.png").exists());
    if std::env::var_os("SF_KEEP_QBOX").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
