//! The model partition's two slots, A and B, as byte slices of flash: their addresses and
//! size are the linker symbols of the board's `memory.x` (regions `MODEL_A`, `MODEL_B`), so
//! the layout is written in one place (which `sf-train image` reads too).

use core::{ptr, slice};

extern "C" {
    // Defined in memory.x; only their addresses are used (`_sf_slot_len` is an absolute
    // symbol whose "address" is the slot size).
    static _sf_slot_a: [u8; 0];
    static _sf_slot_b: [u8; 0];
    static _sf_slot_len: [u8; 0];
}

/// Slots A and B, each the whole region (header, blob, and erased bytes after it).
///
/// Unused by a build with an embedded blob and by `bench/cmsis-peer`, which compiles this
/// module too.
#[allow(dead_code)]
pub fn slots() -> (&'static [u8], &'static [u8]) {
    let len = ptr::addr_of!(_sf_slot_len) as usize;
    let (a, b) = (ptr::addr_of!(_sf_slot_a).cast::<u8>(), ptr::addr_of!(_sf_slot_b).cast::<u8>());
    // SAFETY: memory.x puts both regions, `len` bytes each, in flash outside the firmware's own
    // sections; flash is mapped for the whole run and nothing in this firmware writes it, so
    // the bytes are valid and unchanging for 'static.
    unsafe { (slice::from_raw_parts(a, len), slice::from_raw_parts(b, len)) }
}

/// Both slots as flash the update can program (`board::flash`), on the boards that have one.
#[cfg(any(feature = "board-mps2-an386", feature = "board-microbit"))]
#[allow(dead_code)]
pub fn flash() -> sf_infer::update::Slots<super::flash::SlotFlash> {
    let len = ptr::addr_of!(_sf_slot_len) as usize;
    let (a, b) = (ptr::addr_of!(_sf_slot_a) as usize, ptr::addr_of!(_sf_slot_b) as usize);
    // SAFETY: memory.x makes both regions slots of the partition, page-aligned, outside the
    // firmware; the board's `flash::program` programs them, and nothing else writes them. The
    // update writes only the slot that is not serving (sf_infer::update), so the `'static`
    // slices of `slots()` that a served model borrows are never written while in use.
    unsafe {
        sf_infer::update::Slots {
            a: super::flash::SlotFlash::new(a, len),
            b: super::flash::SlotFlash::new(b, len),
        }
    }
}
