//! The model: either kind behind one API, parsed once from a blob.

use crate::blob::{BlobView, ModelKind};
#[cfg(feature = "continuous")]
use crate::continuous::{ContinuousDecision, ContinuousModel};
use crate::error::{Error, Result};
use crate::fold::FoldedTask;
use crate::gpi::Decision;
use crate::mlp::{HeadBits, MlpModel};
use crate::scratch::Scratch;
use crate::tabular::TabularModel;
use crate::task::Task;
#[cfg(feature = "universal")]
use crate::universal::UniversalModel;

/// What a model decides on: a state index for tabular models, an observation for MLPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input<'i> {
    /// A state index `s < S` of a tabular model.
    State(u32),
    /// An observation vector of int16 Q-format values with [`Model::obs_frac_bits`] fractional
    /// bits, for an MLP.
    Observation(&'i [i16]),
}

/// A validated model, borrowing its arrays from the blob (usually a `&'static [u8]` in flash).
///
/// Once [`Model::from_bytes`] has succeeded, no call on the model can read out of bounds or
/// panic; the remaining errors are about the arguments (a policy, state, observation or task
/// that does not fit the model).
#[derive(Debug, Clone, Copy)]
pub enum Model<'a> {
    /// A tabular int16 ψ table.
    Tabular(TabularModel<'a>),
    /// A quantized MLP.
    Mlp(MlpModel<'a>),
    /// A universal network ψ(s, a, z) with GPI over `{w} ∪ {w_j}` ([`crate::universal`]).
    #[cfg(feature = "universal")]
    #[cfg_attr(docsrs, doc(cfg(feature = "universal")))]
    Universal(UniversalModel<'a>),
    /// SFs over a continuous action box, with an exact greedy step ([`crate::continuous`]).
    #[cfg(feature = "continuous")]
    #[cfg_attr(docsrs, doc(cfg(feature = "continuous")))]
    Continuous(ContinuousModel<'a>),
}

impl<'a> Model<'a> {
    /// Validates `bytes` completely (container, metadata, dims, capacities, array lengths,
    /// quantization parameters) and returns the model.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Model<'a>> {
        Self::from_view(&BlobView::new_checked(bytes)?)
    }

    /// Validates the body of an already checked container.
    pub fn from_view(view: &BlobView<'a>) -> Result<Model<'a>> {
        match view.kind() {
            ModelKind::Tabular => TabularModel::parse(view.body()).map(Model::Tabular),
            // One call site, so the parser stays inline (two cost the M0 ~150 B of stack at boot).
            kind @ (ModelKind::Mlp | ModelKind::Mlp16) => {
                let bits = if kind == ModelKind::Mlp16 { HeadBits::Sixteen } else { HeadBits::Eight };
                MlpModel::parse(view.body(), bits).map(Model::Mlp)
            }
            #[cfg(feature = "universal")]
            ModelKind::Universal => UniversalModel::parse(view.body()).map(Model::Universal),
            #[cfg(not(feature = "universal"))]
            ModelKind::Universal => Err(Error::UniversalUnsupported),
            #[cfg(feature = "continuous")]
            ModelKind::Continuous => ContinuousModel::parse(view.body()).map(Model::Continuous),
            #[cfg(not(feature = "continuous"))]
            ModelKind::Continuous => Err(Error::ContinuousUnsupported),
        }
    }

    /// The model kind.
    pub fn kind(&self) -> ModelKind {
        match self {
            Model::Tabular(_) => ModelKind::Tabular,
            Model::Mlp(m) => m.kind(),
            #[cfg(feature = "universal")]
            Model::Universal(_) => ModelKind::Universal,
            #[cfg(feature = "continuous")]
            Model::Continuous(_) => ModelKind::Continuous,
        }
    }

    /// Number of source policies P; for a universal model, its GPI candidates `J + 1`, which
    /// index a [`Decision`]'s `policy` the same way.
    pub fn policies(&self) -> usize {
        match self {
            Model::Tabular(m) => m.policies(),
            Model::Mlp(m) => m.policies(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.candidates(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().policies(),
        }
    }

    /// Number of actions A.
    pub fn actions(&self) -> usize {
        match self {
            Model::Tabular(m) => m.actions(),
            Model::Mlp(m) => m.actions(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.actions(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().actions(),
        }
    }

    /// Number of features d: the length of w.
    pub fn features(&self) -> usize {
        match self {
            Model::Tabular(m) => m.features(),
            Model::Mlp(m) => m.features(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.features(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().features(),
        }
    }

    /// Fractional bits of ψ.
    pub fn psi_frac_bits(&self) -> u8 {
        match self {
            Model::Tabular(m) => m.psi_frac_bits(),
            Model::Mlp(m) => m.psi_frac_bits(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.mlp().psi_frac_bits(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().psi_frac_bits(),
        }
    }

    /// Fractional bits of the task weights w.
    pub fn w_frac_bits(&self) -> u8 {
        match self {
            Model::Tabular(m) => m.w_frac_bits(),
            Model::Mlp(m) => m.w_frac_bits(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.mlp().w_frac_bits(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().w_frac_bits(),
        }
    }

    /// Fractional bits of Q values: `psi_frac_bits + w_frac_bits`.
    pub fn q_frac_bits(&self) -> u8 {
        self.psi_frac_bits() + self.w_frac_bits()
    }

    /// Fractional bits of an MLP observation; `None` for a tabular model.
    pub fn obs_frac_bits(&self) -> Option<u8> {
        match self {
            Model::Tabular(_) => None,
            Model::Mlp(m) => Some(m.obs_frac_bits()),
            #[cfg(feature = "universal")]
            Model::Universal(m) => Some(m.mlp().obs_frac_bits()),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => Some(m.mlp().obs_frac_bits()),
        }
    }

    /// The length of an observation, the [`Input::Observation`] this model decides on; `None`
    /// for a tabular model, which takes an [`Input::State`].
    pub fn observation_len(&self) -> Option<usize> {
        match self {
            Model::Tabular(_) => None,
            Model::Mlp(m) => Some(m.inputs()),
            #[cfg(feature = "universal")]
            Model::Universal(m) => Some(m.inputs()),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => Some(m.mlp().inputs()),
        }
    }

    /// The smallest `W` of a [`Scratch<W>`] this model accepts (0 for tabular models).
    /// The scratch then takes about `4·W` bytes of RAM (exactly
    /// [`crate::scratch::scratch_bytes`]`(W)`: two int8 buffers and one int16 buffer of `W`).
    pub fn scratch_width(&self) -> usize {
        match self {
            Model::Tabular(_) => 0,
            Model::Mlp(m) => m.scratch_width(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.mlp().scratch_width(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().scratch_width(),
        }
    }

    /// Integer multiply-accumulates per [`Model::gpi`] call.
    pub fn macs_per_decision(&self) -> usize {
        match self {
            Model::Tabular(m) => m.policies() * m.actions() * m.features(),
            Model::Mlp(m) => m.macs_per_decision(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.macs_per_decision(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().macs_per_decision(),
        }
    }

    /// Integer multiply-accumulates per [`Model::gpi_folded`] call. For a tabular model
    /// folding changes nothing, so this equals [`Model::macs_per_decision`].
    pub fn macs_per_decision_folded(&self) -> usize {
        match self {
            Model::Tabular(_) => self.macs_per_decision(),
            Model::Mlp(m) => m.macs_per_decision_folded(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.macs_per_decision_folded(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().macs_per_decision_folded(),
        }
    }

    /// `(V, R)`: the smallest const parameters of a [`FoldedTask<V, R>`] for this model
    /// (`(0, 0)` for a tabular model).
    pub fn folded_len(&self) -> (usize, usize) {
        match self {
            Model::Tabular(_) => (0, 0),
            Model::Mlp(m) => m.folded_len(),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.folded_len(),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.mlp().folded_len(),
        }
    }

    /// Prepares `task` for [`Model::gpi_folded`]: `O(P·A·d·h)` once, so that each decision
    /// costs [`Model::macs_per_decision_folded`]. See [`crate::fold`] for the arithmetic and
    /// its error bound.
    ///
    /// Errors: [`Error::TaskLengthMismatch`], [`Error::FoldBufferTooSmall`]; on either, `out`
    /// keeps the task it held before.
    pub fn fold_task<const V: usize, const R: usize>(
        &self,
        task: &Task,
        out: &mut FoldedTask<V, R>,
    ) -> Result<()> {
        match self {
            Model::Tabular(m) => {
                if task.len() != m.features() {
                    return Err(Error::TaskLengthMismatch);
                }
                out.set_plain(task);
                Ok(())
            }
            Model::Mlp(m) => m.fold(task, out),
            #[cfg(feature = "universal")]
            Model::Universal(m) => m.fold(task, out),
            #[cfg(feature = "continuous")]
            Model::Continuous(m) => m.fold(task, out),
        }
    }

    /// [`Model::q_values`] from a folded task.
    pub fn q_values_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        policy: usize,
        input: Input<'_>,
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        match (self, input) {
            (Model::Tabular(m), Input::State(s)) => m.q_values(policy, s as usize, folded.plain()?, out),
            (Model::Mlp(m), Input::Observation(obs)) => m.q_values_folded(policy, obs, folded, scratch, out),
            #[cfg(feature = "universal")]
            (Model::Universal(m), Input::Observation(obs)) => {
                m.q_values_folded(policy, obs, folded, scratch, out)
            }
            #[cfg(feature = "continuous")]
            (Model::Continuous(m), Input::Observation(obs)) => {
                m.coefficients_folded(policy, obs, folded, scratch, out)
            }
            _ => Err(Error::WrongInputKind),
        }
    }

    /// [`Model::gpi`] from a folded task: the same decision except where two candidates' Q
    /// values lie within the rounding bound of [`crate::fold`]; same tie-break.
    ///
    /// Errors as [`Model::gpi`], plus [`Error::NoTask`] for an empty `folded` and
    /// [`Error::FoldMismatch`] for one folded for another model.
    pub fn gpi_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        input: Input<'_>,
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        match (self, input) {
            (Model::Tabular(m), Input::State(s)) => m.gpi(s as usize, folded.plain()?),
            (Model::Mlp(m), Input::Observation(obs)) => m.gpi_folded(obs, folded, scratch),
            #[cfg(feature = "universal")]
            (Model::Universal(m), Input::Observation(obs)) => m.gpi_folded(obs, folded, scratch),
            #[cfg(feature = "continuous")]
            (Model::Continuous(_), _) => Err(Error::ActionSpaceMismatch),
            _ => Err(Error::WrongInputKind),
        }
    }

    /// A task for this model from raw fixed-point weights, checked against the model's d.
    pub fn task(&self, w: &[i16]) -> Result<Task> {
        if w.len() != self.features() {
            return Err(Error::TaskLengthMismatch);
        }
        Task::new(w)
    }

    /// `Q_policy(input, a) = ψ_policy(input, a)ᵀ w` for each action a, into `out[..A]`, as raw
    /// values with [`Model::q_frac_bits`] fractional bits.
    pub fn q_values<const W: usize>(
        &self,
        policy: usize,
        input: Input<'_>,
        task: &Task,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        match (self, input) {
            (Model::Tabular(m), Input::State(s)) => m.q_values(policy, s as usize, task, out),
            (Model::Mlp(m), Input::Observation(obs)) => m.q_values(policy, obs, task, scratch, out),
            #[cfg(feature = "universal")]
            (Model::Universal(m), Input::Observation(obs)) => m.q_values(policy, obs, task, scratch, out),
            #[cfg(feature = "continuous")]
            (Model::Continuous(m), Input::Observation(obs)) => {
                m.coefficients(policy, obs, task, scratch, out)
            }
            _ => Err(Error::WrongInputKind),
        }
    }

    /// GPI: `action = argmax_a max_j ψ_j(input, a)ᵀ w`, with the policy j that attains it.
    ///
    /// Ties go to the lowest action index, then the lowest policy index. Cost:
    /// [`Model::macs_per_decision`] MACs, a scratch of about `4·W` bytes and no recursion.
    pub fn gpi<const W: usize>(
        &self,
        input: Input<'_>,
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        match (self, input) {
            (Model::Tabular(m), Input::State(s)) => m.gpi(s as usize, task),
            (Model::Mlp(m), Input::Observation(obs)) => m.gpi(obs, task, scratch),
            #[cfg(feature = "universal")]
            (Model::Universal(m), Input::Observation(obs)) => m.gpi(obs, task, scratch),
            #[cfg(feature = "continuous")]
            (Model::Continuous(_), _) => Err(Error::ActionSpaceMismatch),
            _ => Err(Error::WrongInputKind),
        }
    }

    /// The continuous greedy step with GPI: the action in the box that maximizes
    /// `max_j ψ_j(input, a)ᵀ w`, its policy, its Q and its certificate ([`crate::continuous`]).
    ///
    /// Errors: [`Error::ActionSpaceMismatch`] for a discrete model, [`Error::WrongInputKind`]
    /// for a state index, and the errors of [`Model::gpi`].
    #[cfg(feature = "continuous")]
    #[cfg_attr(docsrs, doc(cfg(feature = "continuous")))]
    pub fn decide_continuous<const W: usize>(
        &self,
        input: Input<'_>,
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<ContinuousDecision> {
        match (self, input) {
            (Model::Continuous(m), Input::Observation(obs)) => m.decide(obs, task, scratch),
            (Model::Continuous(_), Input::State(_)) => Err(Error::WrongInputKind),
            _ => Err(Error::ActionSpaceMismatch),
        }
    }

    /// [`Model::decide_continuous`] from a folded task: the same decision except where two
    /// candidates lie within the fold's rounding bound; same tie-break.
    #[cfg(feature = "continuous")]
    #[cfg_attr(docsrs, doc(cfg(feature = "continuous")))]
    pub fn decide_continuous_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        input: Input<'_>,
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<ContinuousDecision> {
        match (self, input) {
            (Model::Continuous(m), Input::Observation(obs)) => m.decide_folded(obs, folded, scratch),
            (Model::Continuous(_), Input::State(_)) => Err(Error::WrongInputKind),
            _ => Err(Error::ActionSpaceMismatch),
        }
    }
}
