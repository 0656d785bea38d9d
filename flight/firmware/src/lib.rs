//! The flight node as `no_std` firmware: the per-step logic of `flight/src/node.rs` (E2E
//! checks, step assembly, held samples, safe mode, status frames, heartbeats) over `protocol`
//! and `flight-core`, without allocation, async or a clock of its own.
//!
//! [`Node::on_frame`] takes each frame read from the bus and hands the frames of every
//! finished step to a callback; the caller (the firmware's main loop in `main.rs`, or a host
//! test) owns the transport and the clock. The host node is async and std (tokio, logs,
//! wall-clock timeouts), so this is a second implementation of its per-step part, kept
//! equal by the byte-for-byte test of `tests/tests/mcu_loop.rs` (the host's bus.log and the
//! firmware's must be the same), not a shared module: factoring the host node would have
//! touched the byte-identical host logs of other work.
//!
//! Left to the caller: the step deadline (an incomplete step is finished by
//! [`Node::finish_open`] when the caller's clock says so) and what to do when the plant goes
//! silent (the firmware keeps waiting; the bench's harness has the timeouts).
#![no_std]
#![deny(missing_docs)]

use flight_core::bdot::{Bdot, BdotSettings};
use flight_core::mpc::{DefaultMpcF32, MpcSettings};
use flight_core::{Controller, Measurement, Output};
use protocol::checker::Checker;
use protocol::{
    fault, CanFrame, ControllerKind, DipoleCommand, FlightHeartbeat, FlightMode, FlightStatus,
    Gyro, Heartbeat, Mag, Message, MpcStatus, NodeState, Sync,
};

/// The oldest sensor sample still used, s (the host node's default `max_sample_age_s`).
pub const MAX_SAMPLE_AGE_S: f64 = 0.25;

/// The control law, chosen at start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// B-dot with default settings.
    Bdot,
    /// C/GMRES MPC ([`DefaultMpcF32`]: the flight default, f32 on the FPU) with default
    /// settings.
    Mpc,
}

/// The controller, without a heap: one of the two laws.
// The MPC is large (its horizon); it lives in the firmware's static memory, once.
#[allow(clippy::large_enum_variant)]
enum Active {
    Bdot(Bdot),
    Mpc(DefaultMpcF32),
}

impl Active {
    fn update(&mut self, m: &Measurement) -> Output {
        match self {
            Active::Bdot(c) => c.update(m),
            Active::Mpc(c) => c.update(m),
        }
    }
    fn reset(&mut self) {
        match self {
            Active::Bdot(c) => c.reset(),
            Active::Mpc(c) => c.reset(),
        }
    }
}

/// A clock for the compute time of a step, in ticks of the caller's timer (counting up).
pub trait Clock {
    /// The timer now.
    fn ticks(&self) -> u32;
}

/// The answer of one step: its frames in sending order and its compute time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// Tick of the step.
    pub tick: u16,
    frames: [CanFrame; 4],
    len: usize,
    /// Timer ticks from the step's last frame read to the answer encoded.
    pub compute_ticks: u32,
    /// The step's Sync said it is the last of the run.
    pub last: bool,
}

impl Answer {
    /// The frames, in sending order (DipoleCommand, FlightStatus, MpcStatus, heartbeat).
    pub fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.len]
    }
}

struct OpenStep {
    sync: Sync,
    gyro: Option<Gyro>,
    mag: Option<Mag>,
}

impl OpenStep {
    fn complete(&self) -> bool {
        (!self.sync.gyro_follows || self.gyro.is_some())
            && (!self.sync.mag_follows || self.mag.is_some())
    }
}

/// Plausibility of the step sequence, as the host node's: a Sync must be 1..=16 ticks ahead
/// of the last one with time advancing by the same period, or continue a dropped one.
#[derive(Default)]
struct SyncTrack {
    last: Option<(u16, f64)>,
    period: Option<f64>,
    candidate: Option<(u16, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Track {
    Dropped,
    Next,
    Resync { from: (u16, f64) },
}

impl SyncTrack {
    fn fits(&self, from: (u16, f64), s: &Sync) -> bool {
        let d = s.tick.wrapping_sub(from.0);
        let dt = s.time_s - from.1;
        (1..=16).contains(&d)
            && dt > 0.0
            && self
                .period
                .is_none_or(|p| libm::fabs(dt - d as f64 * p) <= 0.5 * p)
    }

    fn accept(&mut self, s: &Sync) -> Track {
        let track = match self.last {
            None => Track::Next,
            Some(last) if self.fits(last, s) => Track::Next,
            Some(last) if self.candidate.is_some_and(|c| self.fits(c, s)) => {
                Track::Resync { from: last }
            }
            Some(_) => Track::Dropped,
        };
        if track == Track::Dropped {
            self.candidate = Some((s.tick, s.time_s));
        } else {
            if let Some(last) = self.last.filter(|l| self.fits(*l, s)) {
                let d = s.tick.wrapping_sub(last.0) as f64;
                self.period.get_or_insert((s.time_s - last.1) / d);
            }
            self.last = Some((s.tick, s.time_s));
            self.candidate = None;
        }
        track
    }
}

/// What the node counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Steps answered.
    pub steps: u32,
    /// Steps answered in safe mode.
    pub safe_steps: u32,
    /// Sensor frames or Syncs that fitted no step.
    pub unmatched: u32,
    /// Plant restarts followed.
    pub plant_restarts: u32,
}

/// The flight node's per-step logic.
pub struct Node {
    law: Law,
    controller: Active,
    checker: Checker,
    syncs: SyncTrack,
    open: Option<OpenStep>,
    last_gyro: Option<(f64, Gyro)>,
    last_mag: Option<(f64, Mag)>,
    safe: bool,
    hb_counter: u8,
    next_heartbeat_s: f64,
    rejected_since_report: bool,
    report_compute_time: bool,
    /// Timer ticks per second, for the compute time in FlightStatus.
    ticks_per_s: f64,
    counts: Counts,
}

impl Node {
    /// A node running `law` with the default settings (those of the host's
    /// `FlightConfig::default()`). With `report_compute_time` the FlightStatus frames carry
    /// the compute time (`ticks_per_s` converts), else 0 (reproducible logs, as the host's in
    /// lockstep).
    pub fn new(law: Law, report_compute_time: bool, ticks_per_s: f64) -> Self {
        Self {
            law,
            controller: match law {
                Law::Bdot => Active::Bdot(Bdot::new(BdotSettings::default())),
                Law::Mpc => Active::Mpc(DefaultMpcF32::new(MpcSettings::default())),
            },
            checker: Checker::default().with_own_ids(&[
                protocol::id::DIPOLE_COMMAND,
                protocol::id::FLIGHT_STATUS,
                protocol::id::MPC_STATUS,
                protocol::id::FLIGHT_HEARTBEAT,
            ]),
            syncs: SyncTrack::default(),
            open: None,
            last_gyro: None,
            last_mag: None,
            safe: false,
            hb_counter: 0,
            next_heartbeat_s: 0.0,
            rejected_since_report: false,
            report_compute_time,
            ticks_per_s,
            counts: Counts::default(),
        }
    }

    /// The E2E checker's verdict counts.
    pub fn checker_counts(&self) -> &protocol::checker::Counts {
        self.checker.counts()
    }

    /// What the node counted.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The tick of the open step (waiting for its sensor frames), if any.
    pub fn open_tick(&self) -> Option<u16> {
        self.open.as_ref().map(|s| s.sync.tick)
    }

    /// Takes one frame read from the bus; `answer` gets the answer of every step it finishes
    /// (none, one, or two: a Sync finishes the open step and may complete its own).
    pub fn on_frame(&mut self, frame: &CanFrame, clock: &impl Clock, answer: impl FnMut(&Answer)) {
        let mut answer = answer;
        let checked = self.checker.check(frame);
        let Some(d) = checked.accepted() else {
            self.rejected_since_report = true;
            return;
        };
        let counter = d.counter;
        match d.message {
            Message::Sync(s) => {
                let track = self.syncs.accept(&s);
                if track == Track::Dropped {
                    self.counts.unmatched += 1;
                    return;
                }
                if let Some(prev) = self.open.take() {
                    answer(&self.finish_step(prev, clock.ticks(), clock));
                }
                if let Track::Resync { from } = track {
                    if s.time_s < from.1 {
                        self.plant_restarted();
                    }
                }
                self.open = Some(OpenStep {
                    sync: s,
                    gyro: None,
                    mag: None,
                });
            }
            Message::Gyro(g) => match self.open.as_mut() {
                Some(step) if counter == (step.sync.tick & 0x0F) as u8 => step.gyro = Some(g),
                _ => self.counts.unmatched += 1,
            },
            Message::Mag(m) => match self.open.as_mut() {
                Some(step) if counter == (step.sync.tick & 0x0F) as u8 => step.mag = Some(m),
                _ => self.counts.unmatched += 1,
            },
            Message::PlantHeartbeat(hb)
                if hb.0.state == NodeState::Finished
                    && self
                        .syncs
                        .last
                        .is_none_or(|(t, _)| hb.0.tick.wrapping_sub(t) <= 2) =>
            {
                if let Some(prev) = self.open.take() {
                    answer(&self.finish_step(prev, clock.ticks(), clock));
                }
                return;
            }
            _ => {}
        }
        if self.open.as_ref().is_some_and(|s| s.complete()) {
            let step = self.open.take().expect("checked above");
            answer(&self.finish_step(step, clock.ticks(), clock));
        }
    }

    /// Finishes the open step with what arrived (the caller's step deadline ran out).
    pub fn finish_open(&mut self, clock: &impl Clock) -> Option<Answer> {
        let step = self.open.take()?;
        Some(self.finish_step(step, clock.ticks(), clock))
    }

    fn plant_restarted(&mut self) {
        self.counts.plant_restarts += 1;
        self.controller.reset();
        self.last_gyro = None;
        self.last_mag = None;
        self.next_heartbeat_s = f64::NEG_INFINITY;
    }

    fn finish_step(&mut self, step: OpenStep, start: u32, clock: &impl Clock) -> Answer {
        let t = step.sync.time_s;
        let tick = step.sync.tick;
        if let Some(g) = step.gyro {
            if g.fresh || self.last_gyro.is_none() {
                self.last_gyro = Some((t, g));
            }
        }
        if let Some(m) = step.mag {
            if m.fresh || self.last_mag.is_none() {
                self.last_mag = Some((t, m));
            }
        }
        let mut faults = 0u8;
        let age_ok = |s: Option<f64>| {
            s.is_some_and(|ts| (-1e-9..=MAX_SAMPLE_AGE_S + 1e-9).contains(&(t - ts)))
        };
        if self.law == Law::Mpc && !age_ok(self.last_gyro.map(|x| x.0)) {
            faults |= fault::GYRO_STALE;
        }
        if !age_ok(self.last_mag.map(|x| x.0)) {
            faults |= fault::MAG_STALE;
        }
        let sat = self
            .last_gyro
            .is_some_and(|g| g.1.saturated.iter().any(|&s| s))
            || self
                .last_mag
                .is_some_and(|m| m.1.saturated.iter().any(|&s| s));
        if sat {
            faults |= fault::SENSOR_INVALID;
        }
        if self.rejected_since_report {
            faults |= fault::FRAMES_REJECTED;
            self.rejected_since_report = false;
        }
        let stale = faults & (fault::GYRO_STALE | fault::MAG_STALE) != 0;
        let mut output = Output::ZERO;
        let mut valid = !stale;
        if valid {
            let meas = Measurement {
                t_s: t,
                omega_rad_s: self.last_gyro.map(|g| g.1.rate_rad_s).unwrap_or([0.0; 3]),
                b_body_t: self.last_mag.map(|m| m.1.field_t).unwrap_or([0.0; 3]),
            };
            let bdot_held = self.law == Law::Bdot && step.mag.is_some_and(|m| !m.fresh);
            if !bdot_held {
                output = self.controller.update(&meas);
            }
            if !output.m_x_am2.is_finite() {
                output = Output::REJECTED;
            }
            if output.rejected {
                valid = false;
                faults |= fault::SENSOR_INVALID;
            }
        }
        self.safe = !valid;
        if output.recovered {
            faults |= fault::SOLVER_RECOVERED;
        }
        let mode = if !valid {
            FlightMode::Safe
        } else {
            match (self.law, output.phase) {
                (Law::Mpc, 1) => FlightMode::MpcCondition1,
                (Law::Mpc, 2) => FlightMode::MpcCondition2,
                _ => FlightMode::Detumble,
            }
        };
        let m_x = if valid { output.m_x_am2 } else { 0.0 };
        let counter = (tick & 0x0F) as u8;
        let compute_s = if self.report_compute_time {
            clock.ticks().wrapping_sub(start) as f64 / self.ticks_per_s
        } else {
            0.0
        };
        let mut a = Answer {
            tick,
            frames: [CanFrame::standard(0, &[]).expect("id 0 is valid"); 4],
            len: 0,
            compute_ticks: 0,
            last: step.sync.last,
        };
        let mut push = |m: &Message, c: u8| {
            // Cannot fail for values built here (all finite); never send garbage.
            if let Ok(f) = protocol::encode::<CanFrame>(m, c) {
                a.frames[a.len] = f;
                a.len += 1;
            }
        };
        push(
            &Message::DipoleCommand(DipoleCommand {
                tick,
                m_x_am2: m_x,
                enable: valid,
                saturated: false,
            }),
            counter,
        );
        push(
            &Message::FlightStatus(FlightStatus {
                tick,
                mode,
                controller: match self.law {
                    Law::Bdot => ControllerKind::Bdot,
                    Law::Mpc => ControllerKind::Mpc,
                },
                faults,
                compute_time_s: compute_s,
                compute_time_saturated: false,
                // No measure/actuate schedule in the firmware (it runs the default settings).
                measuring: false,
            }),
            counter,
        );
        if self.law == Law::Mpc {
            push(
                &Message::MpcStatus(MpcStatus {
                    f_norm: output.f_norm as f32,
                    v_am2: output.v,
                    switched: output.switched,
                    recovered: output.recovered,
                    v_saturated: false,
                }),
                counter,
            );
        }
        if t + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = t + 1.0;
            let hb = Heartbeat {
                state: if self.safe {
                    NodeState::Safe
                } else {
                    NodeState::Running
                },
                faults,
                rejected: self.checker.counts().rejected().min(u16::MAX as u32) as u16,
                tick,
            };
            let c = self.hb_counter;
            self.hb_counter = (self.hb_counter + 1) & 0x0F;
            push(&Message::FlightHeartbeat(FlightHeartbeat(hb)), c);
        }
        self.counts.steps += 1;
        if !valid {
            self.counts.safe_steps += 1;
        }
        a.compute_ticks = clock.ticks().wrapping_sub(start);
        a
    }
}
