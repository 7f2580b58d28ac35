//! The postcard metadata of each model kind: the serde types that *are* the body format.
//!
//! The writer (feature `std`) serializes exactly these structs and the parser deserializes
//! them, so the format is defined in one place. Arrays are `&[u8]` of little-endian values,
//! which postcard borrows from the blob without copying or alignment requirements. Field order
//! is the wire order; see `docs/BLOB_FORMAT.md`.

use serde::{Deserialize, Serialize};

/// Body of a tabular blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct TabularMeta<'a> {
    pub policies: u16,
    pub states: u32,
    pub actions: u16,
    pub features: u16,
    pub psi_frac_bits: u8,
    pub w_frac_bits: u8,
    /// int16 LE, index `((j·S + s)·A + a)·d + k`.
    pub psi: &'a [u8],
}

/// The arrays of a stack of dense layers, concatenated in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct DenseMeta<'a> {
    /// int8, row-major `[out][in]` per layer.
    pub weights: &'a [u8],
    /// int32 LE, one per output row.
    pub bias: &'a [u8],
    /// int32 LE Q31 multipliers in `[2^30, 2^31)`, one per output row.
    pub multiplier: &'a [u8],
    /// int8 shifts, one per output row.
    pub shift: &'a [u8],
}

#[cfg(feature = "universal")]
/// Body of a universal blob ([`crate::universal`]): one network ψ(s, a, z) on `[obs; z]`, its
/// first layer split into the observation columns (in `trunk`) and the task columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct UniversalMeta<'a> {
    pub actions: u16,
    pub features: u16,
    pub inputs: u16,
    /// J, the training task vectors stored as fixed candidates.
    pub sources: u16,
    pub obs_frac_bits: u8,
    pub psi_frac_bits: u8,
    pub w_frac_bits: u8,
    /// u16 LE, one per hidden layer (at least one).
    pub hidden_widths: &'a [u8],
    pub input_multiplier: &'a [u8],
    pub input_shift: &'a [u8],
    pub input_zero_point: &'a [u8],
    /// int32 LE Q31 multipliers of the task-input quantizer, one per feature.
    pub task_multiplier: &'a [u8],
    /// int8 shifts of the task-input quantizer, one per feature.
    pub task_shift: &'a [u8],
    /// int8 zero points of the quantized task input, one per feature.
    pub task_zero_point: &'a [u8],
    pub hidden_zero_point: &'a [u8],
    /// The hidden layers; the first one's weights hold the observation columns only.
    pub trunk: DenseMeta<'a>,
    /// int8, `h_0 × d` row-major: the first layer's task columns.
    pub task_weights: &'a [u8],
    /// The one ψ head, `A·d` rows, row `a·d + k`.
    pub head: DenseMeta<'a>,
    /// int16 LE, `J × d`: the source task vectors in the w format.
    pub source_w: &'a [u8],
}

/// Body of an MLP blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct MlpMeta<'a> {
    pub policies: u16,
    pub actions: u16,
    pub features: u16,
    pub inputs: u16,
    /// 0 = one trunk shared by all policies, 1 = one trunk per policy.
    pub trunk_layout: u8,
    pub obs_frac_bits: u8,
    pub psi_frac_bits: u8,
    pub w_frac_bits: u8,
    /// u16 LE, one per hidden layer.
    pub hidden_widths: &'a [u8],
    /// int32 LE Q31 multipliers of the observation quantizer, one per input.
    pub input_multiplier: &'a [u8],
    /// int8 shifts of the observation quantizer, one per input.
    pub input_shift: &'a [u8],
    /// int8 zero points of the quantized observation, one per input.
    pub input_zero_point: &'a [u8],
    /// int8 output zero point of each hidden layer, trunk-major.
    pub hidden_zero_point: &'a [u8],
    /// All hidden layers, trunk-major then layer order.
    pub trunk: DenseMeta<'a>,
    /// One head per policy, rows ordered action-major: row `a·d + k` is ψ_k(s, a).
    pub head: DenseMeta<'a>,
}

#[cfg(feature = "continuous")]
/// Body of a continuous blob ([`crate::continuous`]): an MLP whose head rows per policy are
/// the coefficients of an action basis instead of one row block per discrete action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct ContinuousMeta<'a> {
    /// 0 = the quadratic basis over `[−1, 1]²` (`crate::continuous::ActionBasis`).
    pub basis: u8,
    /// The MLP; its `actions` field counts the basis functions.
    #[serde(borrow)]
    pub mlp: MlpMeta<'a>,
}
