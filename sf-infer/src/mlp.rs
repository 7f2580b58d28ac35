//! The quantized MLP: observation quantizer → int8 ReLU trunk → per-policy int16 ψ heads.
//!
//! ```text
//! obs (int16 Q-format) ─► x_0 = clamp(zp_in + obs·M_in)            per input
//!                     ─► x_l = relu-clamp(zp_l + (b + W_l (x_{l-1} − zp_{l-1}))·M_l)   hidden
//!                     ─► ψ_j(a,k) = clamp_i16((b + W_j (x_L − zp_L))·M_j)   head of policy j
//!                     ─► Q_j(a) = Σ_k ψ_j(a,k) · w_k                       exact in i64
//! ```
//! The trunk is either shared by all policies (computed once per decision) or one per policy.

use crate::blob::{decode_body, ModelKind};
use crate::capacity::{
    MAX_ACTIONS, MAX_FEATURES, MAX_HIDDEN_LAYERS, MAX_INPUTS, MAX_POLICIES, MAX_WIDE_HEAD_INPUTS, MAX_WIDTH,
};
use crate::dense::{Dense, ZeroPoint};
use crate::error::{Array, Dim, Error, Result};
use crate::fixed::{le_i32, requantize_i8, BIAS_LIMIT, MAX_FRAC_BITS, MULTIPLIER_MIN, SHIFT_MAX, SHIFT_MIN};
use crate::fold::FoldedTask;
use crate::gpi::{Best, Decision};
use crate::kernel;
use crate::meta::{DenseMeta, MlpMeta};
use crate::scratch::Scratch;
use crate::tabular::checked_dim;
use crate::task::Task;

/// Whether the policies share one trunk or each has its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrunkLayout {
    /// One trunk feeds every policy's head: the trunk runs once per decision.
    Shared,
    /// Each policy has its own trunk: the trunk runs once per policy per decision.
    PerPolicy,
}

impl TrunkLayout {
    /// The metadata byte of this layout.
    pub const fn code(self) -> u8 {
        match self {
            TrunkLayout::Shared => 0,
            TrunkLayout::PerPolicy => 1,
        }
    }
}

/// The width of the ψ-head weights; the trunk is always int8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadBits {
    /// int8 head weights ([`ModelKind::Mlp`]).
    Eight,
    /// int16 head weights ([`ModelKind::Mlp16`]): the int8 heads' rounding is what limits the
    /// GPI action agreement with f32 (`docs/EXPERIMENTS.md`), and with a folded task a decision
    /// costs the same either way.
    Sixteen,
}

impl HeadBits {
    /// Bytes per head weight.
    pub const fn bytes(self) -> usize {
        match self {
            HeadBits::Eight => 1,
            HeadBits::Sixteen => 2,
        }
    }

    /// The blob kind of an MLP with these heads.
    pub const fn kind(self) -> ModelKind {
        match self {
            HeadBits::Eight => ModelKind::Mlp,
            HeadBits::Sixteen => ModelKind::Mlp16,
        }
    }
}

/// The observation quantizer of one input: `x = clamp(zero_point + obs·M, −128, 127)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputQuant {
    /// Q31 multiplier of `M = multiplier · 2^(shift − 31)`.
    pub multiplier: i32,
    /// Shift of `M`.
    pub shift: i8,
    /// Zero point of the quantized input.
    pub zero_point: i8,
}

/// A validated MLP borrowing its weights from the blob.
#[derive(Debug, Clone, Copy)]
pub struct MlpModel<'a> {
    policies: usize,
    actions: usize,
    features: usize,
    inputs: usize,
    layout: TrunkLayout,
    layers: usize,
    widths: [u16; MAX_HIDDEN_LAYERS],
    obs_frac_bits: u8,
    psi_frac_bits: u8,
    w_frac_bits: u8,
    head_bits: HeadBits,
    input_multiplier: &'a [u8],
    input_shift: &'a [u8],
    input_zero_point: &'a [u8],
    hidden_zero_point: &'a [u8],
    trunk: DenseMeta<'a>,
    head: DenseMeta<'a>,
}

impl<'a> MlpModel<'a> {
    /// Parses and validates an MLP body whose head weights are `head_bits` wide.
    pub(crate) fn parse(body: &'a [u8], head_bits: HeadBits) -> Result<MlpModel<'a>> {
        Self::from_meta(decode_body(body)?, head_bits)
    }

    /// Validates decoded MLP metadata (the universal kind's trunk and head reuse it).
    pub(crate) fn from_meta(m: MlpMeta<'a>, head_bits: HeadBits) -> Result<MlpModel<'a>> {
        let policies = checked_dim(m.policies.into(), MAX_POLICIES, Dim::Policies)?;
        let actions = checked_dim(m.actions.into(), MAX_ACTIONS, Dim::Actions)?;
        let features = checked_dim(m.features.into(), MAX_FEATURES, Dim::Features)?;
        let inputs = checked_dim(m.inputs.into(), MAX_INPUTS, Dim::Inputs)?;
        let layout = match m.trunk_layout {
            0 => TrunkLayout::Shared,
            1 => TrunkLayout::PerPolicy,
            other => return Err(Error::UnknownTrunkLayout(other)),
        };
        if [m.obs_frac_bits, m.psi_frac_bits, m.w_frac_bits].iter().any(|&f| f > MAX_FRAC_BITS) {
            return Err(Error::FracBitsOutOfRange);
        }
        if !m.hidden_widths.len().is_multiple_of(2) {
            return Err(Error::PayloadLengthMismatch(Array::HiddenWidths));
        }
        let layers = m.hidden_widths.len() / 2;
        if layers > MAX_HIDDEN_LAYERS {
            return Err(Error::CapacityExceeded(Dim::Layers));
        }
        let mut widths = [0u16; MAX_HIDDEN_LAYERS];
        for (dst, src) in widths.iter_mut().zip(m.hidden_widths.chunks_exact(2)) {
            let w = u16::from_le_bytes([src.first().copied().unwrap_or(0), src.get(1).copied().unwrap_or(0)]);
            checked_dim(w.into(), MAX_WIDTH, Dim::Width)?;
            *dst = w;
        }
        let model = MlpModel {
            policies,
            actions,
            features,
            inputs,
            layout,
            layers,
            widths,
            obs_frac_bits: m.obs_frac_bits,
            psi_frac_bits: m.psi_frac_bits,
            w_frac_bits: m.w_frac_bits,
            head_bits,
            input_multiplier: m.input_multiplier,
            input_shift: m.input_shift,
            input_zero_point: m.input_zero_point,
            hidden_zero_point: m.hidden_zero_point,
            trunk: m.trunk,
            head: m.head,
        };
        if cfg!(sf_v6m) && head_bits == HeadBits::Sixteen {
            return Err(Error::WideHeadsUnsupported);
        }
        model.check_lengths()?;
        if head_bits == HeadBits::Sixteen && model.head_inputs() > MAX_WIDE_HEAD_INPUTS {
            return Err(Error::WideHeadTooWide);
        }
        check_requant(m.input_multiplier, m.input_shift)?;
        check_requant(m.trunk.multiplier, m.trunk.shift)?;
        check_requant(m.head.multiplier, m.head.shift)?;
        check_bias(m.trunk.bias)?;
        check_bias(m.head.bias)?;
        Ok(model)
    }

    fn check_lengths(&self) -> Result<()> {
        let expect = |array: Array, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::PayloadLengthMismatch(array))
            }
        };
        let n = self.inputs;
        expect(Array::InputMultiplier, self.input_multiplier.len(), 4 * n)?;
        expect(Array::InputShift, self.input_shift.len(), n)?;
        expect(Array::InputZeroPoint, self.input_zero_point.len(), n)?;
        let trunks = self.trunks();
        expect(Array::HiddenZeroPoint, self.hidden_zero_point.len(), trunks * self.layers)?;
        let (rows, weights) = self.trunk_size();
        expect(Array::TrunkWeights, self.trunk.weights.len(), trunks * weights)?;
        expect(Array::TrunkBias, self.trunk.bias.len(), 4 * trunks * rows)?;
        expect(Array::TrunkMultiplier, self.trunk.multiplier.len(), 4 * trunks * rows)?;
        expect(Array::TrunkShift, self.trunk.shift.len(), trunks * rows)?;
        let head_rows = self.policies * self.actions * self.features;
        let head_weights = head_rows * self.head_inputs() * self.head_bits.bytes();
        expect(Array::HeadWeights, self.head.weights.len(), head_weights)?;
        expect(Array::HeadBias, self.head.bias.len(), 4 * head_rows)?;
        expect(Array::HeadMultiplier, self.head.multiplier.len(), 4 * head_rows)?;
        expect(Array::HeadShift, self.head.shift.len(), head_rows)?;
        Ok(())
    }

    /// Number of source policies P.
    pub fn policies(&self) -> usize {
        self.policies
    }
    /// Number of actions A.
    pub fn actions(&self) -> usize {
        self.actions
    }
    /// Number of features d.
    pub fn features(&self) -> usize {
        self.features
    }
    /// Length of the observation vector.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Shared or per-policy trunk.
    pub fn layout(&self) -> TrunkLayout {
        self.layout
    }
    /// Widths of the hidden layers, input side first.
    pub fn hidden_widths(&self) -> impl Iterator<Item = usize> + '_ {
        self.widths.iter().take(self.layers).map(|&w| usize::from(w))
    }
    /// The width of the head weights.
    pub fn head_bits(&self) -> HeadBits {
        self.head_bits
    }
    /// The blob kind: [`ModelKind::Mlp`] or, with int16 heads, [`ModelKind::Mlp16`].
    pub fn kind(&self) -> ModelKind {
        self.head_bits.kind()
    }
    /// Fractional bits of the int16 observation.
    pub fn obs_frac_bits(&self) -> u8 {
        self.obs_frac_bits
    }
    /// Fractional bits of ψ.
    pub fn psi_frac_bits(&self) -> u8 {
        self.psi_frac_bits
    }
    /// Fractional bits of w.
    pub fn w_frac_bits(&self) -> u8 {
        self.w_frac_bits
    }
    /// The quantizer of input `i`, or `None` if `i ≥ inputs`.
    pub fn input_quant(&self, i: usize) -> Option<InputQuant> {
        Some(InputQuant {
            multiplier: le_i32(self.input_multiplier.get(4 * i..4 * i + 4)?),
            shift: *self.input_shift.get(i)? as i8,
            zero_point: *self.input_zero_point.get(i)? as i8,
        })
    }
    /// The output zero point of hidden layer `layer` of trunk `trunk`.
    pub fn hidden_zero_point(&self, trunk: usize, layer: usize) -> Option<i8> {
        if layer >= self.layers {
            return None;
        }
        self.hidden_zero_point.get(trunk * self.layers + layer).map(|&z| z as i8)
    }

    /// The number of trunks stored: 1 if shared, P if per policy.
    pub fn trunks(&self) -> usize {
        match self.layout {
            TrunkLayout::Shared => 1,
            TrunkLayout::PerPolicy => self.policies,
        }
    }

    /// The width a [`Scratch`] needs: the widest of the input and the hidden layers.
    pub fn scratch_width(&self) -> usize {
        self.hidden_widths().fold(self.inputs, usize::max)
    }

    /// Integer multiply-accumulates per GPI decision: trunk(s), heads, and ψ·w.
    pub fn macs_per_decision(&self) -> usize {
        let head_rows = self.policies * self.actions * self.features;
        self.trunk_runs() * self.trunk_size().1 + head_rows * self.head_inputs() + head_rows
    }

    /// Integer multiply-accumulates per [`Model::gpi_folded`](crate::Model::gpi_folded) call: trunk(s) plus one
    /// folded row of `h` weights per (policy, action).
    pub fn macs_per_decision_folded(&self) -> usize {
        self.trunk_runs() * self.trunk_size().1 + self.policies * self.actions * self.head_inputs()
    }

    /// `(V, R)`: the int16 weights and the rows a [`FoldedTask`] needs for this model.
    pub fn folded_len(&self) -> (usize, usize) {
        let rows = self.policies * self.actions;
        (rows * self.head_inputs(), rows)
    }

    fn trunk_runs(&self) -> usize {
        match self.layout {
            TrunkLayout::Shared => 1,
            TrunkLayout::PerPolicy => self.policies,
        }
    }

    /// (rows, weights) of one trunk.
    pub(crate) fn trunk_size(&self) -> (usize, usize) {
        self.layer_shapes().fold((0, 0), |(r, w), (cols, rows)| (r + rows, w + rows * cols))
    }

    /// `(inputs, outputs)` of each hidden layer.
    fn layer_shapes(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let mut cols = self.inputs;
        self.hidden_widths().map(move |rows| {
            let shape = (cols, rows);
            cols = rows;
            shape
        })
    }

    /// The width of the head's input: the last hidden layer, or the inputs if there is none.
    pub(crate) fn head_inputs(&self) -> usize {
        self.hidden_widths().last().unwrap_or(self.inputs)
    }

    /// Runs trunk `trunk` on `obs`; returns the last activations, centred and in kernel order
    /// ([`crate::kernel`]), in `scratch`'s int16 buffer.
    fn trunk_forward<'s, const W: usize>(
        &self,
        trunk: usize,
        obs: &[i16],
        scratch: &'s mut Scratch<W>,
    ) -> Result<&'s [i16]> {
        self.trunk_forward_offset(trunk, obs, None, scratch)
    }

    /// [`MlpModel::trunk_forward`] with `offset(r)` added to row r's accumulator of the first
    /// hidden layer (the universal kind's folded task columns, [`crate::universal`]); one copy
    /// for both kinds ([`Dense::forward_relu`]).
    pub(crate) fn trunk_forward_offset<'s, const W: usize>(
        &self,
        trunk: usize,
        obs: &[i16],
        offset: Option<&dyn Fn(usize) -> i32>,
        scratch: &'s mut Scratch<W>,
    ) -> Result<&'s [i16]> {
        if obs.len() != self.inputs {
            return Err(Error::InputLengthMismatch);
        }
        if self.scratch_width() > W {
            return Err(Error::ScratchTooSmall);
        }
        let Scratch { xt, a, b } = scratch;
        let xt = &mut xt.0;
        let mut src: &mut [i8] = a;
        let mut dst: &mut [i8] = b;
        for (((x, &o), m), (&s, &z)) in src
            .iter_mut()
            .zip(obs)
            .zip(self.input_multiplier.chunks_exact(4))
            .zip(self.input_shift.iter().zip(self.input_zero_point))
        {
            *x = requantize_i8(i32::from(o), le_i32(m), s as i8, z as i8, i8::MIN);
        }
        let (rows_per_trunk, weights_per_trunk) = self.trunk_size();
        let mut row = trunk * rows_per_trunk;
        let mut weight = trunk * weights_per_trunk;
        let mut len = self.inputs;
        let mut zp = ZeroPoint::PerElement(self.input_zero_point);
        for (layer, (cols, rows)) in self.layer_shapes().enumerate() {
            let dense = self
                .trunk_layer(weight, row, rows, cols)
                .ok_or(Error::PayloadLengthMismatch(Array::TrunkWeights))?;
            let zp_out = self
                .hidden_zero_point(trunk, layer)
                .ok_or(Error::PayloadLengthMismatch(Array::HiddenZeroPoint))?;
            let x = src.get(..len).ok_or(Error::ScratchTooSmall)?;
            let x_centred = xt.get_mut(..len).ok_or(Error::ScratchTooSmall)?;
            kernel::center(x, zp, x_centred);
            let y = dst.get_mut(..rows).ok_or(Error::ScratchTooSmall)?;
            dense.forward_relu(x_centred, zp_out, y, if layer == 0 { offset } else { None });
            core::mem::swap(&mut src, &mut dst);
            row += rows;
            weight += rows * cols;
            len = rows;
            zp = ZeroPoint::Tensor(zp_out);
        }
        let x = src.get(..len).ok_or(Error::ScratchTooSmall)?;
        let x_centred = xt.get_mut(..len).ok_or(Error::ScratchTooSmall)?;
        kernel::center(x, zp, x_centred);
        let xt: &'s [i16] = xt;
        xt.get(..len).ok_or(Error::ScratchTooSmall)
    }

    /// The hidden layer whose weights start at `weight` and whose rows start at `row`.
    fn trunk_layer(&self, weight: usize, row: usize, rows: usize, cols: usize) -> Option<Dense<'a>> {
        let t = &self.trunk;
        Some(Dense {
            weights: t.weights.get(weight..weight + rows * cols)?,
            bias: t.bias.get(4 * row..4 * (row + rows))?,
            multiplier: t.multiplier.get(4 * row..4 * (row + rows))?,
            shift: t.shift.get(row..row + rows)?,
            cols,
        })
    }

    /// The ψ rows of `policy`'s head for `action`: d rows.
    fn head_rows(&self, policy: usize, action: usize) -> Result<Dense<'a>> {
        self.head_block(policy * self.actions + action)
    }

    /// The d ψ rows of head block `block = policy·A + action`.
    pub(crate) fn head_block(&self, block: usize) -> Result<Dense<'a>> {
        let start = block * self.features;
        let h = &self.head;
        Dense {
            weights: h.weights,
            bias: h.bias,
            multiplier: h.multiplier,
            shift: h.shift,
            cols: self.head_inputs(),
        }
        .rows_range(start, self.features)
        .ok_or(Error::PolicyOutOfRange)
    }

    /// `ψ_policy(obs, action)` as raw int16 values into `out[..d]`.
    pub fn psi<const W: usize>(
        &self,
        policy: usize,
        obs: &[i16],
        action: usize,
        scratch: &mut Scratch<W>,
        out: &mut [i16],
    ) -> Result<()> {
        if policy >= self.policies {
            return Err(Error::PolicyOutOfRange);
        }
        if action >= self.actions {
            return Err(Error::ActionOutOfRange);
        }
        let out = out.get_mut(..self.features).ok_or(Error::OutputTooShort)?;
        let xt = self.trunk_forward(self.trunk_of(policy), obs, scratch)?;
        self.head_rows(policy, action)?.psi(xt, out);
        Ok(())
    }

    fn trunk_of(&self, policy: usize) -> usize {
        match self.layout {
            TrunkLayout::Shared => 0,
            TrunkLayout::PerPolicy => policy,
        }
    }

    pub(crate) fn task_weights<'t>(&self, task: &'t Task) -> Result<&'t [i16]> {
        if task.len() != self.features {
            return Err(Error::TaskLengthMismatch);
        }
        Ok(task.w())
    }

    /// `Q_policy(obs, a) = ψ_policy(obs, a)ᵀ w` for every action, into `out[..A]`.
    pub(crate) fn q_values<const W: usize>(
        &self,
        policy: usize,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        let w = self.task_weights(task)?;
        if policy >= self.policies {
            return Err(Error::PolicyOutOfRange);
        }
        let out = out.get_mut(..self.actions).ok_or(Error::OutputTooShort)?;
        let xt = self.trunk_forward(self.trunk_of(policy), obs, scratch)?;
        for (action, q) in out.iter_mut().enumerate() {
            *q = self.head_rows(policy, action)?.psi_dot_w(xt, w);
        }
        Ok(())
    }

    /// GPI over all policies for `obs`.
    pub(crate) fn gpi<const W: usize>(
        &self,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        let mut best = Best::new();
        self.for_each_q(obs, task, scratch, |policy, action, q| best.offer(policy as u8, action as u8, q))?;
        best.get().ok_or(Error::ZeroDimension(Dim::Policies))
    }

    /// Calls `f(policy, action, Q)` for every head row, policies ascending and actions
    /// ascending within each, running each trunk once: the one walk that GPI and the
    /// continuous kind's greedy step share.
    pub(crate) fn for_each_q<const W: usize>(
        &self,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
        mut f: impl FnMut(usize, usize, i64),
    ) -> Result<()> {
        let w = self.task_weights(task)?;
        let mut heads = |policy: usize, xt: &[i16]| -> Result<()> {
            for action in 0..self.actions {
                f(policy, action, self.head_rows(policy, action)?.psi_dot_w(xt, w));
            }
            Ok(())
        };
        match self.layout {
            TrunkLayout::Shared => {
                let xt = self.trunk_forward(0, obs, scratch)?;
                for policy in 0..self.policies {
                    heads(policy, xt)?;
                }
            }
            TrunkLayout::PerPolicy => {
                for policy in 0..self.policies {
                    let xt = self.trunk_forward(policy, obs, scratch)?;
                    heads(policy, xt)?;
                }
            }
        }
        Ok(())
    }

    /// Folds `task` into `out` (see [`crate::fold`]). Length and capacity are checked before
    /// `out` is touched, so on those errors it keeps its previous task.
    pub(crate) fn fold<const V: usize, const R: usize>(
        &self,
        task: &Task,
        out: &mut FoldedTask<V, R>,
    ) -> Result<()> {
        self.task_weights(task)?;
        let (_, rows) = self.folded_len();
        let cols = self.head_inputs();
        FoldedTask::<V, R>::check_capacity(rows, cols)?;
        // Row r is block r (= policy·A + action) directly: no division, which the link-time
        // no-panic proof could not show to be by a non-zero A.
        out.fold_rows(task, rows, cols, |r| self.head_block(r))
    }

    /// `Q_policy(obs, a)` for every action from a folded task, into `out[..A]`.
    pub(crate) fn q_values_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        policy: usize,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        if policy >= self.policies {
            return Err(Error::PolicyOutOfRange);
        }
        let (rows, cols) = (self.policies * self.actions, self.head_inputs());
        folded.check(rows, cols)?;
        let out = out.get_mut(..self.actions).ok_or(Error::OutputTooShort)?;
        let xt = self.trunk_forward(self.trunk_of(policy), obs, scratch)?;
        let mut q = out.iter_mut();
        folded.for_each_q(policy * self.actions, self.actions, rows, cols, xt, |_, value| {
            if let Some(q) = q.next() {
                *q = value;
            }
        })
    }

    /// GPI over all policies for `obs` from a folded task.
    pub(crate) fn gpi_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        let mut best = Best::new();
        self.for_each_q_folded(obs, folded, scratch, |policy, action, q| {
            best.offer(policy as u8, action as u8, q)
        })?;
        best.get().ok_or(Error::ZeroDimension(Dim::Policies))
    }

    /// [`MlpModel::for_each_q`] from a folded task.
    pub(crate) fn for_each_q_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
        mut f: impl FnMut(usize, usize, i64),
    ) -> Result<()> {
        let (rows, cols) = (self.policies * self.actions, self.head_inputs());
        // Reject an empty or foreign buffer before running the trunk.
        folded.check(rows, cols)?;
        // Row r = policy·A + action, walked with counters: no division, which the link-time
        // no-panic proof could not show to be by a non-zero A.
        let mut offer = |first_policy: usize, n_rows: usize, xt: &[i16]| -> Result<()> {
            let (mut policy, mut action) = (first_policy, 0usize);
            folded.for_each_q(first_policy * self.actions, n_rows, rows, cols, xt, |_, q| {
                f(policy, action, q);
                action += 1;
                if action == self.actions {
                    action = 0;
                    policy += 1;
                }
            })
        };
        match self.layout {
            TrunkLayout::Shared => {
                let xt = self.trunk_forward(0, obs, scratch)?;
                offer(0, rows, xt)
            }
            TrunkLayout::PerPolicy => {
                for policy in 0..self.policies {
                    let xt = self.trunk_forward(policy, obs, scratch)?;
                    offer(policy, self.actions, xt)?;
                }
                Ok(())
            }
        }
    }
}

/// Every multiplier in `[2^30, 2^31)` and every shift in `SHIFT_MIN..=SHIFT_MAX`.
pub(crate) fn check_requant(multiplier: &[u8], shift: &[u8]) -> Result<()> {
    let bad_m = multiplier.chunks_exact(4).any(|m| le_i32(m) < MULTIPLIER_MIN);
    let bad_s = shift.iter().any(|&s| !(SHIFT_MIN..=SHIFT_MAX).contains(&(s as i8)));
    if bad_m || bad_s {
        Err(Error::InvalidRequantization)
    } else {
        Ok(())
    }
}

fn check_bias(bias: &[u8]) -> Result<()> {
    if bias.chunks_exact(4).any(|b| le_i32(b).unsigned_abs() > BIAS_LIMIT.unsigned_abs()) {
        Err(Error::BiasOutOfRange)
    } else {
        Ok(())
    }
}
