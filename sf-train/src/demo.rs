//! The main job on built-in defaults.
//!
//! Currently: the seed's one-hot example, quantized into a tabular blob and evaluated by
//! `sf-infer` exactly as the firmware will, and the tabular GPI check on the seed's MDP
//! (`examples/seed.json`, built in). Later issues extend it to train → quantize → export → HIL.

use sf_infer::quantize::{frac_bits_for, from_fixed, to_fixed_i16};
use sf_infer::writer::{write_tabular, TabularSpec};
use sf_infer::{Input, Model, Scratch};

use crate::tabular::eval::evaluate_sf;
use crate::tabular::export::{export_tabular, ExportReport};
use crate::tabular::mdp::{dot, Mdp};
use crate::tabular::transfer::{gpi_exact, train_sources, GpiOutput};

/// The seed's example MDP, as shipped in `examples/seed.json`.
pub const SEED_MDP_JSON: &str = include_str!("../../examples/seed.json");

/// The tabular part of the demo on the seed MDP.
#[derive(Debug, Clone)]
pub struct SeedMdpReport {
    /// Exact ψ(s1, a1) of the first training policy (the seed trajectory's policy).
    pub psi_s1a1: Vec<f64>,
    /// `ψ(s1,a1)·w` for the seed's w: 11.6273.
    pub q_s1a1: f64,
    /// Exact GPI transfer to the test tasks.
    pub gpi: GpiOutput,
    /// The quantized export and its check.
    pub export: ExportReport,
}

/// Exact SFs, GPI with its bound, and export, on the seed MDP.
pub fn seed_mdp() -> anyhow::Result<SeedMdpReport> {
    let mdp = Mdp::from_json_str(SEED_MDP_JSON)?;
    let sources = train_sources(&mdp)?;
    let psi = evaluate_sf(&mdp, &sources[0].policy)?;
    let psi_s1a1 = psi[..mdp.features].to_vec();
    let q_s1a1 = dot(&psi_s1a1, &SEED_W);
    let (_, export) = export_tabular(&mdp)?;
    Ok(SeedMdpReport { psi_s1a1, q_s1a1, gpi: gpi_exact(&mdp)?, export })
}

/// ψ(s1, a1) from the seed, in its lexicographic order of (s, a).
pub const SEED_PSI: [f64; 6] = [1.0, 0.73, 0.9, 0.0, 0.0, 1.47];
/// The seed's task weights.
pub const SEED_W: [f64; 6] = [2.0, 1.0, 5.0, 0.0, 0.0, 3.0];

/// What the seed example produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedReport {
    /// `ψ·w` in f64.
    pub q_f64: f64,
    /// `ψ·w` from `sf-infer`'s fixed point.
    pub q_fixed: f64,
    /// The documented bound on `|q_fixed − q_f64|`.
    pub bound: f64,
    /// Size of the blob in bytes.
    pub blob_bytes: usize,
}

/// Runs the seed's one-hot example: ψ(s1,a1)·w = 11.64.
pub fn seed_one_hot() -> Result<SeedReport, sf_infer::Error> {
    let fp = frac_bits_for(SEED_PSI.iter().fold(0.0, |m, x| f64::max(m, x.abs())));
    let fw = frac_bits_for(SEED_W.iter().fold(0.0, |m, x| f64::max(m, x.abs())));
    // One policy over the seed's 3 states × 2 actions; one-hot features give d = 6.
    let mut psi = vec![0i16; 3 * 2 * 6];
    for (dst, &x) in psi.iter_mut().zip(&SEED_PSI) {
        *dst = to_fixed_i16(x, fp)?;
    }
    let spec = TabularSpec {
        policies: 1,
        states: 3,
        actions: 2,
        features: 6,
        psi_frac_bits: fp,
        w_frac_bits: fw,
        psi,
    };
    let blob = write_tabular(&spec)?;
    let model = Model::from_bytes(&blob)?;
    let w: Vec<i16> = SEED_W.iter().map(|&x| to_fixed_i16(x, fw)).collect::<Result<_, _>>()?;
    let task = model.task(&w)?;
    let mut q = [0i64; 2];
    model.q_values(0, Input::State(0), &task, &mut Scratch::<0>::new(), &mut q)?;
    let (ep, ew) = (2f64.powi(-i32::from(fp) - 1), 2f64.powi(-i32::from(fw) - 1));
    let bound =
        SEED_PSI.iter().zip(&w).map(|(p, &wk)| from_fixed(wk.into(), fw).abs() * ep + p.abs() * ew).sum();
    Ok(SeedReport {
        q_f64: SEED_PSI.iter().zip(&SEED_W).map(|(p, w)| p * w).sum(),
        q_fixed: from_fixed(q[0], model.q_frac_bits()),
        bound,
        blob_bytes: blob.len(),
    })
}
