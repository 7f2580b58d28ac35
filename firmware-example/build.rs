//! Picks the board from the one enabled `board-*` cargo feature and puts its `memory.x` where
//! cortex-m-rt's `link.x` looks for it. It also refuses a target the board's core can't run.
//!
//! It copies the blob to embed (`SF_BLOB`, default `../models/reacher.sfb`) into `OUT_DIR`
//! and writes `model_dims.rs`: the folded-task and scratch sizes that blob needs, computed by
//! `sf-infer` itself, so the firmware's RAM is fixed at build time. A blob that does not
//! validate still builds (with minimal buffers): the firmware reports it at boot.
use std::{env, fs, path::PathBuf, process};

/// (board directory, cargo feature, targets whose code that board's core executes).
const BOARDS: &[(&str, &str, &[&str])] = &[
    (
        "mps2-an386",
        "board-mps2-an386",
        &["thumbv7em-none-eabihf", "thumbv7em-none-eabi", "thumbv7m-none-eabi", "thumbv6m-none-eabi"],
    ),
    ("lm3s6965evb", "board-lm3s6965evb", &["thumbv7m-none-eabi", "thumbv6m-none-eabi"]),
    ("microbit", "board-microbit", &["thumbv6m-none-eabi"]),
];

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    process::exit(1);
}

fn main() {
    let enabled: Vec<_> = BOARDS
        .iter()
        .filter(|(_, feature, _)| {
            let var = format!("CARGO_FEATURE_{}", feature.to_uppercase().replace('-', "_"));
            env::var_os(var).is_some()
        })
        .collect();
    let all = BOARDS.iter().map(|b| b.1).collect::<Vec<_>>().join(", ");
    let &(board, feature, targets) = match enabled.as_slice() {
        [one] => *one,
        [] => fail(&format!("no board selected: enable exactly one of {all}")),
        many => {
            let names = many.iter().map(|b| b.1).collect::<Vec<_>>().join(", ");
            fail(&format!(
                "{} boards selected ({names}): enable exactly one \
                 (--no-default-features drops the default, board-mps2-an386)",
                many.len()
            ))
        }
    };
    let target = env::var("TARGET").unwrap_or_default();
    if !targets.contains(&target.as_str()) {
        fail(&format!(
            "{feature} builds for {} only, not {target}: pass --target {}",
            targets.join(" / "),
            targets[0]
        ));
    }
    if let Ok(old) = env::var("SF_BOARD") {
        if old != board {
            fail(&format!(
                "SF_BOARD={old} is no longer read: the board is the cargo feature (now {feature})"
            ));
        }
    }

    let src = PathBuf::from("boards").join(board).join("memory.x");
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    if let Err(e) = fs::copy(&src, out.join("memory.x")) {
        fail(&format!("board {board}: {}: {e}", src.display()));
    }
    embed_blob(&out);
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=boards");
    println!("cargo:rerun-if-env-changed=SF_BOARD");
}

fn embed_blob(out: &std::path::Path) {
    let path =
        env::var("SF_BLOB").map(PathBuf::from).unwrap_or_else(|_| PathBuf::from("../models/reacher.sfb"));
    println!("cargo:rerun-if-env-changed=SF_BLOB");
    println!("cargo:rerun-if-changed={}", path.display());
    let bytes = fs::read(&path).unwrap_or_else(|e| fail(&format!("SF_BLOB {}: {e}", path.display())));
    if let Err(e) = fs::write(out.join("model.sfb"), &bytes) {
        fail(&format!("writing the embedded blob: {e}"));
    }
    let (v, r, w) = match sf_infer::Model::from_bytes(&bytes) {
        Ok(m) => {
            let (v, r) = m.folded_len();
            (v, r, m.scratch_width())
        }
        Err(e) => {
            println!(
                "cargo:warning={} does not validate ({e}); the firmware will report it at boot",
                path.display()
            );
            (0, 0, 0)
        }
    };
    let dims = format!(
        "/// Folded int16 weights the blob needs.\npub const FOLD_V: usize = {v};\n\
         /// Folded rows the blob needs.\npub const FOLD_R: usize = {r};\n\
         /// Scratch width the blob needs.\npub const SCRATCH_W: usize = {w};\n"
    );
    if let Err(e) = fs::write(out.join("model_dims.rs"), dims) {
        fail(&format!("writing model_dims.rs: {e}"));
    }
}
