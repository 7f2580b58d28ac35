//! Building `firmware-example` for a board.

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::board::{repo_root, Board};

/// Builds `firmware-example` for `board` into `target_dir` (default: the firmware's own
/// `target/`); returns the ELF path. Without `embed` the firmware holds no model and reads one
/// from the model partition at boot (the default build); with it, that blob is embedded
/// (`SF_BLOB`).
///
/// The firmware's own `.cargo/config.toml` applies because cargo runs inside its directory.
pub fn build_firmware(
    board: Board,
    embed: Option<&Path>,
    features: &[&str],
    target_dir: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let dir = repo_root().join("firmware-example");
    let embed = embed
        .map(|b| std::fs::canonicalize(b).with_context(|| format!("blob {}", b.display())))
        .transpose()?;
    let mut feats = vec![format!("board-{}", board.name())];
    feats.extend(features.iter().map(|f| f.to_string()));
    let target = match target_dir {
        Some(t) => t.to_path_buf(),
        None => dir.join("target"),
    };
    let mut cmd = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    match &embed {
        Some(blob) => cmd.env("SF_BLOB", blob),
        None => cmd.env_remove("SF_BLOB"),
    };
    let status = cmd
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .args([
            "build",
            "--release",
            "--quiet",
            "--target",
            board.target(),
            "--no-default-features",
            "--features",
        ])
        .arg(feats.join(","))
        .status()
        .context("running cargo build for firmware-example")?;
    anyhow::ensure!(status.success(), "building firmware-example for {} failed", board.name());
    Ok(target.join(board.target()).join("release").join("firmware-example"))
}
