//! The universal model (USFA, Borsa et al. 2019): one network ψ(s, a, z) for every task vector
//! z, acting by GPI over the candidate set `C = {w} ∪ {w_1 … w_J}`.
//!
//! The network is the MLP of [`crate::mlp`] with one shared trunk and one ψ head, its input the
//! observation with z appended. z is quantized like an observation, by its own per-feature
//! quantizer, from the int16 w format (`w_frac_bits`):
//!
//! ```text
//! x_z,k  = clamp(zp_z,k + MBQM(z_k, m_z,k, s_z,k), −128, 127)           task input k
//! acc_r  = b_r + Σ_i W_ri·(x_i − zp_i) + Σ_k U_rk·(x_z,k − zp_z,k)     first layer, row r
//! ψ(s, a, z) = head(trunk(obs, z))                                      one head, A·d rows
//! Q_c(a) = ψ(s, a, z_c)ᵀ w,   c = 0 (z = w), 1 ..= J (z = w_j)
//! GPI    : action = argmax_a max_c Q_c(a); ties → lowest action, then lowest candidate
//! ```
//!
//! The first layer's task columns `U` are stored apart from its observation columns `W`, with
//! the same per-row scales. Since each `z_c` is fixed for a task, its whole contribution
//! `o_c,r = Σ_k U_rk·(x_z,k − zp_z,k)` is an exact int32 computed once, at
//! [`crate::Model::fold_task`], together with the usual fold of w into the head
//! ([`crate::fold`]). A folded decision then costs, per candidate, one trunk pass over the
//! observation inputs with `o_c` added to the first layer's accumulators, plus the A folded
//! head rows. The unfolded path computes the same `o_c` on the fly, so both paths see the same
//! trunk activations bit for bit; only the head fold rounds.
//!
//! The candidate index plays the policy's role in a [`Decision`] and in
//! [`crate::Model::q_values`]: 0 is `z = w`, `j + 1` is the source task `w_j`. Candidates are
//! not deduplicated: a task equal to a source gives two equal candidates, and the tie rule
//! reports the lower index.

use crate::blob::decode_body;
use crate::capacity::{MAX_FEATURES, MAX_SOURCES};
use crate::dense::ZeroPoint;
use crate::error::{Array, Dim, Error, Result};
use crate::fixed::{le_i32, requantize_i8};
use crate::fold::{split_i32, FoldedTask};
use crate::gpi::{Best, Decision};
use crate::kernel;
use crate::meta::{MlpMeta, UniversalMeta};
use crate::mlp::{check_requant, HeadBits, InputQuant, MlpModel};
use crate::scratch::Scratch;
use crate::task::Task;

/// A validated universal model borrowing its weights from the blob.
#[derive(Debug, Clone, Copy)]
pub struct UniversalModel<'a> {
    /// The trunk over the observation inputs and the one head, as a one-policy MLP.
    mlp: MlpModel<'a>,
    sources: usize,
    task_multiplier: &'a [u8],
    task_shift: &'a [u8],
    task_zero_point: &'a [u8],
    task_weights: &'a [u8],
    source_w: &'a [u8],
}

impl<'a> UniversalModel<'a> {
    /// Parses and validates a universal body. Checks, in order: the body decodes; at least one
    /// hidden layer; `J ≤` [`MAX_SOURCES`]; everything an MLP body checks (dims, capacities,
    /// its arrays, requantization, biases); then the task quantizer's, task columns' and source
    /// vectors' lengths and the task quantizer's requantization.
    pub(crate) fn parse(body: &'a [u8]) -> Result<UniversalModel<'a>> {
        let m: UniversalMeta<'a> = decode_body(body)?;
        if m.hidden_widths.is_empty() {
            return Err(Error::ZeroDimension(Dim::Layers));
        }
        let sources = usize::from(m.sources);
        if sources > MAX_SOURCES {
            return Err(Error::CapacityExceeded(Dim::Sources));
        }
        let mlp = MlpModel::from_meta(
            MlpMeta {
                policies: 1,
                actions: m.actions,
                features: m.features,
                inputs: m.inputs,
                trunk_layout: 0,
                obs_frac_bits: m.obs_frac_bits,
                psi_frac_bits: m.psi_frac_bits,
                w_frac_bits: m.w_frac_bits,
                hidden_widths: m.hidden_widths,
                input_multiplier: m.input_multiplier,
                input_shift: m.input_shift,
                input_zero_point: m.input_zero_point,
                hidden_zero_point: m.hidden_zero_point,
                trunk: m.trunk,
                head: m.head,
            },
            HeadBits::Eight,
        )?;
        let model = UniversalModel {
            mlp,
            sources,
            task_multiplier: m.task_multiplier,
            task_shift: m.task_shift,
            task_zero_point: m.task_zero_point,
            task_weights: m.task_weights,
            source_w: m.source_w,
        };
        let d = mlp.features();
        let expect = |array: Array, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::PayloadLengthMismatch(array))
            }
        };
        expect(Array::TaskMultiplier, m.task_multiplier.len(), 4 * d)?;
        expect(Array::TaskShift, m.task_shift.len(), d)?;
        expect(Array::TaskZeroPoint, m.task_zero_point.len(), d)?;
        expect(Array::TaskWeights, m.task_weights.len(), model.first_width() * d)?;
        expect(Array::SourceW, m.source_w.len(), 2 * sources * d)?;
        check_requant(m.task_multiplier, m.task_shift)?;
        Ok(model)
    }

    /// The trunk and the head, as a one-policy MLP over the observation inputs (its first
    /// layer without the task columns).
    pub fn mlp(&self) -> &MlpModel<'a> {
        &self.mlp
    }
    /// Number of source task vectors J stored in the blob.
    pub fn sources(&self) -> usize {
        self.sources
    }
    /// Number of GPI candidates, `J + 1`.
    pub fn candidates(&self) -> usize {
        self.sources + 1
    }
    /// Number of actions A.
    pub fn actions(&self) -> usize {
        self.mlp.actions()
    }
    /// Number of features d: the length of w and of every z.
    pub fn features(&self) -> usize {
        self.mlp.features()
    }
    /// Length of the observation vector (without z).
    pub fn inputs(&self) -> usize {
        self.mlp.inputs()
    }
    /// Source task vector `j`'s weight `k`, raw in the w format, or `None` out of range.
    pub fn source_w(&self, j: usize, k: usize) -> Option<i16> {
        if k >= self.features() {
            return None;
        }
        let at = 2 * (j * self.features() + k);
        match self.source_w.get(at..at + 2)? {
            &[lo, hi] => Some(i16::from_le_bytes([lo, hi])),
            _ => None,
        }
    }
    /// The quantizer of task input `k`, or `None` if `k ≥ d`.
    pub fn task_quant(&self, k: usize) -> Option<InputQuant> {
        Some(InputQuant {
            multiplier: le_i32(self.task_multiplier.get(4 * k..4 * k + 4)?),
            shift: *self.task_shift.get(k)? as i8,
            zero_point: *self.task_zero_point.get(k)? as i8,
        })
    }

    /// Width of the first hidden layer: the rows of the task columns.
    fn first_width(&self) -> usize {
        self.mlp.hidden_widths().next().unwrap_or(0)
    }

    /// `(rows, cols, offsets)` of a folded task: A head rows of h weights, then one int32
    /// first-layer offset per candidate and first-layer row.
    fn folded_shape(&self) -> (usize, usize, usize) {
        (self.actions(), self.mlp.head_inputs(), self.candidates() * self.first_width())
    }

    /// `(V, R)`: the int16 values and the rows a [`FoldedTask`] needs: `A·h` folded weights
    /// plus two per offset, `(J + 1)·h_0` offsets; A rows.
    pub fn folded_len(&self) -> (usize, usize) {
        let (rows, cols, offsets) = self.folded_shape();
        (rows * cols + 2 * offsets, rows)
    }

    /// Integer multiply-accumulates per unfolded GPI decision: per candidate, the task columns
    /// (`h_0·d`), the trunk, the head (`A·d·h`) and ψ·w (`A·d`).
    pub fn macs_per_decision(&self) -> usize {
        let (a, d, h) = (self.actions(), self.features(), self.mlp.head_inputs());
        self.candidates() * (self.first_width() * d + self.mlp.trunk_size().1 + a * d * h + a * d)
    }

    /// Integer multiply-accumulates per folded GPI decision: per candidate, the trunk over the
    /// observation inputs and A folded rows of h weights.
    pub fn macs_per_decision_folded(&self) -> usize {
        self.candidates() * (self.mlp.trunk_size().1 + self.actions() * self.mlp.head_inputs())
    }

    /// Candidate `c`'s quantized task input, centred and in kernel order: `x_z − zp_z`, z being
    /// w for `c = 0` and source `c − 1` otherwise. Entries past d are 0.
    fn centred_z(&self, c: usize, w: &[i16]) -> [i16; MAX_FEATURES] {
        let mut x = [0i8; MAX_FEATURES];
        let d = self.features();
        for (k, xk) in x.iter_mut().enumerate().take(d) {
            let raw = match c.checked_sub(1) {
                None => w.get(k).copied().unwrap_or(0),
                Some(j) => self.source_w(j, k).unwrap_or(0),
            };
            let q = self.task_quant(k).unwrap_or(InputQuant { multiplier: 0, shift: 0, zero_point: 0 });
            *xk = requantize_i8(i32::from(raw), q.multiplier, q.shift, q.zero_point, i8::MIN);
        }
        let mut zt = [0i16; MAX_FEATURES];
        kernel::center(x.get(..d).unwrap_or(&[]), ZeroPoint::PerElement(self.task_zero_point), &mut zt);
        zt
    }

    /// `o_r = Σ_k U_rk·(x_z,k − zp_z,k)`: row r's task-column contribution, exact in i32
    /// (`|o| ≤ 32·128·255`).
    #[inline]
    fn task_offset(&self, r: usize, zt: &[i16; MAX_FEATURES]) -> i32 {
        let d = self.features();
        match (self.task_weights.get(r * d..(r + 1) * d), zt.get(..d)) {
            (Some(row), Some(x)) => kernel::dot1_i8(row, x),
            _ => 0,
        }
    }

    /// Folds `task` into `out`: the head with w as for an MLP, and every candidate's first-layer
    /// offsets. Length and capacity are checked before `out` is touched.
    pub(crate) fn fold<const V: usize, const R: usize>(
        &self,
        task: &Task,
        out: &mut FoldedTask<V, R>,
    ) -> Result<()> {
        let w = self.mlp.task_weights(task)?;
        let (rows, cols, offsets) = self.folded_shape();
        FoldedTask::<V, R>::check_capacity_with(rows, cols, offsets)?;
        let h0 = self.first_width();
        let fill = |dst: &mut [i16]| {
            let mut pairs = dst.chunks_exact_mut(2);
            for c in 0..self.candidates() {
                let zt = self.centred_z(c, w);
                for r in 0..h0 {
                    if let Some([lo, hi]) = pairs.next() {
                        (*lo, *hi) = split_i32(self.task_offset(r, &zt));
                    }
                }
            }
        };
        out.fold_rows_with_offsets(task, (rows, cols), |r| self.mlp.head_block(r), offsets, fill)
    }

    /// GPI over the candidates from a folded task.
    pub(crate) fn gpi_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        let shape = self.folded_shape();
        folded.check_shape(shape.0, shape.1, shape.2)?;
        let mut best = Best::new();
        let mut base = 0;
        for c in 0..self.candidates() {
            let xt = self.mlp.trunk_forward_offset(0, obs, Some(&|r| folded.offset(base + r)), scratch)?;
            folded.for_each_q_shaped(0, shape.0, shape, xt, |a, q| best.offer(c as u8, a as u8, q))?;
            base += self.first_width();
        }
        best.get().ok_or(Error::ZeroDimension(Dim::Policies))
    }

    /// `Q_c(obs, a)` for every action from a folded task, into `out[..A]`.
    pub(crate) fn q_values_folded<const W: usize, const V: usize, const R: usize>(
        &self,
        candidate: usize,
        obs: &[i16],
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        if candidate >= self.candidates() {
            return Err(Error::PolicyOutOfRange);
        }
        let shape = self.folded_shape();
        folded.check_shape(shape.0, shape.1, shape.2)?;
        let out = out.get_mut(..self.actions()).ok_or(Error::OutputTooShort)?;
        let base = candidate * self.first_width();
        let xt = self.mlp.trunk_forward_offset(0, obs, Some(&|r| folded.offset(base + r)), scratch)?;
        let mut q = out.iter_mut();
        folded.for_each_q_shaped(0, shape.0, shape, xt, |_, value| {
            if let Some(q) = q.next() {
                *q = value;
            }
        })
    }

    /// The centred trunk output for candidate `c` (unfolded: the offsets computed on the fly).
    fn trunk_at<'s, const W: usize>(
        &self,
        c: usize,
        obs: &[i16],
        w: &[i16],
        scratch: &'s mut Scratch<W>,
    ) -> Result<&'s [i16]> {
        let zt = self.centred_z(c, w);
        self.mlp.trunk_forward_offset(0, obs, Some(&|r| self.task_offset(r, &zt)), scratch)
    }

    /// `ψ(obs, action, z_c)` as raw int16 values into `out[..d]`; `task` supplies z_0 = w.
    pub fn psi<const W: usize>(
        &self,
        candidate: usize,
        obs: &[i16],
        action: usize,
        task: &Task,
        scratch: &mut Scratch<W>,
        out: &mut [i16],
    ) -> Result<()> {
        let w = self.mlp.task_weights(task)?;
        if candidate >= self.candidates() {
            return Err(Error::PolicyOutOfRange);
        }
        if action >= self.actions() {
            return Err(Error::ActionOutOfRange);
        }
        let out = out.get_mut(..self.features()).ok_or(Error::OutputTooShort)?;
        let xt = self.trunk_at(candidate, obs, w, scratch)?;
        self.mlp.head_block(action)?.psi(xt, out);
        Ok(())
    }

    /// `Q_c(obs, a) = ψ(obs, a, z_c)ᵀ w` for every action, into `out[..A]`.
    pub(crate) fn q_values<const W: usize>(
        &self,
        candidate: usize,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
        out: &mut [i64],
    ) -> Result<()> {
        let w = self.mlp.task_weights(task)?;
        if candidate >= self.candidates() {
            return Err(Error::PolicyOutOfRange);
        }
        let out = out.get_mut(..self.actions()).ok_or(Error::OutputTooShort)?;
        let xt = self.trunk_at(candidate, obs, w, scratch)?;
        for (action, q) in out.iter_mut().enumerate() {
            *q = self.mlp.head_block(action)?.psi_dot_w(xt, w);
        }
        Ok(())
    }

    /// GPI over the candidates, unfolded.
    pub(crate) fn gpi<const W: usize>(
        &self,
        obs: &[i16],
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<Decision> {
        let w = self.mlp.task_weights(task)?;
        let mut best = Best::new();
        for c in 0..self.candidates() {
            let xt = self.trunk_at(c, obs, w, scratch)?;
            for action in 0..self.actions() {
                let q = self.mlp.head_block(action)?.psi_dot_w(xt, w);
                best.offer(c as u8, action as u8, q);
            }
        }
        best.get().ok_or(Error::ZeroDimension(Dim::Policies))
    }
}
