//! Building `firmware-example` for a board.

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::board::{repo_root, Board};

/// Builds `firmware-example` for `board` into `target_dir` (default: the firmware's own
/// `target/`); returns the ELF path. Without `embed` the firmware holds no model and reads one
/// from the model partition at boot; with it, that blob is embedded (`SF_BLOB`). Unless
/// `features` has `signed`, the build is `unsigned`: it serves any valid blob, as the QEMU demos
/// and tests need.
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
    // A build that takes updates must say whether it checks signatures (firmware-example's
    // build.rs): the harness serves the blobs it is given, unsigned, unless asked for `signed`.
    if !features.contains(&"signed") {
        feats.push("unsigned".into());
    }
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

/// The firmware features a model-less build needs to serve `blob`: `universal` for a universal
/// model (kind 3) and `continuous` for a continuous one (kind 4), which the default builds leave
/// out for flash; none otherwise (a blob that
/// does not parse gets the default build, which reports it at boot).
pub fn features_for_blob(blob: &[u8]) -> &'static [&'static str] {
    match sf_infer::blob::BlobView::new_checked(blob).map(|v| v.kind()) {
        Ok(sf_infer::ModelKind::Universal) => &["universal"],
        Ok(sf_infer::ModelKind::Continuous) => &["continuous"],
        _ => &[],
    }
}

/// The model-less firmware for `board` that serves `blob` ([`features_for_blob`]), built now.
/// A build with features goes to its own target dir under the firmware's `target/`, so it never
/// replaces the default build's ELF that another run may be using.
pub fn firmware_for_blob(board: Board, blob: &[u8]) -> anyhow::Result<PathBuf> {
    let features = features_for_blob(blob);
    let dir = (!features.is_empty())
        .then(|| repo_root().join("firmware-example").join("target").join(features.join("-")));
    build_firmware(board, None, features, dir.as_deref())
}
