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
