//! Working memory for MLP inference, sized at compile time.

use crate::capacity::MAX_WIDTH;

/// Two int8 activation buffers of `W` bytes each, used in ping-pong through the layers.
///
/// RAM: exactly `2·W` bytes. `W` must be at least the model's widest layer, counting the input
/// layer ([`crate::Model::scratch_width`]); otherwise inference returns
/// [`Error::ScratchTooSmall`](crate::Error::ScratchTooSmall). Tabular models need no scratch and
/// accept any `W`, including 0.
#[derive(Debug, Clone)]
pub struct Scratch<const W: usize = MAX_WIDTH> {
    pub(crate) a: [i8; W],
    pub(crate) b: [i8; W],
}

impl<const W: usize> Scratch<W> {
    /// Zeroed scratch. `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        Scratch { a: [0; W], b: [0; W] }
    }

    /// The RAM this scratch occupies, in bytes.
    pub const BYTES: usize = 2 * W;
}

impl<const W: usize> Default for Scratch<W> {
    fn default() -> Self {
        Self::new()
    }
}
