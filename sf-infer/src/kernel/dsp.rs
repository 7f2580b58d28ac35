//! The Cortex-M4 (`thumbv7em`, DSP extension) kernels: `SXTB16` + `SMLAD`, three rows a pass.
//!
//! Each kernel checks every length and the alignment it relies on, and returns `None` (the
//! caller then runs the portable twin) for a shape it does not take: rows whose length is not a
//! positive multiple of four, or an x̃ buffer that is not 4-byte aligned. The twins in
//! `super::portable` compute the same wrapping sums; the HIL compares this code with the host's
//! portable build on every decision.
//!
//! Cost per pass of four inputs (instructions): one `LDRD` of x̃ shared by three rows, then per
//! row one load of weights, two unpacks (int8 only) and two `SMLAD`s, then the loop's `SUBS` +
//! `BNE`: 18 instructions for 12 MACs (1.5 per MAC) with int8 weights, 14 for 12 (1.17) with
//! int16 weights.
#![allow(unsafe_code)]

use super::ROWS;
use core::arch::asm;

/// Whether `p` is 4-byte aligned (`LDRD` needs it; single `LDR`s do not on ARMv7-M).
#[inline(always)]
fn aligned4<T>(p: *const T) -> bool {
    (p as usize) & 3 == 0
}

/// The shape every kernel here takes: `full` a positive multiple of 4, at most `cols`, and an
/// x̃ of at least `full` values, 4-byte aligned for `LDRD`.
#[inline(always)]
fn takes(full: usize, cols: usize, xt: &[i16]) -> bool {
    full != 0 && full % 4 == 0 && full <= cols && xt.len() >= full && aligned4(xt.as_ptr())
}

/// One int8 row's step of a pass: load four weights with `$load`, unpack them in two halves
/// (`w0, w2` and `w1, w3`) and multiply-accumulate each against its x̃ pair into `$acc`.
macro_rules! i8_row {
    ($load:literal, $acc:literal) => {
        concat!(
            $load,
            "\n",
            "sxtb16 {t}, {w}\n",
            "smlad ",
            $acc,
            ", {t}, {xa}, ",
            $acc,
            "\n",
            "sxtb16 {t}, {w}, ror #8\n",
            "smlad ",
            $acc,
            ", {t}, {xb}, ",
            $acc,
            "\n",
        )
    };
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int8 rows of
/// `cols` against x̃ in kernel order.
#[inline]
pub(super) fn dot3_i8(w: &[u8], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if !takes(full, cols, xt) || w.len() != 3 * cols {
        return None;
    }
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    // SAFETY: the loop runs `full / 4 ≥ 1` times. Pass g reads 8 bytes of x̃ at
    // `px = xt + 8g` bytes (4-byte aligned, checked above, as `LDRD` needs; `xt` holds at
    // least `full` i16) and 4 bytes at `p`, `p + cols` and `p + 2·cols` with `p = w + 4g`
    // (`w` holds exactly `3·cols` bytes and `4g + 4 ≤ full ≤ cols`; these single `LDR`s may be
    // unaligned, which ARMv7-M allows). So every access stays inside the two slices. The asm
    // writes only its declared registers and the flags, and touches no stack.
    unsafe {
        asm!(
            "2:",
            "ldrd {xa}, {xb}, [{px}], #8",
            i8_row!("ldr {w}, [{p}, {s}, lsl #1]", "{a2}"),
            i8_row!("ldr {w}, [{p}, {s}]", "{a1}"),
            i8_row!("ldr {w}, [{p}], #4", "{a0}"),
            "subs {n}, {n}, #1",
            "bne 2b",
            a0 = inout(reg) a0,
            a1 = inout(reg) a1,
            a2 = inout(reg) a2,
            p = inout(reg) w.as_ptr() => _,
            px = inout(reg) xt.as_ptr() => _,
            n = inout(reg) full / 4 => _,
            s = in(reg) cols,
            xa = out(reg) _,
            xb = out(reg) _,
            w = out(reg) _,
            t = out(reg) _,
            options(nostack, readonly, pure),
        );
    }
    Some([a0, a1, a2])
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`, which is even) of three
/// int16 rows of `cols` (in kernel order) against x̃.
#[inline]
pub(super) fn dot3_i16(v: &[i16], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if !takes(full, cols, xt) || cols % 2 != 0 || v.len() != 3 * cols || !aligned4(v.as_ptr()) {
        return None;
    }
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    // SAFETY: the loop runs `full / 4 ≥ 1` times. Pass g reads 8 bytes at `px = xt + 4g` and
    // at each of the three row pointers `v + 4g`, `v + cols + 4g`, `v + 2·cols + 4g` (in i16
    // elements), all 4-byte aligned as `LDRD` needs (`v` and `xt` checked above, and `cols` is
    // even). `4g + 4 ≤ full ≤ cols`, `v` holds exactly `3·cols` and `xt` at least `full` i16, so
    // every access stays inside them. The asm writes only its declared registers and the
    // flags, and touches no stack.
    unsafe {
        asm!(
            "2:",
            "ldrd {xa}, {xb}, [{px}], #8",
            "ldrd {va}, {vb}, [{p0}], #8",
            "smlad {a0}, {va}, {xa}, {a0}",
            "smlad {a0}, {vb}, {xb}, {a0}",
            "ldrd {va}, {vb}, [{p1}], #8",
            "smlad {a1}, {va}, {xa}, {a1}",
            "smlad {a1}, {vb}, {xb}, {a1}",
            "ldrd {va}, {vb}, [{p2}], #8",
            "smlad {a2}, {va}, {xa}, {a2}",
            "smlad {a2}, {vb}, {xb}, {a2}",
            "subs {n}, {n}, #1",
            "bne 2b",
            a0 = inout(reg) a0,
            a1 = inout(reg) a1,
            a2 = inout(reg) a2,
            p0 = inout(reg) v.as_ptr() => _,
            p1 = inout(reg) v.as_ptr().wrapping_add(cols) => _,
            p2 = inout(reg) v.as_ptr().wrapping_add(2 * cols) => _,
            px = inout(reg) xt.as_ptr() => _,
            n = inout(reg) full / 4 => _,
            xa = out(reg) _,
            xb = out(reg) _,
            va = out(reg) _,
            vb = out(reg) _,
            options(nostack, readonly, pure),
        );
    }
    Some([a0, a1, a2])
}

/// The first `full` inputs (a positive multiple of 4, at most `w.len()`) of one int8 row `w`
/// against x̃ in kernel order: the row left over when a layer's rows are not a multiple of three
/// (the reacher's 64-row layers), 8 instructions per 4 MACs.
#[inline]
pub(super) fn dot1_i8(w: &[u8], full: usize, xt: &[i16]) -> Option<i32> {
    if !takes(full, w.len(), xt) {
        return None;
    }
    let mut a = 0i32;
    // SAFETY: the loop runs `full / 4 ≥ 1` times. Pass g reads 8 bytes of x̃ at
    // `xt + 8g` bytes (4-byte aligned, checked above, as `LDRD` needs; `xt` holds at least
    // `full` i16) and 4 bytes at `w + 4g` (`4g + 4 ≤ full ≤ w.len()`; a single `LDR`, which
    // ARMv7-M allows unaligned). So every access stays inside the two slices. The asm writes
    // only its declared registers and the flags, and touches no stack.
    unsafe {
        asm!(
            "2:",
            "ldrd {xa}, {xb}, [{px}], #8",
            i8_row!("ldr {w}, [{p}], #4", "{a}"),
            "subs {n}, {n}, #1",
            "bne 2b",
            a = inout(reg) a,
            p = inout(reg) w.as_ptr() => _,
            px = inout(reg) xt.as_ptr() => _,
            n = inout(reg) full / 4 => _,
            xa = out(reg) _,
            xb = out(reg) _,
            w = out(reg) _,
            t = out(reg) _,
            options(nostack, readonly, pure),
        );
    }
    Some(a)
}
