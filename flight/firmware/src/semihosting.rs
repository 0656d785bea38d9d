//! ARM semihosting on QEMU's `mps2-an386` (`bkpt 0xab` on M-profile): console output, the
//! command line (QEMU `-semihosting-config ...,arg=...`) and exit. Shared by the firmware's
//! board support (`board.rs`) and the MCU cycle bench's runtime
//! (`flight/core/benches/mcu/rt.rs`, by `#[path]`), so both talk to QEMU the same way.
//! Written by hand: three calls, no crate needed.

use core::arch::asm;

/// One semihosting call: operation `op`, argument block at `arg`.
fn call(op: u32, arg: usize) -> u32 {
    let r;
    // SAFETY: QEMU's semihosting handles the breakpoint; it only reads/writes the memory `arg`
    // points to for the operations used here.
    unsafe {
        asm!("bkpt 0xab", inout("r0") op => r, in("r1") arg, options(nostack));
    }
    r
}

/// Writes a NUL-terminated string to the semihosting console (SYS_WRITE0).
pub fn write0(s: &[u8]) {
    call(0x04, s.as_ptr() as usize);
}

/// Stops QEMU (SYS_EXIT): exit status 0 if `ok` (ADP_Stopped_ApplicationExit), else a failure
/// (RunTimeErrorUnknown).
pub fn exit(ok: bool) -> ! {
    call(0x18, if ok { 0x2_0026 } else { 0x2_0024 });
    loop {
        core::hint::spin_loop();
    }
}

/// The command line (SYS_GET_CMDLINE) in `buf`, or empty if QEMU gives none.
pub fn cmdline(buf: &mut [u8]) -> &[u8] {
    let mut block = [buf.as_mut_ptr() as usize, buf.len()];
    // Fills `buf`, sets block[1] to the length; 0 on success.
    if call(0x15, block.as_mut_ptr() as usize) == 0 {
        &buf[..block[1].min(buf.len())]
    } else {
        &[]
    }
}
