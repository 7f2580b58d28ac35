//! Which quantization stage costs GPI action agreement? Fake-quantizes one stage at a time in
//! f64 (round-to-nearest, the scheme's scales), then dequantizes the real exporter's
//! error-feedback weights, and measures agreement with f32 GPI on the export report's held-out
//! states. Also prints how close the f32 decisions are to ties.
//!
//! `cargo run --release -p sf-train --example quant_ablation` (about 1 min).
#![allow(clippy::too_many_arguments, clippy::needless_range_loop, clippy::unwrap_used)]
use sf_train::deep::policy::{gpi_argmax, SfPolicy};
use sf_train::quant::{export_checkpoint, held_out_states, test_tasks, ExportOptions};

fn fq(x: f64, scale: f64, zp: f64) -> f64 {
    (((x / scale).round() + zp).clamp(-128.0, 127.0) - zp) * scale
}

fn psi_fake(
    p: &SfPolicy,
    obs: &[f64],
    ranges: &[f64],
    act: &[Vec<f64>],
    qin: bool,
    qhid: bool,
    qwt: bool,
    qwh: u8,
) -> Vec<f32> {
    let qw = qwt;
    let mut x: Vec<f64> =
        obs.iter().zip(ranges).map(|(&o, &r)| if qin { fq(o, r / 127.0, 0.0) } else { o }).collect();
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
            y.push(if qhid { fq(v, s, -128.0) } else { v });
        }
        x = y;
    }
    let q8 = |row: &[f64]| -> Vec<f64> {
        let m = row.iter().map(|w| w.abs()).fold(0.0f64, f64::max) / 127.0;
        row.iter().map(|&w| if m > 0.0 { (w / m).round() * m } else { w }).collect()
    };
    let mut out = Vec::new();
    for head in &p.heads {
        let h = head.cols;
        let rows: Vec<Vec<f64>> =
            head.w.chunks_exact(h).map(|r| r.iter().map(|&v| v as f64).collect()).collect();
        let rows: Vec<Vec<f64>> = match qwh {
            0 => rows,
            1 => rows.iter().map(|r| q8(r)).collect(),
            _ => {
                // base per feature k = mean over the 9 actions; delta per (a, k)
                let mut out_rows = rows.clone();
                for k in 0..12 {
                    let base: Vec<f64> =
                        (0..h).map(|i| (0..9).map(|a| rows[a * 12 + k][i]).sum::<f64>() / 9.0).collect();
                    let bq = q8(&base);
                    for a in 0..9 {
                        let delta: Vec<f64> = (0..h).map(|i| rows[a * 12 + k][i] - base[i]).collect();
                        let dq = q8(&delta);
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
    for (name, qi, qh, qw, qwh) in [
        ("none", false, false, false, 0u8),
        ("inputs", true, false, false, 0),
        ("hidden", false, true, false, 0),
        ("w-trunk", false, false, true, 0),
        ("w-head", false, false, false, 1),
        ("w-head-decomp", false, false, false, 2),
        ("all", true, true, true, 1),
        ("all-decomp", true, true, true, 2),
    ] {
        let (mut agree, mut n) = (0, 0);
        for w in test_tasks() {
            for o in &held {
                let f = e.policy.psi(o);
                let q = psi_fake(&e.policy, o, &s.input_ranges, &s.activation_max, qi, qh, qw, qwh);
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
            let mut per_action: Vec<f64> = (0..a)
                .map(|act| {
                    (0..p)
                        .map(|j| {
                            f[(j * a + act) * d..][..d]
                                .iter()
                                .zip(&w)
                                .map(|(x, y)| *x as f64 * y)
                                .sum::<f64>()
                        })
                        .fold(f64::NEG_INFINITY, f64::max)
                })
                .collect();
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
