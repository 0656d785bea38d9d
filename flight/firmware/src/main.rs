//! The flight firmware image for QEMU's `mps2-an386` (Cortex-M4F): the flight node of
//! `flight-firmware`'s lib on CAN frames that come and go as slcan lines on UART0.
//!
//! Build: `cargo build --release -p flight-firmware --target thumbv7em-none-eabihf`
//! (`hil run --flight mcu` builds and runs it). Start-up options come from the semihosting
//! command line (QEMU `-semihosting-config ...,arg=...`): `bdot` or `mpc` (default), and
//! `time` to put the compute time in FlightStatus (else 0, as the host node in lockstep).
//!
//! The main loop polls the UART (no interrupt is ever taken: the worst case of a step is then
//! the plain compute, nothing preempts it; between steps it sleeps in `WFI` until a byte
//! comes), feeds bytes to the slcan [`LineReader`], frames to the
//! [`Node`], and writes each step's answer frames followed by an `X` step report: the step's
//! tick, its compute time in ticks of the 25 MHz APB timer 0 (under QEMU's `-icount shift=8`
//! exactly 6.4 ticks per instruction) and the serial lines refused so far. Adapter commands
//! (`O`, `C`, `L`, `Sn`, `Zn`) are answered `\r`, queries `V`/`N`/`F` with a line, anything
//! refused with BEL; frames while the channel is closed are counted and dropped.
//!
//! Memory is static: the node (with the MPC's horizon) lives in `main`'s frame, which never
//! returns; there is no heap. A step whose sensor frames do not all come is answered with
//! what came after [`STEP_DEADLINE_TICKS`] of the timer.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod board;
#[cfg(target_os = "none")]
mod semihosting;

#[cfg(target_os = "none")]
mod image {
    use super::board;
    use flight_firmware::{Answer, Clock, Law, Node};
    use protocol::slcan::{self, Command, LineReader, StepReport};

    /// The step deadline: 20 s of the 25 MHz timer. Under QEMU the guest's clock runs by
    /// instructions while it polls for the bridge's bytes, not by the wall, so the margin is
    /// wide: a slow host must not fire it while one step's bytes trickle in. On a board, set it to the host node's 0.2 s (`flight.step_deadline_ms`).
    pub const STEP_DEADLINE_TICKS: u32 = 500_000_000;

    struct Timer;
    impl Clock for Timer {
        fn ticks(&self) -> u32 {
            board::timer_ticks()
        }
    }

    fn send_answer(a: &Answer, line_errors: u32) {
        for f in a.frames() {
            board::uart_write(slcan::emit_frame(f).as_bytes());
        }
        let report = Command::StepReport(StepReport {
            tick: a.tick,
            ticks: a.compute_ticks,
            line_errors: line_errors.min(u16::MAX as u32) as u16,
        });
        board::uart_write(slcan::emit(&report).as_bytes());
    }

    #[no_mangle]
    extern "C" fn firmware_main() -> ! {
        board::timer_start();
        board::uart_init();
        let (law, time) = board::options();
        let mut node = Node::new(
            if law { Law::Mpc } else { Law::Bdot },
            time,
            board::TIMER_HZ,
        );
        let mut reader = LineReader::new();
        let mut open_channel = false;
        // Frames that came while the channel was closed (a real adapter drops them too).
        let mut closed_drops: u32 = 0;
        let mut step: Option<(u16, u32)> = None;
        let clock = Timer;
        loop {
            let Some(b) = board::uart_read() else {
                // Between steps, sleep until the next byte; while a step is open, poll, to
                // see its deadline pass (no timer interrupt would wake a sleep).
                if step.is_none() {
                    board::uart_wait();
                }
                if let Some((_, since)) = step {
                    if clock.ticks().wrapping_sub(since) > STEP_DEADLINE_TICKS {
                        if let Some(a) = node.finish_open(&clock) {
                            let e = reader.counts().rejected().saturating_add(closed_drops);
                            send_answer(&a, e);
                        }
                        step = None;
                    }
                }
                continue;
            };
            match reader.push(b) {
                None => {}
                Some(Ok(Command::Frame(f))) if open_channel => {
                    let e = reader.counts().rejected().saturating_add(closed_drops);
                    node.on_frame(&f, &clock, |a| send_answer(a, e));
                    step = match (step, node.open_tick()) {
                        (Some((t, since)), Some(o)) if t == o => Some((t, since)),
                        (_, Some(o)) => Some((o, clock.ticks())),
                        (_, None) => None,
                    };
                }
                Some(Ok(Command::Frame(_))) => closed_drops = closed_drops.saturating_add(1),
                Some(Ok(Command::Open | Command::ListenOnly)) => {
                    open_channel = true;
                    board::uart_write(&[slcan::OK]);
                }
                Some(Ok(Command::Close)) => {
                    open_channel = false;
                    board::uart_write(&[slcan::OK]);
                }
                Some(Ok(Command::Bitrate(_) | Command::Timestamps(_))) => {
                    board::uart_write(&[slcan::OK])
                }
                Some(Ok(Command::Version)) => board::uart_write(b"V0100\r"),
                Some(Ok(Command::SerialNumber)) => board::uart_write(b"NQL01\r"),
                Some(Ok(Command::StatusFlags)) => board::uart_write(b"F00\r"),
                // Replies and reports are not for the firmware; a refused line gets BEL.
                Some(Ok(Command::ErrorReply)) => {}
                Some(Ok(Command::StepReport(_))) | Some(Err(_)) => {
                    board::uart_write(&[slcan::ERROR])
                }
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "flight-firmware is an MCU image: cargo build --release -p flight-firmware --target thumbv7em-none-eabihf (hil run --flight mcu runs it in QEMU)"
    );
    std::process::exit(2);
}
