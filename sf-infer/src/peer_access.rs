//! Read-only access to a validated MLP blob's raw arrays and to a folded task's rows, for
//! building a peer implementation of the same network from the same quantized numbers and
//! checking it against this crate (`bench/cmsis-peer`, the CMSIS-NN peer of `bench/mcu.sh`).
//!
//! Nothing here is needed for inference; it only exposes what [`crate::Model`] already holds.

use crate::blob::{decode_body, BlobView};
use crate::error::{Error, Result};
use crate::fold::FoldedTask;
use crate::meta::{DenseMeta, MlpMeta};
use crate::model::Model;

/// The arrays of a stack of dense rows, as stored in the blob (see `docs/BLOB_FORMAT.md`).
#[derive(Debug, Clone, Copy)]
pub struct DenseArrays<'a> {
    /// Row-major `[out][in]`, layer after layer. int8 in the trunk and in the heads of an MLP
    /// blob (kind 1); the heads of an MLP blob with int16 heads (kind 2) are int16
    /// little-endian, two bytes a weight, each row in kernel order (the weight of input `i`
    /// at [`kernel_index`]`(i, cols)`; `docs/BLOB_FORMAT.md`).
    pub weights: &'a [u8],
    /// int32 LE, one per output row.
    pub bias: &'a [u8],
    /// int32 LE Q31 multipliers, one per output row.
    pub multiplier: &'a [u8],
    /// int8 shifts, one per output row.
    pub shift: &'a [u8],
}

/// The raw arrays of an MLP blob.
#[derive(Debug, Clone, Copy)]
pub struct MlpArrays<'a> {
    /// int8 zero points of the quantized observation, one per input.
    pub input_zero_point: &'a [u8],
    /// int8 output zero point of each hidden layer, trunk-major.
    pub hidden_zero_point: &'a [u8],
    /// All hidden layers, trunk-major then layer order.
    pub trunk: DenseArrays<'a>,
    /// All heads, policy-major; row `a·d + k` of a head is ψ_k(s, a).
    pub head: DenseArrays<'a>,
}

impl<'a> From<DenseMeta<'a>> for DenseArrays<'a> {
    fn from(m: DenseMeta<'a>) -> Self {
        DenseArrays { weights: m.weights, bias: m.bias, multiplier: m.multiplier, shift: m.shift }
    }
}

/// The raw arrays of `blob`, which must be a valid MLP blob ([`Model::from_bytes`] accepts
/// it); [`Error::WrongInputKind`] for a tabular or universal one.
pub fn mlp_arrays(blob: &[u8]) -> Result<MlpArrays<'_>> {
    let view = BlobView::new_checked(blob)?;
    let Model::Mlp(_) = Model::from_view(&view)? else { return Err(Error::WrongInputKind) };
    let m: MlpMeta<'_> = decode_body(view.body())?;
    Ok(MlpArrays {
        input_zero_point: m.input_zero_point,
        hidden_zero_point: m.hidden_zero_point,
        trunk: m.trunk.into(),
        head: m.head.into(),
    })
}

impl<const V: usize, const R: usize> FoldedTask<V, R> {
    /// Folded row `r` (`policy·A + action`) of a model with `rows × cols` folded weights
    /// ([`Model::folded_len`]): `(v, c, E)`, with `Q = round((Σ_i v_i·(x_i − zp) + c)·2^-E)`
    /// (see [`crate::fold`]). **`v` is in kernel order**: the weight of input `i` is
    /// `v[kernel_index(i, cols)]` (groups of four stored as `[v0, v2, v1, v3]`, the order the
    /// Cortex-M4 kernels unpack int8 weights in). Errors as the folded decision does on a
    /// foreign buffer.
    pub fn folded_row(&self, r: usize, rows: usize, cols: usize) -> Result<(&[i16], i64, i8)> {
        self.row(r, rows, cols)
    }
}

/// The position of input `i` of a `cols`-wide folded row in kernel order (see
/// [`FoldedTask::folded_row`]); it is its own inverse.
pub const fn kernel_index(i: usize, cols: usize) -> usize {
    crate::kernel::kernel_index(i, cols)
}
