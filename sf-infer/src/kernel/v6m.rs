//! The Cortex-M0 (`thumbv6m`, ARMv6-M) kernels: `LDRSB`/`MULS`/`ADD`, three rows a pass.
//!
//! ARMv6-M has no long multiply, no DSP instructions, no post-increment loads and, for signed
//! byte and half-word loads, only the register-offset form. So each row shares one walking
//! pointer `q` and reaches rows 1 and 2 through the offsets `cols` and `2·cols` held in
//! registers, row 0 through an immediate-offset load and a sign extension. The three
//! accumulators sit in high registers (`r8`, `r10`, `r11`), which `ADD` reaches and which
//! leaves the low registers that the loads and `MULS` need: `r0`–`r5` hold x̃'s pointer,
//! x̃, the weight, `q` and the two offsets. (`r6` and `r7` are LLVM's.)
//!
//! Cost per pass of four inputs: per input two instructions for x̃ and eleven for the three
//! rows' load, multiply and add, with `q`'s increment; then the loop's three: 55 instructions
//! for 12 MACs, 4.6 per MAC, against 9.3 for the portable twin as LLVM compiles it at
//! opt-level "s". Each kernel returns `None` for shapes it does not take (rows that are not a
//! positive multiple of four long, or lengths that do not match), and the caller runs the
//! portable twin, which computes the same wrapping sums.
#![allow(unsafe_code)]

use super::ROWS;
use core::arch::asm;

/// One input of a three-row pass: x̃ from byte offset `$x` of `px`, the three rows' weights
/// at `q`, `q + c` and `q + c2` (row 0 by an immediate-offset load `$ld` and a sign extension
/// `$ext`, rows 1 and 2 by the register-offset signed load `$lds`), each multiplied into its
/// accumulator (`r8`, `r10`, `r11`); then `q` steps to the next input by `$step` bytes.
macro_rules! input {
    ($x:literal, $ld:literal, $ext:literal, $lds:literal, $step:literal) => {
        concat!(
            "ldrh {x}, [{px}, #",
            $x,
            "]\n",
            "sxth {x}, {x}\n",
            $ld,
            " {w}, [{q}, #0]\n",
            $ext,
            " {w}, {w}\n",
            "muls {w}, {x}, {w}\n",
            "add r8, {w}\n",
            $lds,
            " {w}, [{q}, {c}]\n",
            "muls {w}, {x}, {w}\n",
            "add r10, {w}\n",
            $lds,
            " {w}, [{q}, {c2}]\n",
            "muls {w}, {x}, {w}\n",
            "add r11, {w}\n",
            "adds {q}, #",
            $step,
            "\n",
        )
    };
}

/// The three-row loop: the accumulators and the end of x̃ live in high registers, which
/// Thumb-1 asm can only take as clobbers, so they are set up from the low registers and the sums
/// read back into low ones at the end. `$inputs` are the four [`input!`] steps of one pass.
macro_rules! three_rows {
    ($w:expr, $xt:expr, $c:expr, $c2:expr, $full:expr, $($inputs:expr),+) => {{
        let (a0, a1, a2): (i32, i32, i32);
        asm!(
            "mov r12, {x}",
            "movs {w}, #0",
            "mov r8, {w}",
            "mov r10, {w}",
            "mov r11, {w}",
            "2:",
            $($inputs,)+
            "adds {px}, #8",
            "cmp {px}, r12",
            "bne 2b",
            "mov {x}, r8",
            "mov {w}, r10",
            "mov {c}, r11",
            q = inout(reg) $w => _,
            px = inout(reg) $xt.as_ptr() => _,
            c = inout(reg) $c => a2,
            c2 = in(reg) $c2,
            x = inout(reg) $xt.as_ptr().wrapping_add($full) => a0,
            w = out(reg) a1,
            out("r8") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            options(nostack, readonly, pure),
        );
        [a0, a1, a2]
    }};
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int8 rows of
/// `cols` against x̃ in kernel order. Weights in blob order meet x̃ at kernel positions
/// 0, 2, 1, 3: byte offsets 0, 4, 2, 6 of each pass's four x̃.
#[inline]
pub(super) fn dot3_i8(w: &[u8], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if full == 0 || !full.is_multiple_of(4) || full > cols || w.len() != 3 * cols || xt.len() < full {
        return None;
    }
    // SAFETY: the loop runs `full / 4 ≥ 1` times, until `px` reaches `end = xt + full`. Pass g
    // reads four i16 at `px + 0, 2, 4, 6` bytes with `px = xt + 8g` bytes (`xt` is an
    // `&[i16]`, so 2-byte aligned as `LDRH` needs, and holds at least `full` of them) and,
    // for k = 0..4, one byte at `q + k`, `q + k + cols` and `q + k + 2·cols` with `q = w + 4g`
    // (`w` holds exactly `3·cols` bytes and `4g + 4 ≤ full ≤ cols`). So every access
    // stays inside the two slices. The asm writes only its declared registers and the
    // flags, and touches no stack.
    let acc = unsafe {
        three_rows!(
            w.as_ptr(),
            xt,
            cols,
            2 * cols,
            full,
            input!("0", "ldrb", "sxtb", "ldrsb", "1"),
            input!("4", "ldrb", "sxtb", "ldrsb", "1"),
            input!("2", "ldrb", "sxtb", "ldrsb", "1"),
            input!("6", "ldrb", "sxtb", "ldrsb", "1")
        )
    };
    Some(acc)
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int16 rows of
/// `cols` (in kernel order, as x̃) against x̃: positions meet in order, byte offsets 0, 2, 4, 6.
#[inline]
pub(super) fn dot3_i16(v: &[i16], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if full == 0 || !full.is_multiple_of(4) || full > cols || v.len() != 3 * cols || xt.len() < full {
        return None;
    }
    // SAFETY: the loop runs `full / 4 ≥ 1` times, until `px` reaches `end = xt + full`. Pass g
    // reads four i16 at `px + 0, 2, 4, 6` bytes with `px = xt + 8g` bytes and, for k = 0..4,
    // one i16 at `q + 2k`, `q + 2k + 2·cols` and `q + 2k + 4·cols` bytes with `q = v + 8g`
    // bytes (`v` holds exactly `3·cols` i16, `xt` at least `full`, and `4g + 4 ≤ full ≤ cols`);
    // both slices are `&[i16]`, so every half-word load is 2-byte aligned, as ARMv6-M
    // requires. So every access stays inside
    // the two slices. The asm writes only its declared registers and the flags, and touches
    // no stack.
    let acc = unsafe {
        three_rows!(
            v.as_ptr(),
            xt,
            2 * cols,
            4 * cols,
            full,
            input!("0", "ldrh", "sxth", "ldrsh", "2"),
            input!("2", "ldrh", "sxth", "ldrsh", "2"),
            input!("4", "ldrh", "sxth", "ldrsh", "2"),
            input!("6", "ldrh", "sxth", "ldrsh", "2")
        )
    };
    Some(acc)
}
