//! A simulated NOR flash for the update tests: erase and write granularity, writes refused on
//! bits that are not erased, and a power supply that can fail after any operation or in the
//! middle of one.
//!
//! Every word write (`W` bytes) and every page erase (`E` bytes) is one *operation*, numbered
//! from 0 across both slots (they share one [`Power`]). A cut at operation `n` is either
//! - [`Cut::After`]: operations `0..n` complete, then the power is gone; or
//! - [`Cut::During`]: operations `0..n` complete and operation `n` is interrupted, leaving its
//!   word or page with **random bits** (every bit, not only those the operation would have
//!   changed: harsher than real NOR, which can only clear bits while programming).
//!
//! Once the power is gone every operation fails, as a driver would report it, until
//! [`Power::restore`] ("reboot").
#![allow(dead_code, clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used)]

use std::cell::RefCell;
use std::rc::Rc;

use embedded_storage::nor_flash::{ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash};
use sf_infer::update::MappedFlash;

use super::Rng;

/// Where the power fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cut {
    /// After this many operations completed.
    After(u64),
    /// During operation number `n` (0-based): its word or page is left random.
    During(u64),
}

/// The power supply shared by both slots: counts operations and cuts at the chosen one.
pub struct Power {
    pub ops: u64,
    pub cut: Option<Cut>,
    pub off: bool,
    pub rng: Rng,
    /// Writes refused because their bits were not erased (a bug in the writer, never a cut).
    pub not_erased: u64,
}

impl Power {
    pub fn new(seed: u64) -> Rc<RefCell<Power>> {
        Rc::new(RefCell::new(Power { ops: 0, cut: None, off: false, rng: Rng(seed), not_erased: 0 }))
    }

    pub fn restore(&mut self) {
        self.off = false;
        self.cut = None;
    }

    /// Accounts one operation: `Ok(true)` to perform it, `Ok(false)` to leave it torn (random),
    /// `Err` if the power is already off.
    fn op(&mut self) -> Result<bool, SimError> {
        if self.off {
            return Err(SimError::PowerOff);
        }
        let n = self.ops;
        match self.cut {
            Some(Cut::After(k)) if n >= k => {
                self.off = true;
                return Err(SimError::PowerOff);
            }
            Some(Cut::During(k)) if n == k => {
                self.off = true;
                self.ops += 1;
                return Ok(false);
            }
            _ => {}
        }
        self.ops += 1;
        Ok(true)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimError {
    PowerOff,
    NotAligned,
    OutOfBounds,
    NotErased,
}

impl NorFlashError for SimError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            SimError::NotAligned => NorFlashErrorKind::NotAligned,
            SimError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            _ => NorFlashErrorKind::Other,
        }
    }
}

/// One slot of simulated NOR flash: `W`-byte words, `E`-byte pages.
pub struct SimFlash<const W: usize, const E: usize> {
    pub mem: Vec<u8>,
    pub power: Rc<RefCell<Power>>,
}

impl<const W: usize, const E: usize> SimFlash<W, E> {
    pub fn new(len: usize, power: Rc<RefCell<Power>>) -> Self {
        assert_eq!(len % E, 0);
        SimFlash { mem: vec![0xFF; len], power }
    }
}

impl<const W: usize, const E: usize> ErrorType for SimFlash<W, E> {
    type Error = SimError;
}

impl<const W: usize, const E: usize> ReadNorFlash for SimFlash<W, E> {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimError> {
        let o = offset as usize;
        let src = self.mem.get(o..o + bytes.len()).ok_or(SimError::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.mem.len()
    }
}

impl<const W: usize, const E: usize> NorFlash for SimFlash<W, E> {
    const WRITE_SIZE: usize = W;
    const ERASE_SIZE: usize = E;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimError> {
        let (from, to) = (from as usize, to as usize);
        if !from.is_multiple_of(E) || !to.is_multiple_of(E) || from > to {
            return Err(SimError::NotAligned);
        }
        if to > self.mem.len() {
            return Err(SimError::OutOfBounds);
        }
        for page in (from..to).step_by(E) {
            let mut p = self.power.borrow_mut();
            let whole = p.op()?;
            let dst = &mut self.mem[page..page + E];
            if whole {
                dst.fill(0xFF);
            } else {
                dst.iter_mut().for_each(|b| *b = p.rng.next_u64() as u8);
            }
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimError> {
        let o = offset as usize;
        if !o.is_multiple_of(W) || !bytes.len().is_multiple_of(W) {
            return Err(SimError::NotAligned);
        }
        if o + bytes.len() > self.mem.len() {
            return Err(SimError::OutOfBounds);
        }
        for (i, word) in bytes.chunks_exact(W).enumerate() {
            let at = o + i * W;
            let mut p = self.power.borrow_mut();
            if p.off {
                return Err(SimError::PowerOff);
            }
            if self.mem[at..at + W].iter().any(|&b| b != 0xFF) {
                p.not_erased += 1;
                return Err(SimError::NotErased);
            }
            let whole = p.op()?;
            let dst = &mut self.mem[at..at + W];
            if whole {
                dst.copy_from_slice(word);
            } else {
                dst.iter_mut().for_each(|b| *b = p.rng.next_u64() as u8);
            }
        }
        Ok(())
    }
}

impl<const W: usize, const E: usize> MappedFlash for SimFlash<W, E> {
    fn mapped(&self) -> &[u8] {
        &self.mem
    }
}
