//! A 64-bit tick counter built on SysTick.
//!
//! SysTick counts down from `RELOAD` (0xFF_FFFF, the 24-bit maximum) at the core clock
//! (CLKSOURCE = processor clock) and reloads; its exception counts the wraps, so
//! [`Ticks::now`] is `wraps * 2^24 + (RELOAD - current)` (plus an offset, below) and never
//! goes backwards. [`Ticks::measure`] times a closure across any number of wraps.
//!
//! On hardware a tick is a core clock cycle. Under QEMU with `-icount shift=0` the virtual
//! clock advances exactly 1 ns per guest instruction and SysTick runs at the machine's
//! modelled core clock, so a tick is a fixed number of *instructions* (measured with
//! `cortex_m::asm::delay`: mps2-an386 25 MHz = 40 instructions per tick, lm3s6965evb
//! 12.5 MHz = 80, microbit 16 MHz = 62.5). Without `-icount` ticks follow host time.
//!
//! Because a QEMU tick spans many instructions, a count would also depend (by ±1) on where
//! within a tick the measured code happened to start, which drifts with the real time spent
//! idle. So `measure` first restarts the SysTick period (writes CVR, waits for the reload) and
//! adjusts the offset to keep `now` continuous: under `-icount` the same code then measures
//! the same ticks on every call and every run. On hardware this costs about one tick.

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{SCB, SYST};
use cortex_m_rt::exception;

/// SysTick reload value: the 24-bit maximum, so one period is 2^24 ticks.
pub const RELOAD: u32 = 0x00FF_FFFF;
const PERIOD: u64 = RELOAD as u64 + 1;

/// SysTick wraps since [`Ticks::start`]. Only the SysTick handler and [`count_pending_wrap`]
/// write it, each with SysTick unable to preempt, so load + store is enough (thumbv6m has no
/// atomic read-modify-write).
static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.store(WRAPS.load(Ordering::Relaxed).wrapping_add(1), Ordering::Relaxed);
}

/// Counts a wrap whose exception is pending but can't be taken (PRIMASK set), and clears it.
/// Called by the UART's sleep loop, which runs with interrupts masked for a long time.
pub(super) fn count_pending_wrap() {
    if SCB::is_pendst_pending() {
        SCB::clear_pendst();
        WRAPS.store(WRAPS.load(Ordering::Relaxed).wrapping_add(1), Ordering::Relaxed);
    }
}

/// The running tick counter (owns SysTick).
pub struct Ticks {
    _syst: SYST,
    /// Added to the raw count so that [`Ticks::now`] stays continuous across re-phasing.
    offset: Cell<u64>,
}

impl Ticks {
    /// Starts SysTick from the core clock with reload 0xFF_FFFF and its wrap interrupt.
    pub(super) fn start(mut syst: SYST) -> Ticks {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        WRAPS.store(0, Ordering::Relaxed);
        syst.enable_interrupt();
        syst.enable_counter();
        let ticks = Ticks { _syst: syst, offset: Cell::new(0) };
        ticks.rephase();
        ticks
    }

    /// `wraps * 2^24 + (RELOAD - current)`, with a wrap whose exception is still pending
    /// counted. Must run with interrupts masked.
    fn raw(&self) -> u64 {
        let mut wraps = WRAPS.load(Ordering::Relaxed);
        let mut current = SYST::get_current();
        if SCB::is_pendst_pending() {
            // The counter wrapped and its exception hasn't run yet (masked by us, or by the
            // caller). Count the wrap, and re-read: `current` may predate it.
            wraps = wraps.wrapping_add(1);
            current = SYST::get_current();
        }
        u64::from(wraps) * PERIOD + u64::from(RELOAD - current)
    }

    /// Ticks since [`Ticks::start`]. Monotonic; callable with interrupts masked.
    pub fn now(&self) -> u64 {
        cortex_m::interrupt::free(|_| self.raw().wrapping_add(self.offset.get()))
    }

    /// Restarts the SysTick period here, so that tick edges fall at a fixed distance (in
    /// instructions) from this point, and keeps [`Ticks::now`] continuous (it advances by 1).
    ///
    /// Under `qemu -icount` a tick is tens of instructions, so without this a measurement's
    /// result would depend by ±1 on where within a tick it started (that phase drifts with
    /// the real time spent waiting for input). On hardware it is harmless.
    fn rephase(&self) {
        cortex_m::interrupt::free(|_| {
            // A wrap pending now would be counted twice (here and by its handler later).
            count_pending_wrap();
            let before = self.raw().wrapping_add(self.offset.get());
            // SAFETY: this `Ticks` owns SYST (`_syst`) and, not being `Sync`, is used from
            // this context only. Writing CVR clears it (and COUNTFLAG, but pends nothing);
            // the counter reloads to RELOAD on the next tick.
            unsafe { (*SYST::PTR).cvr.write(0) };
            while SYST::get_current() == 0 {}
            let after = self.raw();
            self.offset.set(before.wrapping_add(1).wrapping_sub(after));
        });
    }

    /// Runs `f` and returns its result with the ticks it took (including a few instructions
    /// of reading the counter). Under `qemu -icount` the same code gives the same count on
    /// every call and every run: it first restarts the SysTick period (see the module docs).
    pub fn measure<R>(&self, f: impl FnOnce() -> R) -> (R, u64) {
        self.rephase();
        let start = self.now();
        let r = f();
        let end = self.now();
        (r, end - start)
    }
}
