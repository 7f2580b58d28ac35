//! The README's main command, `sf-train demo`, end to end through the binary: it must succeed on
//! built-in defaults and leave its blobs, plots and picture in `--out`.
#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn demo_runs_the_whole_main_job() {
    let out = std::env::temp_dir().join(format!("sf-demo-{}", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(["demo", "--episodes", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "demo failed:\n{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    for line in ["seed one-hot Q (11.64)", "HIL bit-exact with host sf-infer", "blobs rebuild as shipped"] {
        let l =
            stdout.lines().find(|l| l.contains(line)).unwrap_or_else(|| panic!("no {line:?} in\n{stdout}"));
        assert!(l.trim_end().ends_with("ok"), "{l}");
    }
    for f in [
        "reacher.sfb",
        "seed-example.sfb",
        "reacher.golden.json",
        "reacher-returns.png",
        "hil-arm-target8.png",
    ] {
        assert!(out.join(f).metadata().unwrap().len() > 0, "{f} missing");
    }
    std::fs::remove_dir_all(&out).unwrap();
}
