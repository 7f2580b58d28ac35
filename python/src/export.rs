//! `sf_gpi.export`: a shared-trunk ψ network's f32 weights quantized into a blob by sf-train's
//! own post-training quantization (`sf-train reacher export`), with the same report.
//!
//! The weights come in sf-train's checkpoint names (`layout="sf-train"`) or in the names of
//! the PyTorch `SfNet` of `bench/torch_sfdqn.py` and `python/examples/torch_sfdqn.py`
//! (`layout="sfnet"`); see `docs/PYTHON.md`. Only the discrete reacher's SF-DQN network is
//! built from raw weights; a checkpoint directory (any kind `sf-train reacher export` takes)
//! goes through `export_checkpoint` unchanged.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use sf_infer::mlp::HeadBits;
use sf_train::deep::checkpoint::Meta;
use sf_train::deep::config::{ActionSpace, Head, Layout, TrainConfig};
use sf_train::deep::net::NetShape;
use sf_train::deep::policy::{DenseF32, SfPolicy};
use sf_train::quant::ptq::{self, PtqOptions};
use sf_train::quant::{calibration_states, ExportOptions, Exported};
use sf_train::reacher::config::{ACTIONS, FEATURES, OBS_DIM, TRAIN_TARGETS};

use crate::errors;

/// A tensor as its shape and row-major f32 data.
struct Tensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

/// The options every source shares, with `sf-train reacher export`'s defaults.
struct Options {
    out: PathBuf,
    golden: Option<PathBuf>,
    export: ExportOptions,
    held_out: usize,
    episodes: usize,
    golden_obs: usize,
    report: bool,
}

#[allow(clippy::too_many_arguments)]
fn options(
    out: PathBuf,
    head_bits: u8,
    w_frac_bits: u8,
    calib: usize,
    seed: u64,
    held_out: usize,
    episodes: usize,
    golden: Option<PathBuf>,
    golden_obs: usize,
    report: bool,
) -> PyResult<Options> {
    let head_bits = match head_bits {
        8 => HeadBits::Eight,
        16 => HeadBits::Sixteen,
        b => return Err(errors::value(format!("head_bits={b}: must be 8 or 16"))),
    };
    for (name, v) in
        [("calib", calib), ("held_out", held_out), ("episodes", episodes), ("golden_obs", golden_obs)]
    {
        if v == 0 {
            return Err(errors::value(format!("{name}=0: must be at least 1")));
        }
    }
    sf_train::quant::check_w_frac_bits(w_frac_bits).map_err(|e| {
        errors::value(format!(
            "w_frac_bits={w_frac_bits}: the blob cannot hold the reacher's tasks ({e}); give at most 14"
        ))
    })?;
    let mut outputs = vec![("out", out.as_path())];
    outputs.extend(golden.as_deref().map(|g| ("golden", g)));
    sf_train::outfile::check_all(&outputs).map_err(errors::train)?;
    Ok(Options {
        out,
        golden,
        export: ExportOptions {
            calib,
            seed,
            ptq: PtqOptions { w_frac_bits, head_bits, ..PtqOptions::default() },
        },
        held_out,
        episodes,
        golden_obs,
        report,
    })
}

/// The tensor `name` with the expected shape, or an error naming both.
fn take(tensors: &HashMap<String, Tensor>, name: &str, shape: &[usize]) -> PyResult<Vec<f32>> {
    let t = tensors
        .get(name)
        .ok_or_else(|| errors::value(format!("missing tensor {name} (expected shape {shape:?})")))?;
    if t.shape != shape {
        return Err(errors::value(format!("tensor {name} has shape {:?}; expected {shape:?}", t.shape)));
    }
    if let Some(i) = t.data.iter().position(|x| !x.is_finite()) {
        return Err(errors::value(format!(
            "tensor {name} has a value that is NaN or infinite (flat index {i})"
        )));
    }
    Ok(t.data.clone())
}

/// The names of one layer in either layout.
fn names(layout: &str, l: usize) -> PyResult<(String, String)> {
    match layout {
        "sf-train" => Ok((format!("trunk0.{l}.weight"), format!("trunk0.{l}.bias"))),
        // torch.nn.Sequential of Linear, ReLU, Linear, ReLU, …: Linear l is module 2·l.
        "sfnet" => Ok((format!("trunk.{}.weight", 2 * l), format!("trunk.{}.bias", 2 * l))),
        other => Err(errors::value(format!("layout={other:?}: must be \"sf-train\" or \"sfnet\""))),
    }
}

/// The f32 network from raw weights: trunk widths from the tensors themselves, then every
/// tensor checked against the shape those widths imply.
fn policy_from(tensors: &HashMap<String, Tensor>, layout: &str, policies: usize) -> PyResult<SfPolicy> {
    let mut trunk = Vec::new();
    let mut width = OBS_DIM;
    for l in 0.. {
        let (wn, bn) = names(layout, l)?;
        let Some(t) = tensors.get(&wn) else {
            if l == 0 {
                return Err(errors::value(format!(
                    "missing tensor {wn} (expected shape [hidden, {OBS_DIM}]): not a {layout:?} ψ network"
                )));
            }
            break;
        };
        let rows = t.shape.first().copied().unwrap_or(0);
        let w = take(tensors, &wn, &[rows, width])?;
        let b = take(tensors, &bn, &[rows])?;
        trunk.push(DenseF32 { w, b, cols: width });
        width = rows;
    }
    let outs = ACTIONS * FEATURES;
    let heads = match layout {
        "sf-train" => (0..policies)
            .map(|j| {
                let w = take(tensors, &format!("head{j}.weight"), &[outs, width])?;
                let b = take(tensors, &format!("head{j}.bias"), &[outs])?;
                Ok(DenseF32 { w, b, cols: width })
            })
            .collect::<PyResult<Vec<_>>>()?,
        // One Linear of P·A·d outputs, ψ[j][a][k] at row (j·A + a)·d + k.
        _ => {
            let w = take(tensors, "heads.weight", &[policies * outs, width])?;
            let b = take(tensors, "heads.bias", &[policies * outs])?;
            (0..policies)
                .map(|j| DenseF32 {
                    w: w[j * outs * width..(j + 1) * outs * width].to_vec(),
                    b: b[j * outs..(j + 1) * outs].to_vec(),
                    cols: width,
                })
                .collect()
        }
    };
    let shape = NetShape {
        inputs: OBS_DIM,
        hidden: trunk.iter().map(|d| d.b.len()).collect(),
        policies,
        actions: ACTIONS,
        features: FEATURES,
        layout: Layout::Shared,
        head: Head::Plain,
        task_inputs: 0,
        action_space: ActionSpace::Discrete,
    };
    Ok(SfPolicy { shape, trunks: vec![trunk], heads, candidates: Vec::new() })
}

/// What an export needs to know about the training run beyond the weights: its tasks, and
/// sf-train's defaults for everything else (γ, ε, the reacher's constants).
fn meta_for(policy: &SfPolicy, tasks: Option<Vec<Vec<f64>>>, gamma: f64) -> PyResult<Meta> {
    let p = policy.shape.policies;
    let tasks = match tasks {
        Some(t) => t,
        None if p <= TRAIN_TARGETS.len() => {
            TRAIN_TARGETS[..p].iter().map(|&k| sf_train::deep::method::one_hot(k)).collect()
        }
        None => {
            return Err(errors::value(format!(
                "{p} policies but the reacher has {} training targets: give tasks=[...] (one w per policy)",
                TRAIN_TARGETS.len()
            )))
        }
    };
    if tasks.len() != p {
        return Err(errors::value(format!("{} tasks for {p} policies: give one w per policy", tasks.len())));
    }
    for (j, w) in tasks.iter().enumerate() {
        if w.len() != FEATURES || w.iter().any(|x| !x.is_finite()) {
            return Err(errors::value(format!("tasks[{j}]: must be {FEATURES} finite weights")));
        }
    }
    if !(0.0..1.0).contains(&gamma) {
        return Err(errors::value(format!("gamma={gamma}: must be in [0, 1)")));
    }
    let config = TrainConfig { gamma, ..TrainConfig::default() };
    Ok(Meta {
        kind: "sfdqn".into(),
        shape: policy.shape.clone(),
        config,
        tasks,
        dqn_task: None,
        step: 0,
        updates: 0,
        rng_word_pos: "0".into(),
        history: Vec::new(),
        wall_seconds: 0.0,
        command: "sf_gpi.export".into(),
    })
}

/// Calibration states: the caller's observations, or rollouts on the training tasks exactly
/// as `sf-train reacher export` draws them.
fn calibration(
    policy: &SfPolicy,
    meta: &Meta,
    calib_obs: Option<PyReadonlyArrayDyn<'_, f64>>,
    opts: &ExportOptions,
) -> PyResult<Vec<[f64; OBS_DIM]>> {
    let Some(obs) = calib_obs else {
        return calibration_states(policy, meta, opts.calib, opts.seed).map_err(errors::train);
    };
    let a = obs.as_array();
    if a.ndim() != 2 || a.shape()[1] != OBS_DIM || a.shape()[0] == 0 {
        return Err(errors::value(format!(
            "calib_obs has shape {:?}; expected [N, {OBS_DIM}] with N ≥ 1",
            a.shape()
        )));
    }
    let mut out = Vec::with_capacity(a.shape()[0]);
    for (i, row) in a.outer_iter().enumerate() {
        let mut o = [0.0; OBS_DIM];
        for (k, (dst, &x)) in o.iter_mut().zip(row.iter()).enumerate() {
            if !x.is_finite() {
                return Err(errors::value(format!("calib_obs[{i}][{k}] = {x}: not finite")));
            }
            *dst = x;
        }
        out.push(o);
    }
    Ok(out)
}

/// The report and the files, as `sf-train reacher export --json --golden` writes them.
fn finish(py: Python<'_>, e: Exported, o: &Options) -> PyResult<Py<PyAny>> {
    let golden = match &o.golden {
        Some(path) => Some((
            path,
            sf_train::quant::golden_vectors(&e, o.golden_obs, o.export.seed).map_err(errors::train)?,
        )),
        None => None,
    };
    let mut v = if !o.report {
        serde_json::json!({})
    } else if e.policy.shape.action_space.is_discrete() {
        let r = sf_train::quant::export_report(&e, o.held_out, o.episodes, o.export.seed)
            .map_err(errors::train)?;
        serde_json::to_value(r).map_err(|x| errors::value(x.to_string()))?
    } else {
        let r = sf_train::quant::export_report_continuous(&e, o.held_out, o.episodes, o.export.seed)
            .map_err(errors::train)?;
        serde_json::to_value(r).map_err(|x| errors::value(x.to_string()))?
    };
    sf_train::outfile::write(&o.out, "out", &e.quantized.blob).map_err(errors::train)?;
    if let Some((path, g)) = &golden {
        let text = serde_json::to_string_pretty(g).map_err(|x| errors::value(x.to_string()))?;
        sf_train::outfile::write(path, "golden", text.as_bytes()).map_err(errors::train)?;
    }
    v["scheme"] = serde_json::to_value(&e.quantized.scheme).map_err(|x| errors::value(x.to_string()))?;
    v["blob"] = serde_json::json!({ "path": o.out.display().to_string(), "bytes": e.quantized.blob.len() });
    crate::json::to_py(py, &v)
}

/// Exports raw weights (a dict of float32 arrays, or a safetensors file's tensors).
#[allow(clippy::too_many_arguments)]
fn export_weights(
    py: Python<'_>,
    tensors: HashMap<String, Tensor>,
    layout: &str,
    policies: Option<usize>,
    tasks: Option<Vec<Vec<f64>>>,
    gamma: f64,
    calib_obs: Option<PyReadonlyArrayDyn<'_, f64>>,
    o: &Options,
) -> PyResult<Py<PyAny>> {
    let p = match (policies, layout) {
        (Some(p), _) => p,
        (None, "sf-train") => (0..).take_while(|j| tensors.contains_key(&format!("head{j}.weight"))).count(),
        (None, _) => tasks.as_ref().map_or(TRAIN_TARGETS.len(), Vec::len),
    };
    if p == 0 {
        return Err(errors::value(format!(
            "missing tensor head0.weight (expected shape [{}, hidden])",
            ACTIONS * FEATURES
        )));
    }
    let policy = policy_from(&tensors, layout, p)?;
    let meta = meta_for(&policy, tasks, gamma)?;
    let states = calibration(&policy, &meta, calib_obs, &o.export)?;
    let quantized = ptq::quantize(&policy, &states, &o.export.ptq).map_err(errors::train)?;
    finish(py, Exported { policy, meta, quantized, calibration: states }, o)
}

/// The raw weights `sf_gpi.export` takes: a state dict (each name to a float32 array) or the
/// path of a safetensors file.
#[derive(FromPyObject)]
pub enum Weights<'py> {
    /// A state dict.
    Tensors(HashMap<String, PyReadonlyArrayDyn<'py, f32>>),
    /// A safetensors file (read by candle, as sf-train reads checkpoints).
    File(PathBuf),
}

/// `sf_gpi.export` on raw weights in `layout`.
#[pyfunction]
#[pyo3(signature = (weights, *, out, layout, policies=None, tasks=None, gamma=0.9, calib_obs=None,
    head_bits=8, w_frac_bits=12, calib=4096, seed=0, held_out=2048, episodes=16, golden=None,
    golden_obs=32, report=true))]
#[allow(clippy::too_many_arguments)]
pub fn export_tensors(
    py: Python<'_>,
    weights: Weights<'_>,
    out: PathBuf,
    layout: &str,
    policies: Option<usize>,
    tasks: Option<Vec<Vec<f64>>>,
    gamma: f64,
    calib_obs: Option<PyReadonlyArrayDyn<'_, f64>>,
    head_bits: u8,
    w_frac_bits: u8,
    calib: usize,
    seed: u64,
    held_out: usize,
    episodes: usize,
    golden: Option<PathBuf>,
    golden_obs: usize,
    report: bool,
) -> PyResult<Py<PyAny>> {
    let o =
        options(out, head_bits, w_frac_bits, calib, seed, held_out, episodes, golden, golden_obs, report)?;
    let tensors = match weights {
        Weights::Tensors(map) => map
            .into_iter()
            .map(|(k, a)| {
                let a = a.as_array();
                (k, Tensor { shape: a.shape().to_vec(), data: a.iter().copied().collect() })
            })
            .collect(),
        Weights::File(path) => read_safetensors(&path)?,
    };
    export_weights(py, tensors, layout, policies, tasks, gamma, calib_obs, &o)
}

fn read_safetensors(path: &Path) -> PyResult<HashMap<String, Tensor>> {
    if let Err(e) = std::fs::metadata(path) {
        return Err(errors::io(path, &e));
    }
    let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu)
        .map_err(|e| errors::value(format!("{}: {e}", path.display())))?;
    map.into_iter()
        .map(|(k, t)| {
            let shape = t.dims().to_vec();
            let data = t
                .to_dtype(candle_core::DType::F32)
                .and_then(|t| t.flatten_all())
                .and_then(|t| t.to_vec1::<f32>())
                .map_err(|e| errors::value(format!("{}: tensor {k}: {e}", path.display())))?;
            Ok((k, Tensor { shape, data }))
        })
        .collect()
}

/// `sf_gpi.export` on an sf-train checkpoint (or run) directory: `sf-train reacher export
/// --run DIR` itself, unless `calib_obs` replaces its calibration rollouts.
#[pyfunction]
#[pyo3(signature = (path, *, out, calib_obs=None, head_bits=8, w_frac_bits=12, calib=4096, seed=0,
    held_out=2048, episodes=16, golden=None, golden_obs=32, report=true))]
#[allow(clippy::too_many_arguments)]
pub fn export_checkpoint(
    py: Python<'_>,
    path: PathBuf,
    out: PathBuf,
    calib_obs: Option<PyReadonlyArrayDyn<'_, f64>>,
    head_bits: u8,
    w_frac_bits: u8,
    calib: usize,
    seed: u64,
    held_out: usize,
    episodes: usize,
    golden: Option<PathBuf>,
    golden_obs: usize,
    report: bool,
) -> PyResult<Py<PyAny>> {
    let o =
        options(out, head_bits, w_frac_bits, calib, seed, held_out, episodes, golden, golden_obs, report)?;
    if let Err(e) = std::fs::metadata(&path) {
        return Err(errors::io(&path, &e));
    }
    let e = match calib_obs {
        None => sf_train::quant::export_checkpoint(&path, &o.export).map_err(errors::train)?,
        Some(obs) => {
            let (policy, meta) = sf_train::deep::results::load_policy(&path).map_err(errors::train)?;
            if policy.shape.is_universal() {
                return Err(errors::value(
                    "calib_obs with a universal (USFA) checkpoint: its calibration also needs task vectors; leave calib_obs out",
                ));
            }
            let states = calibration(&policy, &meta, Some(obs), &o.export)?;
            let quantized = ptq::quantize(&policy, &states, &o.export.ptq).map_err(errors::train)?;
            Exported { policy, meta, quantized, calibration: states }
        }
    };
    finish(py, e, &o)
}
