//! The largest model this build accepts.
//!
//! These bound every buffer in the crate, so the RAM that inference needs is known before
//! flashing. A blob whose dims exceed them is rejected with
//! [`Error::CapacityExceeded`](crate::Error::CapacityExceeded), never truncated.
//! The blob format itself allows larger values; raising a limit here is a rebuild, not a format
//! change.

/// Maximum number of source policies `P`.
pub const MAX_POLICIES: usize = 16;
/// Maximum number of source task vectors J of a universal model: its J + 1 candidates index
/// a [`crate::Decision`] as policies do.
pub const MAX_SOURCES: usize = MAX_POLICIES - 1;
/// Maximum number of discrete actions `A`.
pub const MAX_ACTIONS: usize = 32;
/// Maximum number of features `d`: the length of φ, ψ and w.
pub const MAX_FEATURES: usize = 32;
/// Maximum length of an MLP observation vector.
pub const MAX_INPUTS: usize = 64;
/// Maximum width of an MLP hidden layer.
pub const MAX_WIDTH: usize = 256;
/// Maximum number of hidden layers of an MLP trunk.
pub const MAX_HIDDEN_LAYERS: usize = 4;
/// Maximum number of inputs of an int16-weight ψ head ([`crate::ModelKind::Mlp16`]): its int32
/// accumulator holds `|b| + Σ|w|·|x̃| ≤ 2^30 + 128·2^15·255 < 2^31`. A format limit, not a build
/// capacity, so a wider model is rejected with its own error.
pub const MAX_WIDE_HEAD_INPUTS: usize = 128;

// Indices are reported as `u8` in a `Decision`; keep the limits in range of that.
const _: () = assert!(MAX_POLICIES <= 256 && MAX_ACTIONS <= 256);
// The int32 accumulator bound in `fixed` assumes at most 256 terms per dot product.
const _: () = assert!(MAX_WIDTH <= 256 && MAX_INPUTS <= 256);
const _: () = assert!((1u64 << 30) + (MAX_WIDE_HEAD_INPUTS as u64) * (1 << 15) * 255 < (1 << 31));
