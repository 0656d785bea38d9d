//! Links the firmware image with `link.x` (the memory map of QEMU's mps2-an386) when built
//! for the MCU; host builds (tests of the per-step logic) link as usual.
fn main() {
    println!("cargo:rerun-if-changed=link.x");
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if os == "none" {
        let dir = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default();
        println!("cargo:rustc-link-search={dir}");
        println!("cargo:rustc-link-arg-bins=-Tlink.x");
    }
}
