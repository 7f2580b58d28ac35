//! The CMSIS-NN peer of sf-infer's two decisions, on the same quantized network.
//!
//! - Trunk: the observation quantizer (the same requantization as sf-infer, per input), then
//!   `arm_fully_connected_per_channel_s8` twice (input offset 0 with the first layer's
//!   per-element zero points folded into its bias; then `−zp1`), fused ReLU by the activation
//!   range `[zp, 127]`.
//! - Unfolded decision: the heads (`P·A·d` rows) as one `arm_fully_connected_per_channel_s8`
//!   with int8 output (CMSIS-NN has no int8 → int16 per-channel layer), then ψ·w and the
//!   argmax in Rust. ψ_peer = clamp(ψ_sf-infer, −128, 127).
//! - Folded decision: CMSIS-NN has no int16-weight layer. Its nearest kernel, the int16 × int8
//!   `arm_nn_vec_mat_mult_t_s16` that `arm_fully_connected_s16` runs per batch, takes each
//!   folded row `v_r` (int16, copied into natural order when the task is prepared) as its vector and the trunk output as a one-row int8 matrix, with
//!   the int64 bias `b'_r = c_r − zp2·Σ_i v_ri` and a per-row shift that puts every row on the
//!   common output scale `Q·2^-k`: out_r = requantize_s64(Σ_i v_ri·x_i + b'_r, 2^14, 1 − E_r − k).
//!   `k` is chosen per task so that no output can reach the int16 clamp.

use crate::cmsis::{fully_connected_per_channel_s8, vec_mat_mult_t_s16_row, Fc};
use crate::data::*;
use sf_infer::fixed::requantize_i8;
use sf_infer::peer_access::kernel_index;
use sf_infer::FoldedTask;

pub type Folded = FoldedTask<FOLD_V, FOLD_R>;

/// `arm_nn_requantize_s64`'s multiplier for M = 1 (`REDUCE_MULTIPLIER(2^30)`, shift + 1).
pub const REDUCED_ONE: i32 = 1 << 14;

/// The peer's working memory: every layer's output.
pub struct Buffers {
    pub x0: [i8; INPUTS],
    pub x1: [i8; H1],
    pub x2: [i8; H2],
    pub psi: [i8; HEAD_ROWS],
    pub q16: [i16; FOLD_R],
}

impl Buffers {
    pub const fn new() -> Buffers {
        Buffers { x0: [0; INPUTS], x1: [0; H1], x2: [0; H2], psi: [0; HEAD_ROWS], q16: [0; FOLD_R] }
    }
}

/// The peer's preparation of a folded task: the folded weights in natural order (sf-infer
/// stores them in its kernels' order), the int64 bias and shift per row and the scale k.
pub struct PeerFold {
    pub v: [i16; FOLD_V],
    pub bias: [i64; FOLD_R],
    pub shift: [i32; FOLD_R],
    pub k: i32,
}

impl PeerFold {
    pub const fn new() -> PeerFold {
        PeerFold { v: [0; FOLD_V], bias: [0; FOLD_R], shift: [0; FOLD_R], k: 0 }
    }
}

/// A (policy, action) choice: the largest q, ties to the lowest action, then policy (the
/// order sf-infer documents).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub struct Choice {
    pub action: u8,
    pub policy: u8,
    pub q: i64,
}

fn argmax(q: impl Iterator<Item = i64>) -> Option<Choice> {
    let mut best: Option<Choice> = None;
    for (r, q) in q.enumerate() {
        let (policy, action) = ((r / ACTIONS) as u8, (r % ACTIONS) as u8);
        if best.is_none_or(|b| q > b.q || (q == b.q && action < b.action)) {
            best = Some(Choice { action, policy, q });
        }
    }
    best
}

fn layer1() -> Fc<'static> {
    Fc { weights: &L1_W, bias: &L1_B, multiplier: &L1_M, shift: &L1_S }
}

fn layer2() -> Fc<'static> {
    Fc { weights: &L2_W, bias: &L2_B, multiplier: &L2_M, shift: &L2_S }
}

fn heads() -> Fc<'static> {
    Fc { weights: &HEAD_W, bias: &HEAD_B, multiplier: &HEAD_M, shift: &HEAD_S }
}

/// The trunk into `b.x2`.
pub fn trunk(obs: &[i16; INPUTS], b: &mut Buffers) -> bool {
    for (((x, &o), (&m, &s)), &z) in b.x0.iter_mut().zip(obs).zip(INQ_M.iter().zip(&INQ_S)).zip(&INQ_ZP) {
        *x = requantize_i8(i32::from(o), m, s, z, i8::MIN);
    }
    let act = |zp: i8| (i32::from(zp), 127);
    fully_connected_per_channel_s8(&layer1(), &b.x0, 0, i32::from(ZP1), act(ZP1), &mut b.x1)
        && fully_connected_per_channel_s8(
            &layer2(),
            &b.x1,
            -i32::from(ZP1),
            i32::from(ZP2),
            act(ZP2),
            &mut b.x2,
        )
}

/// The unfolded decision: trunk, int8 ψ heads, ψ·w, argmax. `scaled` uses the head shifts
/// lowered by `PSI_DROP` (ψ/2^PSI_DROP, which fits int8) instead of the blob's.
pub fn decide_unfolded(
    obs: &[i16; INPUTS],
    w: &[i16; FEATURES],
    scaled: bool,
    b: &mut Buffers,
) -> Option<Choice> {
    let fc = if scaled { Fc { shift: &HEAD_S_SCALED, ..heads() } } else { heads() };
    if !(trunk(obs, b)
        && fully_connected_per_channel_s8(&fc, &b.x2, -i32::from(ZP2), 0, (-128, 127), &mut b.psi))
    {
        return None;
    }
    argmax(
        b.psi.chunks_exact(FEATURES).map(|psi| {
            i64::from(psi.iter().zip(w).map(|(&p, &wk)| i32::from(p) * i32::from(wk)).sum::<i32>())
        }),
    )
}

/// Prepares the peer's folded rows from sf-infer's fold: `b'_r`, the shifts and k. `None` if
/// a row does not fit CMSIS-NN's `requantize_s64` (|value|·2^14 must fit an int64).
pub fn prepare(folded: &Folded, p: &mut PeerFold) -> Option<()> {
    let mut t_min = i32::MIN;
    for r in 0..FOLD_R {
        let (v, c, e) = folded.folded_row(r, FOLD_R, H2).ok()?;
        let row = p.v.get_mut(r * H2..(r + 1) * H2)?;
        for (i, out) in row.iter_mut().enumerate() {
            *out = *v.get(kernel_index(i, H2))?;
        }
        let (sum, abs) = v.iter().fold((0i64, 0i64), |(s, a), &x| (s + i64::from(x), a + i64::from(x).abs()));
        let bias = c.checked_sub(i64::from(ZP2) * sum)?;
        let bound = abs.checked_mul(128)?.checked_add(bias.checked_abs()?)?;
        if bound >= 1 << 48 {
            return None;
        }
        // Smallest t = E + k with bound·2^-t < 2^14: no output can reach the int16 clamp.
        let t = (64 - bound.leading_zeros() as i32) - 14;
        t_min = t_min.max(t - i32::from(e));
        *p.bias.get_mut(r)? = bias;
    }
    p.k = t_min;
    for r in 0..FOLD_R {
        let (_, _, e) = folded.folded_row(r, FOLD_R, H2).ok()?;
        let shift = 1 - (i32::from(e) + p.k);
        if !(-49..=14).contains(&shift) {
            return None;
        }
        *p.shift.get_mut(r)? = shift;
    }
    Some(())
}

/// The folded decision: trunk, then one int16 × int8 row per (policy, action), argmax.
pub fn decide_folded(obs: &[i16; INPUTS], p: &PeerFold, b: &mut Buffers) -> Option<Choice> {
    if !trunk(obs, b) {
        return None;
    }
    for ((r, out), v) in b.q16.iter_mut().enumerate().zip(p.v.chunks_exact(H2)) {
        *out = vec_mat_mult_t_s16_row(v, &b.x2, *p.bias.get(r)?, REDUCED_ONE, *p.shift.get(r)?)?;
    }
    argmax(b.q16.iter().map(|&q| i64::from(q)))
}

/// CMSIS-NN's `arm_nn_requantize_s64(val, 2^14, shift)`, for the check.
pub fn requantize_s64_ref(val: i64, shift: i32) -> i32 {
    let r = (val.wrapping_mul(i64::from(REDUCED_ONE)) >> (14 - shift)) as i32;
    (r + 1) >> 1
}
