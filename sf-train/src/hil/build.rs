//! Building `firmware-example` for a board.

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::board::{repo_root, Board};

/// Builds `firmware-example` for `board` with `blob` embedded into `target_dir` (default: the
/// firmware's own `target/`); returns the ELF path.
///
/// The firmware's own `.cargo/config.toml` applies because cargo runs inside its directory.
pub fn build_firmware(
    board: Board,
    blob: &Path,
    features: &[&str],
    target_dir: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let dir = repo_root().join("firmware-example");
    let blob = std::fs::canonicalize(blob).with_context(|| format!("blob {}", blob.display()))?;
    let mut feats = vec![format!("board-{}", board.name())];
    feats.extend(features.iter().map(|f| f.to_string()));
    let target = match target_dir {
        Some(t) => t.to_path_buf(),
        None => dir.join("target"),
    };
    let status = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(&dir)
        .env("SF_BLOB", &blob)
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
