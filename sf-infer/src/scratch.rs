//! Working memory for MLP inference, sized at compile time.

use crate::capacity::MAX_WIDTH;

/// `W` half-words, 4-byte aligned so the Cortex-M4 kernels can load them in pairs (`LDRD`).
#[derive(Debug, Clone)]
#[repr(C, align(4))]
pub(crate) struct Wide<const W: usize>(pub(crate) [i16; W]);

/// Two int8 activation buffers of `W` bytes each, used in ping-pong through the layers, and
/// one buffer of `W` int16 values for a layer's centred input in kernel order
/// (`docs/KERNELS.md`).
///
/// RAM: [`Scratch::BYTES`] = [`scratch_bytes`]`(W)`, about `4·W` bytes. `W` must be at least the
/// model's widest layer, counting the input layer ([`crate::Model::scratch_width`]); otherwise
/// inference returns [`Error::ScratchTooSmall`](crate::Error::ScratchTooSmall). Tabular models
/// need no scratch and accept any `W`, including 0.
#[derive(Debug, Clone)]
pub struct Scratch<const W: usize = MAX_WIDTH> {
    pub(crate) xt: Wide<W>,
    pub(crate) a: [i8; W],
    pub(crate) b: [i8; W],
}

impl<const W: usize> Scratch<W> {
    /// Zeroed scratch. `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        Scratch { xt: Wide([0; W]), a: [0; W], b: [0; W] }
    }

    /// The RAM this scratch occupies, in bytes.
    pub const BYTES: usize = core::mem::size_of::<Self>();
}

/// The exact size in bytes of a `Scratch<W>`, for RAM budgets computed from a blob's
/// [`crate::Model::scratch_width`] before any buffer exists: the int16 buffer rounded up to
/// the 4-byte alignment, then the two int8 buffers, the total rounded up again.
pub const fn scratch_bytes(w: usize) -> usize {
    ((2 * w).div_ceil(4) * 4 + 2 * w).div_ceil(4) * 4
}

impl<const W: usize> Default for Scratch<W> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scratch_bytes_is_exact() {
        assert_eq!(Scratch::<0>::BYTES, scratch_bytes(0));
        assert_eq!(Scratch::<64>::BYTES, 256);
        assert_eq!(Scratch::<64>::BYTES, scratch_bytes(64));
        assert_eq!(Scratch::<6>::BYTES, scratch_bytes(6));
        assert_eq!(Scratch::<7>::BYTES, scratch_bytes(7));
        assert_eq!(Scratch::<256>::BYTES, scratch_bytes(256));
    }
}
