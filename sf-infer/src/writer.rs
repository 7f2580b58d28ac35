//! Host-side blob writer (feature `std`).
//!
//! The writer fills the same `meta` structs (private) that the parser reads, frames them with
//! the header and CRC of [`crate::blob`], and then parses its own output, so it can never emit
//! a blob that `Model::from_bytes` would reject.

use std::vec;
use std::vec::Vec;

use crate::blob::{ModelKind, CRC32, CRC_LEN, FORMAT_VERSION, HEADER_LEN, MAGIC};
use crate::continuous::ActionBasis;
use crate::error::{Error, Result};
use crate::kernel::kernel_index;
use crate::meta::{ContinuousMeta, DenseMeta, MlpMeta, TabularMeta, UniversalMeta};
use crate::mlp::{HeadBits, InputQuant, TrunkLayout};
use crate::model::Model;

/// An owned tabular model: ψ as raw int16 with `psi_frac_bits` fractional bits.
#[derive(Debug, Clone, PartialEq)]
pub struct TabularSpec {
    /// Number of source policies P.
    pub policies: usize,
    /// Number of states S.
    pub states: usize,
    /// Number of actions A.
    pub actions: usize,
    /// Number of features d.
    pub features: usize,
    /// Fractional bits of ψ.
    pub psi_frac_bits: u8,
    /// Fractional bits of w.
    pub w_frac_bits: u8,
    /// `ψ[j][s][a][k]` flattened as `((j·S + s)·A + a)·d + k`.
    pub psi: Vec<i16>,
}

/// An owned block of dense rows: weights and one requantization per row.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DenseSpec {
    /// `rows × cols` weights, row-major, natural order: int8 values, except in the heads of a
    /// model with [`HeadBits::Sixteen`]. A value outside the block's range fails to encode.
    pub weights: Vec<i16>,
    /// One int32 bias per row, in units of the accumulator (input scale × weight scale).
    pub bias: Vec<i32>,
    /// One Q31 multiplier per row, in `[2^30, 2^31)`.
    pub multiplier: Vec<i32>,
    /// One shift per row.
    pub shift: Vec<i8>,
}

/// A hidden layer: dense rows with a fused ReLU and an int8 output zero point.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HiddenSpec {
    /// The rows.
    pub dense: DenseSpec,
    /// The zero point of the layer's int8 output (also the ReLU floor).
    pub output_zero_point: i8,
}

/// An owned quantized MLP.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpSpec {
    /// Number of source policies P.
    pub policies: usize,
    /// Number of actions A.
    pub actions: usize,
    /// Number of features d.
    pub features: usize,
    /// Shared or per-policy trunk.
    pub layout: TrunkLayout,
    /// Fractional bits of the int16 observation.
    pub obs_frac_bits: u8,
    /// Fractional bits of the int16 ψ outputs.
    pub psi_frac_bits: u8,
    /// Fractional bits of w.
    pub w_frac_bits: u8,
    /// One quantizer per input; its length is the number of inputs.
    pub input_quant: Vec<InputQuant>,
    /// `trunks[t][l]`: 1 trunk if shared, P if per policy; every trunk has the same widths.
    pub trunks: Vec<Vec<HiddenSpec>>,
    /// `heads[j]`: A·d rows, row `a·d + k` is ψ_k(·, a).
    pub heads: Vec<DenseSpec>,
    /// The width of the head weights (the trunk is int8).
    pub head_bits: HeadBits,
}

/// An owned universal model ([`crate::universal`]): a one-head network on `[obs; z]` whose
/// first layer's task columns are kept apart, and the source task vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct UniversalSpec {
    /// Number of actions A.
    pub actions: usize,
    /// Number of features d: the length of w and z.
    pub features: usize,
    /// Fractional bits of the int16 observation.
    pub obs_frac_bits: u8,
    /// Fractional bits of the int16 ψ outputs.
    pub psi_frac_bits: u8,
    /// Fractional bits of w, and of z as the task-input quantizer receives it.
    pub w_frac_bits: u8,
    /// One quantizer per observation input; its length is the number of inputs n.
    pub input_quant: Vec<InputQuant>,
    /// One quantizer per task input (d), from the w format.
    pub task_quant: Vec<InputQuant>,
    /// The hidden layers (at least one); the first one's weights are `h_0 × n`, the
    /// observation columns only.
    pub trunk: Vec<HiddenSpec>,
    /// The first layer's task columns, `h_0 × d` int8 values, row-major.
    pub task_weights: Vec<i16>,
    /// The ψ head, A·d rows, row `a·d + k`.
    pub head: DenseSpec,
    /// The source task vectors w_j, raw in the w format, d each.
    pub sources: Vec<Vec<i16>>,
}

impl UniversalSpec {
    /// Splits a one-policy MLP whose last `features` inputs are z into a universal model with
    /// `sources` as the fixed candidates. [`Error::Encode`] if the MLP has several policies, no
    /// hidden layer or fewer inputs than features.
    pub fn from_mlp(mlp: &MlpSpec, sources: Vec<Vec<i16>>) -> Result<UniversalSpec> {
        let d = mlp.features;
        let (Some(trunk), [head], 1) = (mlp.trunks.first(), mlp.heads.as_slice(), mlp.trunks.len()) else {
            return Err(Error::Encode);
        };
        let Some(first) = trunk.first() else { return Err(Error::Encode) };
        let total = mlp.input_quant.len();
        let n = total.checked_sub(d).filter(|&n| n > 0).ok_or(Error::Encode)?;
        let mut layer0 = first.clone();
        layer0.dense.weights.clear();
        let mut task_weights = Vec::new();
        for row in first.dense.weights.chunks(total) {
            let (obs, z) = row.split_at(n.min(row.len()));
            layer0.dense.weights.extend_from_slice(obs);
            task_weights.extend_from_slice(z);
        }
        let mut hidden = vec![layer0];
        hidden.extend(trunk.iter().skip(1).cloned());
        Ok(UniversalSpec {
            actions: mlp.actions,
            features: d,
            obs_frac_bits: mlp.obs_frac_bits,
            psi_frac_bits: mlp.psi_frac_bits,
            w_frac_bits: mlp.w_frac_bits,
            input_quant: mlp.input_quant.get(..n).unwrap_or(&[]).to_vec(),
            task_quant: mlp.input_quant.get(n..).unwrap_or(&[]).to_vec(),
            trunk: hidden,
            task_weights,
            head: head.clone(),
            sources,
        })
    }

    /// The same network as a one-policy MLP on `[obs; z]` (`n + d` inputs, the task
    /// quantizers last): what [`UniversalSpec::from_mlp`] splits. A candidate's Q from the
    /// universal model equals this MLP's at `[obs; z_c]` bit for bit (the tests' check).
    pub fn as_mlp(&self) -> MlpSpec {
        let n = self.input_quant.len();
        let d = self.features;
        let mut trunk = self.trunk.clone();
        if let (Some(first), Some(orig)) = (trunk.first_mut(), self.trunk.first()) {
            first.dense.weights = orig
                .dense
                .weights
                .chunks(n.max(1))
                .zip(self.task_weights.chunks(d.max(1)))
                .flat_map(|(o, z)| o.iter().chain(z).copied())
                .collect();
        }
        MlpSpec {
            policies: 1,
            actions: self.actions,
            features: d,
            layout: TrunkLayout::Shared,
            obs_frac_bits: self.obs_frac_bits,
            psi_frac_bits: self.psi_frac_bits,
            w_frac_bits: self.w_frac_bits,
            input_quant: self.input_quant.iter().chain(&self.task_quant).copied().collect(),
            trunks: vec![trunk],
            heads: vec![self.head.clone()],
            head_bits: HeadBits::Eight,
        }
    }
}

fn dim_u16(n: usize) -> Result<u16> {
    u16::try_from(n).map_err(|_| Error::Encode)
}

fn le_i32s(v: impl IntoIterator<Item = i32>) -> Vec<u8> {
    v.into_iter().flat_map(i32::to_le_bytes).collect()
}

fn bytes_i8(v: impl IntoIterator<Item = i8>) -> Vec<u8> {
    v.into_iter().map(|x| x as u8).collect()
}

/// A `DenseMeta`'s arrays, owned.
struct DenseBytes {
    weights: Vec<u8>,
    bias: Vec<u8>,
    multiplier: Vec<u8>,
    shift: Vec<u8>,
}

impl DenseBytes {
    /// The blocks' arrays end to end, weights `bits` wide: int8 bytes, or int16 little-endian
    /// with each row in kernel order (`docs/KERNELS.md`), the order the head kernels load.
    fn concat<'s>(blocks: impl IntoIterator<Item = &'s DenseSpec>, bits: HeadBits) -> Result<DenseBytes> {
        let mut out =
            DenseBytes { weights: Vec::new(), bias: Vec::new(), multiplier: Vec::new(), shift: Vec::new() };
        for b in blocks {
            match bits {
                HeadBits::Eight => {
                    for &w in &b.weights {
                        out.weights.push(i8::try_from(w).map_err(|_| Error::Encode)? as u8);
                    }
                }
                HeadBits::Sixteen => {
                    let rows = b.shift.len().max(1);
                    let cols = b.weights.len() / rows;
                    if cols * rows != b.weights.len() {
                        return Err(Error::Encode);
                    }
                    for row in b.weights.chunks_exact(cols.max(1)) {
                        for p in 0..cols {
                            let w = row.get(kernel_index(p, cols)).copied().unwrap_or(0);
                            out.weights.extend(w.to_le_bytes());
                        }
                    }
                }
            }
            out.bias.extend(le_i32s(b.bias.iter().copied()));
            out.multiplier.extend(le_i32s(b.multiplier.iter().copied()));
            out.shift.extend(bytes_i8(b.shift.iter().copied()));
        }
        Ok(out)
    }

    fn meta(&self) -> DenseMeta<'_> {
        DenseMeta {
            weights: &self.weights,
            bias: &self.bias,
            multiplier: &self.multiplier,
            shift: &self.shift,
        }
    }
}

/// Adds the header and the CRC around a body. Does not validate the body.
pub fn frame(kind: ModelKind, body: &[u8]) -> Result<Vec<u8>> {
    let total = HEADER_LEN + body.len() + CRC_LEN;
    let total_u32 = u32::try_from(total).map_err(|_| Error::Encode)?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.push(kind.code());
    out.push(0);
    out.extend_from_slice(&total_u32.to_le_bytes());
    out.extend_from_slice(body);
    let crc = CRC32.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Returns `blob` if [`Model::from_bytes`] accepts it, its error otherwise.
fn validated(blob: Vec<u8>) -> Result<Vec<u8>> {
    Model::from_bytes(&blob)?;
    Ok(blob)
}

/// Serializes a tabular model to a blob, and checks that the blob parses.
pub fn write_tabular(spec: &TabularSpec) -> Result<Vec<u8>> {
    validated(encode_tabular(spec)?)
}

/// Serializes a quantized MLP to a blob, and checks that the blob parses.
pub fn write_mlp(spec: &MlpSpec) -> Result<Vec<u8>> {
    validated(encode_mlp(spec)?)
}

/// Serializes a continuous model ([`crate::continuous`]) to a blob, and checks that the blob
/// parses: `spec` is an MLP whose `actions` are the rows of the action basis, 6 for
/// [`ActionBasis::Quadratic2`] (row `k·d + f` is coefficient k of ψ_f).
pub fn write_continuous(spec: &MlpSpec, basis: ActionBasis) -> Result<Vec<u8>> {
    validated(encode_continuous(spec, basis)?)
}

/// Serializes a continuous model **without** validating it: for tests of the rejection paths.
/// Use [`write_continuous`] otherwise.
pub fn encode_continuous(spec: &MlpSpec, basis: ActionBasis) -> Result<Vec<u8>> {
    let body = mlp_body(spec, |mlp| {
        postcard::to_stdvec(&ContinuousMeta { basis: basis.code(), mlp }).map_err(|_| Error::Encode)
    })?;
    frame(ModelKind::Continuous, &body)
}

/// Serializes a universal model to a blob, and checks that the blob parses.
pub fn write_universal(spec: &UniversalSpec) -> Result<Vec<u8>> {
    validated(encode_universal(spec)?)
}

/// Serializes a universal model **without** validating it: for tests of the rejection paths.
/// Use [`write_universal`] otherwise.
pub fn encode_universal(spec: &UniversalSpec) -> Result<Vec<u8>> {
    let widths: Vec<u8> = spec
        .trunk
        .iter()
        .map(|l| dim_u16(l.dense.shift.len()))
        .collect::<Result<Vec<u16>>>()?
        .into_iter()
        .flat_map(u16::to_le_bytes)
        .collect();
    let trunk = DenseBytes::concat(spec.trunk.iter().map(|l| &l.dense), HeadBits::Eight)?;
    let head = DenseBytes::concat([&spec.head], HeadBits::Eight)?;
    let task_weights = spec
        .task_weights
        .iter()
        .map(|&w| i8::try_from(w).map(|w| w as u8).map_err(|_| Error::Encode))
        .collect::<Result<Vec<u8>>>()?;
    let source_w: Vec<u8> = spec.sources.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    let (q, t) = (&spec.input_quant, &spec.task_quant);
    let input_multiplier = le_i32s(q.iter().map(|q| q.multiplier));
    let input_shift = bytes_i8(q.iter().map(|q| q.shift));
    let input_zero_point = bytes_i8(q.iter().map(|q| q.zero_point));
    let task_multiplier = le_i32s(t.iter().map(|q| q.multiplier));
    let task_shift = bytes_i8(t.iter().map(|q| q.shift));
    let task_zero_point = bytes_i8(t.iter().map(|q| q.zero_point));
    let hidden_zero_point = bytes_i8(spec.trunk.iter().map(|l| l.output_zero_point));
    let meta = UniversalMeta {
        actions: dim_u16(spec.actions)?,
        features: dim_u16(spec.features)?,
        inputs: dim_u16(q.len())?,
        sources: dim_u16(spec.sources.len())?,
        obs_frac_bits: spec.obs_frac_bits,
        psi_frac_bits: spec.psi_frac_bits,
        w_frac_bits: spec.w_frac_bits,
        hidden_widths: &widths,
        input_multiplier: &input_multiplier,
        input_shift: &input_shift,
        input_zero_point: &input_zero_point,
        task_multiplier: &task_multiplier,
        task_shift: &task_shift,
        task_zero_point: &task_zero_point,
        hidden_zero_point: &hidden_zero_point,
        trunk: trunk.meta(),
        task_weights: &task_weights,
        head: head.meta(),
        source_w: &source_w,
    };
    let body = postcard::to_stdvec(&meta).map_err(|_| Error::Encode)?;
    frame(ModelKind::Universal, &body)
}

/// Serializes a tabular model **without** validating it: for tests of the rejection paths and
/// for fuzz corpora. Use [`write_tabular`] otherwise.
pub fn encode_tabular(spec: &TabularSpec) -> Result<Vec<u8>> {
    let psi: Vec<u8> = spec.psi.iter().flat_map(|v| v.to_le_bytes()).collect();
    let meta = TabularMeta {
        policies: dim_u16(spec.policies)?,
        states: u32::try_from(spec.states).map_err(|_| Error::Encode)?,
        actions: dim_u16(spec.actions)?,
        features: dim_u16(spec.features)?,
        psi_frac_bits: spec.psi_frac_bits,
        w_frac_bits: spec.w_frac_bits,
        psi: &psi,
    };
    let body = postcard::to_stdvec(&meta).map_err(|_| Error::Encode)?;
    frame(ModelKind::Tabular, &body)
}

/// Serializes a quantized MLP **without** validating it: for tests of the rejection paths and
/// for fuzz corpora. Use [`write_mlp`] otherwise.
pub fn encode_mlp(spec: &MlpSpec) -> Result<Vec<u8>> {
    let body = mlp_body(spec, |meta| postcard::to_stdvec(&meta).map_err(|_| Error::Encode))?;
    frame(spec.head_bits.kind(), &body)
}

/// Builds the [`MlpMeta`] of `spec` (borrowing arrays built here) and hands it to `encode`.
fn mlp_body<T>(spec: &MlpSpec, encode: impl FnOnce(MlpMeta<'_>) -> Result<T>) -> Result<T> {
    let widths: Vec<u8> = match spec.trunks.first() {
        Some(t) => t
            .iter()
            .map(|l| dim_u16(l.dense.shift.len()))
            .collect::<Result<Vec<u16>>>()?
            .into_iter()
            .flat_map(u16::to_le_bytes)
            .collect(),
        None => Vec::new(),
    };
    let trunk = DenseBytes::concat(spec.trunks.iter().flatten().map(|l| &l.dense), HeadBits::Eight)?;
    let head = DenseBytes::concat(&spec.heads, spec.head_bits)?;
    let q = &spec.input_quant;
    let input_multiplier = le_i32s(q.iter().map(|q| q.multiplier));
    let input_shift = bytes_i8(q.iter().map(|q| q.shift));
    let input_zero_point = bytes_i8(q.iter().map(|q| q.zero_point));
    let hidden_zero_point = bytes_i8(spec.trunks.iter().flatten().map(|l| l.output_zero_point));
    let meta = MlpMeta {
        policies: dim_u16(spec.policies)?,
        actions: dim_u16(spec.actions)?,
        features: dim_u16(spec.features)?,
        inputs: dim_u16(q.len())?,
        trunk_layout: spec.layout.code(),
        obs_frac_bits: spec.obs_frac_bits,
        psi_frac_bits: spec.psi_frac_bits,
        w_frac_bits: spec.w_frac_bits,
        hidden_widths: &widths,
        input_multiplier: &input_multiplier,
        input_shift: &input_shift,
        input_zero_point: &input_zero_point,
        hidden_zero_point: &hidden_zero_point,
        trunk: trunk.meta(),
        head: head.meta(),
    };
    encode(meta)
}
