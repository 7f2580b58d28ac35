//! The committed blobs and golden vectors are exactly what the documented commands rebuild.
//!
//! - `models/reacher.sfb`, `models/reacher.golden.json`:
//!   `sf-train reacher export --run models/reacher-ckpt --out models/reacher.sfb --golden models/reacher.golden.json`
//!   (defaults: `--calib 4096 --seed 0 --w-frac-bits 12 --golden-obs 32`)
//! - `models/reacher-usfa.sfb`, `models/reacher-usfa.golden.json` (the universal kind):
//!   `sf-train reacher export --run models/usfa-ckpt --out models/reacher-usfa.sfb --golden models/reacher-usfa.golden.json`
//!   (the same defaults)
//! - `models/reacher-continuous.sfb`, `models/reacher-continuous.golden.json` (the continuous kind):
//!   `sf-train reacher export --run models/continuous-ckpt --out models/reacher-continuous.sfb --golden models/reacher-continuous.golden.json`
//!   (the same defaults)
//! - `models/seed-example.sfb`: `sf-train tabular export --mdp examples/seed.json --out models/seed-example.sfb`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;

use sf_train::quant::golden::{generate, Golden};
use sf_train::quant::{export_checkpoint, golden_vectors, ExportOptions};

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

#[test]
fn reacher_blob_and_golden_vectors_rebuild_bit_identically() {
    let e = export_checkpoint(&repo("models/reacher-ckpt"), &ExportOptions::default()).unwrap();
    let shipped = std::fs::read(repo("models/reacher.sfb")).unwrap();
    assert_eq!(e.quantized.blob.len(), shipped.len(), "blob length changed");
    assert!(e.quantized.blob == shipped, "rebuilt models/reacher.sfb differs from the committed bytes");
    let golden = golden_vectors(&e, 32, 0).unwrap();
    let stored: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher.golden.json")).unwrap()).unwrap();
    assert_eq!(golden, stored, "rebuilt golden vectors differ from models/reacher.golden.json");
}

#[test]
fn usfa_blob_and_golden_vectors_rebuild_bit_identically() {
    let e = export_checkpoint(&repo("models/usfa-ckpt"), &ExportOptions::default()).unwrap();
    let model = sf_infer::Model::from_bytes(&e.quantized.blob).unwrap();
    assert_eq!(model.kind(), sf_infer::ModelKind::Universal);
    assert_eq!(model.policies(), 5, "GPI over w and the 4 training tasks");
    let shipped = std::fs::read(repo("models/reacher-usfa.sfb")).unwrap();
    assert_eq!(e.quantized.blob.len(), shipped.len(), "blob length changed");
    assert!(e.quantized.blob == shipped, "rebuilt models/reacher-usfa.sfb differs from the committed bytes");
    let golden = golden_vectors(&e, 32, 0).unwrap();
    let stored: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher-usfa.golden.json")).unwrap())
            .unwrap();
    assert_eq!(golden, stored, "rebuilt golden vectors differ from models/reacher-usfa.golden.json");
}

#[test]
fn continuous_blob_and_golden_vectors_rebuild_bit_identically() {
    let e = export_checkpoint(&repo("models/continuous-ckpt"), &ExportOptions::default()).unwrap();
    let model = sf_infer::Model::from_bytes(&e.quantized.blob).unwrap();
    assert_eq!(model.kind(), sf_infer::ModelKind::Continuous);
    assert_eq!(model.policies(), 4, "the 4 training tasks' policies");
    let shipped = std::fs::read(repo("models/reacher-continuous.sfb")).unwrap();
    assert_eq!(e.quantized.blob.len(), shipped.len(), "blob length changed");
    assert!(
        e.quantized.blob == shipped,
        "rebuilt models/reacher-continuous.sfb differs from the committed bytes"
    );
    let golden = golden_vectors(&e, 32, 0).unwrap();
    let stored: Golden = serde_json::from_str(
        &std::fs::read_to_string(repo("models/reacher-continuous.golden.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(golden, stored, "rebuilt golden vectors differ from models/reacher-continuous.golden.json");
}

#[test]
fn golden_vectors_match_sf_infer_on_this_host() {
    for (blob, golden) in [
        ("models/reacher.sfb", "models/reacher.golden.json"),
        ("models/reacher-usfa.sfb", "models/reacher-usfa.golden.json"),
        ("models/reacher-continuous.sfb", "models/reacher-continuous.golden.json"),
    ] {
        golden_vectors_match(blob, golden);
    }
}

fn golden_vectors_match(blob: &str, golden: &str) {
    // Independent of the trainer: only the committed blob, the stored inputs and sf-infer.
    let blob = std::fs::read(repo(blob)).unwrap();
    let stored: Golden = serde_json::from_str(&std::fs::read_to_string(repo(golden)).unwrap()).unwrap();
    assert_eq!(stored.decisions.len(), stored.tasks.len() * stored.observations.len());
    let again = generate(&blob, stored.tasks.clone(), stored.observations.clone()).unwrap();
    assert_eq!(again, stored);
    let model = sf_infer::Model::from_bytes(&blob).unwrap();
    if model.kind() == sf_infer::ModelKind::Continuous {
        // Over a box the two paths' maxima sit where Q is flat, so their actions can differ
        // while their values agree: every folded Q within 0.01 of the unfolded one (the fold's
        // bound itself is checked in sf-infer's tests).
        let lsb = 2f64.powi(-i32::from(model.q_frac_bits()));
        let worst = stored.decisions.iter().map(|d| (d.folded.q() - d.unfolded.q()).abs()).max().unwrap();
        assert!(
            worst as f64 * lsb <= 0.01,
            "folded and unfolded Q differ by {} in value",
            worst as f64 * lsb
        );
        return;
    }
    // The folded and unfolded paths choose the same action on most golden inputs; where they
    // differ the q values are close (the fold bound), which the sf-infer tests check.
    let same = stored.decisions.iter().filter(|d| d.folded.same_action(&d.unfolded)).count();
    assert!(same * 10 >= stored.decisions.len() * 9, "{same} of {}", stored.decisions.len());
}

#[test]
fn seed_example_blob_rebuilds_bit_identically() {
    let mdp = sf_train::tabular::mdp::Mdp::from_file(&repo("examples/seed.json")).unwrap();
    let (blob, _) = sf_train::tabular::export::export_tabular(&mdp).unwrap();
    assert!(
        blob == std::fs::read(repo("models/seed-example.sfb")).unwrap(),
        "models/seed-example.sfb differs"
    );
}

/// Every single-bit flip and every truncation of each shipped blob is rejected, both by
/// `Model::from_bytes` and by `sf-train inspect` (its library entry point, which the CLI calls).
#[test]
fn every_bit_flip_and_truncation_of_the_shipped_blobs_is_rejected() {
    for name in [
        "models/reacher.sfb",
        "models/reacher-usfa.sfb",
        "models/reacher-continuous.sfb",
        "models/seed-example.sfb",
    ] {
        let blob = std::fs::read(repo(name)).unwrap();
        assert!(sf_infer::Model::from_bytes(&blob).is_ok());
        let n = blob.len();
        let accepted: usize = std::thread::scope(|s| {
            let workers: Vec<_> = (0..2)
                .map(|part| {
                    let blob = &blob;
                    s.spawn(move || {
                        let mut b = blob.clone();
                        let mut accepted = 0;
                        for i in (part..n).step_by(2) {
                            for bit in 0..8 {
                                b[i] ^= 1 << bit;
                                accepted += usize::from(sf_infer::Model::from_bytes(&b).is_ok());
                                accepted += usize::from(sf_train::inspect::inspect_bytes("flip", &b).valid);
                                b[i] ^= 1 << bit;
                            }
                        }
                        accepted
                    })
                })
                .collect();
            workers.into_iter().map(|w| w.join().unwrap()).sum()
        });
        assert_eq!(accepted, 0, "{name}: {accepted} corrupted copies accepted");
        for len in 0..n {
            assert!(sf_infer::Model::from_bytes(&blob[..len]).is_err(), "{name} truncated to {len}");
            let r = sf_train::inspect::inspect_bytes("cut", &blob[..len]);
            assert!(!r.valid && r.error.is_some(), "{name} truncated to {len}");
        }
        println!("{name}: {} bit flips and {n} truncations, all rejected", 8 * n);
    }
}
