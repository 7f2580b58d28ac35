//! The README's commands, run as written: the quick start is what CI runs (checked in a fresh
//! clone), and the first command of every section runs from an empty directory and succeeds.
//! (`src/main.rs`'s unit tests parse every other README command and compare the defaults it
//! shows with clap's.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

#[path = "readme/mod.rs"]
mod readme;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use readme::{as_written, is_placeholder, readme, sections, sf_train_args, Section};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn section<'a>(all: &'a [Section], prefix: &str) -> &'a Section {
    all.iter().find(|s| s.title.starts_with(prefix)).unwrap_or_else(|| panic!("no README section {prefix:?}"))
}

/// The sections whose first command a test below runs; every section with an `sh` block must
/// be one of them.
const RUN: [&str; 8] = [
    "Quick start",
    "Tabular successor features",
    "The reacher",
    "SF-DQN on the reacher",
    "Sweeps",
    "Export: post-training quantization",
    "Firmware and hardware in the loop",
    "Continuous actions",
];

#[test]
fn every_section_with_commands_has_its_first_command_run() {
    for s in sections(&readme()) {
        if !s.blocks.is_empty() {
            assert!(
                RUN.iter().any(|p| s.title.starts_with(p)),
                "section {:?} has commands no test runs",
                s.title
            );
        }
    }
}

/// Runs the first command of `prefix`'s first `sh` block, as written, in a new empty directory.
fn run_first_command(prefix: &str) -> (Output, PathBuf) {
    let all = sections(&readme());
    let s = section(&all, prefix);
    let first = s.blocks.first().and_then(|b| b.first()).unwrap_or_else(|| panic!("{prefix}: no command"));
    let words = as_written(first);
    assert!(
        !words.iter().any(|w| is_placeholder(w)),
        "{prefix}: the first command `{first}` cannot run as written; show a concrete one first"
    );
    let args = sf_train_args(&words.join(" "))
        .unwrap_or_else(|| panic!("{prefix}: `{first}` is not sf-train"))
        .to_string();
    let dir = std::env::temp_dir().join(format!(
        "sf-readme-{}-{}",
        prefix.replace([' ', ':'], "-"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(args.split(' '))
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "README `{first}` failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out, dir)
}

#[test]
fn quick_start_is_what_ci_runs_in_a_fresh_clone() {
    // A fresh clone holds only what is committed: check the quick start against it.
    let clone = std::env::temp_dir().join(format!("sf-readme-clone-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&clone);
    let cloned = root().join(".git").exists()
        && Command::new("git")
            .args(["clone", "--quiet", "--depth", "1", "--no-local"])
            .arg(format!("file://{}", std::fs::canonicalize(root()).unwrap().display()))
            .arg(&clone)
            .status()
            .is_ok_and(|s| s.success());
    assert!(cloned || !root().join(".git").exists(), "git clone of the workspace failed");
    let base = if cloned { clone.clone() } else { root() };
    let read =
        |p: &str| std::fs::read_to_string(base.join(p)).unwrap_or_else(|e| panic!("{p} in the clone: {e}"));

    let text = read("README.md");
    let all = sections(&text);
    let quick = section(&all, "Quick start");
    assert_eq!(
        quick.blocks.first().map(Vec::as_slice),
        Some(
            ["cargo run --release -p sf-train -- demo".to_string(), "./scripts/test.sh".to_string()]
                .as_slice()
        ),
        "the quick start's two commands"
    );
    // CI runs exactly the second command; the test script runs this test suite, whose
    // `the_quick_start_demo_runs_as_written` runs the first.
    let ci = read(".ci/run");
    assert_eq!(
        ci.lines().rev().find(|l| !l.trim().is_empty()).map(str::trim),
        Some("exec ./scripts/test.sh")
    );
    let test_sh = read("scripts/test.sh");
    assert!(test_sh.contains("cargo test --workspace --all-features"), "scripts/test.sh runs the tests");
    assert!(
        test_sh.contains("apt-get install -y qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi"),
        "scripts/test.sh installs what the HIL step needs"
    );
    // The first run's time is stated.
    let prose = quick.text.split_whitespace().collect::<Vec<_>>().join(" ");
    let how_long =
        prose.find("first run").map(|i| prose[i..].chars().take(100).collect::<String>()).unwrap_or_default();
    assert!(how_long.contains("minute"), "the quick start says how long the first run takes: {how_long:?}");
    // A fresh machine gets the toolchain pieces from rust-toolchain.toml.
    let toolchain = read("rust-toolchain.toml");
    for want in [
        "channel = \"1.95.0\"",
        "thumbv6m-none-eabi",
        "thumbv7m-none-eabi",
        "thumbv7em-none-eabihf",
        "rustfmt",
        "clippy",
    ] {
        assert!(toolchain.contains(want), "rust-toolchain.toml lacks {want}");
    }
    // `cargo install --path sf-train` is named and installs a binary called sf-train.
    assert!(quick.text.contains("cargo install --path sf-train"));
    assert!(read("sf-train/Cargo.toml").contains("name = \"sf-train\""));
    let _ = std::fs::remove_dir_all(&clone);
}

#[test]
fn the_quick_start_demo_runs_as_written() {
    let (out, dir) = run_first_command("Quick start");
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in [
        "seed one-hot Q (11.64)",
        "HIL bit-exact with host sf-infer",
        "blobs rebuild as shipped",
        "tabular GPI bound holds",
    ] {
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
        assert!(dir.join("out").join(f).metadata().unwrap().len() > 0, "out/{f} missing");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_tabular_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("Tabular successor features");
    let stdout = String::from_utf8_lossy(&out.stdout);
    for col in ["q_star", "q_best_source", "q_gpi", "holds"] {
        assert!(stdout.contains(col), "{col} not in\n{stdout}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_continuous_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("Continuous actions");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("all checks pass: true"), "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_reacher_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("The reacher");
    // The constants (`# name value` lines), then a header and one line per control step.
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.lines().any(|l| l.starts_with("# dt ")), "{text}");
    assert_eq!(text.lines().filter(|l| !l.starts_with('#')).count(), 101);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_sf_dqn_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("SF-DQN on the reacher");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 9, "a header and the 8 test tasks:\n{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_sweep_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("Sweeps");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("4 trained, 0 resumed, 0 skipped (finished before), 0 failed"), "{stdout}");
    assert!(dir.join("runs/sweep-smoke/results/sweep-results.json").exists(), "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_export_sections_first_command_runs_as_written() {
    let (_, dir) = run_first_command("Export: post-training quantization");
    let blob = std::fs::read(dir.join("out/reacher.sfb")).unwrap();
    assert!(sf_infer::Model::from_bytes(&blob).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_firmware_sections_first_command_runs_as_written() {
    let (out, dir) = run_first_command("Firmware and hardware in the loop");
    assert!(String::from_utf8_lossy(&out.stdout).contains("bit-exact with host sf-infer: yes"));
    std::fs::remove_dir_all(&dir).unwrap();
}
