//! Tabular successor features: an int16 table `ψ[policy][state][action][feature]`.

use crate::blob::decode_body;
use crate::capacity::{MAX_ACTIONS, MAX_FEATURES, MAX_POLICIES};
use crate::error::{Array, Dim, Error, Result};
use crate::fixed::{dot_q, MAX_FRAC_BITS};
use crate::gpi::{Best, Decision};
use crate::meta::TabularMeta;
use crate::task::Task;

/// A validated tabular model borrowing its table from the blob.
#[derive(Debug, Clone, Copy)]
pub struct TabularModel<'a> {
    policies: usize,
    states: usize,
    actions: usize,
    features: usize,
    psi_frac_bits: u8,
    w_frac_bits: u8,
    psi: &'a [u8],
}

impl<'a> TabularModel<'a> {
    /// Parses and validates a tabular body.
    pub(crate) fn parse(body: &'a [u8]) -> Result<TabularModel<'a>> {
        let m: TabularMeta<'a> = decode_body(body)?;
        let policies = checked_dim(m.policies.into(), MAX_POLICIES, Dim::Policies)?;
        let states = checked_dim(m.states as usize, usize::MAX, Dim::States)?;
        let actions = checked_dim(m.actions.into(), MAX_ACTIONS, Dim::Actions)?;
        let features = checked_dim(m.features.into(), MAX_FEATURES, Dim::Features)?;
        if m.psi_frac_bits > MAX_FRAC_BITS || m.w_frac_bits > MAX_FRAC_BITS {
            return Err(Error::FracBitsOutOfRange);
        }
        let expected = policies
            .checked_mul(states)
            .and_then(|n| n.checked_mul(actions))
            .and_then(|n| n.checked_mul(features))
            .and_then(|n| n.checked_mul(2));
        if expected != Some(m.psi.len()) {
            return Err(Error::PayloadLengthMismatch(Array::Psi));
        }
        Ok(TabularModel {
            policies,
            states,
            actions,
            features,
            psi_frac_bits: m.psi_frac_bits,
            w_frac_bits: m.w_frac_bits,
            psi: m.psi,
        })
    }

    /// Number of source policies P.
    pub fn policies(&self) -> usize {
        self.policies
    }
    /// Number of states S.
    pub fn states(&self) -> usize {
        self.states
    }
    /// Number of actions A.
    pub fn actions(&self) -> usize {
        self.actions
    }
    /// Number of features d.
    pub fn features(&self) -> usize {
        self.features
    }
    /// Fractional bits of ψ.
    pub fn psi_frac_bits(&self) -> u8 {
        self.psi_frac_bits
    }
    /// Fractional bits of w.
    pub fn w_frac_bits(&self) -> u8 {
        self.w_frac_bits
    }

    /// The A rows (d int16 values each) of a [`TabularModel::psi_rows`] block: what
    /// `rows.chunks_exact(2·d)` gives, without its assertion that the chunk size is not zero,
    /// which the link-time no-panic proof (`scripts/no-panic.sh`) cannot discharge. Row `a` is
    /// bytes `2·d·a .. 2·d·(a + 1)`, always in range for a block of a parsed model.
    fn action_rows<'r>(&self, rows: &'r [u8]) -> impl Iterator<Item = &'r [u8]> + 'r {
        let n = 2 * self.features;
        (0..self.actions).map(move |a| rows.get(a * n..(a + 1) * n).unwrap_or(&[]))
    }

    /// ψ_policy(state, ·) as int16 LE bytes: A rows of d values.
    fn psi_rows(&self, policy: usize, state: usize) -> Result<&'a [u8]> {
        if policy >= self.policies {
            return Err(Error::PolicyOutOfRange);
        }
        if state >= self.states {
            return Err(Error::StateOutOfRange);
        }
        let row = 2 * self.actions * self.features;
        let start = (policy * self.states + state) * row;
        self.psi.get(start..start + row).ok_or(Error::StateOutOfRange)
    }

    /// ψ_policy(state, action) as raw int16 values, written into `out[..d]`.
    pub fn psi(&self, policy: usize, state: usize, action: usize, out: &mut [i16]) -> Result<()> {
        if action >= self.actions {
            return Err(Error::ActionOutOfRange);
        }
        let d = self.features;
        let rows = self.psi_rows(policy, state)?;
        let row = rows.get(2 * d * action..2 * d * (action + 1)).ok_or(Error::StateOutOfRange)?;
        let out = out.get_mut(..d).ok_or(Error::OutputTooShort)?;
        for (o, b) in out.iter_mut().zip(row.chunks_exact(2)) {
            *o = i16::from_le_bytes([b.first().copied().unwrap_or(0), b.get(1).copied().unwrap_or(0)]);
        }
        Ok(())
    }

    /// `Q_j(s, a) = ψ_j(s, a)ᵀ w` for every action, into `out[..A]`.
    pub(crate) fn q_values(&self, policy: usize, state: usize, task: &Task, out: &mut [i64]) -> Result<()> {
        let w = self.task_weights(task)?;
        let rows = self.psi_rows(policy, state)?;
        let out = out.get_mut(..self.actions).ok_or(Error::OutputTooShort)?;
        for (q, row) in out.iter_mut().zip(self.action_rows(rows)) {
            *q = dot_q(row, w);
        }
        Ok(())
    }

    /// GPI over all policies at `state`.
    pub(crate) fn gpi(&self, state: usize, task: &Task) -> Result<Decision> {
        let w = self.task_weights(task)?;
        let mut best = Best::new();
        for policy in 0..self.policies {
            let rows = self.psi_rows(policy, state)?;
            for (action, row) in self.action_rows(rows).enumerate() {
                best.offer(policy as u8, action as u8, dot_q(row, w));
            }
        }
        best.get().ok_or(Error::ZeroDimension(Dim::Policies))
    }

    fn task_weights<'t>(&self, task: &'t Task) -> Result<&'t [i16]> {
        if task.len() != self.features {
            return Err(Error::TaskLengthMismatch);
        }
        Ok(task.w())
    }
}

/// Checks `1 ≤ n ≤ max`.
pub(crate) fn checked_dim(n: usize, max: usize, dim: Dim) -> Result<usize> {
    if n == 0 {
        Err(Error::ZeroDimension(dim))
    } else if n > max {
        Err(Error::CapacityExceeded(dim))
    } else {
        Ok(n)
    }
}
