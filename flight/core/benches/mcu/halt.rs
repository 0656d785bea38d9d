//! Panic handler of the MCU images that are only measured, never run (`mcu_size`): it spins,
//! so no output code (semihosting, `core::fmt`) counts in their size and stack figures. The
//! image that runs in QEMU (`mcu_cycles`) reports panics through `rt.rs` instead.

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
