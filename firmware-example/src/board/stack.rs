//! Stack painting and high-water-mark measurement.
//!
//! cortex-m-rt's `link.x` puts the stack at the top of RAM: it starts at `_stack_start` and
//! grows down towards `__sheap`, the end of `.bss` / `.uninit` (there is no heap here). At
//! boot [`paint`] fills that gap with [`PAINT`] up to [`MARGIN`] bytes below the current
//! stack pointer; [`peak_bytes`] later finds the lowest word that is no longer painted.

use core::ptr;

/// The pattern unused stack is filled with.
pub const PAINT: u32 = 0xAAAA_AAAA;
/// Bytes just below the stack pointer left unpainted, for `paint`'s own use.
pub const MARGIN: usize = 256;

extern "C" {
    // Both from cortex-m-rt's link.x; only their addresses are used.
    static _stack_start: u32;
    static __sheap: u32;
}

fn top() -> usize {
    ptr::addr_of!(_stack_start) as usize
}

fn bottom() -> usize {
    ptr::addr_of!(__sheap) as usize
}

/// Paints `[__sheap, SP - MARGIN)` with [`PAINT`]. Must run before anything (an exception
/// frame included) could use the stack below `SP - MARGIN`: first thing in `main`.
#[inline(never)]
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    let end = sp.saturating_sub(MARGIN) & !3;
    let mut p = bottom();
    while p < end {
        // SAFETY: `p` is word-aligned (`__sheap` is 4-aligned by link.x) and lies in RAM
        // between the end of every static and well below the stack pointer: memory no Rust
        // object owns and nothing else uses yet. This loop itself needs no stack beyond its
        // frame, which is above `sp`.
        unsafe { ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// The stack's high-water mark in bytes below `_stack_start` (see [`paint`]).
pub fn peak_bytes() -> usize {
    let (bottom, top) = (bottom(), top());
    let mut p = bottom;
    // SAFETY: `p` stays word-aligned inside `[__sheap, _stack_start)`, which is RAM; reading
    // it (volatile, as a plain integer) can't disturb the stack words still in use above.
    while p < top && unsafe { ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    top - p
}
