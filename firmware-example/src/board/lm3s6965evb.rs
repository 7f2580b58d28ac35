//! TI Stellaris LM3S6965 evaluation board (Cortex-M3), QEMU `-machine lm3s6965evb`.
//!
//! Console: UART0, an ARM PL011, at 0x4000_C000 (QEMU's first `-serial`) on PA0/PA1,
//! interrupt IRQ 5. After reset the core runs at 12 MHz from the internal oscillator (QEMU
//! models 12.5 MHz: 200 MHz / (SYSDIV + 1) with the reset SYSDIV of 15); this code leaves the
//! clock alone. QEMU ignores the baud rate. On real silicon the ±30% internal oscillator is
//! too imprecise for a reliable 115200, so switch to the 8 MHz crystal before trusting it.

use super::{Irq, Mmio, UartError};

const UART0_BASE: usize = 0x4000_C000;
const UART0_IRQ: Irq = Irq(5);
const SYSCTL_BASE: usize = 0x400F_E000;
const GPIOA_BASE: usize = 0x4000_4000;

// System control: run-mode clock gating.
const RCGC1: usize = 0x104; // bit 0: UART0
const RCGC2: usize = 0x108; // bit 0: GPIO port A
                            // GPIO port A: alternate function select and digital enable.
const GPIO_AFSEL: usize = 0x420;
const GPIO_DEN: usize = 0x51C;
const PA0_PA1: u32 = 0b11;

// PL011 register offsets.
const DR: usize = 0x000;
const RSR_ECR: usize = 0x004;
const FR: usize = 0x018;
const IBRD: usize = 0x024;
const FBRD: usize = 0x028;
const LCRH: usize = 0x02C;
const CR: usize = 0x030;
const IMSC: usize = 0x038;
const ICR: usize = 0x044;

// DR error bits, received with each byte.
const DR_FE: u32 = 1 << 8;
const DR_PE: u32 = 1 << 9;
const DR_BE: u32 = 1 << 10;
const DR_OE: u32 = 1 << 11;
// FR bits.
const FR_BUSY: u32 = 1 << 3;
const FR_RXFE: u32 = 1 << 4;
const FR_TXFF: u32 = 1 << 5;
// LCRH: FIFOs on, 8 data bits, no parity, 1 stop bit.
const LCRH_8N1_FIFO: u32 = (0b11 << 5) | (1 << 4);
// CR bits.
const CR_UARTEN: u32 = 1 << 0;
const CR_TXE: u32 = 1 << 8;
const CR_RXE: u32 = 1 << 9;
// Interrupt bits (IMSC / ICR): receive and receive-timeout.
const INT_RX: u32 = 1 << 4;
const INT_RT: u32 = 1 << 6;

/// PL011 UART0, 8N1 with FIFOs, polled, sleeping in WFI while waiting for input.
pub struct Uart {
    regs: Mmio,
    /// An error met after some bytes of a `read` were already taken; the next `read` reports it.
    pending: Option<UartError>,
}

impl Uart {
    pub(super) fn init() -> Uart {
        // SAFETY: these are the LM3S6965's system control, GPIO port A and UART0 register
        // blocks (also in QEMU's model); `Board::init`, the only caller, runs once, and
        // nothing else in the firmware touches them.
        let (sysctl, gpioa, regs) =
            unsafe { (Mmio::new(SYSCTL_BASE), Mmio::new(GPIOA_BASE), Mmio::new(UART0_BASE)) };
        sysctl.write(RCGC1, sysctl.read(RCGC1) | 1);
        sysctl.write(RCGC2, sysctl.read(RCGC2) | 1);
        // A few cycles for the clocks to start before the peripherals are touched.
        let _ = sysctl.read(RCGC2);
        gpioa.write(GPIO_AFSEL, gpioa.read(GPIO_AFSEL) | PA0_PA1);
        gpioa.write(GPIO_DEN, gpioa.read(GPIO_DEN) | PA0_PA1);

        regs.write(CR, 0);
        // 115200 at 12 MHz: 12e6 / (16 * 115200) = 6.51 -> IBRD 6, FBRD round(0.51 * 64) = 33.
        regs.write(IBRD, 6);
        regs.write(FBRD, 33);
        regs.write(LCRH, LCRH_8N1_FIFO); // also latches IBRD/FBRD
        regs.write(RSR_ECR, 0);
        regs.write(ICR, 0x7FF);
        // The mask only gates the line to the NVIC, which is unmasked just while sleeping.
        regs.write(IMSC, INT_RX | INT_RT);
        regs.write(CR, CR_UARTEN | CR_TXE | CR_RXE);
        Uart { regs, pending: None }
    }

    fn rx_ready(&self) -> bool {
        self.regs.read(FR) & FR_RXFE == 0
    }
}

/// The error a received word's flags report, if any.
fn dr_error(word: u32) -> Option<UartError> {
    if word & DR_OE != 0 {
        Some(UartError::Overrun)
    } else if word & DR_BE != 0 {
        Some(UartError::Break)
    } else if word & DR_FE != 0 {
        Some(UartError::Framing)
    } else if word & DR_PE != 0 {
        Some(UartError::Parity)
    } else {
        None
    }
}

impl embedded_io::ErrorType for Uart {
    type Error = UartError;
}

impl embedded_io::ReadReady for Uart {
    fn read_ready(&mut self) -> Result<bool, UartError> {
        Ok(self.pending.is_some() || self.rx_ready())
    }
}

impl embedded_io::Read for Uart {
    /// Blocks until at least one byte has arrived, then returns what is there. A byte
    /// received with an error flag is dropped and the error returned (after the good bytes
    /// before it, which this call returns first).
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        let regs = self.regs;
        super::sleep_until(UART0_IRQ, || regs.write(ICR, INT_RX | INT_RT), || self.rx_ready());
        let mut n = 0;
        for slot in buf.iter_mut() {
            if !self.rx_ready() {
                break;
            }
            let word = regs.read(DR);
            if let Some(e) = dr_error(word) {
                regs.write(RSR_ECR, 0);
                if n == 0 {
                    return Err(e);
                }
                self.pending = Some(e);
                break;
            }
            *slot = word as u8;
            n += 1;
        }
        Ok(n)
    }
}

impl embedded_io::Write for Uart {
    /// Blocks until every byte is in the transmit FIFO.
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        for &b in buf {
            while self.regs.read(FR) & FR_TXFF != 0 {}
            self.regs.write(DR, u32::from(b));
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        while self.regs.read(FR) & FR_BUSY != 0 {}
        Ok(())
    }
}
