//! Selects the kernel path from the target: `cfg(sf_dsp)` on cores with the DSP extension,
//! `cfg(sf_v6m)` on cores without a long multiply.
//!
//! `cfg(target_feature = "dsp")` is false on stable Rust even for `thumbv7em`, so the target
//! name decides: every `thumbv7em-*` target (Cortex-M4/M7) has `SXTB16` and `SMLAD`;
//! `thumbv6m` and `thumbv7m` do not, and run the portable kernels, as does every host.
fn main() {
    println!("cargo::rustc-check-cfg=cfg(sf_dsp)");
    println!("cargo::rustc-check-cfg=cfg(sf_v6m)");
    println!("cargo::rerun-if-changed=build.rs");
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv7em") {
        println!("cargo::rustc-cfg=sf_dsp");
    }
    // ARMv6-M (Cortex-M0/M0+/M1) has no long multiply: `fixed::mul_wide` splits into halves.
    if target.starts_with("thumbv6m") {
        println!("cargo::rustc-cfg=sf_v6m");
    }
}
