//! Bare-metal runtime of the MCU cycle bench on QEMU's `mps2-an386` board (Cortex-M4 with FPU).
//!
//! * Reset entry `_start` (stack at the top of SSRAM2/3, FPU on, then the bench's
//!   `extern "C" fn mcu_main() -> !`). There is no vector table in the image (it is linked at
//!   0x10000 without one): `scripts/mcu-cycles` builds the four-word table (initial SP,
//!   `_start`, `mcu_cycles_fault` for NMI and HardFault) and QEMU loads it at address 0.
//! * Semihosting (`bkpt 0xab`): [`write0`] for output lines, [`exit`] to stop QEMU with a
//!   status, [`profile_mode`] reads the command line (which MPC the profile run marks).
//! * The panic handler and the fault handler print `PANIC` / `FAULT` and exit with a failure.
//! * Timing: the CMSDK APB timer 0 (25 MHz, 32 bit, counting down), started by
//!   [`timer_start`] and read by [`now`]; [`nops_1000`] is the calibration block; [`mark`] calls
//!   the profile markers `mcu_cycles_mark_begin` / `mcu_cycles_mark_end` (`bx lr`, only their
//!   addresses matter: the exec trace of the profile run is counted between them).
//!
//! The symbol names `_start`, `mcu_cycles_fault` and `mcu_cycles_mark_*` are looked up by
//! `scripts/mcu-cycles`.

use core::arch::{asm, global_asm};
use core::ptr::{read_volatile, write_volatile};

/// CMSDK APB timer 0 (mps2-an386): CTRL, VALUE, RELOAD.
const TIMER_CTRL: *mut u32 = 0x4000_0000 as *mut u32;
const TIMER_VALUE: *mut u32 = 0x4000_0004 as *mut u32;
const TIMER_RELOAD: *mut u32 = 0x4000_0008 as *mut u32;

// Reset entry (the vector table is a blob QEMU loads at 0, see scripts/mcu-cycles): stack
// at the top of SSRAM2/3, FPU on (CPACR CP10/CP11 full access; f64 arguments travel in
// VFP registers under the hard-float ABI), then the bench's `mcu_main`.
global_asm!(
    ".section .text._start,\"ax\",%progbits",
    ".global _start",
    ".type _start,%function",
    ".thumb_func",
    "_start:",
    "ldr r0, =0x20400000",
    "mov sp, r0",
    "ldr r0, =0xE000ED88",
    "ldr r1, [r0]",
    "orr r1, r1, #0xF00000",
    "str r1, [r0]",
    "dsb",
    "isb",
    "bl mcu_main",
    "b .",
    ".p2align 2",
    ".ltorg",
    ".size _start, . - _start",
    // NMI / HardFault vector target.
    ".global mcu_cycles_fault",
    ".type mcu_cycles_fault,%function",
    ".thumb_func",
    "mcu_cycles_fault:",
    "bl mcu_cycles_on_fault",
    "b .",
    ".size mcu_cycles_fault, . - mcu_cycles_fault",
    // Markers for the instruction-mix profile: only their addresses matter.
    ".global mcu_cycles_mark_begin",
    ".type mcu_cycles_mark_begin,%function",
    ".thumb_func",
    "mcu_cycles_mark_begin:",
    "bx lr",
    ".global mcu_cycles_mark_end",
    ".type mcu_cycles_mark_end,%function",
    ".thumb_func",
    "mcu_cycles_mark_end:",
    "bx lr",
);

/// Semihosting, the same module as the firmware's.
#[path = "../../../firmware/src/semihosting.rs"]
mod semihosting;
pub use semihosting::{exit, write0};

extern "C" {
    fn mcu_cycles_mark_begin();
    fn mcu_cycles_mark_end();
}

/// The profile run the semihosting command line (QEMU `-append`) asks for: `profile` marks
/// the f64 MPC's updates (64), `profile32` the f32 MPC's (32), `profile_est` the estimator's
/// steps (1); otherwise `None`.
pub fn profile_mode() -> Option<u8> {
    let mut buf = [0u8; 64];
    let line = semihosting::cmdline(&mut buf);
    if line.starts_with(b"profile_est") {
        Some(1)
    } else if line.starts_with(b"profile32") {
        Some(32)
    } else if line.starts_with(b"profile") {
        Some(64)
    } else {
        None
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    write0(b"PANIC\n\0");
    exit(false)
}

/// Called from the NMI/HardFault vector (`mcu_cycles_fault`).
#[no_mangle]
pub extern "C" fn mcu_cycles_on_fault() -> ! {
    write0(b"FAULT\n\0");
    exit(false)
}

macro_rules! nops {
    (10) => {
        "nop\nnop\nnop\nnop\nnop\nnop\nnop\nnop\nnop\nnop\n"
    };
    (100) => {
        concat!(
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10),
            nops!(10)
        )
    };
    (1000) => {
        concat!(
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100),
            nops!(100)
        )
    };
}

/// The timer's counter (counts down at 25 MHz). Inlined: the read is the timed region's edge.
#[inline(always)]
pub fn now() -> u32 {
    // SAFETY: MMIO read of the timer's counter register.
    unsafe { read_volatile(TIMER_VALUE) }
}

/// Starts timer 0 free-running from 2^32 - 1, no interrupt.
pub fn timer_start() {
    // SAFETY: MMIO writes to timer 0: free-running from 2^32 - 1, no interrupt.
    unsafe {
        write_volatile(TIMER_CTRL, 0);
        write_volatile(TIMER_RELOAD, u32::MAX);
        write_volatile(TIMER_VALUE, u32::MAX);
        write_volatile(TIMER_CTRL, 1);
    }
}

/// Executes 1000 `nop`s (the calibration block). Inlined, so no call overhead is counted.
#[inline(always)]
pub fn nops_1000() {
    // SAFETY: 1000 nops, no side effects. Spelt out (not `.rept`) so that LLVM
    // sizes the block right and keeps pc-relative branches and loads in range.
    unsafe { asm!(nops!(1000), options(nomem, nostack)) }
}

/// Calls the profile marker `mcu_cycles_mark_begin` (`begin`) or `mcu_cycles_mark_end`.
#[inline(always)]
pub fn mark(begin: bool) {
    // SAFETY: the markers are `bx lr`.
    unsafe {
        if begin {
            mcu_cycles_mark_begin()
        } else {
            mcu_cycles_mark_end()
        }
    }
}
