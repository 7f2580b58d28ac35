//! Feature `f32-baseline`: a plain f32 implementation of the embedded blob's network, built for
//! the same core, so that `bench/mcu.sh` can compare the int8 decision against float in the
//! same run.
//!
//! The network is the f32 checkpoint the blob was quantized from (build.rs checks the shapes
//! against the blob and writes its weights into flash as `f32_net.rs`). A decision computes
//! what the unfolded int8 path ([`Model::gpi`]) computes, with the same multiply-accumulates:
//!
//! ```text
//! x = obs / 2^obs_frac_bits                          f32, per input
//! h = relu(b + W h)                                  each trunk layer, row-major [out][in]
//! ψ_j(a, k) = b + W_j h                              every head row, row a·d + k
//! Q_j(a) = Σ_k ψ_j(a, k) · w_k,  w = w_raw / 2^w_frac_bits
//! ```
//!
//! then the GPI argmax, ties to the lowest action, then the lowest policy. Straight loops,
//! no tricks: it is the baseline. On thumbv7em-none-eabihf every multiply and add is an FPU
//! instruction.

use sf_infer::error::Dim;
use sf_infer::{Decision, Error, Input, Model, Task};

/// One dense layer in flash: `y_r = b_r + Σ_i w[r·inputs + i] · x_i`, `b.len()` rows.
pub struct Layer {
    w: &'static [f32],
    b: &'static [f32],
    inputs: usize,
}

// INPUTS, ACTIONS, FEATURES, WIDTH, TRUNK, HEADS (build.rs, from the f32 checkpoint).
include!(concat!(env!("OUT_DIR"), "/f32_net.rs"));

/// `2^bits` (exact in f32 for the at most 30 fractional bits of a blob's Q values).
fn pow2(bits: u8) -> f32 {
    (1u32 << bits.min(31)) as f32
}

/// The GPI decision of the f32 network for `input` and `task`, with `q` converted to the raw
/// fixed point of `model` (`Q · 2^q_frac_bits`, saturated to `i64`).
pub fn gpi(model: &Model<'_>, input: Input<'_>, task: Option<&Task>) -> Result<Decision, Error> {
    let (Input::Observation(obs), Some(obs_frac_bits)) = (input, model.obs_frac_bits()) else {
        return Err(Error::WrongInputKind);
    };
    let task = task.ok_or(Error::NoTask)?;
    if obs.len() != INPUTS {
        return Err(Error::InputLengthMismatch);
    }
    if task.len() != FEATURES {
        return Err(Error::TaskLengthMismatch);
    }
    let mut w = [0.0f32; FEATURES];
    let w_scale = 1.0 / pow2(model.w_frac_bits());
    for (dst, &raw) in w.iter_mut().zip(task.w()) {
        *dst = f32::from(raw) * w_scale;
    }

    // The trunk, ping-ponging between two activation buffers.
    let (mut a, mut b) = ([0.0f32; WIDTH], [0.0f32; WIDTH]);
    let (mut src, mut dst) = (&mut a, &mut b);
    let obs_scale = 1.0 / pow2(obs_frac_bits);
    for (x, &raw) in src.iter_mut().zip(obs) {
        *x = f32::from(raw) * obs_scale;
    }
    let mut len = INPUTS;
    for layer in &TRUNK {
        let x = &src[..len];
        for ((y, row), &bias) in dst.iter_mut().zip(layer.w.chunks_exact(layer.inputs)).zip(layer.b) {
            let mut acc = bias;
            for (&wi, &xi) in row.iter().zip(x) {
                acc += wi * xi;
            }
            *y = if acc > 0.0 { acc } else { 0.0 };
        }
        len = layer.b.len();
        core::mem::swap(&mut src, &mut dst);
    }
    let h = &src[..len];

    // Every ψ row of every head, each dotted with w as soon as it is computed.
    let mut best: Option<(u8, u8, f32)> = None;
    for (policy, head) in HEADS.iter().enumerate() {
        let rows = head.w.chunks_exact(head.inputs * FEATURES).zip(head.b.chunks_exact(FEATURES));
        for (action, (psi_w, psi_b)) in rows.take(ACTIONS).enumerate() {
            let mut q = 0.0f32;
            for ((row, &bias), &wk) in psi_w.chunks_exact(head.inputs).zip(psi_b).zip(&w) {
                let mut psi = bias;
                for (&wi, &hi) in row.iter().zip(h) {
                    psi += wi * hi;
                }
                q += psi * wk;
            }
            let better = match best {
                None => true,
                Some((_, best_action, best_q)) => q > best_q || (q == best_q && (action as u8) < best_action),
            };
            if better {
                best = Some((policy as u8, action as u8, q));
            }
        }
    }
    let (policy, action, q) = best.ok_or(Error::ZeroDimension(Dim::Policies))?;
    // `as` saturates (and maps NaN to 0).
    let q = (q * pow2(model.q_frac_bits())) as i64;
    Ok(Decision { action, policy, q })
}
