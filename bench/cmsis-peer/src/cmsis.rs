//! The CMSIS-NN entry points the peer calls, with safe wrappers that check every length the C
//! code relies on. This is the firmware's only `unsafe` besides the board support and the exit.
//!
//! Struct layouts are those of `Include/arm_nn_types.h` (all `int32_t` fields and pointers).

use core::ffi::c_void;
use core::ptr;

#[repr(C)]
struct Context {
    buf: *mut c_void,
    size: i32,
}

#[repr(C)]
struct Activation {
    min: i32,
    max: i32,
}

#[repr(C)]
struct FcParams {
    input_offset: i32,
    filter_offset: i32,
    output_offset: i32,
    activation: Activation,
}

#[repr(C)]
struct PerChannelQuant {
    multiplier: *const i32,
    shift: *const i32,
}

#[repr(C)]
struct Dims {
    n: i32,
    h: i32,
    w: i32,
    c: i32,
}

extern "C" {
    fn arm_fully_connected_per_channel_s8(
        ctx: *const Context,
        fc_params: *const FcParams,
        quant_params: *const PerChannelQuant,
        input_dims: *const Dims,
        input_data: *const i8,
        filter_dims: *const Dims,
        kernel: *const i8,
        bias_dims: *const Dims,
        bias_data: *const i32,
        output_dims: *const Dims,
        output_data: *mut i8,
    ) -> i32;

    fn arm_nn_vec_mat_mult_t_s16(
        lhs: *const i16,
        rhs: *const i8,
        bias: *const i64,
        dst: *mut i16,
        dst_multiplier: i32,
        dst_shift: i32,
        rhs_cols: i32,
        rhs_rows: i32,
        activation_min: i32,
        activation_max: i32,
    ) -> i32;
}

/// A per-channel int8 fully connected layer as CMSIS-NN takes it: `rows × cols` weights,
/// int32 bias, multiplier and shift per row.
pub struct Fc<'a> {
    pub weights: &'a [i8],
    pub bias: &'a [i32],
    pub multiplier: &'a [i32],
    pub shift: &'a [i32],
}

/// `arm_fully_connected_per_channel_s8`, batch 1: `out_r = clamp(output_offset +
/// requantize(bias_r + Σ_i W_ri·(x_i + input_offset)), act_min, act_max)`. Returns false (and
/// calls nothing) if a length does not match `out.len()` rows of `input.len()` columns.
pub fn fully_connected_per_channel_s8(
    fc: &Fc<'_>,
    input: &[i8],
    input_offset: i32,
    output_offset: i32,
    activation: (i32, i32),
    out: &mut [i8],
) -> bool {
    let (rows, cols) = (out.len(), input.len());
    if fc.weights.len() != rows * cols || [fc.bias.len(), fc.multiplier.len(), fc.shift.len()] != [rows; 3] {
        return false;
    }
    let (Ok(r), Ok(c)) = (i32::try_from(rows), i32::try_from(cols)) else { return false };
    let ctx = Context { buf: ptr::null_mut(), size: 0 };
    let params = FcParams {
        input_offset,
        filter_offset: 0,
        output_offset,
        activation: Activation { min: activation.0, max: activation.1 },
    };
    let quant = PerChannelQuant { multiplier: fc.multiplier.as_ptr(), shift: fc.shift.as_ptr() };
    let input_dims = Dims { n: 1, h: 1, w: 1, c };
    let filter_dims = Dims { n: c, h: 1, w: 1, c: r };
    let bias_dims = Dims { n: 1, h: 1, w: 1, c: r };
    let output_dims = Dims { n: 1, h: 1, w: 1, c: r };
    // SAFETY: every pointer comes from a live slice or local; the lengths checked above are
    // exactly what the C code reads (cols inputs, rows·cols weights, rows bias, multiplier and
    // shift values) and writes (rows outputs). On cores without MVE it ignores `ctx` (a null
    // buffer is what TFLM passes when no kernel-sum buffer is needed). It keeps no pointer.
    let status = unsafe {
        arm_fully_connected_per_channel_s8(
            &ctx,
            &params,
            &quant,
            &input_dims,
            input.as_ptr(),
            &filter_dims,
            fc.weights.as_ptr(),
            &bias_dims,
            fc.bias.as_ptr(),
            &output_dims,
            out.as_mut_ptr(),
        )
    };
    status == 0
}

/// `arm_nn_vec_mat_mult_t_s16` for one row of `rhs`: `clamp_i16(requantize_s64(bias +
/// Σ_i lhs_i·rhs_i, reduced_multiplier, shift))`, with CMSIS-NN's
/// `arm_nn_requantize_s64` (`((v·m) >> (14 − shift) + 1) >> 1`). `None` if the lengths
/// differ or `shift` is outside what that function shifts by (`14 − shift` in `0..64`).
pub fn vec_mat_mult_t_s16_row(
    lhs: &[i16],
    rhs: &[i8],
    bias: i64,
    reduced_multiplier: i32,
    shift: i32,
) -> Option<i16> {
    if lhs.len() != rhs.len() || !(-49..=14).contains(&shift) {
        return None;
    }
    let cols = i32::try_from(rhs.len()).ok()?;
    let mut out = 0i16;
    // SAFETY: `lhs` and `rhs` hold `cols` values each (checked), `bias` and `out` are single
    // live locals and rhs_rows is 1, so the C code reads cols + cols + 1 values and writes one.
    let status = unsafe {
        arm_nn_vec_mat_mult_t_s16(
            lhs.as_ptr(),
            rhs.as_ptr(),
            &bias,
            &mut out,
            reduced_multiplier,
            shift,
            cols,
            1,
            i32::from(i16::MIN),
            i32::from(i16::MAX),
        )
    };
    (status == 0).then_some(out)
}
