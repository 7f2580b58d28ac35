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

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int8 rows of
/// `cols` against x̃ in kernel order.
#[inline]
pub(super) fn dot3_i8(w: &[u8], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if full == 0 || full % 4 != 0 || full > cols || w.len() != 3 * cols || xt.len() < full {
        return None;
    }
    let (a0, a1, a2): (i32, i32, i32);
    // SAFETY: the loop runs `full / 4 ≥ 1` times, until `px` reaches `end = xt + full`. Pass g
    // reads four i16 at `px + 0, 2, 4, 6` bytes with `px = xt + 8g` bytes (`xt` is an
    // `&[i16]`, so 2-byte aligned as `LDRH` needs, and holds at least `full` of them) and,
    // for k = 0..4, one byte at `q + k`, `q + k + cols` and `q + k + 2·cols` with `q = w + 4g`
    // (`w` holds exactly `3·cols` bytes and `4g + 4 ≤ full ≤ cols`). So every access
    // stays inside the two slices. The asm writes only its declared registers and the
    // flags, and touches no stack.
    unsafe {
        asm!(
            // The accumulators and the end of x̃ live in high registers, which Thumb-1 asm
            // can only take as clobbers: set them up from the low registers, and read the
            // sums back into low ones at the end.
            "mov r12, {x}",
            "movs {w}, #0",
            "mov r8, {w}",
            "mov r10, {w}",
            "mov r11, {w}",
            "2:",
            // input 0: x̃ at kernel position 0
            "ldrh {x}, [{px}, #0]",
            "sxth {x}, {x}",
            "ldrb {w}, [{q}, #0]",
            "sxtb {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "ldrsb {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsb {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "adds {q}, #1",
            // input 1: kernel position 2
            "ldrh {x}, [{px}, #4]",
            "sxth {x}, {x}",
            "ldrb {w}, [{q}, #0]",
            "sxtb {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "ldrsb {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsb {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "adds {q}, #1",
            // input 2: kernel position 1
            "ldrh {x}, [{px}, #2]",
            "sxth {x}, {x}",
            "ldrb {w}, [{q}, #0]",
            "sxtb {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "ldrsb {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsb {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "adds {q}, #1",
            // input 3: kernel position 3
            "ldrh {x}, [{px}, #6]",
            "sxth {x}, {x}",
            "ldrb {w}, [{q}, #0]",
            "sxtb {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "ldrsb {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsb {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "adds {q}, #1",
            "adds {px}, #8",
            "cmp {px}, r12",
            "bne 2b",
            "mov {x}, r8",
            "mov {w}, r10",
            "mov {c}, r11",
            q = inout(reg) w.as_ptr() => _,
            px = inout(reg) xt.as_ptr() => _,
            c = inout(reg) cols => a2,
            c2 = in(reg) 2 * cols,
            x = inout(reg) xt.as_ptr().wrapping_add(full) => a0,
            w = out(reg) a1,
            out("r8") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            options(nostack, readonly, pure),
        );
    }
    Some([a0, a1, a2])
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int16 rows of
/// `cols` (in kernel order) against x̃.
#[inline]
pub(super) fn dot3_i16(v: &[i16], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if full == 0 || full % 4 != 0 || full > cols || v.len() != 3 * cols || xt.len() < full {
        return None;
    }
    let (a0, a1, a2): (i32, i32, i32);
    // SAFETY: the loop runs `full / 4 ≥ 1` times, until `px` reaches `end = xt + full`. Pass g
    // reads four i16 at `px + 0, 2, 4, 6` bytes with `px = xt + 8g` bytes and, for k = 0..4,
    // one i16 at `q + 2k`, `q + 2k + 2·cols` and `q + 2k + 4·cols` bytes with `q = v + 8g`
    // bytes (`v` holds exactly `3·cols` i16, `xt` at least `full`, and `4g + 4 ≤ full ≤ cols`);
    // both slices are `&[i16]`, so every half-word load is 2-byte aligned, as ARMv6-M
    // requires. So every access stays inside
    // the two slices. The asm writes only its declared registers and the flags, and touches
    // no stack.
    unsafe {
        asm!(
            // The accumulators and the end of x̃ live in high registers, which Thumb-1 asm
            // can only take as clobbers: set them up from the low registers, and read the
            // sums back into low ones at the end.
            "mov r12, {x}",
            "movs {w}, #0",
            "mov r8, {w}",
            "mov r10, {w}",
            "mov r11, {w}",
            "2:",
            "ldrh {x}, [{px}, #0]",
            "sxth {x}, {x}",
            "ldrh {w}, [{q}, #0]",
            "sxth {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "ldrsh {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsh {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "ldrh {x}, [{px}, #2]",
            "sxth {x}, {x}",
            "ldrh {w}, [{q}, #2]",
            "sxth {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "adds {q}, #2",
            "ldrsh {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsh {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "ldrh {x}, [{px}, #4]",
            "sxth {x}, {x}",
            "ldrh {w}, [{q}, #2]",
            "sxth {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "adds {q}, #2",
            "ldrsh {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsh {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "ldrh {x}, [{px}, #6]",
            "sxth {x}, {x}",
            "ldrh {w}, [{q}, #2]",
            "sxth {w}, {w}",
            "muls {w}, {x}, {w}",
            "add r8, {w}",
            "adds {q}, #2",
            "ldrsh {w}, [{q}, {c}]",
            "muls {w}, {x}, {w}",
            "add r10, {w}",
            "ldrsh {w}, [{q}, {c2}]",
            "muls {w}, {x}, {w}",
            "add r11, {w}",
            "adds {q}, #2",
            "adds {px}, #8",
            "cmp {px}, r12",
            "bne 2b",
            "mov {x}, r8",
            "mov {w}, r10",
            "mov {c}, r11",
            q = inout(reg) v.as_ptr() => _,
            px = inout(reg) xt.as_ptr() => _,
            c = inout(reg) 2 * cols => a2,
            c2 = in(reg) 4 * cols,
            x = inout(reg) xt.as_ptr().wrapping_add(full) => a0,
            w = out(reg) a1,
            out("r8") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            options(nostack, readonly, pure),
        );
    }
    Some([a0, a1, a2])
}
