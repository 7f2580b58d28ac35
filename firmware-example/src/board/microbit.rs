//! BBC micro:bit v1, Nordic nRF51822 (Cortex-M0, 16 MHz), QEMU `-machine microbit`.
//!
//! Console: UART0 at 0x4000_2000 (QEMU's first `-serial`), TX on P0.24 and RX on P0.25 (the
//! USB interface chip's serial port), interrupt IRQ 2.
//!
//! QEMU's model differs from the silicon in ways that matter here:
//! - while ENABLE != 4 it ignores every write but ENABLE, and every register reads 0;
//! - it ignores PSELTXD/PSELRXD (and the baud rate) altogether. The real chip wants the pins
//!   selected while the UART is still disabled, so they are written first, which QEMU drops;
//! - RX needs TASKS_STARTRX, or QEMU accepts no input at all; TXD writes are ignored until
//!   TASKS_STARTTX and while a byte is still pending;
//! - reading RXD pops its 6-byte FIFO and sets EVENTS_RXDRDY again if more bytes wait, so
//!   clear the event *before* reading RXD;
//! - a break on the chardev sets ERRORSRC to 3 (overrun | parity), not BREAK.

use super::{Irq, Mmio, UartError};

const UART0_BASE: usize = 0x4000_2000;
const UART0_IRQ: Irq = Irq(2);
const GPIO_BASE: usize = 0x5000_0000;
const TX_PIN: u32 = 24;
const RX_PIN: u32 = 25;

// GPIO offsets.
const GPIO_OUTSET: usize = 0x508;
const GPIO_PIN_CNF: usize = 0x700;

// UART offsets.
const TASKS_STARTRX: usize = 0x000;
const TASKS_STARTTX: usize = 0x008;
const EVENTS_RXDRDY: usize = 0x108;
const EVENTS_TXDRDY: usize = 0x11C;
const EVENTS_ERROR: usize = 0x124;
const INTENSET: usize = 0x304;
const ERRORSRC: usize = 0x480;
const ENABLE: usize = 0x500;
const PSELRTS: usize = 0x508;
const PSELTXD: usize = 0x50C;
const PSELCTS: usize = 0x510;
const PSELRXD: usize = 0x514;
const RXD: usize = 0x518;
const TXD: usize = 0x51C;
const BAUDRATE: usize = 0x524;
const CONFIG: usize = 0x56C;

const ENABLE_UART: u32 = 4;
const BAUD_115200: u32 = 0x01D7_E000;
const PSEL_DISCONNECTED: u32 = 0xFFFF_FFFF;
const INT_RXDRDY: u32 = 1 << 2;
// ERRORSRC bits (write-1-to-clear).
const ERR_OVERRUN: u32 = 1 << 0;
const ERR_PARITY: u32 = 1 << 1;
const ERR_FRAMING: u32 = 1 << 2;
const ERR_BREAK: u32 = 1 << 3;

/// nRF51 UART0, 115200 8N1 without flow control, polled, sleeping in WFI while waiting.
pub struct Uart {
    regs: Mmio,
}

impl Uart {
    pub(super) fn init() -> Uart {
        // SAFETY: 0x5000_0000 is the nRF51's GPIO block and 0x4000_2000 its UART0 (also in
        // QEMU's model); `Board::init`, the only caller, runs once, and nothing else in the
        // firmware touches either.
        let (gpio, regs) = unsafe { (Mmio::new(GPIO_BASE), Mmio::new(UART0_BASE)) };
        // TX: output, idle high. RX: input (PIN_CNF reset value: input, buffer connected).
        gpio.write(GPIO_OUTSET, 1 << TX_PIN);
        gpio.write(GPIO_PIN_CNF + 4 * TX_PIN as usize, 1);
        gpio.write(GPIO_PIN_CNF + 4 * RX_PIN as usize, 0);

        regs.write(ENABLE, 0);
        regs.write(PSELTXD, TX_PIN);
        regs.write(PSELRXD, RX_PIN);
        regs.write(PSELRTS, PSEL_DISCONNECTED);
        regs.write(PSELCTS, PSEL_DISCONNECTED);
        regs.write(BAUDRATE, BAUD_115200);
        regs.write(CONFIG, 0);
        regs.write(ENABLE, ENABLE_UART);
        // In QEMU only now do these writes take effect.
        regs.write(BAUDRATE, BAUD_115200);
        regs.write(EVENTS_RXDRDY, 0);
        regs.write(EVENTS_TXDRDY, 0);
        regs.write(EVENTS_ERROR, 0);
        regs.write(ERRORSRC, 0xF);
        // The event raises the line to the NVIC, which is unmasked just while sleeping.
        regs.write(INTENSET, INT_RXDRDY);
        regs.write(TASKS_STARTTX, 1);
        regs.write(TASKS_STARTRX, 1);
        Uart { regs }
    }

    fn rx_ready(&self) -> bool {
        self.regs.read(EVENTS_RXDRDY) != 0 || self.regs.read(EVENTS_ERROR) != 0
    }

    /// Takes and clears a receive error, if one was flagged.
    fn take_error(&mut self) -> Option<UartError> {
        if self.regs.read(EVENTS_ERROR) == 0 {
            return None;
        }
        self.regs.write(EVENTS_ERROR, 0);
        let src = self.regs.read(ERRORSRC);
        self.regs.write(ERRORSRC, src);
        Some(if src & ERR_BREAK != 0 {
            UartError::Break
        } else if src & ERR_FRAMING != 0 {
            UartError::Framing
        } else if src & ERR_PARITY != 0 {
            UartError::Parity
        } else if src & ERR_OVERRUN != 0 {
            UartError::Overrun
        } else {
            // An ERROR event with no source bit: report it as data loss rather than drop it.
            UartError::Overrun
        })
    }
}

impl embedded_io::ErrorType for Uart {
    type Error = UartError;
}

impl embedded_io::ReadReady for Uart {
    fn read_ready(&mut self) -> Result<bool, UartError> {
        Ok(self.rx_ready())
    }
}

impl embedded_io::Read for Uart {
    /// Blocks until at least one byte has arrived (or an error was flagged), then returns
    /// what is there.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        super::sleep_until(UART0_IRQ, || {}, || self.rx_ready());
        if let Some(e) = self.take_error() {
            return Err(e);
        }
        let regs = self.regs;
        let mut n = 0;
        for slot in buf.iter_mut() {
            if regs.read(EVENTS_RXDRDY) == 0 {
                break;
            }
            regs.write(EVENTS_RXDRDY, 0);
            *slot = regs.read(RXD) as u8;
            n += 1;
        }
        Ok(n)
    }
}

impl embedded_io::Write for Uart {
    /// Blocks until every byte has been sent (TXDRDY after each).
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        for &b in buf {
            self.regs.write(EVENTS_TXDRDY, 0);
            self.regs.write(TXD, u32::from(b));
            while self.regs.read(EVENTS_TXDRDY) == 0 {}
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        Ok(())
    }
}
