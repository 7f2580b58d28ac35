//! Generalized policy improvement: `a = argmax_a max_j ψ_j(s, a)ᵀ w`.

/// The GPI choice for one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// The chosen action, `argmax_a max_j Q_j(s, a)`.
    pub action: u8,
    /// The source policy j whose value attains the maximum for that action.
    pub policy: u8,
    /// `max_j Q_j(s, action)` as a raw fixed-point value with
    /// [`crate::Model::q_frac_bits`] fractional bits.
    pub q: i64,
}

/// Running argmax with the documented tie-break.
///
/// Candidates are offered with `policy` ascending in the outer loop and `action` ascending in
/// the inner one. The best is the largest `q`; ties go to the lowest action, then to the lowest
/// policy.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Best(Option<Decision>);

impl Best {
    pub(crate) const fn new() -> Best {
        Best(None)
    }

    #[inline]
    pub(crate) fn offer(&mut self, policy: u8, action: u8, q: i64) {
        let better = match self.0 {
            None => true,
            Some(b) => q > b.q || (q == b.q && action < b.action),
        };
        if better {
            self.0 = Some(Decision { action, policy, q });
        }
    }

    pub(crate) fn get(self) -> Option<Decision> {
        self.0
    }
}
