//! Task folding: combine w with the ψ heads once per task, so a decision skips ψ entirely.
//!
//! For an MLP head row block (policy j, action a) with int8 weights `W_k`, int32 bias `b_k`
//! and requantization `M_k` per feature k, the unfolded Q (in Q-LSBs, `f_ψ + f_w` fractional
//! bits) is `Q = Σ_k round(M_k·(b_k + W_k·x̃))·w_k`, with `x̃ = x − zp` the centred last
//! activations. Dropping the per-ψ rounding gives a linear function of `x̃`:
//!
//! ```text
//! Q ≈ Σ_i V_i·x̃_i + C,   V_i = Σ_k M_k·W_ki·w_k,   C = Σ_k M_k·b_k·w_k
//! ```
//!
//! [`FoldedTask`] stores `v_i = round(V_i·2^E)` as int16 and `c = round(C·2^E)` as int64 (the
//! sum `C` rounded once, not term by term), with one exponent `E` per (j, a) chosen so that
//! `max_i |v_i|` uses the int16 range: the largest E at which every `V_i·2^E` rounds inside
//! ±32767, so no `v_i` is clamped (or lower, if `c` would not fit an `i64` otherwise). A
//! decision is
//! then `Q = round((Σ_i v_i·x̃_i + c)·2^-E)`: the trunk plus `P·A·h` MACs instead of
//! `P·A·d·h` (+ `P·A·d` for ψ·w). The sum `Σ v_i·x̃_i` is exact in `i32`:
//! `32767 · 255 · 256 < 2^31`.
//!
//! Folding costs `2·P·A·d·h` integer multiply-adds once per task, each two exact 32-bit
//! products of a 31-bit coefficient (`fold_row`), with an exact `i128` fallback. `v` is stored
//! in the kernel order of `docs/KERNELS.md`, so decisions run the same loops as the layers.
//!
//! # Error
//! Against the real value of the same linear function (same trunk activations), the folded Q
//! errs by at most [`FoldedTask::error_bound`] Q-LSBs: `(255·h + 1)·2^-E + ½`, rounded up. The
//! unfolded Q errs by at most `Σ_k |w_k|` (1 LSB per ψ, before the int16 clamp). So folded and
//! unfolded Q differ by at most the sum of the two, and their GPI decisions agree unless two
//! candidates are closer than twice that. The terms of the bound: each `v_i` is within ½ LSB of
//! `V_i·2^E` (¾ on the fast path of `fold_row`), at most 255 times per column; `c` within ½ of
//! `C·2^E`; the final rounding ½. Three documented saturations sit outside the bound: an `E`
//! clamped to [`EXP_MIN`] (a head whose one activation step moves Q by more than 2^46 Q-LSBs,
//! which a quantizer never emits), the unfolded ψ's int16 clamp, and the folded Q's own `i64`
//! range (a real Q beyond ±2^63 Q-LSBs, where every ψ would be far past its int16 clamp).

use crate::capacity::MAX_FEATURES;
use crate::dense::Dense;
use crate::error::{Error, Result};
use crate::kernel::{self, kernel_index, ROWS};
use crate::scratch::Wide;
use crate::task::Task;

/// The smallest folding exponent; below it `v` saturates (see the module doc).
pub const EXP_MIN: i8 = -31;
/// The largest folding exponent: rows whose `V` is tiny keep fewer than 15 bits in `v`.
pub const EXP_MAX: i8 = 62;

/// The exact size in bytes of a `FoldedTask<V, R>`, for RAM budgets computed from a blob's
/// [`crate::Model::folded_len`] before any buffer exists: the int16 weights, one int64 bias and
/// one exponent per row, the [`Task`] and a small state word, rounded up to the 8-byte alignment.
pub const fn folded_task_bytes(v: usize, r: usize) -> usize {
    let raw = 2 * v + 9 * r + core::mem::size_of::<Task>() + core::mem::size_of::<State>();
    raw.div_ceil(8) * 8
}

/// What a [`FoldedTask`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Nothing set yet.
    Empty,
    /// A tabular model's task: nothing to fold, the task is used as is.
    Plain,
    /// An MLP task folded into `rows` rows of `cols` int16 weights, followed (universal kind)
    /// by `offsets` int32 first-layer offsets, each stored as two int16 halves.
    Folded { rows: u16, cols: u16, offsets: u16 },
}

/// A task prepared for fast decisions, in a buffer sized at compile time.
///
/// `V` int16 folded weights and `R` rows (one per (policy, action)): an MLP needs
/// `V ≥ P·A·h` and `R ≥ P·A` ([`crate::Model::folded_len`]); a tabular model needs none and
/// accepts `V = R = 0`. RAM: [`FoldedTask::BYTES`], about `2·V + 9·R + 72` bytes.
///
/// Build one with [`FoldedTask::new`] (const, so it can be a `static`) and fill it with
/// [`crate::Model::fold_task`].
#[derive(Debug, Clone)]
pub struct FoldedTask<const V: usize, const R: usize> {
    state: State,
    task: Task,
    /// Row-major, each row in kernel order (`docs/KERNELS.md`), 4-byte aligned.
    v: Wide<V>,
    bias: [i64; R],
    exp: [i8; R],
}

impl<const V: usize, const R: usize> FoldedTask<V, R> {
    /// An empty buffer; using it before a task is folded gives [`Error::NoTask`].
    pub const fn new() -> Self {
        FoldedTask { state: State::Empty, task: Task::EMPTY, v: Wide([0; V]), bias: [0; R], exp: [0; R] }
    }

    /// The RAM this buffer occupies, in bytes.
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// The task that was folded, if any.
    pub fn task(&self) -> Option<&Task> {
        match self.state {
            State::Empty => None,
            _ => Some(&self.task),
        }
    }

    /// The folding exponent `E` of row `row = policy·A + action`, if folded.
    pub fn exponent(&self, row: usize) -> Option<i8> {
        match self.state {
            State::Folded { rows, .. } if row < usize::from(rows) => self.exp.get(row).copied(),
            _ => None,
        }
    }

    /// The bound, in Q-LSBs, on `|folded Q − real linear Q|` for row `row`, from the module
    /// doc: `ceil((255·h + 1)·2^-E + ½)`. `None` if `row` is not folded.
    pub fn error_bound(&self, row: usize) -> Option<i64> {
        let State::Folded { cols, .. } = self.state else { return None };
        let e = i32::from(self.exponent(row)?);
        let n = 255 * i64::from(cols) + 1;
        // ceil(n / 2^e) + 1 covers the final ½-LSB rounding as well.
        Some(if e <= 0 { n << (-e).min(32) } else { (n + (1i64 << e.min(62)) - 1) >> e.min(62) } + 1)
    }

    /// Marks the buffer as holding `task` for a tabular model.
    pub(crate) fn set_plain(&mut self, task: &Task) {
        self.task = *task;
        self.state = State::Plain;
    }

    /// The plain task, or the reason there is none.
    pub(crate) fn plain(&self) -> Result<&Task> {
        match self.state {
            State::Plain => Ok(&self.task),
            State::Empty => Err(Error::NoTask),
            State::Folded { .. } => Err(Error::FoldMismatch),
        }
    }

    /// Checks that `rows × cols` fit, before anything is written.
    pub(crate) fn check_capacity(rows: usize, cols: usize) -> Result<()> {
        Self::check_capacity_with(rows, cols, 0)
    }

    /// Checks that `rows × cols` weights and `offsets` int32 offsets (two int16 each) fit.
    pub(crate) fn check_capacity_with(rows: usize, cols: usize, offsets: usize) -> Result<()> {
        let n = rows.checked_mul(cols).and_then(|n| n.checked_add(offsets.checked_mul(2)?));
        match n {
            Some(n)
                if rows <= R
                    && n <= V
                    && cols <= usize::from(u16::MAX)
                    && offsets <= usize::from(u16::MAX) =>
            {
                Ok(())
            }
            _ => Err(Error::FoldBufferTooSmall),
        }
    }

    #[cfg(feature = "universal")]
    /// [`FoldedTask::fold_rows`], then `offsets` int32 values `offset(i)` stored after the rows
    /// (the universal kind's per-candidate first-layer offsets). The caller has checked the
    /// capacity with [`FoldedTask::check_capacity_with`].
    pub(crate) fn fold_rows_with_offsets<'a>(
        &mut self,
        task: &Task,
        (rows, cols): (usize, usize),
        heads: impl Fn(usize) -> Result<Dense<'a>>,
        offsets: usize,
        mut offset: impl FnMut(&mut [i16]),
    ) -> Result<()> {
        Self::check_capacity_with(rows, cols, offsets)?;
        self.state = State::Empty;
        let start = rows * cols;
        let dst = self.v.0.get_mut(start..start + 2 * offsets).ok_or(Error::FoldBufferTooSmall)?;
        offset(dst);
        self.fold_rows(task, rows, cols, heads)?;
        if let State::Folded { rows, cols, .. } = self.state {
            // offsets ≤ u16::MAX was checked.
            self.state = State::Folded { rows, cols, offsets: offsets as u16 };
        }
        Ok(())
    }

    #[cfg(feature = "universal")]
    /// The int32 offset `i` stored after the rows by [`FoldedTask::fold_rows_with_offsets`], or
    /// 0 out of range (the caller has checked the shape with [`FoldedTask::check_shape`]).
    #[inline]
    pub(crate) fn offset(&self, i: usize) -> i32 {
        let State::Folded { rows, cols, .. } = self.state else { return 0 };
        let at = usize::from(rows) * usize::from(cols) + 2 * i;
        match self.v.0.get(at..at + 2) {
            Some(&[lo, hi]) => join_i32(lo, hi),
            _ => 0,
        }
    }

    /// Folds every row; `heads(r)` is the d-row head block of row `r`. The caller has checked
    /// the capacity and the task length, so this only fails if `heads` does.
    pub(crate) fn fold_rows<'a>(
        &mut self,
        task: &Task,
        rows: usize,
        cols: usize,
        heads: impl Fn(usize) -> Result<Dense<'a>>,
    ) -> Result<()> {
        Self::check_capacity(rows, cols)?;
        self.state = State::Empty;
        let w = task.w();
        for r in 0..rows {
            let head = heads(r)?;
            let v = self.v.0.get_mut(r * cols..(r + 1) * cols).ok_or(Error::FoldBufferTooSmall)?;
            let (bias, exp) = fold_row(&head, w, v);
            *self.bias.get_mut(r).ok_or(Error::FoldBufferTooSmall)? = bias;
            *self.exp.get_mut(r).ok_or(Error::FoldBufferTooSmall)? = exp;
        }
        self.task = *task;
        // rows ≤ R and cols ≤ u16::MAX were checked; R ≤ MAX_POLICIES·MAX_ACTIONS in practice.
        self.state =
            State::Folded { rows: rows.min(usize::from(u16::MAX)) as u16, cols: cols as u16, offsets: 0 };
        Ok(())
    }

    /// The folded row `r`: `(v, c, E)`, `v` in kernel order, checked against the model's
    /// `rows × cols` (for `peer_access`).
    #[cfg(feature = "peer-access")]
    pub(crate) fn row(&self, r: usize, rows: usize, cols: usize) -> Result<(&[i16], i64, i8)> {
        self.check(rows, cols)?;
        let v = self.v.0.get(r * cols..(r + 1) * cols).ok_or(Error::FoldMismatch)?;
        let c = *self.bias.get(r).ok_or(Error::FoldMismatch)?;
        let e = *self.exp.get(r).ok_or(Error::FoldMismatch)?;
        Ok((v, c, e))
    }

    /// Checks that the buffer holds a task folded for a model of `rows × cols` (with no
    /// offsets: an MLP's).
    pub(crate) fn check(&self, rows: usize, cols: usize) -> Result<()> {
        self.check_shape(rows, cols, 0)
    }

    /// Checks that the buffer holds a task folded for `rows × cols` rows and `offsets` offsets.
    pub(crate) fn check_shape(&self, rows: usize, cols: usize, offsets: usize) -> Result<()> {
        match self.state {
            State::Folded { rows: fr, cols: fc, offsets: fo }
                if usize::from(fr) == rows && usize::from(fc) == cols && usize::from(fo) == offsets =>
            {
                Ok(())
            }
            State::Empty => Err(Error::NoTask),
            _ => Err(Error::FoldMismatch),
        }
    }

    /// Runs `f(row, Q_row)` for rows `first .. first + n` in order, with
    /// `Q = round((Σ_i v_i·x̃_i + c)·2^-E)` and `xt` the centred last activations in kernel
    /// order. The rows run three at a time through [`kernel::dot3_i16`].
    pub(crate) fn for_each_q(
        &self,
        first: usize,
        n: usize,
        rows: usize,
        cols: usize,
        xt: &[i16],
        f: impl FnMut(usize, i64),
    ) -> Result<()> {
        self.for_each_q_shaped(first, n, (rows, cols, 0), xt, f)
    }

    /// [`FoldedTask::for_each_q`] for a buffer of `rows × cols` rows and `offsets` offsets.
    pub(crate) fn for_each_q_shaped(
        &self,
        first: usize,
        n: usize,
        (rows, cols, offsets): (usize, usize, usize),
        xt: &[i16],
        mut f: impl FnMut(usize, i64),
    ) -> Result<()> {
        self.check_shape(rows, cols, offsets)?;
        let end = first.checked_add(n).filter(|&e| e <= rows).ok_or(Error::FoldMismatch)?;
        let v = self.v.0.get(first * cols..end * cols).ok_or(Error::FoldMismatch)?;
        let bias = self.bias.get(first..end).ok_or(Error::FoldMismatch)?;
        let exp = self.exp.get(first..end).ok_or(Error::FoldMismatch)?;
        // Index loops rather than iterator adaptors, as in `Dense`: they stay inline at
        // opt-level "s".
        let mut i = 0;
        while i < n {
            let k = if i + ROWS <= n { ROWS } else { 1 };
            let Some(block) = v.get(i * cols..(i + k) * cols) else { break };
            let acc = if k == ROWS {
                kernel::dot3_i16(block, cols, xt)
            } else {
                [kernel::dot1_i16(block, xt), 0, 0]
            };
            for (j, &a) in acc.iter().take(k).enumerate() {
                if let (Some(&c), Some(&e)) = (bias.get(i + j), exp.get(i + j)) {
                    f(first + i + j, shift_round_i64(i64::from(a).saturating_add(c), -i32::from(e)));
                }
            }
            i += k;
        }
        Ok(())
    }
}

impl<const V: usize, const R: usize> Default for FoldedTask<V, R> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(feature = "universal")]
/// Splits an int32 into the (low, high) int16 halves a [`FoldedTask`] stores it as.
#[inline]
pub(crate) fn split_i32(x: i32) -> (i16, i16) {
    (x as i16, (x >> 16) as i16)
}

#[cfg(feature = "universal")]
/// The int32 of [`split_i32`]'s halves.
#[inline]
fn join_i32(lo: i16, hi: i16) -> i32 {
    (i32::from(hi) << 16) | i32::from(lo as u16)
}

/// Folds one (policy, action) block of d head rows with `w` into `v`, returning `(c, E)`.
///
/// The column sums `V_i = Σ_k W_ki·m_k·w_k·2^(s_k − 31)` are computed from one 31-bit
/// coefficient per row, `c_k = ⌊m_k·w_k·2^(s_k − top − r)⌋` (`top` the largest shift among
/// the rows with `w_k ≠ 0`, `r ≥ 0` just large enough for `|c_k| < 2^31`), as
/// `X'_i = Σ_k W_ki·c_k`: two exact `i32` sums over the 16-bit halves of `c_k`, so a term is two
/// 32-bit multiplies even on a Cortex-M0, which has no 64-bit multiply. Each `c_k` is within one
/// unit of its real value, so `|X'_i − X_i| < err = 128·(rows with w_k ≠ 0)`, where
/// `V_i = X_i·2^(top − 31 + r)`.
///
/// The exponent E is the exact fold's whenever the bit length of `max_i |X_i|`, and whether its
/// `v` would round up to 2^15 ([`rounds_past_i16`]), are certain from `max_i |X'_i| ± err`,
/// and each `v_i = round(X'_i·2^g)` is then within
/// `½ + err·2^g ≤ ¾` LSB of `V_i·2^E` when `g ≤ −2 − bits(err)`, inside the bound of the module
/// doc. Otherwise (a head whose columns nearly cancel) the exact `i128` path runs. The `i128`
/// path is exact; this one exists because folding is `P·A·d·h` terms per task, and on a
/// Cortex-M0 an `i64` or `i128` multiply per term is a long library call.
fn fold_row(head: &Dense<'_>, w: &[i16], v: &mut [i16]) -> (i64, i8) {
    match fold_row_fast(head, w, v) {
        Some(folded) => folded,
        None => fold_row_exact(head, w, v),
    }
}

/// The fast path of [`fold_row`], or `None` where its precision is not certain.
fn fold_row_fast(head: &Dense<'_>, w: &[i16], v: &mut [i16]) -> Option<(i64, i8)> {
    let rows = || head.rows().zip(w);
    let active = || rows().filter(|(_, &wk)| wk != 0);
    let cols = v.len();
    let Some(top) = active().map(|((_, _, _, s), _)| i32::from(s)).max() else {
        v.fill(0);
        return Some((0, 0));
    };
    // C_k = m_k·w_k·2^(s_k − top), |C_k| < 2^46; then c_k = C_k >> r with |c_k| < 2^31.
    let wide =
        |m: i32, s: i8, wk: i16| (i64::from(m) * i64::from(wk)) >> ((top - i32::from(s)).clamp(0, 63) as u32);
    let c_max = rows().map(|((_, _, m, s), &wk)| wide(m, s, wk).unsigned_abs()).max().unwrap_or(0);
    let r = (64 - c_max.leading_zeros() as i32 - 31).max(0);
    let mut hi = [0i32; MAX_FEATURES];
    let mut lo = [0i32; MAX_FEATURES];
    let mut d = 0;
    for (((_, _, m, s), &wk), (h, l)) in rows().zip(hi.iter_mut().zip(lo.iter_mut())) {
        let c = (wide(m, s, wk) >> r) as i32;
        (*h, *l) = (c >> 16, c & 0xFFFF);
        d += 1;
    }
    let (hi, lo) = (hi.get(..d).unwrap_or(&[]), lo.get(..d).unwrap_or(&[]));
    // X'_i: |W·hi| ≤ 2^22 and |W·lo| < 2^23, 32 terms at most: both sums are exact in i32.
    // An index walk down the column (`step_by` divides to size itself, a library call on the
    // Cortex-M0, and stayed out of line at opt-level "s").
    let column8 = |i: usize| -> i64 {
        let (mut ah, mut al) = (0i32, 0i32);
        let mut at = i;
        for (&h, &l) in hi.iter().zip(lo) {
            let wv = i32::from(head.weights.get(at).map_or(0, |&b| b as i8));
            ah += wv * h;
            al += wv * l;
            at += cols;
        }
        (i64::from(ah) << 16) + i64::from(al)
    };
    // int16 weights: |W·c| < 2^46, 32 terms < 2^51, exact in i64 (one `SMLAL` a term on the
    // Cortex-M4; the Cortex-M0 keeps int8 heads).
    // The same index walk as `column8`, over the kernel-order position of input i.
    let column16 = |i: usize| -> i64 {
        let mut acc = 0i64;
        let mut at = 2 * kernel_index(i, cols);
        for (&h, &l) in hi.iter().zip(lo) {
            let wv = match head.weights.get(at..at + 2) {
                Some(&[b0, b1]) => i32::from(i16::from_le_bytes([b0, b1])),
                _ => 0,
            };
            // c_k = hi·2^16 + lo exactly (|c_k| < 2^31): one 32×32→64 multiply-accumulate.
            acc += i64::from(wv) * i64::from((h << 16) + l);
            at += 2 * cols;
        }
        acc
    };
    let int16 = head.wide();
    let column = |i: usize| if int16 { column16(i) } else { column8(i) };
    let s_max = (0..cols).map(|i| column(i).unsigned_abs()).max().unwrap_or(0);
    // Each c_k is within one unit of C_k·2^-r, so X'_i errs by less than Σ_k |W_ki|.
    let w_max = if int16 { 1u64 << 15 } else { 128 };
    let err = w_max * active().count() as u64;
    let bits = |x: u64| 64 - x.leading_zeros() as i32;
    if s_max <= err || bits(s_max - err) != bits(s_max + err) {
        return None;
    }
    // The exponent that puts max_i |X_i| just below 2^15, one lower where it would round up
    // to 2^15 (the exact fold's choice, so only where X'_max ± err agree on it).
    let exp = 46 - bits(s_max) - r - top;
    let g = r + top - 31 + exp;
    let (low, high) = (
        rounds_past_i16(u128::from(s_max - err), g),
        rounds_past_i16(u128::from(s_max.saturating_add(err)), g),
    );
    if low != high {
        return None;
    }
    let exp =
        (exp - i32::from(high)).min(bias_exp_cap(head, w)).clamp(i32::from(EXP_MIN), i32::from(EXP_MAX));
    let g = r + top - 31 + exp;
    if g > -2 - bits(err) {
        return None;
    }
    for (p, out) in v.iter_mut().enumerate() {
        let x = shift_round_i64(column(kernel_index(p, cols)), g);
        *out = x.clamp(-i64::from(i16::MAX), i64::from(i16::MAX)) as i16;
    }
    Some((fold_bias(head, w, exp), exp as i8))
}

/// The largest E at which `c = round(C·2^E)` fits an `i64` with room for the `i32` sum of
/// [`folded_q`]: each of the d ≤ 32 terms `b_k·m_k·w_k·2^(s_k − 31 + E)` stays below `2^57`,
/// bounding `|b·m·w|` by the sum of the bit lengths (cheap on a Cortex-M0; at most 2 bits
/// pessimistic). E is the smaller of this and the exponent the weight columns ask for:
/// otherwise a head whose weights sit only in rows of tiny scale (a large E) and whose bias
/// sits in a row of larger scale saturated `c`, and the folded Q left the error bound (see
/// `tests/fuzz_regressions.rs`). It never binds for a quantizer's heads, where `c` is far
/// below `2^57`, and it is at least −20 > [`EXP_MIN`]: the bit lengths are at most 31 (`|b| ≤
/// 2^30`), 31 (`m < 2^31`) and 16 (`|w| ≤ 2^15`), and `s ≤ 30`, so `57 − 78 + 1 = −20`.
fn bias_exp_cap(head: &Dense<'_>, w: &[i16]) -> i32 {
    head.rows()
        .zip(w)
        .filter(|((_, b, _, _), &wk)| *b != 0 && wk != 0)
        .map(|((_, b, m, s), &wk)| {
            let bits = (32 - b.unsigned_abs().leading_zeros())
                + (32 - m.unsigned_abs().leading_zeros())
                + (16 - wk.unsigned_abs().leading_zeros());
            57 - bits as i32 - (i32::from(s) - 31)
        })
        .min()
        .unwrap_or(i32::MAX)
}

/// `c = round(C·2^E)`, `C = Σ_k b_k·m_k·w_k·2^(s_k − 31)`, rounded once (half away from
/// zero), exactly: each term `t_k·2^(e_k)` (`|t_k| < 2^77`, `e_k = s_k − 31 + E`) is split
/// into its floor, summed in an `i128`, and its fraction, summed in units of `2^-96` in a
/// `u128` whose carries move into the integer part. `−e_k ≤ 31 − SHIFT_MIN − EXP_MIN = 93 <
/// 96`, so every fraction is held without loss. [`bias_exp_cap`] keeps E low enough that the
/// integer part stays below `32·2^57` (saturated past `i64`, which it never reaches).
fn fold_bias(head: &Dense<'_>, w: &[i16], exp: i32) -> i64 {
    const FRAC: u32 = 96;
    const MASK: u128 = (1u128 << FRAC) - 1;
    let (mut int, mut frac) = (0i128, 0u128);
    for ((_, b, m, s), &wk) in head.rows().zip(w) {
        let t = i128::from(i64::from(b) * i64::from(m)) * i128::from(wk);
        let e = i32::from(s) - 31 + exp;
        if e >= 0 {
            int = int.saturating_add(shift_round_i128(t, e));
        } else {
            let n = (-e).min(127) as u32;
            // t = q·2^n + rem with 0 ≤ rem < 2^n: the floor, then the fraction rem·2^-n.
            let q = t >> n;
            let rem = (t - (q << n)) as u128;
            let f = if n <= FRAC { rem << (FRAC - n) } else { rem >> (n - FRAC) };
            int = int.saturating_add(q);
            frac += f;
            int = int.saturating_add((frac >> FRAC) as i128);
            frac &= MASK;
        }
    }
    // C·2^E = int + frac·2^-96 with 0 ≤ frac < 2^96: half away from zero.
    let half = 1u128 << (FRAC - 1);
    let up = if int >= 0 { frac >= half } else { frac > half };
    let c = int.saturating_add(i128::from(up));
    c.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// The exact fold, every sum in `i128` aligned to the smallest shift.
fn fold_row_exact(head: &Dense<'_>, w: &[i16], v: &mut [i16]) -> (i64, i8) {
    let rows = || head.rows().zip(w);
    // V_i = S_i · 2^(base − 31), S_i = Σ_k W_ki·m_k·w_k·2^(s_k − base).
    let base = rows().map(|((_, _, _, s), _)| i32::from(s)).min().unwrap_or(0);
    let column = |i: usize| -> i128 {
        rows()
            .enumerate()
            .map(|(k, ((_, _, m, s), &wk))| {
                let wi = i128::from(head.weight(k, i));
                // |W·m·w| < 2^61 (int16 W; 2^53 for int8) and s − base ≤ 61: each term
                // < 2^122, so 32 of them stay below 2^127.
                (wi * i128::from(m) * i128::from(wk)) << (s_shift(s, base))
            })
            .sum()
    };
    let s_max = (0..v.len()).map(|i| column(i).unsigned_abs()).max().unwrap_or(0);
    // Put the largest |S_i| just below 2^15 after scaling by 2^(base − 31 + E).
    let bits = 128 - s_max.leading_zeros() as i32;
    let exp = if s_max == 0 { 0 } else { 46 - bits - base };
    // One lower where the largest |S_i| would round up to 2^15, which int16 cannot hold.
    let over = s_max != 0 && rounds_past_i16(s_max, base - 31 + exp);
    let exp =
        (exp - i32::from(over)).min(bias_exp_cap(head, w)).clamp(i32::from(EXP_MIN), i32::from(EXP_MAX));
    let g = base - 31 + exp;
    let cols = v.len();
    for (p, out) in v.iter_mut().enumerate() {
        *out = shift_round_i128(column(kernel_index(p, cols)), g)
            .clamp(-i128::from(i16::MAX), i128::from(i16::MAX)) as i16;
    }
    (fold_bias(head, w, exp), exp as i8)
}

/// Whether `mag·2^g` rounds (half away from zero) to 2^15 or more: whether it is at least
/// 32767.5, that is `mag·2^(g+1) ≥ 65535`. A `v` there would not fit int16, so the fold takes
/// the next lower exponent instead of clamping it to 32767 (an error of up to one LSB on top of
/// the rounding's half).
fn rounds_past_i16(mag: u128, g: i32) -> bool {
    let n = -(g + 1);
    if n <= 0 {
        // mag·2^k, k = g + 1 ≥ 0: at least 65535 once mag ≥ 65535 or k ≥ 16 (mag ≠ 0).
        let k = (-n) as u32;
        mag != 0 && (mag >= 65535 || k >= 16 || (mag << k) >= 65535)
    } else {
        // floor(mag / 2^n) ≥ 65535 exactly when mag ≥ 65535·2^n (65535 is an integer).
        mag.checked_shr(n as u32).unwrap_or(0) >= 65535
    }
}

/// `s − base` as a shift amount (0..=61 for valid blobs).
#[inline]
fn s_shift(s: i8, base: i32) -> u32 {
    (i32::from(s) - base).clamp(0, 61) as u32
}

/// `x · 2^g`, rounded half away from zero when `g < 0`, saturated when `g > 0`.
fn shift_round_i128(x: i128, g: i32) -> i128 {
    if g >= 0 {
        let g = g.min(126) as u32;
        if x == 0 {
            0
        } else if x.unsigned_abs().leading_zeros() > g {
            x << g
        } else if x > 0 {
            i128::MAX
        } else {
            i128::MIN
        }
    } else {
        let e = (-g).min(127) as u32;
        let half = 1i128 << (e - 1);
        let mag = x.unsigned_abs();
        let q = (mag >> e) + u128::from(mag & ((1u128 << e) - 1) >= half as u128);
        let q = q.min(i128::MAX as u128) as i128;
        if x < 0 {
            -q
        } else {
            q
        }
    }
}

/// `x · 2^g` for `i64`: [`shift_round_i128`] saturated to `i64`, in 64-bit arithmetic (the
/// `i128` one is a long library call on a Cortex-M, and this runs once per folded row per
/// decision).
#[inline]
fn shift_round_i64(x: i64, g: i32) -> i64 {
    if g >= 0 {
        let g = g.min(63) as u32;
        if x == 0 {
            0
        } else if x.unsigned_abs().leading_zeros() > g {
            x << g
        } else if x > 0 {
            i64::MAX
        } else {
            i64::MIN
        }
    } else {
        // Half away from zero on the magnitude: add the highest dropped bit.
        let e = (-g).min(127) as u32;
        let mag = x.unsigned_abs();
        let q = mag.checked_shr(e).unwrap_or(0) + (mag.checked_shr(e - 1).unwrap_or(0) & 1);
        // q ≤ 2^62 + 1 for e ≥ 1, so it fits.
        if x < 0 {
            -(q as i64)
        } else {
            q as i64
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// The `i64` fast path agrees with the exact `i128` fold to 1 LSB of `v`, with the same
    /// exponent and bias, on blocks with narrow and wide shift ranges.
    #[test]
    // 400 random 12×64 blocks, each folded twice (i64 and i128 paths): over 10 minutes under
    // miri. It is safe integer code, run natively by `cargo test`; miri still runs the fold
    // through tests/folding.rs and the other unit tests.
    #[cfg_attr(miri, ignore)]
    fn fast_fold_matches_exact_fold() {
        fast_fold_matches_exact_fold_with(false);
        fast_fold_matches_exact_fold_with(true);
    }

    /// The test above for int8 (`wide = false`) or int16 head weights.
    fn fast_fold_matches_exact_fold_with(wide: bool) {
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let (d, h) = (12, 64);
        let (mut fast_runs, mut max_diff) = (0, 0);
        for case in 0..400 {
            let spread = if case % 4 == 0 { 40 } else { 6 };
            let weights: std::vec::Vec<u8> =
                (0..d * h * if wide { 2 } else { 1 }).map(|_| next() as u8).collect();
            let bias: std::vec::Vec<u8> =
                (0..d).flat_map(|_| ((next() % 20001) as i32 - 10000).to_le_bytes()).collect();
            let mult: std::vec::Vec<u8> =
                (0..d).flat_map(|_| ((1i32 << 30) + (next() % (1 << 30)) as i32).to_le_bytes()).collect();
            let shift: std::vec::Vec<u8> =
                (0..d).map(|_| (-12 + (next() % spread) as i32) as i8 as u8).collect();
            let w: std::vec::Vec<i16> = (0..d)
                .map(|k| if (case + k) % 3 == 0 { 0 } else { next() as i16 >> (next() % 12) })
                .collect();
            let head = Dense { weights: &weights, bias: &bias, multiplier: &mult, shift: &shift, cols: h };
            assert_eq!(head.wide(), wide);
            let (mut a, mut b) = ([0i16; 64], [0i16; 64]);
            let exact = fold_row_exact(&head, &w, &mut b);
            let Some(fast) = fold_row_fast(&head, &w, &mut a) else { continue };
            assert_eq!(fast, exact, "case {case}, wide {wide}: (c, E)");
            for (p, q) in a.iter().zip(&b) {
                max_diff = max_diff.max((i32::from(*p) - i32::from(*q)).abs());
            }
            fast_runs += 1;
        }
        assert!(max_diff <= 1, "v differs by {max_diff} LSB (wide {wide})");
        assert!(fast_runs > 300, "the fast path ran {fast_runs} of 400 times (wide {wide})");
    }

    #[cfg(feature = "universal")]
    #[test]
    fn int32_halves_round_trip() {
        for x in [0, 1, -1, 65535, 65536, -65536, i32::MAX, i32::MIN, 388_620, -388_620] {
            let (lo, hi) = split_i32(x);
            assert_eq!(join_i32(lo, hi), x);
        }
    }

    #[test]
    fn folded_task_bytes_is_exact() {
        assert_eq!(folded_task_bytes(0, 0), FoldedTask::<0, 0>::BYTES);
        assert_eq!(folded_task_bytes(2304, 36), FoldedTask::<2304, 36>::BYTES);
        assert_eq!(folded_task_bytes(7, 3), FoldedTask::<7, 3>::BYTES);
        assert_eq!(folded_task_bytes(4096, 144), FoldedTask::<4096, 144>::BYTES);
    }

    /// The 64-bit `shift_round_i64` equals the `i128` reference saturated to `i64`.
    #[test]
    fn shift_round_i64_matches_the_i128_reference() {
        let reference = |x: i64, g: i32| {
            shift_round_i128(i128::from(x), g).clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
        };
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let specials = [0i64, 1, -1, 2, -2, 3, -3, i64::MAX, i64::MIN, i64::MIN + 1, 1 << 62, -(1 << 62)];
        for g in -70..=70 {
            for &x in &specials {
                assert_eq!(shift_round_i64(x, g), reference(x, g), "x={x} g={g}");
            }
            for _ in 0..200 {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                let x = (s as i64) >> (s % 63);
                assert_eq!(shift_round_i64(x, g), reference(x, g), "x={x} g={g}");
            }
        }
    }

    #[test]
    fn shift_rounds_half_away_from_zero_and_saturates() {
        assert_eq!(shift_round_i128(5, -1), 3);
        assert_eq!(shift_round_i128(-5, -1), -3);
        assert_eq!(shift_round_i128(7, -2), 2);
        assert_eq!(shift_round_i128(-6, -2), -2);
        assert_eq!(shift_round_i128(3, 4), 48);
        assert_eq!(shift_round_i128(1, 200), 1 << 126);
        assert_eq!(shift_round_i128(3, 126), i128::MAX);
        assert_eq!(shift_round_i128(-3, 126), i128::MIN);
        assert_eq!(shift_round_i64(i64::MAX, 1), i64::MAX);
        assert_eq!(shift_round_i128(i128::MIN, -1), -(1i128 << 126));
    }
}

/// The bound of [`FoldedTask::error_bound`] against an independent `f64` evaluation of the
/// linear Q, on hand-made heads and on random blobs at the format's extremes.
#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]
mod bound_tests {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    /// One head row: natural-order weights, bias, multiplier and shift, as a blob stores them.
    #[derive(Debug, Clone)]
    struct Row {
        weights: Vec<i16>,
        bias: i32,
        multiplier: i32,
        shift: i8,
    }

    /// The real value of the linear Q the fold approximates, in Q-LSBs, and a bound on the
    /// `f64` evaluation's own rounding error: `Σ_k m_k·2^(s_k − 31)·(b_k + Σ_i W_ki·x̃_i)·w_k`.
    /// Each accumulator is an exact integer in `f64` (< 2^31), each term two roundings, the sum
    /// d more: the error is at most `(d + 2)·2^-53·Σ_k |term_k|`, doubled here.
    fn linear_q(rows: &[Row], w: &[i16], xt: &[i32]) -> (f64, f64) {
        let (mut q, mut abs) = (0f64, 0f64);
        for (row, &wk) in rows.iter().zip(w) {
            let acc = f64::from(row.bias)
                + row.weights.iter().zip(xt).map(|(&a, &x)| f64::from(a) * f64::from(x)).sum::<f64>();
            let scale = f64::from(row.multiplier) * 2f64.powi(i32::from(row.shift) - 31);
            let term = scale * acc * f64::from(wk);
            q += term;
            abs += term.abs();
        }
        (q, (rows.len() as f64 + 2.0) * abs * 2f64.powi(-52))
    }

    /// `(folded Q, error_bound, E)` of one int8 head block `rows` with `w`, at the centred
    /// input `xt` (natural order, the same as kernel order for one column).
    fn fold_one(rows: &[Row], w: &[i16], xt: &[i16]) -> (i64, i64, i8) {
        let cols = xt.len();
        assert_eq!(cols, 1, "int8 kernel order is the natural order for one column only");
        let weights: Vec<u8> = rows.iter().flat_map(|r| r.weights.iter().map(|&x| x as i8 as u8)).collect();
        let bias: Vec<u8> = rows.iter().flat_map(|r| r.bias.to_le_bytes()).collect();
        let mult: Vec<u8> = rows.iter().flat_map(|r| r.multiplier.to_le_bytes()).collect();
        let shift: Vec<u8> = rows.iter().map(|r| r.shift as u8).collect();
        let head = Dense { weights: &weights, bias: &bias, multiplier: &mult, shift: &shift, cols };
        let task = Task::new(w).unwrap();
        let mut folded = FoldedTask::<4, 1>::new();
        folded.fold_rows(&task, 1, cols, |_| Ok(head)).unwrap();
        let mut q = None;
        folded.for_each_q(0, 1, 1, cols, xt, |_, v| q = Some(v)).unwrap();
        (q.unwrap(), folded.error_bound(0).unwrap(), folded.exponent(0).unwrap())
    }

    /// The review's counterexample (issue 30, section 8): P = A = 1, d = 32, one input with
    /// x̃ = 255. Row 0 has W = 1, m = 2^31 − 1, s = 0 and w = 16384, so `V·2^E` is just below
    /// 2^15 and its rounding reached 32768; rows 1-31 have W = 0, b = 1, m = ⌊1.49·2^30⌋ and
    /// w = 1, so each rounded its bias term down by 0.49. Before the fix the folded Q was
    /// 4177808 against a real 4177943.093 (|err| = 135.093 > the bound 129).
    fn counterexample() -> (Vec<Row>, Vec<i16>) {
        let mut rows = std::vec![Row { weights: std::vec![1], bias: 0, multiplier: i32::MAX, shift: 0 }];
        let m = (1.49 * f64::from(1 << 30)) as i32;
        rows.extend((1..32).map(|_| Row { weights: std::vec![0], bias: 1, multiplier: m, shift: 0 }));
        let mut w = std::vec![1i16; 32];
        w[0] = 16384;
        (rows, w)
    }

    #[test]
    fn the_counterexample_is_inside_the_bound() {
        let (rows, w) = counterexample();
        let (real, slack) = linear_q(&rows, &w, &[255]);
        assert!((real - 4_177_943.093).abs() < 1e-3, "real linear Q {real}");
        let (q, bound, e) = fold_one(&rows, &w, &[255]);
        let err = (q as f64 - real).abs();
        std::println!("folded Q={q}, real linear Q={real:.3}, |err|={err:.3}, error_bound={bound}, E={e}");
        assert!(err <= bound as f64 + slack, "|err| = {err:.3} > bound {bound} (E = {e})");
    }

    /// Builds the int8 (`wide = false`) or int16 head of `rows` (one column).
    fn head_bytes(rows: &[Row], wide: bool) -> [Vec<u8>; 4] {
        let weights = rows
            .iter()
            .flat_map(|r| {
                if wide {
                    r.weights[0].to_le_bytes().to_vec()
                } else {
                    std::vec![r.weights[0] as i8 as u8]
                }
            })
            .collect();
        [
            weights,
            rows.iter().flat_map(|r| r.bias.to_le_bytes()).collect(),
            rows.iter().flat_map(|r| r.multiplier.to_le_bytes()).collect(),
            rows.iter().map(|r| r.shift as u8).collect(),
        ]
    }

    /// At the int16 edge, where `V·2^E` would round up to 32768, the fold takes the next lower
    /// E instead of clamping `v` to 32767: the exact path on the counterexample (E = 0, `v =
    /// round(16383.99998)`, `c = round(23.095)`), and both paths, agreeing, on heads where the
    /// fast one is certain (`V·2^E = 2^15·(1 − 2^-21)` before the change).
    #[test]
    fn the_fold_lowers_the_exponent_at_the_int16_edge() {
        let (rows, w) = counterexample();
        let [weights, bias, mult, shift] = head_bytes(&rows, false);
        let head = Dense { weights: &weights, bias: &bias, multiplier: &mult, shift: &shift, cols: 1 };
        let mut v = [0i16; 1];
        assert_eq!(fold_row(&head, &w, &mut v), (23, 0));
        assert_eq!(v, [16384]);

        for (wide, weight) in [(false, -128i16), (true, 16384), (true, i16::MIN)] {
            let mut rows = rows.clone();
            rows[0].weights[0] = weight;
            rows[0].multiplier = i32::MAX - 1023;
            let [weights, bias, mult, shift] = head_bytes(&rows, wide);
            let head = Dense { weights: &weights, bias: &bias, multiplier: &mult, shift: &shift, cols: 1 };
            assert_eq!(head.wide(), wide);
            let (mut a, mut b) = ([0i16; 1], [0i16; 1]);
            let exact = fold_row_exact(&head, &w, &mut b);
            let fast = fold_row_fast(&head, &w, &mut a);
            assert_eq!(fast, Some(exact), "W = {weight}: the fast path runs and agrees");
            assert_eq!(a, b, "W = {weight}");
            let big_v = f64::from(weight) * f64::from(rows[0].multiplier) * 2f64.powi(-31) * 16384.0;
            let e = i32::from(exact.1);
            let scaled = big_v * 2f64.powi(e);
            assert_eq!(f64::from(b[0]), scaled.round(), "W = {weight}: v = round(V·2^E), not clamped");
            assert!((big_v * 2f64.powi(e + 1)).abs() >= 32767.5, "W = {weight}: E + 1 would not fit");
        }
    }

    /// [`bias_exp_cap`] at the format's extremes (`|b| = 2^30`, `m = 2^31 − 1`, `w = −2^15`,
    /// `s = 30`) is −20, its documented minimum, above [`EXP_MIN`].
    #[test]
    fn the_bias_exponent_cap_is_at_least_minus_20() {
        use crate::fixed::{BIAS_LIMIT, SHIFT_MAX};
        let bias = (-BIAS_LIMIT).to_le_bytes();
        let mult = i32::MAX.to_le_bytes();
        let shift = [SHIFT_MAX as u8];
        let head = Dense { weights: &[0], bias: &bias, multiplier: &mult, shift: &shift, cols: 1 };
        assert_eq!(bias_exp_cap(&head, &[i16::MIN]), -20);
        assert!(-20 > i32::from(EXP_MIN));
        // And c then stays below 2^57 (here (−2^30)·(2^31 − 1)·(−2^15)·2^(−1 − 20) ≈ 2^55).
        let c = fold_bias(&head, &[i16::MIN], -20);
        let real = f64::from(BIAS_LIMIT) * f64::from(i32::MAX) * 32768.0 * 2f64.powi(-21);
        assert!((c as f64 - real).abs() <= 0.5, "c = {c} against {real}");
    }

    /// `c` is `C·2^E` rounded once: with no weights (E = 0), 31 bias terms of 0.745 each sum
    /// to 23.095, so c must be 23; rounding each term gave 31.
    #[test]
    fn the_bias_is_rounded_once() {
        let (mut rows, mut w) = counterexample();
        rows[0].weights[0] = 0;
        w[0] = 1;
        let (real, _) = linear_q(&rows, &w, &[0]);
        let (q, _, e) = fold_one(&rows, &w, &[0]);
        assert_eq!(e, 0);
        assert_eq!(q, real.round() as i64, "folded Q {q} against the real {real:.4}");
        assert_eq!(q, 23);
    }

    /// Random blobs at the format's extremes: multipliers near 2^31 − 1, shifts at their limits,
    /// biases at ±[`crate::fixed::BIAS_LIMIT`], w at ±full scale, x̃ at 0 and ±255, up to
    /// [`MAX_FEATURES`] rows; every folded row of every one within its `error_bound` of the
    /// `f64` linear Q (rows with `E =` [`EXP_MIN`], the documented saturation, excepted).
    #[cfg(feature = "std")]
    mod blobs {
        use super::*;
        use crate::fixed::{BIAS_LIMIT, MULTIPLIER_MIN, SHIFT_MAX, SHIFT_MIN};
        use crate::mlp::{HeadBits, InputQuant, TrunkLayout};
        use crate::writer::{write_mlp, DenseSpec, MlpSpec};
        use crate::{Input, Model, Scratch};
        use proptest::prelude::*;
        use std::vec;

        fn multiplier() -> impl Strategy<Value = i32> {
            prop_oneof![
                2 => Just(i32::MAX),
                2 => (i32::MAX - 1023)..=i32::MAX,
                1 => Just(MULTIPLIER_MIN),
                1 => Just((1.49 * f64::from(1 << 30)) as i32),
                1 => MULTIPLIER_MIN..=i32::MAX,
            ]
        }

        fn shift() -> impl Strategy<Value = i8> {
            prop_oneof![Just(SHIFT_MIN), Just(SHIFT_MAX), Just(0), SHIFT_MIN..=SHIFT_MAX, SHIFT_MIN..=8]
        }

        fn bias() -> impl Strategy<Value = i32> {
            prop_oneof![
                Just(0),
                Just(1),
                Just(BIAS_LIMIT),
                Just(-BIAS_LIMIT),
                -BIAS_LIMIT..=BIAS_LIMIT,
                -1000..=1000i32,
            ]
        }

        fn weight(wide: bool) -> impl Strategy<Value = i16> {
            let (lo, hi) = if wide { (i16::MIN, i16::MAX) } else { (-128, 127) };
            prop_oneof![Just(lo), Just(hi), Just(1), Just(-1), Just(0), lo..=hi]
        }

        fn task_weight() -> impl Strategy<Value = i16> {
            prop_oneof![
                Just(i16::MIN),
                Just(i16::MAX),
                Just(-i16::MAX),
                Just(16384),
                Just(-16384),
                Just(1),
                Just(0),
                any::<i16>(),
            ]
        }

        /// A centred input x̃: the extremes 0 and ±255 or any value between.
        fn centred() -> impl Strategy<Value = i32> {
            prop_oneof![2 => Just(255), 2 => Just(-255), 1 => Just(0), 1 => -255..=255i32]
        }

        /// One head row of `h` weights; a third of them have no weight at all (bias only).
        fn row(h: usize, wide: bool) -> impl Strategy<Value = Row> {
            (prop::collection::vec(weight(wide), h), 0u8..3, bias(), multiplier(), shift()).prop_map(
                |(mut weights, kind, bias, multiplier, shift)| {
                    if kind == 0 {
                        weights.fill(0);
                    }
                    Row { weights, bias, multiplier, shift }
                },
            )
        }

        /// `(A, int16 heads, rows, w, x̃)`: `A·d` rows of `h` weights. In half the cases every row
        /// but the first of each block is one bias-only template with one w (the shape of the
        /// review's counterexample: their rounding errors add up instead of averaging out, and
        /// the first row alone sets `V`, which can then sit just below 2^15·2^-E).
        #[allow(clippy::type_complexity)]
        fn case() -> impl Strategy<Value = (usize, bool, Vec<Row>, Vec<i16>, Vec<i32>)> {
            let dims = (
                1usize..=2,
                prop_oneof![Just(MAX_FEATURES), 1..=MAX_FEATURES],
                prop_oneof![3 => Just(1), 1 => 1usize..=16, 1 => Just(64)],
                any::<bool>(),
            );
            dims.prop_flat_map(|(a, d, h, wide)| {
                (
                    Just(a),
                    Just(wide),
                    prop::collection::vec(row(h, wide), a * d),
                    prop::collection::vec(task_weight(), d),
                    prop::collection::vec(centred(), h),
                    prop::option::of((bias(), multiplier(), shift(), task_weight())),
                )
            })
            .prop_map(|(a, wide, mut rows, mut w, xt, template)| {
                if let Some((bias, multiplier, shift, wk)) = template {
                    let d = w.len();
                    for (k, row) in rows.iter_mut().enumerate() {
                        if k % d != 0 {
                            row.weights.fill(0);
                            (row.bias, row.multiplier, row.shift) = (bias, multiplier, shift);
                            w[k % d] = wk;
                        }
                    }
                }
                (a, wide, rows, w, xt)
            })
        }

        proptest! {
            #[test]
            fn folded_q_is_within_the_bound_of_the_f64_linear_q((a, wide, rows, w, xt) in case()) {
                let d = w.len();
                // x = zp + obs (multiplier 2^30, shift 1: M = 1), with zp chosen so that x fits.
                let zp: Vec<i8> = xt.iter().map(|&t| if t >= 0 { -128 } else { 127 }).collect();
                let obs: Vec<i16> = xt.iter().map(|&t| t as i16).collect();
                let spec = MlpSpec {
                    policies: 1,
                    actions: a,
                    features: d,
                    layout: TrunkLayout::Shared,
                    obs_frac_bits: 8,
                    psi_frac_bits: 8,
                    w_frac_bits: 8,
                    input_quant: zp.iter().map(|&z| InputQuant { multiplier: 1 << 30, shift: 1, zero_point: z }).collect(),
                    trunks: vec![vec![]],
                    heads: vec![DenseSpec {
                        weights: rows.iter().flat_map(|r| r.weights.iter().copied()).collect(),
                        bias: rows.iter().map(|r| r.bias).collect(),
                        multiplier: rows.iter().map(|r| r.multiplier).collect(),
                        shift: rows.iter().map(|r| r.shift).collect(),
                    }],
                    head_bits: if wide { HeadBits::Sixteen } else { HeadBits::Eight },
                };
                let blob = write_mlp(&spec).unwrap();
                let model = Model::from_bytes(&blob).unwrap();
                let task = model.task(&w).unwrap();
                let mut folded = FoldedTask::<{ 2 * 64 }, 2>::new();
                model.fold_task(&task, &mut folded).unwrap();
                let mut q = [0i64; 2];
                model.q_values_folded(0, Input::Observation(&obs), &folded, &mut Scratch::<64>::new(), &mut q).unwrap();
                for act in 0..a {
                    let e = folded.exponent(act).unwrap();
                    if e == EXP_MIN {
                        continue;
                    }
                    let (real, slack) = linear_q(&rows[act * d..(act + 1) * d], &w, &xt);
                    let bound = folded.error_bound(act).unwrap();
                    // The folded Q saturates at the i64 range (the module doc): past it, a
                    // real Q that no int16 ψ could come near.
                    if real.abs() + bound as f64 + slack >= 2f64.powi(63) {
                        continue;
                    }
                    let err = (q[act] as f64 - real).abs();
                    prop_assert!(err <= bound as f64 + slack,
                        "action {act}: folded {} real {real:.3}: |err| {err:.3} > {bound} + {slack:.3} (E = {e})", q[act]);
                }
            }
        }
    }
}
