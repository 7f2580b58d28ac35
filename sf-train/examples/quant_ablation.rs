//! Which quantization stage costs GPI action agreement? Fake-quantizes one stage at a time in
//! f64 (round-to-nearest, the scheme's scales), then dequantizes the real exporter's
//! error-feedback weights, and measures agreement with f32 GPI on the export report's held-out
//! states. Also prints how close the f32 decisions are to ties. Wider variants (int16
//! activations, 12/16-bit heads, a base + delta head split) are simulated the same way.
//!
//! `cargo run --release -p sf-train --example quant_ablation` (about 1 min).
#![allow(clippy::too_many_arguments, clippy::needless_range_loop, clippy::unwrap_used)]
use sf_train::deep::policy::{gpi_argmax, gpi_value, SfPolicy};
use sf_train::quant::{export_checkpoint, held_out_states, test_tasks, ExportOptions};

/// Fake-quantizes to a `bits`-wide signed integer with zero point `zp` (in units of the 8-bit
/// grid: finer grids keep the same range).
fn fq_bits(x: f64, scale8: f64, zp8: f64, bits: u32) -> f64 {
    let k = f64::from(1u32 << (bits - 8));
    let (scale, zp) = (scale8 / k, zp8 * k);
    let (lo, hi) = (-(f64::from(1u32 << (bits - 1))), f64::from(1u32 << (bits - 1)) - 1.0);
    (((x / scale).round() + zp).clamp(lo, hi) - zp) * scale
}

type RowQuant<'a> = dyn Fn(&[f64]) -> Vec<f64> + 'a;

fn psi_fake(
    p: &SfPolicy,
    obs: &[f64],
    ranges: &[f64],
    act: &[Vec<f64>],
    qin: bool,
    qhid: bool,
    qwt: bool,
    qwh: u8,
    act_bits: u32,
) -> Vec<f32> {
    let qw = qwt;
    let mut x: Vec<f64> = obs
        .iter()
        .zip(ranges)
        .map(|(&o, &r)| if qin { fq_bits(o, r / 127.0, 0.0, act_bits) } else { o })
        .collect();
    let wq = |row: &[f32]| -> Vec<f64> {
        let m = row.iter().map(|w| w.abs()).fold(0.0f32, f32::max) as f64 / 127.0;
        row.iter().map(|&w| if qw && m > 0.0 { (w as f64 / m).round() * m } else { w as f64 }).collect()
    };
    for (l, layer) in p.trunks[0].iter().enumerate() {
        let mut y = Vec::new();
        for (r, row) in layer.w.chunks_exact(layer.cols).enumerate() {
            let row = wq(row);
            let v: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() + layer.b[r] as f64;
            let v = v.max(0.0);
            let s = act[0][l] / 255.0;
            y.push(if qhid { fq_bits(v, s, -128.0, act_bits) } else { v });
        }
        x = y;
    }
    // Round to nearest on the grid of step `m`.
    let on_grid = |row: &[f64], m: f64| -> Vec<f64> {
        row.iter().map(|&w| if m > 0.0 { (w / m).round() * m } else { w }).collect()
    };
    let qn = |row: &[f64], bits: i32| -> Vec<f64> {
        on_grid(row, row.iter().map(|w| w.abs()).fold(0.0f64, f64::max) / (2f64.powi(bits - 1) - 1.0))
    };
    let q8 = |row: &[f64]| qn(row, 8);
    let exact = |row: &[f64]| row.to_vec();
    // qwh: 0 exact, 1 int8, 3 int12, 4 int16; 2 base + delta both int8, 5 only the delta int8,
    // 6 only the base int8.
    let (qb, qd): (&RowQuant, &RowQuant) = match qwh {
        5 => (&exact, &q8),
        6 => (&q8, &exact),
        _ => (&q8, &q8),
    };
    let mut out = Vec::new();
    for head in &p.heads {
        let h = head.cols;
        let rows: Vec<Vec<f64>> =
            head.w.chunks_exact(h).map(|r| r.iter().map(|&v| v as f64).collect()).collect();
        let rows: Vec<Vec<f64>> = match qwh {
            0 => rows,
            1 => rows.iter().map(|r| q8(r)).collect(),
            3 => rows.iter().map(|r| qn(r, 12)).collect(),
            7 => {
                // One scale per (policy, feature), shared by its 9 action rows, in the hope that
                // nearly equal rows round alike and their errors cancel in the differences that
                // pick an action. Measured: worse than per-row scales (see the README).
                let mut out_rows = rows.clone();
                for k in 0..12 {
                    let m = (0..9).flat_map(|a| rows[a * 12 + k].iter()).fold(0.0f64, |m, w| m.max(w.abs()))
                        / 127.0;
                    for a in 0..9 {
                        out_rows[a * 12 + k] = on_grid(&rows[a * 12 + k], m);
                    }
                }
                out_rows
            }
            4 => rows.iter().map(|r| qn(r, 16)).collect(),
            _ => {
                // base per feature k = mean over the 9 actions; delta per (a, k)
                let mut out_rows = rows.clone();
                for k in 0..12 {
                    let base: Vec<f64> =
                        (0..h).map(|i| (0..9).map(|a| rows[a * 12 + k][i]).sum::<f64>() / 9.0).collect();
                    let bq = qb(&base);
                    for a in 0..9 {
                        let delta: Vec<f64> = (0..h).map(|i| rows[a * 12 + k][i] - base[i]).collect();
                        let dq = qd(&delta);
                        out_rows[a * 12 + k] = (0..h).map(|i| bq[i] + dq[i]).collect();
                    }
                }
                out_rows
            }
        };
        for (r, row) in rows.iter().enumerate() {
            out.push((row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() + head.b[r] as f64) as f32);
        }
    }
    out
}

fn main() -> anyhow::Result<()> {
    let e = export_checkpoint(std::path::Path::new("models/reacher-ckpt"), &ExportOptions::default())?;
    let held = held_out_states(&e, 2048, 0)?;
    let s = &e.quantized.scheme;
    println!("ranges {:?} act {:?}", s.input_ranges, s.activation_max);
    let (a, d, p) = (9, 12, 4);
    // act_bits 16: TFLite's 16x8 mode (int16 activations, int8 weights).
    for (name, qi, qh, qw, qwh, act_bits) in [
        ("none", false, false, false, 0u8, 8u32),
        ("inputs", true, false, false, 0, 8),
        ("hidden", false, true, false, 0, 8),
        ("inputs16", true, false, false, 0, 16),
        ("hidden16", false, true, false, 0, 16),
        ("w-trunk", false, false, true, 0, 8),
        ("w-head", false, false, false, 1, 8),
        ("w-head-decomp", false, false, false, 2, 8),
        ("w-all-decomp", false, false, true, 2, 8),
        ("w-head-delta-only", false, false, false, 5, 8),
        ("w-head-base-only", false, false, false, 6, 8),
        ("w-head12", false, false, false, 3, 8),
        ("w-head-group-scale", false, false, false, 7, 8),
        ("all-group-scale", true, true, true, 7, 8),
        ("w-head16", false, false, false, 4, 8),
        ("16x8-head16", true, true, true, 4, 16),
        ("all", true, true, true, 1, 8),
        ("all-decomp", true, true, true, 2, 8),
        ("all-16x8", true, true, true, 1, 16),
        ("all-16x8-decomp", true, true, true, 2, 16),
    ] {
        let (mut agree, mut n) = (0, 0);
        for w in test_tasks() {
            for o in &held {
                let f = e.policy.psi(o);
                let q = psi_fake(&e.policy, o, &s.input_ranges, &s.activation_max, qi, qh, qw, qwh, act_bits);
                let b = gpi_argmax(&f, a, d, &w, 0..p);
                let c = gpi_argmax(&q, a, d, &w, 0..p);
                agree += usize::from(b.1 == c.1);
                n += 1;
            }
        }
        println!("{name:>8}: agreement {:.2} %", 100.0 * agree as f64 / n as f64);
    }
    for (name, h, t) in [("gptq heads", true, false), ("gptq trunk", false, true), ("gptq both", true, true)]
    {
        let dq = dequantized(&e, h, t);
        let (mut agree, mut n) = (0, 0);
        for w in test_tasks() {
            for o in &held {
                let b = gpi_argmax(&e.policy.psi(o), a, d, &w, 0..p);
                let c = gpi_argmax(&dq.psi(o), a, d, &w, 0..p);
                agree += usize::from(b.1 == c.1);
                n += 1;
            }
        }
        println!("{name:>12}: agreement {:.2} %", 100.0 * agree as f64 / n as f64);
    }
    // How close are the f32 decisions to ties? Gap between the best and second-best action.
    let mut small = [0usize; 4];
    let mut n = 0;
    for w in test_tasks() {
        for o in &held {
            let f = e.policy.psi(o);
            let mut per_action: Vec<f64> = (0..a).map(|act| gpi_value(&f, a, d, &w, 0..p, act)).collect();
            per_action.sort_by(|x, y| y.partial_cmp(x).unwrap());
            let gap = per_action[0] - per_action[1];
            for (i, t) in [0.001, 0.01, 0.03, 0.1].iter().enumerate() {
                if gap < *t {
                    small[i] += 1;
                }
            }
            n += 1;
        }
    }
    println!("f32 action gap < 0.001/0.01/0.03/0.1: {:?} of {n}", small);
    Ok(())
}

/// The exported spec's weights, dequantized back to f32 (the GPTQ-rounded weights), with every
/// activation kept real: isolates the weight rounding of the real exporter.
#[allow(dead_code)]
pub fn dequantized(e: &sf_train::quant::Exported, heads: bool, trunk: bool) -> SfPolicy {
    use sf_infer::quantize::multiplier_value;
    let s = &e.quantized.scheme;
    let spec = &e.quantized.spec;
    let mut p = e.policy.clone();
    let mut in_scales: Vec<f64> = s.input_ranges.iter().map(|r| r / 127.0).collect();
    for (l, layer) in p.trunks[0].iter_mut().enumerate() {
        let out_scale = s.activation_max[0][l].max(1e-6) / 255.0;
        let d = &spec.trunks[0][l].dense;
        if trunk {
            for r in 0..layer.b.len() {
                let s_acc = multiplier_value(d.multiplier[r], d.shift[r]) * out_scale;
                for i in 0..layer.cols {
                    layer.w[r * layer.cols + i] =
                        (f64::from(d.weights[r * layer.cols + i]) * s_acc / in_scales[i]) as f32;
                }
            }
        }
        in_scales = vec![out_scale; layer.b.len()];
    }
    if heads {
        let unit = 2f64.powi(i32::from(s.psi_frac_bits));
        for (j, head) in p.heads.iter_mut().enumerate() {
            let d = &spec.heads[j];
            for r in 0..head.b.len() {
                let s_acc = multiplier_value(d.multiplier[r], d.shift[r]) / unit;
                for i in 0..head.cols {
                    head.w[r * head.cols + i] =
                        (f64::from(d.weights[r * head.cols + i]) * s_acc / in_scales[i]) as f32;
                }
            }
        }
    }
    p
}
