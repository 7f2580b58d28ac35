//! `sf-train update` through the binary: bad input fails before any device is touched, with an
//! error that names the flag and the value. (Updates themselves run in `tests/tests/update.rs`,
//! under QEMU.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_sf-train")).arg("update").args(args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn repo(path: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path).display().to_string()
}

#[test]
fn bad_input_names_the_flag_and_the_value() {
    let reacher = repo("models/reacher.sfb");
    let (ok, err) = run(&["--board", "mps2-an386", "--model", "no-such-model.sfb"]);
    assert!(!ok && err.contains("--model") && err.contains("no-such-model.sfb"), "{err}");

    let junk = std::env::temp_dir().join(format!("sf-update-junk-{}.sfb", std::process::id()));
    std::fs::write(&junk, [0x5Au8; 100]).unwrap();
    let (ok, err) = run(&["--board", "microbit", "--model", junk.to_str().unwrap()]);
    let _ = std::fs::remove_file(&junk);
    assert!(!ok && err.contains("--model") && err.contains("magic"), "{err}");

    let (ok, err) = run(&["--board", "mps2-an386", "--model", &reacher, "--port", "/dev/no-such-tty"]);
    assert!(!ok && err.contains("--port /dev/no-such-tty"), "{err}");

    let (ok, err) = run(&["--board", "mps2-an386", "--model", &reacher, "--port", "/dev/null", "--baud", "0"]);
    assert!(!ok && err.contains("--baud") && err.contains('0'), "{err}");

    let (ok, err) = run(&["--board", "pdp11", "--model", &reacher]);
    assert!(!ok && err.contains("--board") && err.contains("pdp11"), "{err}");
}
