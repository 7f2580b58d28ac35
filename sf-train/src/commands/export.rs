//! `sf-train export` and `sf-train inspect`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use sf_train::quant::ptq::PtqOptions;
use sf_train::quant::{export_checkpoint, export_report, golden_vectors, ExportOptions};

/// Options of `export` beyond the checkpoint and the output.
pub struct ExportArgs {
    pub calib: usize,
    pub seed: u64,
    pub w_frac_bits: u8,
    pub report: bool,
    pub json: bool,
    pub held_out: usize,
    pub episodes: usize,
    pub golden: Option<PathBuf>,
    pub golden_obs: usize,
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader never sees a
/// half-written blob.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}

pub fn export(checkpoint: &Path, out: &Path, a: &ExportArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(a.calib > 0, "--calib must be at least 1");
    let opts = ExportOptions {
        calib: a.calib,
        seed: a.seed,
        ptq: PtqOptions { w_frac_bits: a.w_frac_bits, ..PtqOptions::default() },
    };
    let e = export_checkpoint(checkpoint, &opts)?;
    write_atomic(out, &e.quantized.blob)?;
    let s = &e.quantized.scheme;
    if !a.json {
        println!(
            "wrote {} ({} bytes): int8 MLP, obs Q.{}, ψ Q.{}, w Q.{}, calibrated on {} states",
            out.display(),
            e.quantized.blob.len(),
            s.obs_frac_bits,
            s.psi_frac_bits,
            s.w_frac_bits,
            s.calib_states
        );
    }
    if let Some(path) = &a.golden {
        let g = golden_vectors(&e, a.golden_obs, a.seed)?;
        write_atomic(path, serde_json::to_string_pretty(&g)?.as_bytes())?;
        if !a.json {
            println!("wrote {} ({} decisions)", path.display(), g.decisions.len());
        }
    }
    if !(a.report || a.json) {
        return Ok(ExitCode::SUCCESS);
    }
    let r = export_report(&e, a.held_out, a.episodes, a.seed)?;
    if a.json {
        let mut v = serde_json::to_value(&r)?;
        v["scheme"] = serde_json::to_value(s)?;
        v["blob"] = serde_json::json!({ "path": out.display().to_string(), "bytes": e.quantized.blob.len() });
        println!("{v}");
    } else {
        println!(
            "quantization report on {} held-out states (test-task rollouts, not calibration):",
            r.held_out_states
        );
        println!(
            "  ε = max |Q_f32 − Q_int8| = {:.4}  (mean {:.4}; unfolded max {:.4}, folded max {:.4})",
            r.eps_max, r.eps_mean, r.eps_max_unfolded, r.eps_max_folded
        );
        println!(
            "  GPI action agreement: {:.2} % folded, {:.2} % unfolded  (goal ≥ 98 %)",
            100.0 * r.action_agreement,
            100.0 * r.action_agreement_unfolded
        );
        println!(
            "  {:.1} % of f32 decisions are near-ties (best − second < 0.001); agreement on the rest {:.2} %",
            100.0 * r.near_tie_fraction,
            100.0 * r.action_agreement_beyond_ties
        );
        println!(
            "  f32 GPI value given up by the int8 action: mean {:.5}, max {:.4}",
            r.action_regret_mean, r.action_regret_max
        );
        println!("  return on the 8 test tasks, {} greedy episodes each: f32 {:.2}, int8 {:.2}, ratio {:.4}  (goal ≥ 0.99)",
            r.episodes, r.return_f32, r.return_int8, r.return_ratio);
        println!("  bound 2/(1−γ)·(φ_max·min_j‖w−w_j‖ + ε), φ_max = {:.3}, γ = {}:", r.phi_max, r.gamma);
        for (b, t) in r.bounds.iter().zip(&r.returns) {
            let k = b.w.iter().position(|&x| x != 0.0).unwrap_or(0);
            println!(
                "    target {k:>2}: min distance {:.3}, bound {:.2}; return f32 {:.2} int8 {:.2}",
                b.min_distance, b.bound, t.f32, t.int8
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub fn inspect(files: &[PathBuf], json: bool) -> anyhow::Result<ExitCode> {
    let reports: Vec<_> = files.iter().map(|f| sf_train::inspect::inspect_file(f)).collect();
    if json {
        println!("{}", serde_json::json!({ "files": reports }));
    } else {
        for r in &reports {
            print!("{}", sf_train::inspect::render(r));
        }
    }
    Ok(if reports.iter().all(|r| r.valid) { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
