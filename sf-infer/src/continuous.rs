//! The continuous model: successor features over an action box, with a greedy step of fixed
//! cost and a certified error.
//!
//! Each source policy's SFs are represented in a fixed basis B(a) of the action
//! `a ∈ [−1, 1]²`: `ψ_j(s, a) = C_j(s)·B(a)`, with `C_j(s)` a `d × K` matrix from the network.
//! For the quadratic basis (the only one so far, [`ActionBasis::Quadratic2`]),
//!
//! ```text
//! B(a) = [1, x, y, x², x·y, y²],   a = (x, y)
//! Q_j(s, a) = ψ_j(s, a)ᵀ w = Σ_k (Σ_f w_f·C_j,fk(s))·B_k(a) = Σ_k c_jk(s)·B_k(a)
//! ```
//!
//! The network is the int8 MLP of [`crate::mlp`] whose head holds `K·d` rows per policy
//! (row `k·d + f` is `C_j,fk`) where a discrete MLP holds `A·d`. Folding w ([`crate::fold`])
//! turns those rows into the K coefficients `c_jk(s)` of a quadratic per policy, so a decision
//! never computes ψ. The greedy step over the box is exact with a fixed candidate set
//! ([`crate::action_box`]); GPI is the maximum over policies of each policy's box maximum.
//!
//! # The decision and its certificate
//! [`ContinuousDecision::eps_argmax`] bounds, in Q-LSBs and rounded up, how far the chosen
//! action's value can lie below `max_j max_{a ∈ box} Q_j(s, a)` of the integer model: the
//! upper bounds of every policy's maximization against the chosen value. Against the float
//! model the quantization error adds to it; the host measures that on held-out states.
//!
//! # Cost
//! One trunk pass, `P·6·h` folded head MACs, and at most 9 candidates per policy, each a
//! handful of `i64` products ([`ContinuousModel::greedy_candidates`]): fixed by the blob.

use crate::action_box::{self, BoxMax, ACTION_DIMS, COEFFICIENTS, FINE_BITS};
use crate::blob::{decode_body, ModelKind};
use crate::error::{Dim, Error, Result};
use crate::fold::FoldedTask;
use crate::meta::ContinuousMeta;
use crate::mlp::{HeadBits, MlpModel};
use crate::scratch::Scratch;
use crate::task::Task;

/// The basis in which a continuous model's ψ depends on the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionBasis {
    /// `[1, x, y, x², x·y, y²]` over `[−1, 1]²`: 6 head rows per feature and policy, and an
    /// exact box maximum ([`crate::action_box`]).
    Quadratic2,
}

impl ActionBasis {
    /// The basis byte in the blob.
    pub const fn code(self) -> u8 {
        match self {
            ActionBasis::Quadratic2 => 0,
        }
    }

    /// The basis of a blob byte.
    pub const fn from_code(code: u8) -> Result<ActionBasis> {
        match code {
            0 => Ok(ActionBasis::Quadratic2),
            other => Err(Error::UnknownActionBasis(other)),
        }
    }

    /// The number of basis functions K: head rows per feature and policy.
    pub const fn functions(self) -> usize {
        match self {
            ActionBasis::Quadratic2 => COEFFICIENTS,
        }
    }

    /// The dimension of the action box.
    pub const fn action_dims(self) -> usize {
        match self {
            ActionBasis::Quadratic2 => ACTION_DIMS,
        }
    }
}

/// One continuous decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContinuousDecision {
    /// The action, Q12 per dimension ([`crate::action_box::ONE`] is 1.0), inside the box.
    pub action: [i16; ACTION_DIMS],
    /// The source policy whose box maximum is the largest; ties go to the lowest index.
    pub policy: u8,
    /// `Q_policy(s, action)`, in Q-LSBs ([`crate::Model::q_frac_bits`]), rounded to nearest.
    pub q: i64,
    /// The certificate, in Q-LSBs rounded up: `q ≥ max_j max_{a ∈ box} Q_j(s, a) − eps_argmax`
    /// for the integer model (up to the ½ LSB of rounding `q` itself).
    pub eps_argmax: i64,
}

/// A validated continuous model borrowing its weights from the blob.
#[derive(Debug, Clone, Copy)]
pub struct ContinuousModel<'a> {
    basis: ActionBasis,
    mlp: MlpModel<'a>,
}

impl<'a> ContinuousModel<'a> {
    /// Parses and validates a continuous body.
    pub(crate) fn parse(body: &'a [u8]) -> Result<ContinuousModel<'a>> {
        let meta: ContinuousMeta<'a> = decode_body(body)?;
        let basis = ActionBasis::from_code(meta.basis)?;
        let mlp = MlpModel::from_meta(meta.mlp, HeadBits::Eight)?;
        if mlp.actions() != basis.functions() {
            return Err(Error::BasisMismatch);
        }
        Ok(ContinuousModel { basis, mlp })
    }

    /// The action basis.
    pub fn basis(&self) -> ActionBasis {
        self.basis
    }

    /// The underlying MLP (its `actions` are the basis functions).
    pub fn mlp(&self) -> &MlpModel<'a> {
        &self.mlp
    }

    /// The blob kind.
    pub fn kind(&self) -> ModelKind {
        ModelKind::Continuous
    }

    /// The most box candidates one decision evaluates: 9 per policy.
    pub fn greedy_candidates(&self) -> usize {
        self.mlp.policies() * action_box::MAX_CANDIDATES
    }

    /// The quadratic's coefficients `c_policy,k(obs)` for the task, into `out[..6]`, in Q-LSBs.
    pub(crate) fn coefficients<const W: usize>(
        &self,
        policy: usize,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        self.mlp.q_values(policy, obs, task, scratch, out)
    }

    /// [`ContinuousModel::coefficients`] from a folded task.
    pub(crate) fn coefficients_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        policy: usize,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        self.mlp.q_values_folded(policy, obs, folded, scratch, out)
    }

    /// Folds `task` into `out` ([`crate::fold`]).
    pub(crate) fn fold<const V: usize, const R: usize>(
        &self,
        task: &Task,
        out: &mut FoldedTask<V, R>,
    ) -> Result<()> {
        self.mlp.fold(task, out)
    }

    /// GPI over the box from the exact coefficients (ψ computed, then dotted with w).
    pub(crate) fn decide<const W: usize>(
        &self,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<ContinuousDecision> {
        let mut gpi = Gpi::new();
        self.mlp.for_each_q(obs, task, scratch, |policy, k, c| gpi.coefficient(policy, k, c))?;
        gpi.finish()
    }

    /// GPI over the box from a folded task: the same as [`ContinuousModel::decide`] except
    /// within the fold's rounding bound, with the same tie-break.
    pub(crate) fn decide_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<ContinuousDecision> {
        let mut gpi = Gpi::new();
        self.mlp.for_each_q_folded(obs, folded, scratch, |policy, k, c| gpi.coefficient(policy, k, c))?;
        gpi.finish()
    }
}

/// GPI over policies, fed one coefficient at a time in policy-major order.
struct Gpi {
    coefficients: [i64; COEFFICIENTS],
    best: Option<(usize, BoxMax)>,
    upper: i64,
    error: Option<Error>,
}

impl Gpi {
    fn new() -> Gpi {
        Gpi { coefficients: [0; COEFFICIENTS], best: None, upper: i64::MIN, error: None }
    }

    fn coefficient(&mut self, policy: usize, k: usize, c: i64) {
        if let Some(slot) = self.coefficients.get_mut(k) {
            *slot = c;
        }
        if k + 1 != COEFFICIENTS {
            return;
        }
        match action_box::maximize(&self.coefficients) {
            Ok(m) => {
                self.upper = self.upper.max(m.upper);
                if self.best.is_none_or(|(_, b)| m.value > b.value) {
                    self.best = Some((policy, m));
                }
            }
            Err(e) => self.error = self.error.or(Some(e)),
        }
    }

    fn finish(self) -> Result<ContinuousDecision> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let (policy, m) = self.best.ok_or(Error::ZeroDimension(Dim::Policies))?;
        let half = 1i64 << (FINE_BITS - 1);
        let lsb = 1i64 << FINE_BITS;
        // |value|, |upper| < 2^61 fine units, so neither sum overflows.
        let q = (m.value + half) >> FINE_BITS;
        let eps = (self.upper - m.value + lsb - 1) >> FINE_BITS;
        Ok(ContinuousDecision { action: m.action, policy: policy as u8, q, eps_argmax: eps })
    }
}
