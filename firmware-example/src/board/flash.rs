//! The model partition's slots as `embedded-storage` [`NorFlash`], for updates over the link
//! (`sf_infer::update`).
//!
//! QEMU models no flash controller on the MPS2, and none on the LM3S6965; it does model the
//! nRF51's NVMC. So each board programs its slots its own way, behind one [`SlotFlash`]:
//! - **microbit**: the nRF51 NVMC (`CONFIG`, `ERASEPAGE`, `READY`), 1 KiB pages, 4-byte words:
//!   the real chip's procedure, which QEMU's model executes (writes AND into the flash, as NOR
//!   programming does; a page erase sets it to `FF`);
//! - **mps2-an386**: the slots sit in SSRAM, which the CPU writes directly; the backing keeps
//!   NOR's rules anyway (1 KiB "pages" erased to `FF`, 4-byte words whose write can only clear
//!   bits), so the update runs as it would on flash;
//! - **lm3s6965evb**: QEMU maps its flash read-only and ignores writes, and models none of its
//!   flash controller (FMA/FMD/FMC), so there is nothing to program: that board answers the
//!   update messages with `UpdateUnsupported`, and a real FMC driver would go here.
//!
//! A real HAL's flash driver drops in by implementing the same two traits.

use core::{ptr, slice};

use embedded_storage::nor_flash::{ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash};
use sf_infer::update::MappedFlash;

/// Bytes of a page (the erase unit).
pub const PAGE: usize = 1024;
/// Bytes of a word (the write unit).
pub const WORD: usize = 4;

/// A refused erase or write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlashError {
    /// Not on a word (write) or page (erase) boundary.
    NotAligned,
    /// Outside the slot.
    OutOfBounds,
}

impl NorFlashError for FlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            FlashError::NotAligned => NorFlashErrorKind::NotAligned,
            FlashError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
        }
    }
}

/// One slot: `len` bytes of flash at `base`, in pages of [`PAGE`] and words of [`WORD`].
pub struct SlotFlash {
    base: usize,
    len: usize,
}

impl SlotFlash {
    /// # Safety
    ///
    /// `base..base + len` must be one slot of the model partition (`memory.x`), word-aligned,
    /// mapped for reads for the whole run, and programmable by [`program`]; nothing else may
    /// write it, and no reference to its bytes may be in use while this value writes them
    /// (the firmware serves a model from the *other* slot while an update writes this one:
    /// `sf_infer::update` only ever writes the slot boot does not serve).
    pub const unsafe fn new(base: usize, len: usize) -> SlotFlash {
        SlotFlash { base, len }
    }

    fn check(&self, offset: usize, n: usize, unit: usize) -> Result<(), FlashError> {
        if !offset.is_multiple_of(unit) || !n.is_multiple_of(unit) {
            return Err(FlashError::NotAligned);
        }
        match offset.checked_add(n) {
            Some(end) if end <= self.len => Ok(()),
            _ => Err(FlashError::OutOfBounds),
        }
    }
}

impl ErrorType for SlotFlash {
    type Error = FlashError;
}

impl ReadNorFlash for SlotFlash {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), FlashError> {
        let o = offset as usize;
        let src = o.checked_add(bytes.len()).and_then(|end| self.mapped().get(o..end));
        bytes.copy_from_slice(src.ok_or(FlashError::OutOfBounds)?);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.len
    }
}

impl NorFlash for SlotFlash {
    const WRITE_SIZE: usize = WORD;
    const ERASE_SIZE: usize = PAGE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), FlashError> {
        let (from, to) = (from as usize, to as usize);
        self.check(from, to.checked_sub(from).ok_or(FlashError::OutOfBounds)?, PAGE)?;
        for page in (from..to).step_by(PAGE) {
            program::erase_page(self.base + page);
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), FlashError> {
        let o = offset as usize;
        self.check(o, bytes.len(), WORD)?;
        for (i, w) in bytes.chunks_exact(WORD).enumerate() {
            if let &[a, b, c, d] = w {
                program::write_word(self.base + o + i * WORD, u32::from_le_bytes([a, b, c, d]));
            }
        }
        Ok(())
    }
}

impl MappedFlash for SlotFlash {
    fn mapped(&self) -> &[u8] {
        // SAFETY: `new`'s contract: the slot is mapped for reads; it changes only through
        // `&mut self` (erase, write), which cannot run while this borrow of `self` lives.
        unsafe { slice::from_raw_parts(self.base as *const u8, self.len) }
    }
}

/// The nRF51's NVMC, as the reference manual gives it and QEMU models it.
#[cfg(feature = "board-microbit")]
mod program {
    use super::ptr;

    const NVMC: usize = 0x4001_E000;
    const READY: usize = NVMC + 0x400;
    const CONFIG: usize = NVMC + 0x504;
    const ERASEPAGE: usize = NVMC + 0x508;
    const CONFIG_REN: u32 = 0;
    const CONFIG_WEN: u32 = 1;
    const CONFIG_EEN: u32 = 2;

    fn reg(addr: usize) -> *mut u32 {
        addr as *mut u32
    }

    fn wait_ready() {
        // SAFETY: READY is the NVMC's read-only status register.
        while unsafe { ptr::read_volatile(reg(READY)) } & 1 == 0 {}
    }

    fn config(v: u32) {
        wait_ready();
        // SAFETY: CONFIG is the NVMC's mode register; only this module touches the NVMC.
        unsafe { ptr::write_volatile(reg(CONFIG), v) };
        wait_ready();
    }

    /// Erases the page at `addr` (page-aligned, inside a slot).
    pub fn erase_page(addr: usize) {
        config(CONFIG_EEN);
        // SAFETY: ERASEPAGE takes the address of a page to erase; `SlotFlash::new`'s contract
        // makes it a page of a slot that nothing is reading.
        unsafe { ptr::write_volatile(reg(ERASEPAGE), addr as u32) };
        config(CONFIG_REN);
    }

    /// Programs the word at `addr` (word-aligned, inside a slot): its bits can only clear.
    pub fn write_word(addr: usize, word: u32) {
        config(CONFIG_WEN);
        // SAFETY: with CONFIG.WEN a word write to flash programs it; the address is a word of
        // a slot (`SlotFlash::new`'s contract).
        unsafe { ptr::write_volatile(reg(addr), word) };
        config(CONFIG_REN);
    }
}

/// SSRAM standing in for NOR flash: erase sets a page to `FF`, a write ANDs into a word.
#[cfg(feature = "board-mps2-an386")]
mod program {
    use super::{ptr, PAGE, WORD};

    /// Erases the page at `addr` (page-aligned, inside a slot).
    pub fn erase_page(addr: usize) {
        for w in (addr..addr + PAGE).step_by(WORD) {
            // SAFETY: `SlotFlash::new`'s contract: a word of a slot in SSRAM nothing reads now.
            unsafe { ptr::write_volatile(w as *mut u32, u32::MAX) };
        }
    }

    /// Programs the word at `addr`: as on NOR flash, only the bits that are 0 in `word` change.
    pub fn write_word(addr: usize, word: u32) {
        // SAFETY: as in `erase_page`.
        unsafe {
            let old = ptr::read_volatile(addr as *const u32);
            ptr::write_volatile(addr as *mut u32, old & word);
        }
    }
}

/// The NorFlash contract of [`SlotFlash`] on the board it runs on (feature `flash-selftest`,
/// run by `tests/tests/update.rs` under QEMU): erase sets whole pages to `FF` and stops at the
/// page boundary, a write programs whole words and can only clear bits (NOR), and misaligned
/// or out-of-range requests are refused. It uses (and erases) the first two pages of `f`.
/// `Err(step)` names the first check that failed.
#[cfg(feature = "flash-selftest")]
pub fn selftest(f: &mut SlotFlash) -> Result<(), u8> {
    let len = f.capacity();
    let ok = |c: bool, step: u8| if c { Ok(()) } else { Err(step) };
    fn bytes<const N: usize>(f: &SlotFlash, from: usize) -> Option<[u8; N]> {
        let mut out = [0u8; N];
        out.copy_from_slice(f.mapped().get(from..from + N)?);
        Some(out)
    }
    ok(len >= 2 * PAGE && len.is_multiple_of(PAGE), 1)?;
    ok(f.erase(0, 2 * PAGE as u32).is_ok(), 2)?;
    ok(f.mapped().get(..2 * PAGE).is_some_and(|b| b.iter().all(|&x| x == 0xFF)), 3)?;
    ok(f.write(4, &[0x78, 0x56, 0x34, 0x12]).is_ok(), 4)?;
    ok(
        bytes::<12>(f, 0) == Some([0xFF, 0xFF, 0xFF, 0xFF, 0x78, 0x56, 0x34, 0x12, 0xFF, 0xFF, 0xFF, 0xFF]),
        5,
    )?;
    // NOR: a second write only clears bits.
    ok(f.write(4, &[0x00, 0xFF, 0xF0, 0xFF]).is_ok(), 6)?;
    ok(bytes::<4>(f, 4) == Some([0x00, 0x56, 0x30, 0x12]), 7)?;
    let mut r = [0u8; 4];
    ok(f.read(4, &mut r).is_ok() && r == [0x00, 0x56, 0x30, 0x12], 8)?;
    // A page erase stops at its boundary.
    ok(f.write(PAGE as u32, &[1, 2, 3, 4]).is_ok(), 9)?;
    ok(f.erase(0, PAGE as u32).is_ok(), 10)?;
    ok(f.mapped().get(..PAGE).is_some_and(|b| b.iter().all(|&x| x == 0xFF)), 11)?;
    ok(bytes::<4>(f, PAGE) == Some([1, 2, 3, 4]), 12)?;
    // Refusals.
    ok(f.write(2, &[0; 4]) == Err(FlashError::NotAligned), 13)?;
    ok(f.write(4, &[0; 3]) == Err(FlashError::NotAligned), 14)?;
    ok(f.write(len as u32, &[0; 4]) == Err(FlashError::OutOfBounds), 15)?;
    ok(f.erase(512, PAGE as u32) == Err(FlashError::NotAligned), 16)?;
    ok(f.erase(0, (len + PAGE) as u32) == Err(FlashError::OutOfBounds), 17)?;
    ok(f.erase(0, 2 * PAGE as u32).is_ok(), 18)?;
    Ok(())
}
