//! `sf-train sweep --backend local`: runs every job, resumes an interrupted one from its
//! checkpoint, skips finished ones when resubmitted, merges the results; bad specs and flags
//! are named once and write nothing. (The Slurm backend runs against a real Slurm in
//! scripts/slurm-test.sh.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use sf_train::deep::checkpoint::{read_meta, resolve};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sf-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `configs/smoke.toml`, shorter: 4 × 500 steps, a checkpoint every 100.
fn base_config() -> String {
    let smoke =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/smoke.toml")).unwrap();
    let c = smoke
        .replace("steps_per_task = 1500", "steps_per_task = 500")
        .replace("warmup = 200", "warmup = 50")
        .replace("eval_every = 1500", "eval_every = 500")
        .replace("eval_episodes = 2", "eval_episodes = 1")
        .replace("checkpoint_every = 1000", "checkpoint_every = 100")
        .replace("hidden = [32, 32]", "hidden = [8, 8]");
    assert!(c.contains("checkpoint_every = 100") && c.contains("hidden = [8, 8]"), "smoke.toml changed");
    c
}

/// A spec of 2 learning rates × 2 seeds on `base.toml` in `d`, into `d/sweep`.
fn write_spec(d: &Path, extra: &str) -> PathBuf {
    std::fs::write(d.join("base.toml"), base_config()).unwrap();
    let spec = d.join("spec.toml");
    std::fs::write(
        &spec,
        format!(
            "configs = [\"{0}/base.toml\"]\nseeds = [0, 1]\nout = \"{0}/sweep\"\n{extra}\n[vary]\nlr = [1e-3, 5e-4]\n",
            d.display()
        ),
    )
    .unwrap();
    spec
}

fn sf_train(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).stdin(Stdio::null()).output().unwrap()
}

fn text(o: &Output) -> (String, String) {
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn a_local_sweep_runs_resumes_and_skips() {
    let d = dir("local");
    let spec = write_spec(&d, "");
    let spec_s = spec.to_str().unwrap();

    // The dry run lists the four commands and writes nothing.
    let o = sf_train(&["sweep", "--spec", spec_s, "--backend", "local", "--dry-run"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert_eq!(out.matches(" reacher train --config ").count(), 4, "{out}");
    assert!(out.contains("4 new, 0 interrupted (resumed), 0 finished (skipped)"), "{out}");
    assert!(!d.join("sweep").exists());

    // Interrupt the sweep once job 0 has its first checkpoint: SIGKILL to its process group
    // (the sweep and its trainer).
    let job0 = d.join("sweep/base-lr=0.001/sfdqn-s0");
    let mut child = {
        use std::os::unix::process::CommandExt;
        Command::new(env!("CARGO_BIN_EXE_sf-train"))
            .args(["sweep", "--spec", spec_s, "--backend", "local", "--jobs", "1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap()
    };
    let deadline = Instant::now() + Duration::from_secs(120);
    while !job0.join("latest").exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    let pgid = child.id().to_string();
    Command::new("kill").args(["-KILL", "--", &format!("-{pgid}")]).status().unwrap();
    child.wait().unwrap();
    let kept = read_meta(&resolve(&job0).expect("a checkpoint of job 0")).unwrap().step;
    assert!(kept < 2000, "job 0 finished before the kill; the test needs a longer run");

    // Resubmitted: job 0 resumes, the other three train; all finish and are merged.
    let o = sf_train(&["sweep", "--spec", spec_s, "--backend", "local", "--jobs", "2", "--episodes", "1"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.contains("3 new, 1 interrupted (resumed), 0 finished (skipped)"), "{out}");
    assert!(out.contains(&format!("job  0 base-lr=0.001 s0  resuming at step {kept}/2000")), "{out}");
    // Plain progress lines, one job per line, though stdout is a pipe.
    assert!(out.contains("job  3 base-lr=0.0005 s1 step 2000/2000 (100 %)"), "{out}");
    assert!(
        out.contains("4 jobs in")
            && out.contains("3 trained, 1 resumed, 0 skipped (finished before), 0 failed"),
        "{out}"
    );
    assert!(out.contains("merged 4 of 4 jobs of sweep spec"), "{out}");
    for (variant, seed) in
        [("base-lr=0.001", 0), ("base-lr=0.001", 1), ("base-lr=0.0005", 0), ("base-lr=0.0005", 1)]
    {
        let meta = read_meta(&resolve(&d.join(format!("sweep/{variant}/sfdqn-s{seed}"))).unwrap()).unwrap();
        assert_eq!((meta.step, meta.config.seed), (2000, seed), "{variant} s{seed}");
        let steps: Vec<usize> = meta.history.iter().map(|h| h.step).collect();
        assert_eq!(steps, [500, 1000, 1500, 2000], "{variant} s{seed}: each evaluation once");
    }
    assert_eq!(
        read_meta(&resolve(&d.join("sweep/base-lr=0.0005/sfdqn-s0")).unwrap()).unwrap().config.lr,
        5e-4
    );
    let merged = std::fs::read_to_string(d.join("sweep/results/sweep-results.json")).unwrap();
    let merged: serde_json::Value = serde_json::from_str(&merged).unwrap();
    assert_eq!(merged["jobs"].as_array().unwrap().len(), 4);
    assert_eq!(merged["variants"].as_array().unwrap().len(), 2);

    // Resubmitted again: nothing to do.
    let o = sf_train(&["sweep", "--spec", spec_s, "--backend", "local", "--episodes", "1"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.contains("0 new, 0 interrupted (resumed), 4 finished (skipped)"), "{out}");
    assert!(out.contains("0 trained, 0 resumed, 4 skipped (finished before), 0 failed"), "{out}");

    // `reacher results` merges the folder on its own.
    let res = d.join("res");
    let o = sf_train(&[
        "reacher",
        "results",
        "--runs",
        d.join("sweep").to_str().unwrap(),
        "--episodes",
        "1",
        "--out",
        res.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.contains("base-lr=0.0005 GPI") && out.contains("over 2 seeds"), "{out}");
    assert!(res.join("sweep-results.json").exists() && res.join("sweep-returns.png").exists());
    let o = sf_train(&[
        "reacher",
        "results",
        "--runs",
        d.join("sweep").to_str().unwrap(),
        "--seeds",
        "0",
        "--out",
        res.to_str().unwrap(),
    ]);
    assert!(!o.status.success() && text(&o).1.contains("--seeds: "), "{}", text(&o).1);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Runs a sweep that must fail; returns stderr, checking it says `want` exactly once.
fn fails(args: &[&str], want: &str, status: i32) -> String {
    let o = sf_train(args);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(status), "{args:?}: {out}{err}");
    assert_eq!(err.matches(want).count(), 1, "{args:?}: `{want}` not once in:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn bad_input_is_named_once_and_writes_nothing() {
    let d = dir("bad");
    let spec = write_spec(&d, "");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let bad = |name: &str, body: &str| {
        let p = d.join(name);
        std::fs::write(&p, body.replace("DIR", &d.display().to_string())).unwrap();
        s(&p)
    };
    let head = "configs = [\"DIR/base.toml\"]\nout = \"DIR/out\"\n";

    let p = bad("unknown.toml", &format!("{head}seeds = [0]\n[vary]\nlearning_rate = [1e-3]\n"));
    let e = fails(&["sweep", "--spec", &p, "--backend", "local"], "vary.learning_rate", 1);
    assert!(e.contains("unknown field `learning_rate`"), "{e}");
    let p = bad("noseeds.toml", &format!("{head}seeds = []\n"));
    fails(&["sweep", "--spec", &p, "--backend", "local"], "seeds is empty", 1);
    let p = bad("noconfig.toml", "configs = [\"DIR/nope.toml\"]\nout = \"DIR/out\"\nseeds = [0]\n");
    let e = fails(&["sweep", "--spec", &p, "--backend", "local"], "configs[0]", 1);
    assert!(e.contains("nope.toml"), "{e}");
    fails(&["sweep", "--spec", &s(&d.join("missing.toml")), "--backend", "local"], "--spec ", 1);
    let e = fails(&["sweep", "--spec", &s(&spec), "--backend", "pbs"], "'pbs'", 2);
    assert!(e.contains("--backend"), "{e}");
    fails(&["sweep", "--spec", &s(&spec), "--backend", "slurm", "--dry-run"], "has no [slurm] table", 1);
    let p = bad(
        "time.toml",
        &format!("{head}seeds = [0]\n[slurm]\ncpus_per_task = 1\ntime = \"1 hour\"\nmem = \"1G\"\n"),
    );
    fails(&["sweep", "--spec", &p, "--backend", "slurm"], "slurm.time = \"1 hour\"", 1);
    fails(&["sweep", "--spec", &s(&spec), "--backend", "local", "--jobs", "0"], "--jobs", 2);
    assert!(!d.join("out").exists() && !d.join("sweep").exists(), "a failed sweep wrote its folder");

    // A sweep folder whose config differs from what the spec now gives is left alone.
    std::fs::create_dir_all(d.join("sweep/configs")).unwrap();
    let mine = d.join("sweep/configs/base-lr=0.001.toml");
    std::fs::write(&mine, "# mine\n").unwrap();
    fails(&["sweep", "--spec", &s(&spec), "--backend", "local"], "exists with another config", 1);
    assert_eq!(std::fs::read_to_string(&mine).unwrap(), "# mine\n");
    assert!(!d.join("sweep/sweep.json").exists());
    std::fs::remove_dir_all(&d).unwrap();
}
