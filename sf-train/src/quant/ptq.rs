//! Post-training quantization: f32 SF network → int8 `sf-infer` MLP blob.
//!
//! The scheme follows the TFLite int8 quantization spec
//! (<https://www.tensorflow.org/lite/performance/quantization_spec>) where it applies:
//! - **weights**: int8, symmetric (zero point 0), one scale per output channel (row),
//!   `s_w[r] = max_i |W'[r][i]| / 127`;
//! - **biases**: int32 in units of the accumulator scale (`input scale × s_w[r]`), zero point 0;
//! - **activations**: int8, one scale and zero point per tensor, from the min/max seen on the
//!   calibration states. After a ReLU the minimum is 0, so the zero point is −128 and
//!   `s = max / 255`;
//! - **requantization**: `M = s_acc / s_out` as a Q31 multiplier and a shift
//!   (`QuantizeMultiplier`), applied with `MultiplyByQuantizedMultiplier`.
//!
//! Where it departs, and why:
//! - **Inputs**: the observation arrives as int16 Q-format (`obs_frac_bits`) and is mapped to
//!   int8 per element with its own symmetric scale `s_i = r_i / 127`, from the documented
//!   observation ranges: `[−1, 1]` for cos/sin, and ±(headroom × the largest |θ̇| seen during
//!   calibration) for the rates. Per-element input scales are folded into the first layer's
//!   weights (`W' = W · diag(s)`) before the per-row weight scale is chosen.
//! - **ψ heads** output int16 Q-format with `psi_frac_bits` chosen from the largest |ψ| seen
//!   during calibration (× headroom), not int8: ψ·w then needs no further scale, and int8 ψ
//!   would cost 5 bits of Q precision for no flash saving. The head weights are int8, or int16
//!   with `head_bits = Sixteen` (`export --head-bits 16`).
//! - **Bias range**: if `b / s_acc` would exceed `2^30` (the blob limit that keeps the int32
//!   accumulator from overflowing), the row scale is raised to `|b| / 2^30` instead.

use serde::Serialize;
use sf_infer::continuous::ActionBasis;
use sf_infer::mlp::{HeadBits, InputQuant, TrunkLayout};
use sf_infer::quantize::{frac_bits_for, quantize_multiplier};
use sf_infer::writer::{
    write_continuous, write_mlp, write_universal, DenseSpec, HiddenSpec, MlpSpec, UniversalSpec,
};

use crate::deep::config::{ActionSpace, Layout};
use crate::deep::policy::{DenseF32, SfPolicy};
use crate::reacher::env::Observation;

/// Options of the quantizer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PtqOptions {
    /// Fractional bits of the task weights w in the blob (w must lie within ±2^(15−f)).
    pub w_frac_bits: u8,
    /// Multiplies the calibrated rate and ψ ranges, so states slightly beyond calibration do not
    /// saturate.
    pub headroom: f64,
    /// Round weights with calibration-driven error feedback (GPTQ) instead of to nearest.
    pub error_feedback: bool,
    /// Width of the ψ-head weights: 8 (every board) or 16 (a larger blob, for boards with the
    /// flash; the trunk stays int8).
    pub head_bits: HeadBits,
}

impl Default for PtqOptions {
    /// w in Q3.12 (|w| < 8), 25 % headroom, error-feedback rounding, int8 heads.
    fn default() -> Self {
        PtqOptions { w_frac_bits: 12, headroom: 1.25, error_feedback: true, head_bits: HeadBits::Eight }
    }
}

/// The scales the quantizer chose, for the report and for `inspect`.
#[derive(Debug, Clone, Serialize)]
pub struct Scheme {
    /// Fractional bits of the int16 observation.
    pub obs_frac_bits: u8,
    /// Fractional bits of ψ.
    pub psi_frac_bits: u8,
    /// Fractional bits of w.
    pub w_frac_bits: u8,
    /// Symmetric real range ±r of each input.
    pub input_ranges: Vec<f64>,
    /// Largest post-ReLU activation per trunk and layer on the calibration states.
    pub activation_max: Vec<Vec<f64>>,
    /// Largest |ψ| on the calibration states.
    pub psi_abs_max: f64,
    /// Number of calibration states.
    pub calib_states: usize,
}

/// A quantized network: the spec, its blob and the scheme.
#[derive(Debug, Clone)]
pub struct Quantized {
    /// The integer network; for a universal blob, the equivalent one-policy MLP on `[obs; z]`
    /// ([`UniversalSpec::as_mlp`]).
    pub spec: MlpSpec,
    /// The validated blob bytes.
    pub blob: Vec<u8>,
    /// The chosen scales.
    pub scheme: Scheme,
}

/// Indices of the observation that are angular rates (the rest are cos/sin in [−1, 1]).
const RATE_INPUTS: [usize; 2] = [4, 5];

/// Quantizes `policy` with activation ranges from `calib`.
pub fn quantize(policy: &SfPolicy, calib: &[Observation], opts: &PtqOptions) -> anyhow::Result<Quantized> {
    anyhow::ensure!(!calib.is_empty(), "calibration needs at least one state (--calib)");
    anyhow::ensure!(opts.headroom >= 1.0 && opts.headroom.is_finite(), "headroom must be ≥ 1");
    anyhow::ensure!(opts.w_frac_bits <= 15, "w_frac_bits must be in 0..=15");
    check_finite(policy)?;
    let shape = &policy.shape;
    anyhow::ensure!(
        shape.inputs == calib[0].len(),
        "network takes {} inputs, observations have 6",
        shape.inputs
    );

    // Observation ranges.
    let mut input_ranges = vec![1.0; shape.inputs];
    for &i in &RATE_INPUTS {
        let seen = calib.iter().map(|o| o[i].abs()).fold(0.0, f64::max);
        input_ranges[i] = (seen * opts.headroom).max(1.0);
    }
    let obs_frac_bits = frac_bits_for(input_ranges.iter().copied().fold(0.0, f64::max));
    let xs: Vec<Vec<f32>> = calib.iter().map(|o| o.iter().map(|&v| v as f32).collect()).collect();
    let units = vec![obs_frac_bits; shape.inputs];
    let (spec, scheme) = quantize_inputs(policy, &xs, input_ranges, &units, obs_frac_bits, opts)?;
    // A continuous network is the same MLP, its head rows ψ's coefficients in the action basis.
    let blob = match shape.action_space {
        ActionSpace::Discrete => write_mlp(&spec),
        ActionSpace::Continuous => write_continuous(&spec, ActionBasis::Quadratic2),
    }
    .map_err(|e| anyhow::anyhow!("the quantized network does not form a valid blob: {e}"))?;
    Ok(Quantized { spec, blob, scheme: Scheme { calib_states: calib.len(), ..scheme } })
}

/// The task-input range of a universal network: D_z draws unit vectors and one-hots, so every
/// |z_k| ≤ 1 (`deep::usfa`); a task w with a larger weight saturates its task input.
pub const TASK_INPUT_RANGE: f64 = 1.0;

/// Quantizes a universal network ψ(s, a, z) (USFA) into a universal blob whose fixed candidates
/// are `sources` (the training tasks). Calibration inputs are `[obs; z]` for every state of
/// `calib` and every z of `calib_z`; the observation ranges are those of [`quantize`], every
/// task input has range ±[`TASK_INPUT_RANGE`] and arrives in the w format (`w_frac_bits`). The
/// first layer's per-row weight scale is chosen from all its columns, observation and task,
/// as for any layer; the task columns are then stored apart ([`UniversalSpec::from_mlp`]).
pub fn quantize_universal(
    policy: &SfPolicy,
    calib: &[Observation],
    calib_z: &[Vec<f64>],
    sources: &[Vec<f64>],
    opts: &PtqOptions,
) -> anyhow::Result<Quantized> {
    anyhow::ensure!(!calib.is_empty() && !calib_z.is_empty(), "calibration needs states and task vectors");
    anyhow::ensure!(opts.headroom >= 1.0 && opts.headroom.is_finite(), "headroom must be ≥ 1");
    anyhow::ensure!(opts.w_frac_bits <= 15, "w_frac_bits must be in 0..=15");
    anyhow::ensure!(opts.head_bits == HeadBits::Eight, "a universal blob has int8 heads only");
    check_finite(policy)?;
    let shape = &policy.shape;
    let (n, d) = (calib[0].len(), shape.task_inputs);
    anyhow::ensure!(
        shape.is_universal() && shape.inputs == n + d && d == shape.features,
        "a universal blob needs a network on [observation; z] with z of the features' length"
    );
    let mut input_ranges = vec![1.0; n];
    for &i in &RATE_INPUTS {
        let seen = calib.iter().map(|o| o[i].abs()).fold(0.0, f64::max);
        input_ranges[i] = (seen * opts.headroom).max(1.0);
    }
    let obs_frac_bits = frac_bits_for(input_ranges.iter().copied().fold(0.0, f64::max));
    input_ranges.extend(std::iter::repeat_n(TASK_INPUT_RANGE, d));
    let mut units = vec![obs_frac_bits; n];
    units.extend(std::iter::repeat_n(opts.w_frac_bits, d));
    let xs: Vec<Vec<f32>> = calib
        .iter()
        .flat_map(|o| calib_z.iter().map(move |z| o.iter().chain(z).map(|&v| v as f32).collect()))
        .collect();
    let (spec, scheme) = quantize_inputs(policy, &xs, input_ranges, &units, obs_frac_bits, opts)?;
    let fixed =
        sources.iter().map(|w| super::w_fixed(w, opts.w_frac_bits)).collect::<anyhow::Result<Vec<_>>>()?;
    let universal = UniversalSpec::from_mlp(&spec, fixed)
        .map_err(|e| anyhow::anyhow!("splitting the task columns off: {e}"))?;
    let blob = write_universal(&universal)
        .map_err(|e| anyhow::anyhow!("the quantized network does not form a valid blob: {e}"))?;
    Ok(Quantized { spec, blob, scheme: Scheme { calib_states: calib.len(), ..scheme } })
}

/// The quantizer proper: the network on calibration inputs `xs` (full input vectors), input i
/// with real range ±`input_ranges[i]` arriving as int16 with `input_frac[i]` fractional bits.
fn quantize_inputs(
    policy: &SfPolicy,
    xs: &[Vec<f32>],
    input_ranges: Vec<f64>,
    input_frac: &[u8],
    obs_frac_bits: u8,
    opts: &PtqOptions,
) -> anyhow::Result<(MlpSpec, Scheme)> {
    let shape = &policy.shape;
    // Activation ranges per trunk and layer, and the ψ range, on the calibration states.
    let trunks = shape.trunks();
    let mut activation_max = vec![vec![0.0f64; shape.hidden.len()]; trunks];
    let mut psi_abs_max = 0.0f64;
    // inputs[t][l]: the calibration inputs of layer l of trunk t (l = hidden.len(): the heads).
    let mut inputs: Vec<Vec<Vec<Vec<f32>>>> =
        vec![vec![Vec::with_capacity(xs.len()); shape.hidden.len() + 1]; trunks];
    let mut psi = Vec::new();
    for x in xs {
        for (t, layers) in policy.trunks.iter().enumerate() {
            let (mut a, mut b) = (x.clone(), Vec::new());
            for (l, layer) in layers.iter().enumerate() {
                inputs[t][l].push(a.clone());
                layer.apply(&a, true, &mut b);
                let m = b.iter().copied().fold(0.0f32, f32::max);
                activation_max[t][l] = activation_max[t][l].max(f64::from(m));
                std::mem::swap(&mut a, &mut b);
            }
            inputs[t][layers.len()].push(a);
        }
        // ψ of every head from its trunk's output (what `SfPolicy::psi` computes).
        for (j, head) in policy.heads.iter().enumerate() {
            let t = if trunks == 1 { 0 } else { j };
            if let Some(h) = inputs[t][shape.hidden.len()].last() {
                head.apply(h, false, &mut psi);
                let m = psi.iter().map(|p| p.abs()).fold(0.0f32, f32::max);
                psi_abs_max = psi_abs_max.max(f64::from(m));
            }
        }
    }
    anyhow::ensure!(psi_abs_max.is_finite(), "the network's ψ is not finite on the calibration states");
    let psi_frac_bits = frac_bits_for(psi_abs_max * opts.headroom);

    let input_quant = input_ranges
        .iter()
        .enumerate()
        .map(|(i, &r)| {
            let (multiplier, shift) = multiplier(2f64.powi(-i32::from(input_frac[i])) * 127.0 / r, || {
                format!("input {i} quantizer")
            })?;
            Ok(InputQuant { multiplier, shift, zero_point: 0 })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    // Trunks: each layer's input scale per element, then its output scale.
    let mut trunk_specs = Vec::with_capacity(trunks);
    let mut last_scales = Vec::with_capacity(trunks);
    for (t, layers) in policy.trunks.iter().enumerate() {
        let mut in_scales: Vec<f64> = input_ranges.iter().map(|r| r / 127.0).collect();
        let mut hidden = Vec::with_capacity(layers.len());
        for (l, layer) in layers.iter().enumerate() {
            let out_scale = activation_max[t][l].max(1e-6) / 255.0;
            let dense = quantize_dense(
                layer,
                &in_scales,
                &inputs[t][l],
                opts.error_feedback,
                WEIGHT_MAX_I8,
                |_| 1.0 / out_scale,
                &format!("trunk{t}.{l}"),
            )?;
            hidden.push(HiddenSpec { dense, output_zero_point: -128 });
            in_scales = vec![out_scale; layer.b.len()];
        }
        trunk_specs.push(hidden);
        last_scales.push(in_scales);
    }

    // Heads: ψ in Q.psi_frac_bits, so M = s_acc · 2^psi_frac_bits.
    let psi_unit = 2f64.powi(i32::from(psi_frac_bits));
    let head_max = match opts.head_bits {
        HeadBits::Eight => WEIGHT_MAX_I8,
        HeadBits::Sixteen => f64::from(i16::MAX),
    };
    let heads = policy
        .heads
        .iter()
        .enumerate()
        .map(|(j, head)| {
            let t = if trunks == 1 { 0 } else { j };
            let x = &inputs[t][shape.hidden.len()];
            let name = format!("head{j}");
            quantize_dense(head, &last_scales[t], x, opts.error_feedback, head_max, |_| psi_unit, &name)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let spec = MlpSpec {
        policies: shape.policies,
        actions: shape.actions,
        features: shape.features,
        layout: match shape.layout {
            Layout::Shared => TrunkLayout::Shared,
            Layout::PerPolicy => TrunkLayout::PerPolicy,
        },
        obs_frac_bits,
        psi_frac_bits,
        w_frac_bits: opts.w_frac_bits,
        input_quant,
        trunks: trunk_specs,
        heads,
        head_bits: opts.head_bits,
    };
    let scheme = Scheme {
        obs_frac_bits,
        psi_frac_bits,
        w_frac_bits: opts.w_frac_bits,
        input_ranges,
        activation_max,
        psi_abs_max,
        calib_states: xs.len(),
    };
    Ok((spec, scheme))
}

/// The largest int8 weight magnitude (symmetric: −128 is never used).
const WEIGHT_MAX_I8: f64 = 127.0;

/// One dense block: `W' = W·diag(in_scales)`, per-row symmetric weights in `±q_max` (127 for
/// int8, 32767 for int16), bias in accumulator units, and `M_r = s_acc[r] · out_unit(r)` where
/// `out_unit` converts reals to output LSBs.
fn quantize_dense(
    layer: &DenseF32,
    in_scales: &[f64],
    calib_inputs: &[Vec<f32>],
    error_feedback: bool,
    q_max: f64,
    out_unit: impl Fn(usize) -> f64,
    name: &str,
) -> anyhow::Result<DenseSpec> {
    let rows = layer.b.len();
    let cols = layer.cols;
    anyhow::ensure!(in_scales.len() == cols, "{name}: {cols} inputs but {} input scales", in_scales.len());
    let feedback = if error_feedback { Some(ErrorFeedback::new(calib_inputs, in_scales)?) } else { None };
    let mut out = DenseSpec::default();
    for r in 0..rows {
        let row: Vec<f64> =
            layer.w[r * cols..(r + 1) * cols].iter().zip(in_scales).map(|(&w, s)| f64::from(w) * s).collect();
        let b = f64::from(layer.b[r]);
        let w_max = row.iter().map(|w| w.abs()).fold(0.0, f64::max);
        let bias_limit = f64::from(sf_infer::fixed::BIAS_LIMIT);
        // The accumulator scale: weights use the whole range, unless the bias would overflow.
        let mut s_acc = (w_max / q_max).max(b.abs() / bias_limit);
        if s_acc == 0.0 {
            s_acc = 1e-9;
        }
        match &feedback {
            Some(f) => out.weights.extend(f.round_row(&row, s_acc, q_max)),
            None => out.weights.extend(row.iter().map(|w| (w / s_acc).round().clamp(-q_max, q_max) as i16)),
        }
        out.bias.push((b / s_acc).round().clamp(-bias_limit, bias_limit) as i32);
        let (m, s) = multiplier(s_acc * out_unit(r), || format!("{name} row {r}"))?;
        out.multiplier.push(m);
        out.shift.push(s);
    }
    Ok(out)
}

/// Error-feedback rounding of a row (the GPTQ / optimal-brain-quantization update, Frantar et
/// al. 2022): weights are rounded one input at a time, and each rounding error is pushed onto
/// the not-yet-rounded weights in proportion to how the calibration inputs correlate, so the
/// row's *output* on calibration data moves as little as possible. Plain rounding minimises
/// each weight's error instead, which for the ψ heads loses the small differences between
/// actions that GPI compares.
struct ErrorFeedback {
    /// Upper Cholesky factor `U` of `H⁻¹`, `H = E[x̃ x̃ᵀ] + λI` in the integer input domain.
    u: nalgebra::DMatrix<f64>,
}

impl ErrorFeedback {
    fn new(inputs: &[Vec<f32>], in_scales: &[f64]) -> anyhow::Result<ErrorFeedback> {
        let n = in_scales.len();
        let mut h = nalgebra::DMatrix::<f64>::zeros(n, n);
        for x in inputs {
            let xs: Vec<f64> = x.iter().zip(in_scales).map(|(&v, s)| f64::from(v) / s).collect();
            for i in 0..n {
                for j in 0..=i {
                    h[(i, j)] += xs[i] * xs[j];
                }
            }
        }
        for i in 0..n {
            for j in 0..i {
                h[(j, i)] = h[(i, j)];
            }
        }
        h /= inputs.len().max(1) as f64;
        // Dampening, as in GPTQ: 1 % of the mean diagonal keeps H invertible (dead units).
        let damp = 0.01 * (0..n).map(|i| h[(i, i)]).sum::<f64>() / n as f64 + 1e-12;
        for i in 0..n {
            h[(i, i)] += damp;
        }
        let h_inv = h.try_inverse().ok_or_else(|| anyhow::anyhow!("calibration Hessian is singular"))?;
        let chol =
            nalgebra::Cholesky::new(h_inv).ok_or_else(|| anyhow::anyhow!("H⁻¹ is not positive definite"))?;
        Ok(ErrorFeedback { u: chol.l().transpose() })
    }

    fn round_row(&self, row: &[f64], scale: f64, q_max: f64) -> Vec<i16> {
        let mut w: Vec<f64> = row.iter().map(|w| w / scale).collect();
        let n = w.len();
        let mut q = Vec::with_capacity(n);
        for i in 0..n {
            let qi = w[i].round().clamp(-q_max, q_max);
            let e = (w[i] - qi) / self.u[(i, i)];
            for (j, wj) in w.iter_mut().enumerate().skip(i + 1) {
                *wj -= e * self.u[(i, j)];
            }
            q.push(qi as i16);
        }
        q
    }
}

fn multiplier(real: f64, what: impl Fn() -> String) -> anyhow::Result<(i32, i8)> {
    quantize_multiplier(real).map_err(|e| anyhow::anyhow!("{}: requantization scale {real:e}: {e}", what()))
}

/// Names the first non-finite weight, if any.
fn check_finite(policy: &SfPolicy) -> anyhow::Result<()> {
    let layers = policy
        .trunks
        .iter()
        .enumerate()
        .flat_map(|(t, ls)| ls.iter().enumerate().map(move |(l, d)| (format!("trunk{t}.{l}"), d)))
        .chain(policy.heads.iter().enumerate().map(|(j, d)| (format!("head{j}"), d)));
    for (name, d) in layers {
        if let Some(i) = d.w.iter().position(|x| !x.is_finite()) {
            anyhow::bail!("checkpoint weight {name}.weight[{i}] is {}", d.w[i]);
        }
        if let Some(i) = d.b.iter().position(|x| !x.is_finite()) {
            anyhow::bail!("checkpoint weight {name}.bias[{i}] is {}", d.b[i]);
        }
    }
    Ok(())
}
