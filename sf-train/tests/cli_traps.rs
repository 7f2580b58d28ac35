//! The command line holds no traps: each bad input gets one clear error naming the flag, value
//! or field, raised before anything is written; nothing lands in `models/` unless named; zero
//! and empty inputs are refused alike; the text output says what the JSON says.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).current_dir(dir).output().expect("sf-train runs")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sf-traps-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn repo(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn file_errors_print_their_cause_once() {
    let dir = tmp("once");
    std::fs::write(dir.join("empty.json"), "").unwrap();
    std::fs::write(dir.join("typo.json"), r#"{"gama": 0.9}"#).unwrap();
    std::fs::write(dir.join("garbage.json"), "xyz").unwrap();
    let missing = dir.join("missing.json").display().to_string();
    let cases: [(&str, &str); 5] = [
        (&missing, "No such file or directory"),
        ("empty.json", "EOF while parsing"),
        ("typo.json", "unknown field `gama`"),
        ("garbage.json", "expected value at line 1 column 1"),
        (".", "Is a directory"),
    ];
    for (file, cause) in cases {
        let o = run_in(&dir, &["tabular", "gpi", "--mdp", file]);
        assert_eq!(o.status.code(), Some(1), "{file}");
        let e = stderr(&o);
        assert_eq!(e.matches(cause).count(), 1, "{file}: the cause once in {e:?}");
        assert_eq!(e.lines().count(), 1, "{file}: one line, {e:?}");
    }
    // A relative path found neither here nor in the workspace says where it looked.
    let e = stderr(&run_in(&dir, &["tabular", "gpi", "--mdp", "nope.json"]));
    assert!(
        e.contains("--mdp nope.json: not found in the current directory")
            && e.contains("nor in the workspace"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn export_writes_only_where_told_and_checks_everything_first() {
    let dir = tmp("export");
    let shipped = std::fs::read(repo("models/reacher.sfb")).unwrap();
    let ckpt = repo("models/reacher-ckpt");
    // No --out: a usage error, and models/ untouched.
    let o = run_in(&dir, &["reacher", "export", "--run", &ckpt, "--calib", "64"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out"), "{}", stderr(&o));
    let o = run_in(&dir, &["export", "--checkpoint", &ckpt, "--calib", "64"]);
    assert_eq!(o.status.code(), Some(2), "the old spelling is an alias with the same rule");
    assert_eq!(std::fs::read(repo("models/reacher.sfb")).unwrap(), shipped);
    // Bad values name the flag, the value and what is allowed, and nothing is written.
    for (args, want) in [
        (vec!["--held-out", "0", "--report"], "invalid value '0' for '--held-out"),
        (vec!["--episodes", "0", "--report"], "invalid value '0' for '--episodes"),
        (vec!["--w-frac-bits", "20"], "20 is not in 0..=15"),
        (vec!["--calib", "0"], "invalid value '0' for '--calib"),
    ] {
        let mut a = vec!["reacher", "export", "--run", &ckpt, "--out", "x.sfb"];
        a.extend(args.iter().copied());
        let o = run_in(&dir, &a);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
        assert!(!dir.join("x.sfb").exists(), "{args:?} wrote the blob");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn zero_and_out_of_range_counts_are_refused_alike() {
    let dir = tmp("zero");
    let seed = repo("examples/seed.json");
    for (args, want) in [
        (
            vec!["tabular", "learn", "--mdp", &seed, "--algo", "td", "--steps", "0"],
            "'--steps <STEPS>': must be at least 1",
        ),
        (vec!["tabular", "demo", "fourroom", "--tasks", "0"], "'--tasks <TASKS>': must be at least 1"),
        (
            vec!["reacher", "eval", "--run", "x", "--learn-w", "--learn-steps", "0"],
            "'--learn-steps <LEARN_STEPS>'",
        ),
        (vec!["reacher", "eval", "--run", "x", "--episodes", "0"], "'--episodes <EPISODES>'"),
        (vec!["demo", "--episodes", "0"], "'--episodes <EPISODES>'"),
    ] {
        let o = run_in(&dir, &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    for (args, want) in [
        (
            vec!["reacher", "rollout", "--steps", "200"],
            "--steps 200: an episode has 100 control steps; give 1..=100",
        ),
        (vec!["reacher", "rollout", "--steps", "0"], "--steps 0: an episode has 100 control steps"),
        (vec!["hil", "--steps", "101", "--elf", "none.elf"], "--steps 101: an episode has 100 control steps"),
        (
            vec!["reacher", "render", "--out", "noext"],
            "--out noext: the picture is a PNG; give a file name ending in .png",
        ),
    ] {
        let o = run_in(&dir, &args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    assert!(!dir.join("noext").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_mdp_without_test_tasks_is_refused_by_gpi_and_learn() {
    let dir = tmp("notest");
    let text = std::fs::read_to_string(repo("examples/seed.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["test_tasks"] = serde_json::json!([]);
    std::fs::write(dir.join("m.json"), v.to_string()).unwrap();
    for args in [
        vec!["tabular", "gpi", "--mdp", "m.json"],
        vec!["tabular", "learn", "--mdp", "m.json", "--algo", "td", "--steps", "10"],
    ] {
        let o = run_in(&dir, &args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(stderr(&o).contains("m.json: test_tasks is empty or absent"), "{}", stderr(&o));
        assert!(o.stdout.is_empty(), "nothing printed but the error");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn text_output_says_what_the_json_says() {
    let dir = tmp("text");
    let seed = repo("examples/seed.json");
    // gpi: the values themselves, not only the gaps.
    let o = run_in(&dir, &["tabular", "gpi", "--mdp", &seed]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let v: serde_json::Value =
        serde_json::from_slice(&run_in(&dir, &["tabular", "gpi", "--mdp", &seed, "--json"]).stdout).unwrap();
    let q = v["test_tasks"][0]["q_star"][0][0].as_f64().unwrap();
    assert!(text.contains("q_star") && text.contains("q_best_source") && text.contains("q_gpi"), "{text}");
    assert!(text.contains(&format!("{q:.4}")), "q_star[0][0] = {q:.4} not in\n{text}");
    // learn: the algorithm's own name.
    let o = run_in(&dir, &["tabular", "learn", "--mdp", &seed, "--algo", "sfql", "--steps", "200"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.starts_with("SFs learned by sfql, 200 steps, seed 0"), "{text}");
    assert!(!text.contains("Sfql"));
    // inspect: labelled lines, no JSON fragments.
    let o = run_in(&dir, &["inspect", &repo("models/reacher.sfb")]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success()
            && text.contains("valid mlp blob")
            && text.contains("MACs/decision   32560 unfolded, 6784 folded"),
        "{text}"
    );
    assert!(!text.contains('{') && !text.contains('"'), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fourroom_reports_a_difference_right_for_any_sign() {
    let dir = tmp("fourroom");
    let o = run_in(
        &dir,
        &["tabular", "demo", "fourroom", "--tasks", "1", "--steps", "10", "--seeds", "1", "--out", "."],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(!text.contains("NaN"), "{text}");
    assert!(text.contains("one seed, so no spread"), "{text}");
    let o = run_in(
        &dir,
        &["tabular", "demo", "fourroom", "--tasks", "3", "--steps", "300", "--seeds", "2", "--out", "."],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("fourroom.json")).unwrap()).unwrap();
    let mean = |r: &serde_json::Value, k: &str| {
        let x: Vec<f64> = r[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        x.iter().sum::<f64>() / x.len() as f64
    };
    for r in v["runs"].as_array().unwrap() {
        // SFQL ahead means a positive number, whatever the sign of the rewards.
        let d = mean(r, "sfql") - mean(r, "q_learning");
        assert!((r["advantage"].as_f64().unwrap() - d).abs() < 1e-9);
    }
    assert!(v["advantage_std"].as_f64().is_some());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn old_spellings_still_work_and_help_names_the_exit_status() {
    let dir = tmp("alias");
    for args in [
        vec!["reacher", "eval", "--checkpoint", "x", "--help"],
        vec!["reacher", "dqn", "--task", "1", "--help"],
        vec!["export", "--help"],
    ] {
        assert!(run_in(&dir, &args).status.success(), "{args:?}");
    }
    let help = String::from_utf8_lossy(&run_in(&dir, &["--help"]).stdout).into_owned();
    assert!(
        help.contains("Exit status:") && help.contains("3  the command ran, but a check it reports failed"),
        "{help}"
    );
    assert!(!help.contains("\n  export"), "the old top-level export is hidden:\n{help}");
    let reacher = String::from_utf8_lossy(&run_in(&dir, &["reacher", "--help"]).stdout).into_owned();
    assert!(reacher.contains("export") && reacher.contains("train"), "{reacher}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_demo_names_what_to_install_before_doing_anything() {
    // A PATH holding only the toolchain's own tools: no QEMU and no ARM GCC on it.
    let sysroot = Command::new("rustc").args(["--print", "sysroot"]).output().unwrap();
    let bin = PathBuf::from(String::from_utf8_lossy(&sysroot.stdout).trim()).join("bin");
    let dir = tmp("preflight");
    let o = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(["demo", "--no-install", "--out", "o"])
        .env("PATH", &bin)
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("the qemu-system-arm emulator (Debian package qemu-system-arm)"), "{e}");
    assert!(e.contains("arm-none-eabi-gcc (Debian package gcc-arm-none-eabi)"), "{e}");
    assert!(e.contains("sudo apt-get install -y qemu-system-arm gcc-arm-none-eabi"), "{e}");
    assert!(!e.contains("error[E0463]") && !e.contains("can't find crate"), "{e}");
    assert!(o.stdout.is_empty() && !dir.join("o").exists(), "nothing done or written before the check");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_closed_pipe_ends_the_output_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sf-train"))
        .args(["reacher", "rollout", "--steps", "100"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader is gone before the first line is written (as with `| head` once it has
    // read enough): every write meets a closed pipe.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
}

/// The names of the files in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn export_checks_every_output_path_before_computing_and_leaves_no_tmp() {
    let dir = tmp("export-paths");
    std::fs::create_dir_all(dir.join("d")).unwrap();
    std::fs::write(dir.join("keep.sfb"), b"keep").unwrap();
    let ckpt = repo("models/reacher-ckpt");
    for (extra, want) in [
        (vec!["--out", "x.sfb", "--golden", "d"], "--golden d: is a directory"),
        (vec!["--out", "d"], "--out d: is a directory"),
        (vec!["--out", "keep.sfb/x.sfb"], "--out keep.sfb/x.sfb: keep.sfb is a file, not a directory"),
        (vec!["--out", "g.json", "--golden", "g.json"], "--golden g.json: the same file as --out"),
    ] {
        let mut a = vec!["reacher", "export", "--run", &ckpt];
        a.extend(extra.iter().copied());
        let started = std::time::Instant::now();
        let o = run_in(&dir, &a);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{extra:?}: {e}");
        assert!(e.contains(want), "{extra:?}: {e}");
        assert_eq!(e.lines().count(), 1, "{extra:?}: one line, {e}");
        assert!(started.elapsed().as_secs() < 20, "{extra:?}: refused before the export is computed");
        assert_eq!(names(&dir), ["d", "keep.sfb"], "{extra:?}: nothing written");
        assert!(names(&dir.join("d")).is_empty());
        assert_eq!(std::fs::read(dir.join("keep.sfb")).unwrap(), b"keep", "{extra:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_w_format_that_cannot_hold_the_tasks_is_refused_every_time_before_writing() {
    let dir = tmp("w-frac");
    std::fs::write(dir.join("keep.sfb"), b"keep").unwrap();
    let ckpt = repo("models/reacher-ckpt");
    for extra in [&[][..], &["--report"][..], &["--golden", "g.json"][..]] {
        let mut a = vec!["reacher", "export", "--run", &ckpt, "--out", "keep.sfb", "--w-frac-bits", "15"];
        a.extend(extra.iter().copied());
        let o = run_in(&dir, &a);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{extra:?}: {e}");
        // The flag, and the task value that does not fit: w = 1 of the first test task (target 4).
        assert!(e.starts_with("error: --w-frac-bits 15: the blob cannot hold the reacher's tasks"), "{e}");
        assert!(e.contains("w[4] = 1: outside ±1.000") && e.contains("at most 14"), "{e}");
        assert_eq!(std::fs::read(dir.join("keep.sfb")).unwrap(), b"keep", "{extra:?}");
        assert_eq!(names(&dir), ["keep.sfb"], "{extra:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A valid int8 MLP with one hidden layer `width` wide (6 inputs, 1 policy, 2 actions, 2
/// features): 65 is wider than the micro:bit firmware's scratch.
fn mlp_of_width(width: usize) -> Vec<u8> {
    use sf_infer::mlp::{HeadBits, InputQuant, TrunkLayout};
    use sf_infer::writer::{write_mlp, DenseSpec, HiddenSpec, MlpSpec};
    let dense = |rows: usize, cols: usize| DenseSpec {
        weights: vec![1; rows * cols],
        bias: vec![0; rows],
        multiplier: vec![1 << 30; rows],
        shift: vec![-8; rows],
    };
    write_mlp(&MlpSpec {
        policies: 1,
        actions: 2,
        features: 2,
        layout: TrunkLayout::Shared,
        obs_frac_bits: 8,
        psi_frac_bits: 8,
        w_frac_bits: 8,
        input_quant: vec![InputQuant { multiplier: 1 << 30, shift: -1, zero_point: 0 }; 6],
        trunks: vec![vec![HiddenSpec { dense: dense(width, 6), output_zero_point: -128 }]],
        heads: vec![dense(4, width)],
        head_bits: HeadBits::Eight,
    })
    .unwrap()
}

#[test]
fn blob_errors_name_the_flag_they_came_from_once_before_any_build() {
    let dir = tmp("blob-flags");
    std::fs::write(dir.join("empty.sfb"), b"").unwrap();
    std::fs::write(dir.join("wide.sfb"), mlp_of_width(65)).unwrap();
    let seed_blob = repo("models/seed-example.sfb");
    for (args, flag, want) in [
        (vec!["hil", "--board", "microbit", "--blob", "empty.sfb"], "--blob", "empty.sfb: not a valid blob"),
        (vec!["hil", "--board", "microbit", "--blob", "wide.sfb"], "--blob", "buffers"),
        (vec!["hil", "--board", "microbit", "--blob", &seed_blob], "--blob", "tabular blob"),
        (
            vec!["image", "--board", "microbit", "--format", "bin", "--out", "x.bin", "--model", "wide.sfb"],
            "--model",
            "buffers",
        ),
    ] {
        let o = run_in(&dir, &args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
        assert_eq!(e.matches("--").count(), 1, "{args:?}: only {flag}, once: {e}");
        assert!(e.contains(flag) && !e.contains("building"), "{args:?}: {e}");
    }
    assert_eq!(names(&dir), ["empty.sfb", "wide.sfb"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A minimal ELF32 for ARM whose `.ARM.attributes` say `Tag_CPU_arch` `arch` (13: ARMv7E-M,
/// 12: ARMv6S-M) with profile M, and an FPU if `fp`.
fn arm_elf(arch: u8, fp: u8) -> Vec<u8> {
    let attrs = [6u8, arch, 7, b'M', 10, fp];
    let mut sub = vec![1u8];
    sub.extend_from_slice(&(5 + attrs.len() as u32).to_le_bytes());
    sub.extend_from_slice(&attrs);
    let mut sec = vec![b'A'];
    sec.extend_from_slice(&(10 + sub.len() as u32).to_le_bytes());
    sec.extend_from_slice(b"aeabi\0");
    sec.extend_from_slice(&sub);
    let mut b = vec![0u8; 52];
    b[..6].copy_from_slice(b"\x7fELF\x01\x01");
    b[0x12] = 40;
    let sec_at = b.len();
    b.extend_from_slice(&sec);
    let shoff = b.len();
    b.extend_from_slice(&[0u8; 40]);
    let mut sh = [0u8; 40];
    sh[4..8].copy_from_slice(&0x7000_0003u32.to_le_bytes());
    sh[0x10..0x14].copy_from_slice(&(sec_at as u32).to_le_bytes());
    sh[0x14..0x18].copy_from_slice(&(sec.len() as u32).to_le_bytes());
    b.extend_from_slice(&sh);
    b[0x20..0x24].copy_from_slice(&(shoff as u32).to_le_bytes());
    b[0x2E] = 40;
    b[0x30] = 2;
    b
}

#[test]
fn an_elf_for_another_core_is_refused_by_hil_and_image() {
    let dir = tmp("elf-core");
    std::fs::write(dir.join("m4f.elf"), arm_elf(13, 6)).unwrap();
    std::fs::write(dir.join("m0.elf"), arm_elf(12, 0)).unwrap();
    for (args, flag, elf_core, board_core) in [
        (
            vec!["hil", "--board", "microbit", "--elf", "m4f.elf"],
            "--elf m4f.elf",
            "ARMv7E-M with FPU",
            "Cortex-M0",
        ),
        (
            vec!["image", "--board", "mps2-an386", "--model", &repo("models/reacher.sfb")]
                .into_iter()
                .chain(["--format", "hex", "--out", "x.hex", "--with-firmware", "m0.elf"])
                .collect(),
            "--with-firmware m0.elf",
            "ARMv6S-M",
            "Cortex-M4F",
        ),
    ] {
        let o = run_in(&dir, &args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(e.contains(flag) && e.contains(elf_core) && e.contains(board_core), "{args:?}: {e}");
        assert!(!e.contains("R00=") && !e.contains("qemu"), "{args:?}: no QEMU in {e}");
    }
    assert_eq!(names(&dir), ["m0.elf", "m4f.elf"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_into_a_directory_names_out_not_the_drawing_backend() {
    let dir = tmp("render-dir");
    std::fs::create_dir_all(dir.join("arm.png")).unwrap();
    let o = run_in(&dir, &["reacher", "render", "--out", "arm.png"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("--out arm.png: is a directory") && !e.contains("Drawing backend"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_row_that_does_not_sum_to_1_is_reported_as_the_readme_shows() {
    let dir = tmp("row-sum");
    let mdp = std::fs::read_to_string(repo("examples/seed.json")).unwrap().replacen(
        "[[0, 1, 0, 0]",
        "[[0, 0.9, 0, 0]",
        1,
    );
    std::fs::write(dir.join("bad.json"), mdp).unwrap();
    let e = stderr(&run_in(&dir, &["tabular", "gpi", "--mdp", "bad.json"]));
    assert!(e.contains("transitions[0][0]: sums to 0.9, not 1 (±1e-9)"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inspect_refuses_a_file_that_is_not_a_blob_without_reading_a_header() {
    let dir = tmp("inspect-json");
    let o = run_in(&dir, &["inspect", &repo("examples/seed.json")]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains("not an sf-infer blob") && !out.contains("version") && !out.contains("flash"),
        "{out}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rollout_text_prints_the_constants_its_help_promises() {
    let dir = tmp("rollout-constants");
    let help = String::from_utf8_lossy(&run_in(&dir, &["reacher", "rollout", "--help"]).stdout).into_owned();
    assert!(help.contains("print its constants"), "{help}");
    let text =
        String::from_utf8_lossy(&run_in(&dir, &["reacher", "rollout", "--steps", "1"]).stdout).into_owned();
    let json: serde_json::Value =
        serde_json::from_slice(&run_in(&dir, &["reacher", "rollout", "--steps", "1", "--json"]).stdout)
            .unwrap();
    for key in json["constants"].as_object().unwrap().keys() {
        assert!(text.lines().any(|l| l.starts_with(&format!("# {key} "))), "{key} not in\n{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(unix)]
#[test]
fn results_names_a_missing_seed_before_evaluating_any() {
    let dir = tmp("results-missing");
    let runs = dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    // Seed 0 complete (the shipped checkpoint stands in for every run), seed 1 absent.
    let ckpt = Path::new(&repo("models/reacher-ckpt")).canonicalize().unwrap();
    std::os::unix::fs::symlink(&ckpt, runs.join("sfdqn-s0")).unwrap();
    for k in 4..12 {
        std::os::unix::fs::symlink(&ckpt, runs.join(format!("dqn-t{k}-s0"))).unwrap();
    }
    let started = std::time::Instant::now();
    let o = run_in(&dir, &["reacher", "results", "--runs", "runs", "--seeds", "0,1", "--out", "out"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("holds neither sfdqn-s1 nor usfa-s1"), "{e}");
    // Seed 0's 30 episodes × 8 tasks (and its DQN baselines) take far longer than this.
    let secs = started.elapsed().as_secs_f64();
    assert!(secs < 3.0, "the missing run is named after {secs:.1} s: it was checked only after evaluating");
    assert!(!dir.join("out").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
