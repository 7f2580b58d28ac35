//! The PyTorch twin of the SF-DQN update (`bench/torch_sfdqn.py`, timed by
//! `bench/train_speed.sh`) computes the same loss, gradient and Adam step as sf-train's fast
//! update on the same weights, Adam state and minibatch, to 1e-5: an implementation written
//! independently of both of ours. It needs python3 with torch, which `scripts/test.sh` installs
//! (PyPI's Linux wheel, about 5 GB with its CUDA packages); without it the test fails, naming the
//! install command.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

fn torch_available() -> bool {
    Command::new("python3").args(["-c", "import torch"]).output().map(|o| o.status.success()).unwrap_or(false)
}

#[test]
fn the_torch_twin_computes_the_same_loss_gradient_and_adam_step() {
    assert!(
        torch_available(),
        "python3 with torch is not installed: `python3 -m pip install torch` (scripts/test.sh and \
         bench/train_speed.sh run it)"
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("sf-torch-twin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for task in ["0", "1", "3"] {
        let rec = dir.join(format!("rec{task}.json"));
        let out = Command::new(env!("CARGO_BIN_EXE_sf-train"))
            .current_dir(&root)
            .args([
                "reacher",
                "speed",
                "--config",
                "configs/reacher.toml",
                "--fill",
                "2000",
                "--updates",
                "1",
            ])
            .args(["--task", task, "--record"])
            .arg(&rec)
            .output()
            .unwrap();
        assert!(out.status.success(), "sf-train reacher speed: {}", String::from_utf8_lossy(&out.stderr));
        let check = Command::new("python3")
            .arg(root.join("bench/torch_sfdqn.py"))
            .arg("--check")
            .arg(&rec)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&check.stdout);
        assert!(
            check.status.success(),
            "task {task}: the twin disagrees:\n{text}{}",
            String::from_utf8_lossy(&check.stderr)
        );
        assert!(text.contains("weights after one Adam step"), "the check printed no comparison:\n{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
