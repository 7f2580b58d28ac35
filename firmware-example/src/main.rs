//! Skeleton firmware: proves that `sf-infer` links into a `no_std`, allocator-free Cortex-M
//! binary. The UART protocol, the boards and the embedded reacher blob arrive with the HIL issue.
#![no_std]
#![no_main]

use core::panic::PanicInfo;
use cortex_m_rt::entry;

/// Placeholder until a model is exported: an empty buffer, which `sf-infer` rejects cleanly.
static BLOB: &[u8] = &[];

#[entry]
fn main() -> ! {
    let result = sf_infer::Model::from_bytes(core::hint::black_box(BLOB)).map(|m| m.actions());
    core::hint::black_box(&result);
    loop {
        core::hint::spin_loop();
    }
}

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
