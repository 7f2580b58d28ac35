//! A task: the reward weights w of `R(s, a) = φ(s, a)ᵀ w`, in fixed point.

use crate::capacity::MAX_FEATURES;
use crate::error::{Dim, Error, Result};

/// The weights w of a task as int16 Q-format values, with the model's `w_frac_bits`
/// fractional bits ([`crate::Model::w_frac_bits`]).
///
/// A task lives in RAM (`2·MAX_FEATURES + 1` bytes) and can be replaced at any time, for
/// example when a `SetTask` frame arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Task {
    w: [i16; MAX_FEATURES],
    len: u8,
}

impl Task {
    /// A placeholder with no weights, for buffers filled later.
    pub(crate) const EMPTY: Task = Task { w: [0; MAX_FEATURES], len: 0 };

    /// A task from raw fixed-point weights.
    ///
    /// Errors: [`Error::ZeroDimension`] for an empty w, [`Error::CapacityExceeded`] for more
    /// than [`MAX_FEATURES`] weights.
    pub fn new(w: &[i16]) -> Result<Task> {
        let mut task = Task { w: [0; MAX_FEATURES], len: 0 };
        task.set(w)?;
        Ok(task)
    }

    /// Replaces the weights in place. On error the task is left unchanged.
    pub fn set(&mut self, w: &[i16]) -> Result<()> {
        if w.is_empty() {
            return Err(Error::ZeroDimension(Dim::Features));
        }
        let dst = self.w.get_mut(..w.len()).ok_or(Error::CapacityExceeded(Dim::Features))?;
        dst.copy_from_slice(w);
        // MAX_FEATURES ≤ 256 is asserted in `capacity`, so the length fits.
        self.len = w.len() as u8;
        Ok(())
    }

    /// The raw weights.
    pub fn w(&self) -> &[i16] {
        self.w.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// The number of weights d.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Always false: a task has at least one weight.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}
