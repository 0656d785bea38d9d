//! The flight node as `no_std` firmware: the per-step core of `flight-step` (E2E checks,
//! step assembly, held samples, safe mode, status frames, heartbeats; the same code the host
//! node `flight/src/node.rs` runs) over a static controller, with its answers encoded as CAN
//! frames, without allocation, async or a clock of its own.
//!
//! [`Node::on_frame`] takes each frame read from the bus and hands the frames of every
//! finished step to a callback; the caller (the firmware's main loop in `main.rs`, or a host
//! test) owns the transport and the clock. `tests/tests/mcu_loop.rs` checks that the
//! firmware's bus.log equals the host node's byte for byte.
//!
//! Left to the caller: the step deadline (an incomplete step is finished by
//! [`Node::finish_open`] when the caller's clock says so) and what to do when the plant goes
//! silent (the firmware keeps waiting; the bench's harness has the timeouts).
#![no_std]
#![deny(missing_docs)]

use flight_core::bdot::{Bdot, BdotSettings};
use flight_core::mpc::{DefaultMpcF32, MpcSettings};
use flight_core::{Controller, Measurement, Output};
use flight_step::{ComputeTime, DeclareSettings, Intake, StepAnswer, StepCore, StepSettings};
use protocol::{CanFrame, ControllerKind};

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

impl Controller for Active {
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

/// The caller's timer as the core's clock: stamps in ticks, `per_s` ticks a second.
struct Ticks<'a, K> {
    timer: &'a K,
    per_s: f64,
}

impl<K: Clock> flight_step::Clock for Ticks<'_, K> {
    type Stamp = u32;
    fn now(&self) -> u32 {
        self.timer.ticks()
    }
    fn seconds(&self, from: u32, to: u32) -> f64 {
        to.wrapping_sub(from) as f64 / self.per_s
    }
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

impl Counts {
    /// Encodes a step's answer (the frames of the core's messages) and counts it.
    fn answer<K: Clock>(&mut self, a: &StepAnswer<u32>, timer: &K) -> Answer {
        let mut out = Answer {
            tick: a.tick,
            frames: [CanFrame::standard(0, &[]).expect("id 0 is valid"); 4],
            len: 0,
            compute_ticks: 0,
            last: a.last,
        };
        for (m, c) in a.messages() {
            // Cannot fail for values the core builds (all finite); never send garbage.
            if let Ok(f) = protocol::encode::<CanFrame>(m, *c) {
                out.frames[out.len] = f;
                out.len += 1;
            }
        }
        self.steps += 1;
        if a.mode == protocol::FlightMode::Safe {
            self.safe_steps += 1;
        }
        out.compute_ticks = timer.ticks().wrapping_sub(a.started);
        out
    }
}

/// The flight node's per-step logic: the shared core over the static controller.
pub struct Node {
    core: StepCore<Active>,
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
        let (kind, controller, m_max_am2) = match law {
            Law::Bdot => {
                let s = BdotSettings::default();
                (ControllerKind::Bdot, Active::Bdot(Bdot::new(s)), s.m_max)
            }
            Law::Mpc => {
                let s = MpcSettings::default();
                (
                    ControllerKind::Mpc,
                    Active::Mpc(DefaultMpcF32::new(s)),
                    s.m_max,
                )
            }
        };
        let settings = StepSettings {
            law: kind,
            max_sample_age_s: MAX_SAMPLE_AGE_S,
            // No measure/actuate schedule in the firmware (it runs the default settings).
            schedule: None,
            m_max_am2,
            compute_time: if report_compute_time {
                ComputeTime::Step
            } else {
                ComputeTime::Off
            },
            declare: DeclareSettings::default(),
        };
        // As the host's default (`gyro_fallback = "off"`): no fallback law, safe mode while
        // the MPC's gyro is lost.
        Self {
            core: StepCore::new(settings, controller),
            ticks_per_s,
            counts: Counts::default(),
        }
    }

    /// The E2E checker's verdict counts.
    pub fn checker_counts(&self) -> &protocol::checker::Counts {
        self.core.checker_counts()
    }

    /// What the node counted.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The tick of the open step (waiting for its sensor frames), if any.
    pub fn open_tick(&self) -> Option<u16> {
        self.core.open_tick()
    }

    /// Takes one frame read from the bus; `answer` gets the answer of every step it finishes
    /// (none, one, or two: a Sync finishes the open step and may complete its own).
    pub fn on_frame(&mut self, frame: &CanFrame, clock: &impl Clock, answer: impl FnMut(&Answer)) {
        let mut answer = answer;
        let ticks = Ticks {
            timer: clock,
            per_s: self.ticks_per_s,
        };
        let counts = &mut self.counts;
        let intake = self
            .core
            .on_frame(frame, &ticks, |a| answer(&counts.answer(&a, clock)));
        match intake {
            Intake::SyncDropped(_) | Intake::Unmatched => self.counts.unmatched += 1,
            Intake::Opened {
                restart_from: Some(_),
                ..
            } => self.counts.plant_restarts += 1,
            _ => {}
        }
    }

    /// Finishes the open step with what arrived (the caller's step deadline ran out).
    pub fn finish_open(&mut self, clock: &impl Clock) -> Option<Answer> {
        let ticks = Ticks {
            timer: clock,
            per_s: self.ticks_per_s,
        };
        let a = self.core.finish_open(&ticks)?;
        Some(self.counts.answer(&a, clock))
    }
}
