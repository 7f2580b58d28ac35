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
    full != 0 && full.is_multiple_of(4) && full <= cols && xt.len() >= full && aligned4(xt.as_ptr())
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

/// The three-row int16 pass of [`dot3_i16`] and [`dot3_w16`]: per four inputs, one `LDRD` of x̃
/// and, per row, its four int16 weights loaded by `$load` (`"ldrd"` from aligned memory, `"ldr"`
/// twice from blob bytes, which ARMv7-M allows unaligned), then two `SMLAD`s. Expands to the
/// `asm!` statement; the caller's `unsafe` block states why its pointers and count are in bounds.
macro_rules! i16_rows_asm {
    ($load:tt, $a0:ident, $a1:ident, $a2:ident, $p0:expr, $p1:expr, $p2:expr, $px:expr, $n:expr) => {
        asm!(
            "2:",
            "ldrd {xa}, {xb}, [{px}], #8",
            i16_row!($load, "{p0}", "{a0}"),
            i16_row!($load, "{p1}", "{a1}"),
            i16_row!($load, "{p2}", "{a2}"),
            "subs {n}, {n}, #1",
            "bne 2b",
            a0 = inout(reg) $a0,
            a1 = inout(reg) $a1,
            a2 = inout(reg) $a2,
            p0 = inout(reg) $p0 => _,
            p1 = inout(reg) $p1 => _,
            p2 = inout(reg) $p2 => _,
            px = inout(reg) $px => _,
            n = inout(reg) $n => _,
            xa = out(reg) _,
            xb = out(reg) _,
            va = out(reg) _,
            vb = out(reg) _,
            options(nostack, readonly, pure),
        )
    };
}

/// One int16 row's step of [`i16_rows_asm`]: its four weights loaded through the pointer register
/// `$p`, then the two `SMLAD`s into `$acc`.
macro_rules! i16_row {
    ("ldrd", $p:literal, $acc:literal) => {
        concat!("ldrd {va}, {vb}, [", $p, "], #8\n", smlad_pair!($acc))
    };
    ("ldr", $p:literal, $acc:literal) => {
        concat!("ldr {va}, [", $p, "], #4\nldr {vb}, [", $p, "], #4\n", smlad_pair!($acc))
    };
}

/// The two `SMLAD`s of one row: its weight pairs `{va}`, `{vb}` against x̃'s `{xa}`, `{xb}`.
macro_rules! smlad_pair {
    ($acc:literal) => {
        concat!("smlad ", $acc, ", {va}, {xa}, ", $acc, "\nsmlad ", $acc, ", {vb}, {xb}, ", $acc, "\n")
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
    if !takes(full, cols, xt) || !cols.is_multiple_of(2) || v.len() != 3 * cols || !aligned4(v.as_ptr()) {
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
        i16_rows_asm!(
            "ldrd",
            a0,
            a1,
            a2,
            v.as_ptr(),
            v.as_ptr().wrapping_add(cols),
            v.as_ptr().wrapping_add(2 * cols),
            xt.as_ptr(),
            full / 4
        );
    }
    Some([a0, a1, a2])
}

/// The first `full` inputs (a positive multiple of 4, at most `cols`) of three int16 rows of
/// `cols`, stored as little-endian bytes in kernel order (the 16-bit heads), against x̃. The
/// rows come straight from the blob, whose bytes need not be aligned: single `LDR`s, which
/// ARMv7-M allows unaligned, instead of the `LDRD` of [`dot3_i16`]: 17 instructions for 12 MACs (1.42 per MAC).
#[inline]
pub(super) fn dot3_w16(w: &[u8], cols: usize, full: usize, xt: &[i16]) -> Option<[i32; ROWS]> {
    if !takes(full, cols, xt) || w.len() != 6 * cols {
        return None;
    }
    let (mut a0, mut a1, mut a2) = (0i32, 0i32, 0i32);
    // SAFETY: the loop runs `full / 4 ≥ 1` times. Pass g reads 8 bytes of x̃ at `px = xt + 8g`
    // bytes (4-byte aligned, checked above, as `LDRD` needs; `xt` holds at least `full` i16)
    // and 8 bytes at each of `w + 8g`, `w + 2·cols + 8g` and `w + 4·cols + 8g` (`w` holds
    // exactly `6·cols` bytes and `8g + 8 ≤ 2·full ≤ 2·cols`); these single `LDR`s may be
    // unaligned, which ARMv7-M allows. So every access stays inside the two slices. The asm
    // writes only its declared registers and the flags, and touches no stack.
    unsafe {
        i16_rows_asm!(
            "ldr",
            a0,
            a1,
            a2,
            w.as_ptr(),
            w.as_ptr().wrapping_add(2 * cols),
            w.as_ptr().wrapping_add(4 * cols),
            xt.as_ptr(),
            full / 4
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

/// The requantization loop shared by [`requantize_relu`] and [`requantize_i16`]: per row
/// `x = sat(acc + b)`, `high = ⌊(x·m + 2^30) / 2^31⌋` (`SMULL` + add), TFLite's rounding right
/// shift by `−shift`, then `$finish` (clamp and store) and the loop. `$finish` sees the result in
/// `{x}`.
macro_rules! requantize_rows {
    ($($finish:literal),+) => {
        concat!(
            "2:\n",
            "ldr {x}, [{pa}], #4\n",
            "ldr {t}, [{pb}], #4\n",
            "qadd {x}, {x}, {t}\n",
            "ldr {t}, [{pm}], #4\n",
            "ldrsb {e}, [{ps}], #1\n",
            "rsb {e}, {e}, #0\n",
            "smull {x}, {hi}, {x}, {t}\n",
            "adds {x}, {x}, #0x40000000\n",
            "adc {hi}, {hi}, #0\n",
            "lsr {x}, {x}, #31\n",
            "orr {x}, {x}, {hi}, lsl #1\n",
            // (x >> e) + ((x & mask) > (mask >> 1) + (x < 0)), mask = 2^e − 1
            "mov {t}, #1\n",
            "lsl {t}, {t}, {e}\n",
            "sub {t}, {t}, #1\n",
            "and {hi}, {x}, {t}\n",
            "lsr {t}, {t}, #1\n",
            "add {t}, {t}, {x}, lsr #31\n",
            "asr {x}, {x}, {e}\n",
            "cmp {hi}, {t}\n",
            "it gt\n",
            "addgt {x}, {x}, #1\n",
            $($finish, "\n",)+
            "subs {n}, {n}, #1\n",
            "bne 2b\n",
        )
    };
}

/// Whether a block's rows take the assembly requantization: equal lengths, and every shift
/// ≤ 0 (a shift may be positive when M ≥ 1). Multipliers need no check: a `Dense` exists only
/// for a parsed blob, whose multipliers `Model::from_bytes` has checked to lie in [2^30, 2^31).
#[inline(always)]
fn requantizes(n: usize, bias: &[u8], mult: &[u8], shift: &[u8], out: usize) -> bool {
    n != 0
        && bias.len() == 4 * n
        && mult.len() == 4 * n
        && shift.len() == n
        && out == n
        && shift.iter().all(|&s| s as i8 <= 0)
}

/// Requantizes up to three accumulators of a hidden layer in one pass, fused ReLU:
/// `y_r = clamp(zp + round(sat(acc_r + b_r)·M_r), zp, 127)`, where `bias`, `mult` are the rows'
/// int32 LE bytes and `shift` their int8 shifts, straight from the blob.
///
/// The same arithmetic as [`crate::fixed::requantize_i8`] for a multiplier in `[2^30, 2^31)`
/// and a shift ≤ 0 ([`requantizes`]), about 27 instructions a row against about 70 for the
/// compiled Rust with its parameter reads. Returns `false`, having written nothing, for any
/// other shape or parameter (the caller then runs the Rust path).
#[inline]
pub(super) fn requantize_relu(
    acc: &[i32],
    bias: &[u8],
    mult: &[u8],
    shift: &[u8],
    zp: i8,
    y: &mut [i8],
) -> bool {
    let n = acc.len();
    if !requantizes(n, bias, mult, shift, y.len()) {
        return false;
    }
    // SAFETY: the loop runs `n ≥ 1` times; pass r reads `acc[r]` (an `&[i32]`, aligned), 4 bytes at
    // `bias + 4r` and `mult + 4r` (single `LDR`s, which ARMv7-M allows unaligned) and 1 byte at
    // `shift + r`, and writes 1 byte at `y + r`; every length was checked equal to `n` (4·n for the
    // int32 arrays) above. The asm writes only its declared registers, the flags and `y`, and
    // touches no stack.
    unsafe {
        asm!(
            requantize_rows!(
                // + zero point (saturating), fused ReLU clamp to [zp, 127]
                "qadd {x}, {x}, {zp}",
                "cmp {x}, #127",
                "it gt",
                "movgt {x}, #127",
                "cmp {x}, {zp}",
                "it lt",
                "movlt {x}, {zp}",
                "strb {x}, [{py}], #1"
            ),
            pa = inout(reg) acc.as_ptr() => _,
            pb = inout(reg) bias.as_ptr() => _,
            pm = inout(reg) mult.as_ptr() => _,
            ps = inout(reg) shift.as_ptr() => _,
            py = inout(reg) y.as_mut_ptr() => _,
            n = inout(reg) n => _,
            zp = in(reg) i32::from(zp),
            x = out(reg) _,
            t = out(reg) _,
            hi = out(reg) _,
            e = out(reg) _,
            options(nostack),
        );
    }
    true
}

/// Requantizes up to three head accumulators to int16 ψ: `ψ_r = clamp_i16(round(sat(acc_r +
/// b_r)·M_r))`, as [`crate::fixed::requantize_i16`] for the parameters [`requantizes`] takes
/// (`SSAT #16` is the clamp). Returns `false`, having written nothing, otherwise.
#[inline]
pub(super) fn requantize_i16(acc: &[i32], bias: &[u8], mult: &[u8], shift: &[u8], psi: &mut [i16]) -> bool {
    let n = acc.len();
    if !requantizes(n, bias, mult, shift, psi.len()) {
        return false;
    }
    // SAFETY: as in `requantize_relu`, with 2 bytes written at `psi + 2r` (an `&mut [i16]`, so
    // 2-byte aligned as `STRH` needs; `psi.len() == n` was checked above).
    unsafe {
        asm!(
            requantize_rows!("ssat {x}, #16, {x}", "strh {x}, [{py}], #2"),
            pa = inout(reg) acc.as_ptr() => _,
            pb = inout(reg) bias.as_ptr() => _,
            pm = inout(reg) mult.as_ptr() => _,
            ps = inout(reg) shift.as_ptr() => _,
            py = inout(reg) psi.as_mut_ptr() => _,
            n = inout(reg) n => _,
            x = out(reg) _,
            t = out(reg) _,
            hi = out(reg) _,
            e = out(reg) _,
            options(nostack),
        );
    }
    true
}
