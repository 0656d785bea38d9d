//! Instructions per controller update on the MCU target (Cortex-M4F, f64 in software, f32 on
//! the FPU).
//!
//! For `thumbv7em-none-eabihf` this is a bare-metal image for QEMU's `mps2-an386` board (a
//! Cortex-M4 with FPU) that runs a closed loop on the MCU itself: the test plant of
//! `flight/core/tests/common` (RK4 rigid body, paper inertia, w0 = 0.1 rad/s per axis, dipole
//! field on a polar orbit, 20-40 uT; here with `libm` maths so it runs without `std`), sampled
//! at 10 Hz and quantised to the protocol's LSBs, drives `DefaultMpc` (= `Mpc<20, 10>`); B-dot
//! and the f32 MPC (`DefaultMpcF32`, analytic Jacobians; its commands are not applied) are fed
//! the same samples. Every 15th step a commanded recovery (`recover`) of both MPCs runs on
//! copies, so the loop itself is not disturbed. Before the controllers, each step runs the
//! on-board attitude and gyro-bias estimator (f32, as the flight software by default, IGRF to
//! degree 8, the test plant's orbit) on the same gyro sample and, on the steps the
//! measure/actuate schedule of `scenarios/realistic_pwm.toml` takes one, the magnetometer's
//! (`benches/mcu/estimator.rs`); its estimate is reported, not fed back.
//!
//! Counting: QEMU runs with `-icount shift=8` (every guest instruction advances the virtual
//! clock by exactly 256 ns) and the guest reads the CMSDK APB timer 0 (25 MHz, 32 bit) right
//! before and after each call, so one update is `ticks / 6.4` instructions. In icount mode an
//! MMIO read ends its translation block, so the clock is exact at the read. The guest
//! calibrates itself: an empty region (two back-to-back timer reads) and a block of 1000
//! `nop`s; the empty region is subtracted from every sample, so a figure is the instructions
//! of the call itself (argument set-up, `bl`, the controller, return), not of the harness.
//! Results go out through semihosting (`bkpt 0xab`) as text lines:
//!
//! ```text
//! C <empty ticks> <1000 nop ticks>
//! I <ticks> <m_x bits> <v bits> <f32 ticks> <f32 m_x bits> <f32 v bits>   (initial solve)
//! U <k> <ticks> <recovered> <gmres iters> <phase> <m_x bits> <v bits> <bdot ticks> <bdot m_x bits>
//!   <evals> <f32 ticks> <f32 m_x bits> <f32 v bits> <f32 recovered> <f32 evals> <f32 iters>
//! R <k> <ticks> <||F|| bits> <f32 ticks> <f32 ||F|| bits>       (commanded recoveries on copies)
//! N <ticks>                                          (the estimator's construction, once)
//! S <k> <ticks> <mag given> <running> <updates> <refused> <restarts> <omega x3 bits>
//!   <bias x3 bits> <bias sigma x3 bits> <q wxyz bits>               (estimator step, every k)
//! E <steps>
//! ```
//!
//! On the host the same driver (same plant, same controllers, same inputs) runs with a clock
//! that reads 0: `--reference` prints its lines, `--analyze FILE` compares them with the MCU
//! log in FILE (outputs must be bit-identical: both sides do IEEE f64 and f32 maths with correctly
//! rounded + - * / sqrt, no FMA contraction, and the same pure-Rust `libm`) and prints the statistics as
//! `BENCH mcu.insn.* / mcu.cycles.*` lines. Without arguments it prints how to use it.
//!
//! Cycles: with the semihosting argument `profile` (`profile32`, `profile_est`) the image runs
//! 3 steps only and calls two marker functions (`bx lr`) around updates 1 and 2 of the f64
//! (f32) MPC (the estimator's steps 1 and 2, both with a magnetometer update) outside the
//! timed region. QEMU's
//! `-d in_asm,exec,nochain` log of that run, read by `--profile LOG BEGIN END [WHAT]`, gives the
//! executed instruction mix and taken/not-taken branches, which a Cortex-M4 timing model (TRM
//! cycle counts, low: pipeline refill P = 1, pipelined neighbouring loads/stores, IT folded;
//! high: P = 3, no pipelining, IT 1 cycle) turns into a CPI range. It assumes 0-wait-state
//! memory (code in SRAM, or flash with all accelerator hits); flash misses add on top.
//!
//! `scripts/mcu-cycles` builds both, runs QEMU and the analysis.
//!
//! The bare-metal harness lives in `benches/mcu/`: `rt.rs` (startup, semihosting, panic and
//! fault handlers, timer, calibration block, profile markers), `line.rs` (the output lines),
//! `estimator.rs` (the estimator's settings, schedule and line) and, for the host only,
//! `analysis.rs` (the reference run, the comparison with the MCU log and its statistics),
//! `estimator_report.rs` (the same for the estimator's lines) and `m4_timing.rs` (the
//! Cortex-M4 cycle model of `--profile`). This
//! file is what the image runs: the plant as the flight software sees it and the driver, the
//! same on the host.
#![cfg_attr(target_os = "none", no_std, no_main)]
#![allow(clippy::needless_range_loop)]

use flight_core::bdot::Bdot;
use flight_core::estimator::{AnyEstimator, Estimate};
use flight_core::mpc::{DefaultMpc, DefaultMpcF32, MpcSettings};
use flight_core::{Controller, Measurement};

/// Closed-loop steps (0.1 s each: 5 min of flight).
const STEPS: usize = 3000;
/// A commanded recovery every `RECOVER_STRIDE` steps.
const RECOVER_STRIDE: usize = 15;

// ---------------------------------------------------------------- plant (libm, no_std)

/// The shared test plant of `tests/common` (no_std-clean, `libm` maths).
#[path = "../tests/common/mod.rs"]
mod common;

/// The test plant as the flight software sees it: sampled at 10 Hz, quantised like the bus.
mod plant {
    use super::common;

    pub const DT: f64 = 0.1;
    /// Protocol LSBs (protocol::scale): 0.002 deg/s and 2 nT.
    const RATE_LSB: f64 = 0.002 * core::f64::consts::PI / 180.0;
    const FIELD_LSB: f64 = 2.0e-9;

    fn quantise(x: f64, lsb: f64) -> f64 {
        libm::round(x / lsb) * lsb
    }

    /// Body rate, attitude quaternion, time.
    pub struct Plant(common::Plant);

    impl Plant {
        pub fn paper() -> Self {
            Plant(common::Plant::paper())
        }

        /// The sensor sample at the current time (quantised like the CAN protocol).
        pub fn measure(&self, t_s: f64) -> super::Measurement {
            let b = self.0.b_body(&common::field_orbit);
            super::Measurement {
                t_s,
                omega_rad_s: self.0.w.map(|x| quantise(x, RATE_LSB)),
                b_body_t: b.map(|x| quantise(x, FIELD_LSB)),
            }
        }

        /// Seed `s > 0`: initial rates + (golden-ratio pattern) x 1e-3 rad/s; 0 = the paper's.
        #[allow(dead_code)]
        pub fn perturb(&mut self, seed: usize) {
            for (i, w) in self.0.w.iter_mut().enumerate() {
                let r = libm::fmod((seed * 3 + i) as f64 * 0.618_033_988_75, 1.0);
                *w += if seed == 0 { 0.0 } else { 2e-3 * (r - 0.5) };
            }
        }

        /// One RK4 step of `h` with a constant dipole `[m_x, 0, 0]`.
        pub fn step(&mut self, h: f64, m_x: f64) {
            self.0
                .step(h, &common::field_orbit, &|_, _| [m_x, 0.0, 0.0]);
        }
    }
}

// ---------------------------------------------------------------- output lines

/// Text lines without `core::fmt`, the same on the MCU and the host.
#[path = "mcu/line.rs"]
mod line;
use line::Line;

/// The on-board estimator's settings, magnetometer schedule and output line.
#[path = "mcu/estimator.rs"]
mod estimator;

// ---------------------------------------------------------------- the driver (MCU and host)

/// One timed region: clock, fence, `f`, fence, clock. Returns `f`'s result and the ticks of the
/// down-counting clock `now` between the two reads. Inlined, so every region (the calibration's
/// empty one included) has the same shape and the empty region's cost is the harness overhead.
#[inline(always)]
fn timed<T>(now: &impl Fn() -> u32, f: impl FnOnce() -> T) -> (T, u64) {
    use core::sync::atomic::{compiler_fence, Ordering::SeqCst};
    let a = now();
    compiler_fence(SeqCst);
    let r = core::hint::black_box(f());
    compiler_fence(SeqCst);
    let b = now();
    (r, a.wrapping_sub(b) as u64)
}

/// The f32 MPC (the flight default, `flight.mpc.precision = "f32"`, analytic Jacobians) the
/// bench runs beside the f64 one, fed the same samples; its commands do not drive the plant
/// (the f64 MPC's do), so both see one closed loop.
fn mpc_f32() -> DefaultMpcF32 {
    DefaultMpcF32::new(MpcSettings::default())
}

/// Runs `steps` steps of the closed loop; `now` reads a down-counting clock, `nops` executes
/// 1000 `nop`s, `mark(p, true)` / `mark(p, false)` is called (outside the timed region) before
/// and after each update but the first of the f64 (`p = 64`) and the f32 (`p = 32`) MPC and
/// of the estimator (`p = 1`), `emit` gets each NUL-terminated line.
// Long: the bench image's closed loop in the order the QEMU run reports it; the host replays
// the same sequence.
fn drive(
    steps: usize,
    now: impl Fn() -> u32,
    nops: impl FnOnce(),
    mark: impl Fn(u8, bool),
    mut emit: impl FnMut(&[u8]),
) {
    use core::hint::black_box;

    // Calibration: empty region and 1000 nops, measured like an update.
    let ((), empty) = timed(&now, || ());
    // `nops` by value, not `&nops`: the `&F` call shim is not always inlined (it was not once
    // the MPC kernels were inlined into the driver), which counted a call in the 1000 nops.
    let ((), nop1000) = timed(&now, nops);
    emit(Line::new(b'C').dec(empty).dec(nop1000).finish());

    let mut plant = plant::Plant::paper();
    let mut mpc = DefaultMpc::default();
    let mut mpc32 = mpc_f32();
    let mut bdot = Bdot::default();
    // The flight software builds its estimator at start-up (parsing the IGRF table): timed
    // once, apart from the steps.
    let (mut est, new_ticks) = timed(&now, estimator::new);
    emit(Line::new(b'N').dec(new_ticks).finish());
    for k in 0..steps {
        let m = black_box(plant.measure(k as f64 * plant::DT));

        // The estimator first, as in the flight step (its rates would feed the law; here
        // they are only reported).
        estimator_step(&mut est, k, &m, &now, &mark, &mut emit);

        if k > 0 {
            mark(64, true);
        }
        let (o, mpc_ticks) = timed(&now, || mpc.update(&m));
        if k > 0 {
            mark(64, false);
        }

        let (ob, bdot_ticks) = timed(&now, || bdot.update(&m));

        if k > 0 {
            mark(32, true);
        }
        let (o32, mpc32_ticks) = timed(&now, || mpc32.update(&m));
        if k > 0 {
            mark(32, false);
        }

        if k == 0 {
            emit(
                Line::new(b'I')
                    .dec(mpc_ticks)
                    .hex(o.m_x_am2.to_bits())
                    .hex(o.v.to_bits())
                    .dec(mpc32_ticks)
                    .hex(o32.m_x_am2.to_bits())
                    .hex(o32.v.to_bits())
                    .finish(),
            );
        } else {
            emit(
                Line::new(b'U')
                    .dec(k as u64)
                    .dec(mpc_ticks)
                    .dec(o.recovered as u64)
                    .dec(o.gmres_iterations as u64)
                    .dec(o.phase as u64)
                    .hex(o.m_x_am2.to_bits())
                    .hex(o.v.to_bits())
                    .dec(bdot_ticks)
                    .hex(ob.m_x_am2.to_bits())
                    .dec(o.residual_evals as u64)
                    .dec(mpc32_ticks)
                    .hex(o32.m_x_am2.to_bits())
                    .hex(o32.v.to_bits())
                    .dec(o32.recovered as u64)
                    .dec(o32.residual_evals as u64)
                    .dec(o32.gmres_iterations as u64)
                    .finish(),
            );
        }

        if k > 0 && k % RECOVER_STRIDE == 0 {
            let mut copy = black_box(mpc.clone());
            let t = m.t_s;
            let (f, recover_ticks) = timed(&now, || copy.recover(&m.omega_rad_s, &m.b_body_t, t));
            let mut copy32 = black_box(mpc32.clone());
            let (w32, b32) = (
                m.omega_rad_s.map(|x| x as f32),
                m.b_body_t.map(|x| x as f32),
            );
            let (f32_, recover32_ticks) = timed(&now, || copy32.recover(&w32, &b32, t as f32));
            emit(
                Line::new(b'R')
                    .dec(k as u64)
                    .dec(recover_ticks)
                    .hex(f.to_bits())
                    .dec(recover32_ticks)
                    .hex(f64::from(f32_).to_bits())
                    .finish(),
            );
        }

        // The plant is integrated at 50 Hz with the command held (as in benches/controllers.rs).
        for _ in 0..5 {
            plant.step(0.02, o.m_x_am2);
        }
    }
    emit(Line::new(b'E').dec(steps as u64).finish());
}

/// Step `k` of the estimator on the sample `m` (the magnetometer's if the schedule takes it),
/// timed and marked (`p = 1`) as `drive`'s updates, and its `S` line.
fn estimator_step(
    est: &mut AnyEstimator,
    k: usize,
    m: &Measurement,
    now: &impl Fn() -> u32,
    mark: &impl Fn(u8, bool),
    emit: &mut impl FnMut(&[u8]),
) {
    let mag = estimator::mag_taken(k);
    let mag_b = mag.then_some(m.b_body_t);
    let mut e = Estimate::default();
    if k > 0 {
        mark(1, true);
    }
    // The estimate is stored inside the timed region: moved out of `timed`'s result it is a
    // copy of the whole `Estimate` between the timer read and the profile marker.
    let ((), ticks) = timed(now, || e = est.step(m.t_s, Some(m.omega_rad_s), mag_b));
    if k > 0 {
        mark(1, false);
    }
    let mut l = Line::new(b'S');
    estimator::step_line(&mut l, k, ticks, mag, &e);
    emit(l.finish());
}

// ---------------------------------------------------------------- MCU (QEMU mps2-an386)

/// Startup, semihosting, panic/fault handlers, timer (see the module).
#[cfg(target_os = "none")]
#[path = "mcu/rt.rs"]
mod rt;

/// The image's entry after reset (called by `rt`'s `_start`): runs the closed loop and exits.
#[cfg(target_os = "none")]
#[no_mangle]
pub extern "C" fn mcu_main() -> ! {
    rt::timer_start();
    let profile = rt::profile_mode();
    drive(
        if profile.is_some() { 3 } else { STEPS },
        rt::now,
        rt::nops_1000,
        |which, begin| {
            if profile == Some(which) {
                rt::mark(begin)
            }
        },
        rt::write0,
    );
    rt::exit(true)
}

// ---------------------------------------------------------------- host

/// The host side: reference run, comparison with the MCU log, statistics, profile.
#[cfg(not(target_os = "none"))]
#[path = "mcu/analysis.rs"]
mod analysis;

/// The host side of the estimator's lines: comparison and statistics.
#[cfg(not(target_os = "none"))]
#[path = "mcu/estimator_report.rs"]
mod estimator_report;

// ---------------------------------------------------------------- instruction-mix profile

/// The Cortex-M4 cycle model over QEMU's exec trace (`--profile`).
#[cfg(not(target_os = "none"))]
#[path = "mcu/m4_timing.rs"]
mod m4_timing;

#[cfg(not(target_os = "none"))]
fn main() {
    analysis::main()
}
