//! Flash/RAM footprint of the flight core on the MCU target.
//!
//! For `thumbv7em-none-eabihf` this is a bare `#![no_std] #![no_main]` image whose entry point
//! (`_start`) runs the default MPC (`PaperMpc` = `Mpc<10, 10>`) and B-dot on measurements read
//! through volatile loads, so the linker keeps every function an update can reach and nothing
//! else. `size` on the result gives text/data/bss (the controllers live in `.bss`):
//!
//! ```text
//! cargo build --release -p flight-core --target thumbv7em-none-eabihf --bench mcu_size
//! size target/thumbv7em-none-eabihf/release/deps/mcu_size-*   (the file without extension)
//! ```
//!
//! `scripts/bench` does this, and with `RUSTC_BOOTSTRAP=1 -Z emit-stack-sizes` also sums the
//! per-function stack frames along the call graph of `_start` (the worst-case stack).
//!
//! On the host it is an ordinary binary that says how to use it.
#![cfg_attr(target_os = "none", no_std, no_main)]

/// The spinning panic handler (shared MCU harness in `benches/mcu/`).
#[cfg(target_os = "none")]
#[path = "mcu/halt.rs"]
mod halt;

#[cfg(target_os = "none")]
mod mcu {
    use core::mem::MaybeUninit;
    use core::ptr::{addr_of, addr_of_mut, read_volatile, write_volatile};
    use flight_core::bdot::Bdot;
    use flight_core::mpc::PaperMpc;
    use flight_core::{Controller, Measurement};

    static mut MPC: MaybeUninit<PaperMpc> = MaybeUninit::uninit();
    static mut BDOT: MaybeUninit<Bdot> = MaybeUninit::uninit();
    /// Stand-in for the CAN receive buffer (written by a driver, read volatile).
    static mut RX: [f64; 7] = [0.0; 7];
    /// Stand-in for the CAN transmit buffer.
    static mut TX: [f64; 2] = [0.0; 2];

    fn read() -> Measurement {
        // SAFETY: single-threaded bare-metal image; plain volatile loads of a static.
        let r = unsafe { read_volatile(addr_of!(RX)) };
        Measurement {
            t_s: r[0],
            omega_rad_s: [r[1], r[2], r[3]],
            b_body_t: [r[4], r[5], r[6]],
        }
    }

    #[no_mangle]
    pub extern "C" fn _start() -> ! {
        // SAFETY: the only code that touches these statics, on one thread, initialised before
        // any reference is made.
        let (mpc, bdot) = unsafe {
            (*addr_of_mut!(MPC)).write(PaperMpc::default());
            (*addr_of_mut!(BDOT)).write(Bdot::default());
            (
                (*addr_of_mut!(MPC)).assume_init_mut(),
                (*addr_of_mut!(BDOT)).assume_init_mut(),
            )
        };
        loop {
            let m = read();
            let a = mpc.update(&m).m_x_am2;
            let b = bdot.update(&m).m_x_am2;
            // SAFETY: as above.
            unsafe { write_volatile(addr_of_mut!(TX), [a, b]) };
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    println!(
        "mcu_size: build it for the MCU to measure it: cargo build --release -p flight-core \
         --target thumbv7em-none-eabihf --bench mcu_size (scripts/bench does this and runs size)"
    );
}
