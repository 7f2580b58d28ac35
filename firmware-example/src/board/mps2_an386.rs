//! ARM MPS2 with the AN386 FPGA image (Cortex-M4F), QEMU `-machine mps2-an386`.
//!
//! Console: CMSDK APB UART0 at 0x4000_4000 (QEMU's first `-serial`), RX interrupt on IRQ 0.
//! The APB clock is 25 MHz, as is the core clock SysTick counts.

use super::{Irq, Mmio, UartError};

const UART0_BASE: usize = 0x4000_4000;
const UART0_RX_IRQ: Irq = Irq(0);
const PCLK_HZ: u32 = 25_000_000;
const BAUD: u32 = 115_200;

// Register offsets.
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTSTATUS: usize = 0x0C;
const BAUDDIV: usize = 0x10;

// STATE bits (OVERRUN bits are write-1-to-clear).
const STATE_TXFULL: u32 = 1 << 0;
const STATE_RXFULL: u32 = 1 << 1;
const STATE_RXOVERRUN: u32 = 1 << 3;
// CTRL bits.
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
const CTRL_RX_INTEN: u32 = 1 << 3;
// INTSTATUS bits (write-1-to-clear).
const INT_RX: u32 = 1 << 1;

/// CMSDK APB UART0, 115200 8N1, polled, sleeping in WFI while waiting for input.
pub struct Uart {
    regs: Mmio,
}

impl Uart {
    pub(super) fn init() -> Uart {
        // SAFETY: 0x4000_4000 is UART0's register block on the AN386 (and in QEMU's model);
        // `Board::init`, the only caller, runs once, and nothing else touches UART0.
        let regs = unsafe { Mmio::new(UART0_BASE) };
        regs.write(CTRL, 0);
        // QEMU ignores (and logs) a BAUDDIV below 16; with TX enabled but no valid divisor
        // real hardware sends nothing. 25 MHz / 115200 = 217.
        regs.write(BAUDDIV, PCLK_HZ / BAUD);
        regs.write(STATE, STATE_RXOVERRUN | (1 << 2));
        regs.write(INTSTATUS, 0xF);
        // RX_INTEN only sets INTSTATUS.RX (and the NVIC's pending bit): the line is unmasked
        // in the NVIC just while sleeping, so no handler ever runs.
        regs.write(CTRL, CTRL_TX_EN | CTRL_RX_EN | CTRL_RX_INTEN);
        Uart { regs }
    }

    fn rx_ready(&self) -> bool {
        self.regs.read(STATE) & (STATE_RXFULL | STATE_RXOVERRUN) != 0
    }

    fn write_byte(&mut self, byte: u8) {
        // QEMU keeps TXFULL set while its chardev can't take the byte (e.g. a full pipe).
        while self.regs.read(STATE) & STATE_TXFULL != 0 {}
        self.regs.write(DATA, u32::from(byte));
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
    /// Blocks until at least one byte has arrived, then returns what is there.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        let regs = self.regs;
        // INTSTATUS.RX is latched: clear it before each sleep so the next byte re-raises it.
        super::sleep_until(UART0_RX_IRQ, || regs.write(INTSTATUS, INT_RX), || self.rx_ready());
        if regs.read(STATE) & STATE_RXOVERRUN != 0 {
            // The byte in DATA is the newest; older ones were lost. It stays for the next read.
            regs.write(STATE, STATE_RXOVERRUN);
            return Err(UartError::Overrun);
        }
        let mut n = 0;
        for slot in buf.iter_mut() {
            if regs.read(STATE) & STATE_RXFULL == 0 {
                break;
            }
            *slot = regs.read(DATA) as u8;
            n += 1;
        }
        Ok(n)
    }
}

impl embedded_io::Write for Uart {
    /// Blocks until every byte is in the transmitter.
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        for &b in buf {
            self.write_byte(b);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        while self.regs.read(STATE) & STATE_TXFULL != 0 {}
        Ok(())
    }
}
