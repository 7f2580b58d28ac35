//! Board support: one blocking UART, a tick counter, stack-usage measurement and the model
//! partition's slots per board.
//!
//! Exactly one `board-*` cargo feature selects the board (build.rs checks that and picks its
//! `memory.x`). Everything the application needs goes through [`Board`]:
//!
//! ```ignore
//! let mut board = Board::init();
//! board.uart.write_all(b"hello\n")?;
//! let (out, ticks) = board.ticks.measure(|| work());
//! let peak = board::stack_peak_bytes();
//! ```
//!
//! Only this module and its children may use `unsafe` (register access, linker symbols).

use core::fmt;
use core::ptr;

#[cfg(any(feature = "board-mps2-an386", feature = "board-microbit"))]
#[allow(dead_code)]
pub mod flash;
pub mod slots;
mod stack;
mod ticks;

pub use ticks::Ticks;

#[cfg(not(any(feature = "board-mps2-an386", feature = "board-lm3s6965evb", feature = "board-microbit")))]
compile_error!("enable one board feature: board-mps2-an386, board-lm3s6965evb or board-microbit");

#[cfg(feature = "board-mps2-an386")]
#[path = "mps2_an386.rs"]
mod imp;

#[cfg(all(feature = "board-lm3s6965evb", not(feature = "board-mps2-an386")))]
#[path = "lm3s6965evb.rs"]
mod imp;

#[cfg(all(
    feature = "board-microbit",
    not(any(feature = "board-mps2-an386", feature = "board-lm3s6965evb"))
))]
#[path = "microbit.rs"]
mod imp;

/// The board's UART: blocking [`embedded_io::Read`] / [`embedded_io::Write`], pollable
/// through [`embedded_io::ReadReady`].
pub use imp::Uart;

/// Everything the firmware gets from the board.
pub struct Board {
    /// The console UART (QEMU's first serial port, `-serial stdio`).
    pub uart: Uart,
    /// SysTick-based tick counter.
    pub ticks: Ticks,
}

impl Board {
    /// Brings the board up: paints the unused stack (see [`stack_peak_bytes`]), starts
    /// the tick counter and configures the UART.
    ///
    /// Call it once, first thing in `main`: it takes the core peripherals (SysTick, NVIC), so
    /// a second call stops the firmware ([`halt`]).
    pub fn init() -> Board {
        // First, before anything else can push an exception frame below the current SP.
        stack::paint();
        let Some(core) = cortex_m::Peripherals::take() else { halt() };
        Board { ticks: Ticks::start(core.SYST), uart: Uart::init() }
    }
}

/// The deepest the stack has been since [`Board::init`], in bytes from the top of RAM.
///
/// It is found by scanning for the paint pattern from the bottom of the stack region
/// (`__sheap`, the end of `.bss`) up. It is an upper bound: the part of the stack that was
/// already in use when `init` ran, plus a safety margin below it, was never painted and
/// always counts as used.
pub fn stack_peak_bytes() -> usize {
    stack::peak_bytes()
}

/// A UART receive error. Each board's UART reports the subset its hardware detects.
#[allow(dead_code)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UartError {
    /// A byte arrived while the receiver still held an unread one; data was lost.
    Overrun,
    /// A byte arrived without a valid stop bit.
    Framing,
    /// A byte arrived with the wrong parity.
    Parity,
    /// The line was held low for longer than a frame.
    Break,
}

impl UartError {
    /// A short, fixed description (no formatting machinery needed).
    pub const fn as_str(self) -> &'static str {
        match self {
            UartError::Overrun => "uart rx overrun",
            UartError::Framing => "uart framing error",
            UartError::Parity => "uart parity error",
            UartError::Break => "uart break",
        }
    }
}

impl fmt::Display for UartError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::error::Error for UartError {}

impl embedded_io::Error for UartError {
    fn kind(&self) -> embedded_io::ErrorKind {
        match self {
            UartError::Overrun => embedded_io::ErrorKind::Other,
            UartError::Framing | UartError::Parity | UartError::Break => embedded_io::ErrorKind::InvalidData,
        }
    }
}

/// A block of 32-bit memory-mapped registers.
#[derive(Clone, Copy)]
struct Mmio {
    base: usize,
}

impl Mmio {
    /// # Safety
    ///
    /// `base` must be the address of a device register block that is valid for aligned
    /// 32-bit volatile reads and writes at every offset the caller uses, and the caller must
    /// be its only user (nothing else in the firmware may touch that device).
    const unsafe fn new(base: usize) -> Mmio {
        Mmio { base }
    }

    #[inline(always)]
    fn read(self, offset: usize) -> u32 {
        // SAFETY: `Mmio::new`'s contract: `base + offset` is a valid, aligned device register.
        unsafe { ptr::read_volatile((self.base + offset) as *const u32) }
    }

    #[inline(always)]
    fn write(self, offset: usize, value: u32) {
        // SAFETY: as in `read`.
        unsafe { ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }
}

/// An external interrupt line (NVIC number).
#[derive(Clone, Copy)]
struct Irq(u16);

// SAFETY: every `Irq` the board modules create is a line their SoC actually has.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        self.0
    }
}

/// Sleeps (WFI) until `ready()` holds, woken by the UART's receive interrupt line.
///
/// The UART line is unmasked in the NVIC only inside this function, and all of it runs with
/// PRIMASK set, so no handler ever runs for it: a pending, enabled interrupt still ends WFI.
/// SysTick wraps that happen meanwhile are counted here (their handler can't run either).
/// The caller's `arm()` is run before every sleep to make the UART raise its line on the next
/// received byte (e.g. by clearing a latched interrupt status).
///
/// Under QEMU this keeps an idle firmware from spinning a host core. A byte that arrives
/// between the `ready()` check and WFI still wakes it: the line pends the NVIC.
fn sleep_until(irq: Irq, mut arm: impl FnMut(), mut ready: impl FnMut() -> bool) {
    if ready() {
        return;
    }
    cortex_m::interrupt::free(|_| {
        // SAFETY: PRIMASK is set for as long as the line is unmasked, and it is masked and
        // unpended again below, so its (default) handler can never run.
        unsafe { cortex_m::peripheral::NVIC::unmask(irq) };
        loop {
            arm();
            cortex_m::peripheral::NVIC::unpend(irq);
            if ready() {
                break;
            }
            cortex_m::asm::wfi();
            ticks::count_pending_wrap();
        }
        cortex_m::peripheral::NVIC::mask(irq);
        cortex_m::peripheral::NVIC::unpend(irq);
    });
}

/// Stops for good. Under QEMU with `-semihosting-config enable=on` (as `run-qemu.sh` and the
/// cargo runners start it) this makes QEMU exit with status 1; elsewhere it traps.
pub fn halt() -> ! {
    // SAFETY: a semihosting SYS_EXIT request (r0 = 0x18, r1 = ADP_Stopped_RunTimeErrorUnknown).
    // With a semihosting host (QEMU, a debugger) it ends the program; without one, BKPT
    // escalates to HardFault, whose default handler loops. It touches no memory.
    unsafe {
        core::arch::asm!(
            "bkpt 0xab",
            in("r0") 0x18u32,
            in("r1") 0x2_0023u32,
            options(nomem, nostack, preserves_flags)
        );
    }
    cortex_m::asm::udf()
}

/// Ends QEMU (semihosting SYS_EXIT_EXTENDED) with exit status `code`; elsewhere it traps.
#[cfg(feature = "flash-selftest")]
pub fn exit(code: u32) -> ! {
    // The block SYS_EXIT_EXTENDED (0x20) reads: ADP_Stopped_ApplicationExit, then the status.
    let block = [0x2_0026u32, code];
    // SAFETY: a semihosting request that only reads `block`; without a semihosting host BKPT
    // escalates to HardFault, whose default handler loops.
    unsafe {
        core::arch::asm!(
            "bkpt 0xab",
            in("r0") 0x20u32,
            in("r1") block.as_ptr(),
            options(nostack, preserves_flags)
        );
    }
    cortex_m::asm::udf()
}

/// The panic handler: no formatting, no message; it just stops (see [`halt`]).
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    halt()
}
