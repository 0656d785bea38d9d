//! Board support for QEMU's `mps2-an386` (Cortex-M4F): the vector table and reset code, the
//! CMSDK APB UART0 (0x4000_4000) and timer 0 (0x4000_0000), semihosting for the start-up
//! options, panics and faults. Written by hand: a few registers, no HAL crate models this
//! QEMU board. On a real board this file is what changes (docs/OBC_GUIDE.md).

use crate::semihosting;
use core::arch::global_asm;
use core::ptr::{read_volatile, write_volatile};

/// The APB timer's clock (the board's 25 MHz peripheral clock).
pub const TIMER_HZ: f64 = 25.0e6;

const TIMER_CTRL: *mut u32 = 0x4000_0000 as *mut u32;
const TIMER_VALUE: *mut u32 = 0x4000_0004 as *mut u32;
const TIMER_RELOAD: *mut u32 = 0x4000_0008 as *mut u32;
/// Timer 1: only written, to wake QEMU's main loop (see [`uart_read`]).
const TIMER1_CTRL: *mut u32 = 0x4000_1000 as *mut u32;
const TIMER1_VALUE: *mut u32 = 0x4000_1004 as *mut u32;
const TIMER1_RELOAD: *mut u32 = 0x4000_1008 as *mut u32;
const UART_DATA: *mut u32 = 0x4000_4000 as *mut u32;
const UART_STATE: *mut u32 = 0x4000_4004 as *mut u32;
const UART_CTRL: *mut u32 = 0x4000_4008 as *mut u32;
const UART_INTCLEAR: *mut u32 = 0x4000_400C as *mut u32;
const UART_BAUDDIV: *mut u32 = 0x4000_4010 as *mut u32;
const STATE_TX_FULL: u32 = 1;
const STATE_RX_FULL: u32 = 2;
/// CTRL: transmit and receive on, the receive interrupt raised (only to wake [`uart_wait`]).
const CTRL_TX_RX_RXINT: u32 = 0b1011;
/// INTSTATUS/INTCLEAR: the receive interrupt.
const INT_RX: u32 = 2;
/// NVIC set-enable and clear-pending of IRQ 0..31; UART0's receive interrupt is IRQ 0 on the
/// CMSDK boards (AN385/AN386).
const NVIC_ISER0: *mut u32 = 0xE000_E100 as *mut u32;
const NVIC_ICPR0: *mut u32 = 0xE000_E280 as *mut u32;
const IRQ_UART0_RX: u32 = 1;

// The vector table (initial SP, reset, NMI, HardFault, MemManage, BusFault, UsageFault) and
// the reset code: FPU on (CPACR CP10/CP11 full access: the hard-float ABI passes f64 in VFP
// registers), .bss zeroed, then `firmware_main`.
global_asm!(
    ".section .vectors,\"a\",%progbits",
    ".word __stack_top",
    ".word reset",
    ".word firmware_fault",
    ".word firmware_fault",
    ".word firmware_fault",
    ".word firmware_fault",
    ".word firmware_fault",
    ".section .text.reset,\"ax\",%progbits",
    ".global reset",
    ".type reset,%function",
    ".thumb_func",
    "reset:",
    "ldr r0, =__stack_top",
    "mov sp, r0",
    "ldr r0, =0xE000ED88",
    "ldr r1, [r0]",
    "orr r1, r1, #0xF00000",
    "str r1, [r0]",
    "dsb",
    "isb",
    "ldr r0, =__sbss",
    "ldr r1, =__ebss",
    "movs r2, #0",
    "1:",
    "cmp r0, r1",
    "bhs 2f",
    "str r2, [r0], #4",
    "b 1b",
    "2:",
    "bl firmware_main",
    "b .",
    ".p2align 2",
    ".ltorg",
    ".size reset, . - reset",
    ".global firmware_fault",
    ".type firmware_fault,%function",
    ".thumb_func",
    "firmware_fault:",
    "bl firmware_on_fault",
    "b .",
    ".size firmware_fault, . - firmware_fault",
);

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    semihosting::write0(b"flight-firmware: PANIC\n\0");
    semihosting::exit(false)
}

/// Called from the fault vectors.
#[no_mangle]
extern "C" fn firmware_on_fault() -> ! {
    semihosting::write0(b"flight-firmware: FAULT\n\0");
    semihosting::exit(false)
}

/// The start-up options from the semihosting command line: (MPC rather than B-dot, compute
/// time in FlightStatus).
pub fn options() -> (bool, bool) {
    let mut buf = [0u8; 64];
    let line = semihosting::cmdline(&mut buf);
    let has = |w: &[u8]| line.split(|&c| c == b' ').any(|x| x == w);
    (!has(b"bdot"), has(b"time"))
}

/// Starts timer 0 free-running from 2^32 - 1, no interrupt.
pub fn timer_start() {
    // SAFETY: MMIO writes to timer 0.
    unsafe {
        write_volatile(TIMER_CTRL, 0);
        write_volatile(TIMER_RELOAD, u32::MAX);
        write_volatile(TIMER_VALUE, u32::MAX);
        write_volatile(TIMER_CTRL, 1);
        write_volatile(TIMER1_CTRL, 0);
        write_volatile(TIMER1_RELOAD, WAKE_TICKS);
        write_volatile(TIMER1_VALUE, WAKE_TICKS);
        write_volatile(TIMER1_CTRL, 1);
    }
}

/// Timer 1's count: any will do (the write re-arms it); long, so that its expiries (each
/// one stops QEMU's guest execution loop) are rare: 0.67 s of the 25 MHz clock.
const WAKE_TICKS: u32 = 0x00FF_FFFF;

/// Timer 0 as a count up (it counts down), 25 MHz, wrapping.
#[inline(always)]
pub fn timer_ticks() -> u32 {
    // SAFETY: MMIO read of the timer's counter.
    !unsafe { read_volatile(TIMER_VALUE) }
}

/// UART0 on, transmit and receive. Its receive interrupt is enabled but never taken:
/// PRIMASK is set first (the vector table has no IRQ entries), so a received byte only ends
/// a `WFI` (ARMv7-M: a pending interrupt that PRIMASK masks still wakes the core).
pub fn uart_init() {
    // SAFETY: PRIMASK set before any interrupt is enabled; MMIO writes to UART0 and the NVIC;
    // QEMU wants a divider of at least 16.
    unsafe {
        core::arch::asm!("cpsid i", options(nomem, nostack, preserves_flags));
        write_volatile(UART_BAUDDIV, 16);
        write_volatile(UART_CTRL, CTRL_TX_RX_RXINT);
        write_volatile(NVIC_ISER0, IRQ_UART0_RX);
    }
}

/// Sleeps (`WFI`) until a byte has come, if none is there: the idle loop between steps then
/// costs no host CPU under QEMU (a polling guest keeps one host core busy, which starved the
/// emulated VM of the SocketCAN tests beside it). A byte that comes between the check and the
/// `WFI` leaves its interrupt pending, so the `WFI` returns at once; the loop polls again
/// either way, so a spurious wake-up is harmless.
#[inline(always)]
pub fn uart_wait() {
    // SAFETY: MMIO writes to UART0's interrupt clear and the NVIC's clear-pending, an MMIO
    // read of UART0's state; WFI with interrupts masked returns on the next pending one.
    unsafe {
        write_volatile(UART_INTCLEAR, INT_RX);
        write_volatile(NVIC_ICPR0, IRQ_UART0_RX);
        if read_volatile(UART_STATE) & STATE_RX_FULL == 0 {
            core::arch::asm!("dsb", "wfi", options(nomem, nostack, preserves_flags));
        }
    }
}

/// The next received byte, if one is there.
///
/// QEMU's model of this UART holds one received byte and does not tell QEMU's main loop
/// when the guest has taken it, so the next byte would wait for the main loop's next wake-up
/// (about 1 ms, and much longer under `-icount`). Restarting timer 1
/// re-arms a guest-clock timer, which wakes the main loop: the next byte comes at once. On
/// real hardware the write is harmless (timer 1 has no interrupt enabled).
#[inline(always)]
pub fn uart_read() -> Option<u8> {
    // SAFETY: MMIO reads of UART0, a write to the unused timer 1.
    unsafe {
        if read_volatile(UART_STATE) & STATE_RX_FULL != 0 {
            let b = read_volatile(UART_DATA) as u8;
            write_volatile(TIMER1_VALUE, WAKE_TICKS);
            Some(b)
        } else {
            None
        }
    }
}

/// Writes `bytes`, waiting (bounded) for room in the transmitter: a byte that finds it full
/// for 10^6 polls is dropped, so a stuck line cannot hang the loop.
pub fn uart_write(bytes: &[u8]) {
    for &b in bytes {
        let mut polls = 0u32;
        // SAFETY: MMIO reads/writes of UART0.
        unsafe {
            while read_volatile(UART_STATE) & STATE_TX_FULL != 0 && polls < 1_000_000 {
                polls += 1;
            }
            if polls < 1_000_000 {
                write_volatile(UART_DATA, b as u32);
            }
        }
    }
}
