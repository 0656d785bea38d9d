//! The per-step core of the flight node, shared by the host node (`flight/src/node.rs`,
//! async, std) and the firmware (`flight/firmware/src/lib.rs`, `no_std`): one
//! implementation of what a step is, so the two cannot drift apart.
//!
//! [`StepCore::on_frame`] takes each frame read from the bus: it checks it with the E2E
//! [`Checker`], follows the step sequence ([`SyncTrack`]: stray Syncs dropped, a restarted
//! plant followed), assembles the open step from its Sync, Gyro and Mag frames, and finishes
//! every step that is complete (or that a new Sync or the plant's `Finished` heartbeat
//! closes): held samples and their age check, the controller's update, the mode, the fault
//! bits, the measure/actuate [`Schedule`], and the DipoleCommand, FlightStatus, MpcStatus and
//! heartbeat messages, in sending order ([`StepAnswer`]). What the frame was is returned as
//! an [`Intake`], so the caller can count and log it.
//!
//! Left to the caller: the transport, encoding and sending the answer's messages, logs and
//! statistics, and every wait: the step deadline (an incomplete step is finished by
//! [`StepCore::finish_open`] when the caller's clock says so) and what to do when the plant
//! goes silent. No allocation, no async; time comes from the caller's [`Clock`].
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]

use flight_core::bdot::Bdot;
use flight_core::estimator::{AnyEstimator, Estimate};
use flight_core::{Controller, Output};
use protocol::checker::Checker;
use protocol::{CanFrame, ControllerKind, FlightMode, Gyro, Mag, Message, NodeState, Sync};

/// The f64 maths of [`turn_with_body`]: the platform's with `std` (the host node's logs
/// stay bit for bit what they were), else libm's.
#[cfg(feature = "std")]
mod math {
    pub fn sqrt(x: f64) -> f64 {
        x.sqrt()
    }
    pub fn sin_cos(x: f64) -> (f64, f64) {
        x.sin_cos()
    }
}
#[cfg(not(feature = "std"))]
mod math {
    pub fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }
    pub fn sin_cos(x: f64) -> (f64, f64) {
        (libm::sin(x), libm::cos(x))
    }
}

/// The measure/actuate schedule: in each cycle of `cycle_periods` control periods the first
/// `blank_periods` command 0 (measure phase); the others apply the law's dipole divided by
/// the duty (actuate phase), clipped to the torquer's limit, so the cycle's mean is the law's
/// command. The laws see the limit times the duty (the mean the cycle can deliver), so the
/// MPC predicts with what the schedule can apply on average. Only magnetometer samples taken
/// after a whole period with 0 commanded are used.
///
/// Without the feature `schedule` the type has no values (a private field of the empty type
/// `Infallible`), so [`StepSettings::schedule`] is always `None` and the schedule's code,
/// with the sin/cos of [`turn_with_body`] (~10 KB of libm), drops out of the build: the
/// firmware runs the default settings only (`hil/src/mcu.rs` refuses a schedule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Schedule {
    /// Control periods per cycle.
    pub cycle_periods: u32,
    /// Measure periods at the start of each cycle.
    pub blank_periods: u32,
    #[cfg(not(feature = "schedule"))]
    #[cfg_attr(feature = "serde", serde(skip))]
    _none: core::convert::Infallible,
}

impl Schedule {
    /// Fraction of the cycle the torquer can act, (cycle - blank) / cycle.
    pub fn duty(&self) -> f64 {
        (self.cycle_periods - self.blank_periods) as f64 / self.cycle_periods as f64
    }

    /// Whether step `pos` (0-based within the cycle) is in the measure phase.
    pub fn measuring(&self, pos: u32) -> bool {
        pos < self.blank_periods
    }
}

/// Which compute time the FlightStatus frames carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComputeTime {
    /// 0 (bit-reproducible bus logs).
    Off,
    /// The controller's update alone (the host node).
    Update,
    /// From the start of finishing the step to its messages (the firmware: fault checks and
    /// the update).
    Step,
}

/// What the core needs to know of the node's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSettings {
    /// The control law the controller runs (selects the frames and modes reported, and
    /// whether the gyro is needed).
    pub law: ControllerKind,
    /// Oldest sensor sample still used, s of simulated time (older: safe mode).
    pub max_sample_age_s: f64,
    /// Measure/actuate schedule; `None`: the torquer acts every period.
    pub schedule: Option<Schedule>,
    /// The torquer's dipole limit, A m^2 (the clip of the actuate phase with a schedule).
    pub m_max_am2: f64,
    /// Which compute time the FlightStatus frames carry.
    pub compute_time: ComputeTime,
    /// When the node declares itself detumbled (FlightStatus `detumbled`).
    pub declare: DeclareSettings,
}

/// A clock for compute times: the host's `Instant`, the firmware's timer.
pub trait Clock {
    /// A reading of the clock.
    type Stamp: Copy;
    /// The clock now.
    fn now(&self) -> Self::Stamp;
    /// Seconds from `from` to `to`.
    fn seconds(&self, from: Self::Stamp, to: Self::Stamp) -> f64;
}

/// `b` (body axes) after the body turned at `w` (rad/s, body axes) for `dt` s: an inertially
/// fixed vector turns by -w dt in body axes (Rodrigues' formula).
pub fn turn_with_body(b: [f64; 3], w: [f64; 3], dt: f64) -> [f64; 3] {
    let n = math::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if !(n * dt).is_finite() || n * dt == 0.0 {
        return b;
    }
    let u = [w[0] / n, w[1] / n, w[2] / n];
    let (s, c) = math::sin_cos(-n * dt);
    let ub = u[0] * b[0] + u[1] * b[1] + u[2] * b[2];
    let x = [
        u[1] * b[2] - u[2] * b[1],
        u[2] * b[0] - u[0] * b[2],
        u[0] * b[1] - u[1] * b[0],
    ];
    core::array::from_fn(|i| b[i] * c + x[i] * s + u[i] * ub * (1.0 - c))
}

mod sync;
pub use sync::{SyncTrack, Track};

mod declare;
pub use declare::{DeclareSettings, DetumbleWatch};

// Finishing a step, job by job (`finish.rs`).
mod finish;

/// The step being assembled: its Sync and the sensor frames that came for it.
#[derive(Debug, Clone, Copy)]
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

/// What [`StepCore::on_frame`] made of a frame (the steps it finished went to its callback).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Intake {
    /// Refused by the E2E checker (its counts say why).
    Rejected,
    /// A Sync that does not fit the step sequence: dropped.
    SyncDropped(Sync),
    /// A Sync accepted: it opened a new step.
    Opened {
        /// The Sync.
        sync: Sync,
        /// The open step it closed was finished first (the first answer given).
        finished_prev: bool,
        /// The plant restarted (a new sequence with time going backwards): where its old run
        /// had got to (tick, time). The controller, the held samples, the schedule and the
        /// heartbeat schedule were reset after `finished_prev`'s answer.
        restart_from: Option<(u16, f64)>,
    },
    /// A Gyro or Mag frame taken for the open step.
    Sample,
    /// A Gyro or Mag frame that belongs to no open step (late, misaligned).
    Unmatched,
    /// The plant's `Finished` heartbeat, its tick fitting the steps seen: the end of the run
    /// (the open step, if any, was finished).
    PlantFinished,
    /// Any other frame (status frames of other nodes): nothing to act on.
    Other,
}

/// The answer of one step: its messages in sending order and what was decided.
#[derive(Debug, Clone, Copy)]
pub struct StepAnswer<S> {
    /// Tick of the step.
    pub tick: u16,
    /// Simulated time of the step's Sync, s.
    pub t_s: f64,
    /// The step's Sync said it is the last of the run.
    pub last: bool,
    /// The controller's output (zero when it did not run).
    pub output: Output,
    /// Mode reported.
    pub mode: FlightMode,
    /// Fault bits reported.
    pub faults: u8,
    /// A sample was stale (gyro with the MPC, or magnetometer).
    pub stale: bool,
    /// The controller refused the sample (screened out, time not advancing).
    pub refused: bool,
    /// The controller's output was not finite (m_x, v or ||F||): no command (0, safe mode,
    /// fault bit 2), and [`StepAnswer::output`] has 0 in place of its floats and the trigger
    /// `non_finite`.
    pub non_finite: bool,
    /// The node entered (`Some(true)`) or left (`Some(false)`) safe mode at this step.
    pub safe_change: Option<bool>,
    /// Dipole commanded, A m^2.
    pub m_x_am2: f64,
    /// In the measure phase of the schedule.
    pub measuring: bool,
    /// Seconds the controller's update took by the caller's clock (0 when it did not run).
    pub update_s: f64,
    /// When the core started finishing the step, by the caller's clock.
    pub started: S,
    /// The estimator's state after this step (with an estimator, when the law ran).
    pub estimate: Option<Estimate>,
    /// The node's own detumble decision at this step (FlightStatus `detumbled`).
    pub detumbled: bool,
    /// The MPC's gyro was stale and the fallback B-dot ran on the magnetometer (FlightStatus
    /// then says controller B-dot, mode Detumble, fault gyro stale; no MpcStatus).
    pub fallback: bool,
    messages: [Option<(Message, u8)>; 4],
}

impl<S> StepAnswer<S> {
    /// The messages with their E2E counters, in sending order (DipoleCommand, FlightStatus,
    /// MpcStatus with the MPC, the heartbeat when due).
    pub fn messages(&self) -> impl Iterator<Item = &(Message, u8)> {
        self.messages.iter().flatten()
    }
}

/// The flight node's per-step state and decisions, over a controller `C`.
pub struct StepCore<C> {
    settings: StepSettings,
    controller: C,
    checker: Checker,
    syncs: SyncTrack,
    open: Option<OpenStep>,
    last_gyro: Option<(f64, Gyro)>,
    last_mag: Option<(f64, Mag)>,
    safe: bool,
    hb_counter: u8,
    next_heartbeat_s: f64,
    rejected_since_report: bool,
    /// Position of the next step in the measure/actuate cycle (with a schedule).
    cycle_pos: u32,
    /// Dipole commanded for the previous step: 0 means the coil had a whole period off, so
    /// this step's magnetometer sample holds no coil field (used with a schedule).
    prev_m_x: f64,
    /// B-dot with a schedule: the law's last output, held between its updates.
    held_output: Output,
    /// MPC with a schedule: the last clean field sample turned with the gyro rate since
    /// (sim time, body field T), so the law sees a field that moves with the body between
    /// clean samples instead of one that jumps once per cycle.
    field_estimate: Option<(f64, [f64; 3])>,
    /// The attitude and gyro-bias estimator: with one, the law sees the measured rate less
    /// the bias estimate.
    estimator: Option<AnyEstimator>,
    /// The detumble decision, on the rates the law used.
    declare: DetumbleWatch,
    /// The law that runs while the MPC's gyro is lost (B-dot on the magnetometer alone).
    fallback: Option<Bdot>,
}

impl<C: Controller> StepCore<C> {
    /// A core running `controller` with `settings`.
    pub fn new(settings: StepSettings, controller: C) -> Self {
        Self {
            settings,
            controller,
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
            cycle_pos: 0,
            prev_m_x: 0.0,
            held_output: Output::ZERO,
            field_estimate: None,
            estimator: None,
            declare: DetumbleWatch::default(),
            fallback: None,
        }
    }

    /// The same core with an attitude and gyro-bias estimator: the law gets bias-corrected
    /// rates, the estimator the held gyro sample every step the law runs and the
    /// magnetometer samples the step takes as valid (fresh, and with a schedule taken after a
    /// whole period with the torquer off).
    pub fn with_estimator(mut self, estimator: AnyEstimator) -> Self {
        self.estimator = Some(estimator);
        self
    }

    /// The same core with a fallback law for a lost gyro: while the MPC's gyro is stale and
    /// the magnetometer is not, `bdot` runs on the magnetometer instead of safe mode (B-dot
    /// damps y and z, not x: it keeps the spacecraft from spinning up until the gyro is back;
    /// the MPC then re-solves after the gap). Without one, a stale gyro means safe mode.
    pub fn with_fallback(mut self, bdot: Bdot) -> Self {
        self.fallback = Some(bdot);
        self
    }

    /// The settings, to change (e.g. which compute time is reported).
    pub fn settings_mut(&mut self) -> &mut StepSettings {
        &mut self.settings
    }

    /// The controller, to replace.
    pub fn controller_mut(&mut self) -> &mut C {
        &mut self.controller
    }

    /// The E2E checker's verdict counts.
    pub fn checker_counts(&self) -> &protocol::checker::Counts {
        self.checker.counts()
    }

    /// The last Sync accepted: (tick, simulated time s).
    pub fn last_sync(&self) -> Option<(u16, f64)> {
        self.syncs.last()
    }

    /// The tick of the open step (waiting for its sensor frames), if any.
    pub fn open_tick(&self) -> Option<u16> {
        self.open.as_ref().map(|s| s.sync.tick)
    }

    /// Takes one frame read from the bus; `answer` gets the answer of every step it finishes,
    /// in order (none, one, or two: a Sync finishes the open step and may complete its own).
    pub fn on_frame<K: Clock>(
        &mut self,
        frame: &CanFrame,
        clock: &K,
        mut answer: impl FnMut(StepAnswer<K::Stamp>),
    ) -> Intake {
        let checked = self.checker.check(frame);
        let Some(d) = checked.accepted() else {
            self.rejected_since_report = true;
            return Intake::Rejected;
        };
        let counter = d.counter;
        let intake = match d.message {
            Message::Sync(s) => {
                let track = self.syncs.accept(&s);
                if track == Track::Dropped {
                    return Intake::SyncDropped(s);
                }
                let prev = self.open.take();
                if let Some(prev) = prev {
                    answer(self.finish_step(prev, clock));
                }
                let restart_from = match track {
                    Track::Resync { from } if s.time_s < from.1 => {
                        self.plant_restarted();
                        Some(from)
                    }
                    _ => None,
                };
                self.open = Some(OpenStep {
                    sync: s,
                    gyro: None,
                    mag: None,
                });
                Intake::Opened {
                    sync: s,
                    finished_prev: prev.is_some(),
                    restart_from,
                }
            }
            Message::Gyro(g) => match self.open.as_mut() {
                Some(step) if counter == (step.sync.tick & 0x0F) as u8 => {
                    step.gyro = Some(g);
                    Intake::Sample
                }
                _ => Intake::Unmatched,
            },
            Message::Mag(m) => match self.open.as_mut() {
                Some(step) if counter == (step.sync.tick & 0x0F) as u8 => {
                    step.mag = Some(m);
                    Intake::Sample
                }
                _ => Intake::Unmatched,
            },
            // The end of the run, but only from a heartbeat whose tick fits the steps seen.
            Message::PlantHeartbeat(hb)
                if hb.0.state == NodeState::Finished
                    && self
                        .syncs
                        .last()
                        .is_none_or(|(t, _)| hb.0.tick.wrapping_sub(t) <= 2) =>
            {
                if let Some(prev) = self.open.take() {
                    answer(self.finish_step(prev, clock));
                }
                return Intake::PlantFinished;
            }
            _ => Intake::Other,
        };
        if let Some(step) = self.open.take_if(|s| s.complete()) {
            answer(self.finish_step(step, clock));
        }
        intake
    }

    /// Finishes the open step with what arrived (the caller's step deadline ran out).
    pub fn finish_open<K: Clock>(&mut self, clock: &K) -> Option<StepAnswer<K::Stamp>> {
        let step = self.open.take()?;
        Some(self.finish_step(step, clock))
    }

    /// The plant started its run again (a new step sequence, time going backwards): what the
    /// node holds from the old run would be misread as from the future (sample ages < 0, the
    /// controller's dt < 0, the next heartbeat due far ahead), so it starts afresh. The E2E
    /// checker needs nothing: it re-synchronises on each id by itself after one frame, and
    /// resetting it would let one replayed frame per id through.
    fn plant_restarted(&mut self) {
        self.controller.reset();
        self.last_gyro = None;
        self.last_mag = None;
        self.next_heartbeat_s = f64::NEG_INFINITY;
        self.cycle_pos = 0;
        self.prev_m_x = 0.0;
        self.held_output = Output::ZERO;
        self.field_estimate = None;
        if let Some(e) = self.estimator.as_mut() {
            e.reset();
        }
        self.declare.forget();
        if let Some(b) = self.fallback.as_mut() {
            b.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flight_core::Measurement;
    use protocol::fault;

    /// Stamps are not needed here.
    struct NoClock;
    impl Clock for NoClock {
        type Stamp = ();
        fn now(&self) {}
        fn seconds(&self, _: (), _: ()) -> f64 {
            0.0
        }
    }

    /// Commands 1 A m^2 whatever it sees.
    struct One;
    impl Controller for One {
        fn update(&mut self, _: &Measurement) -> Output {
            Output {
                m_x_am2: 1.0,
                ..Output::ZERO
            }
        }
        fn reset(&mut self) {}
    }

    fn core() -> StepCore<One> {
        let settings = StepSettings {
            law: ControllerKind::Bdot,
            max_sample_age_s: 0.25,
            schedule: None,
            m_max_am2: 1.0,
            compute_time: ComputeTime::Off,
            declare: DeclareSettings::default(),
        };
        StepCore::new(settings, One)
    }

    fn frame(m: Message, counter: u8) -> CanFrame {
        protocol::encode(&m, counter).unwrap()
    }

    fn sync(tick: u16, sensors: bool) -> CanFrame {
        let s = Sync {
            tick,
            time_s: 0.1 * tick as f64,
            gyro_follows: sensors,
            mag_follows: sensors,
            last: false,
        };
        frame(Message::Sync(s), (tick & 0x0F) as u8)
    }

    /// Feeds `f`; returns the intake and the ticks answered, in order.
    fn feed(c: &mut StepCore<One>, f: &CanFrame) -> (Intake, [Option<u16>; 2]) {
        let mut ticks = [None; 2];
        let mut n = 0;
        let intake = c.on_frame(f, &NoClock, |a| {
            ticks[n] = Some(a.tick);
            n += 1;
        });
        (intake, ticks)
    }

    #[test]
    fn a_sync_closes_the_open_step_before_its_own_and_a_sensorless_one_is_answered_at_once() {
        let mut c = core();
        let gyro = Gyro {
            rate_rad_s: [0.1, 0.0, 0.0],
            saturated: [false; 3],
            fresh: true,
        };
        let mag = Mag {
            field_t: [2e-5, 0.0, 3e-5],
            saturated: [false; 3],
            fresh: true,
        };
        assert!(matches!(
            feed(&mut c, &sync(0, true)).0,
            Intake::Opened {
                finished_prev: false,
                restart_from: None,
                ..
            }
        ));
        assert_eq!(
            feed(&mut c, &frame(Message::Gyro(gyro), 0)),
            (Intake::Sample, [None, None])
        );
        assert_eq!(
            feed(&mut c, &frame(Message::Mag(mag), 0)),
            (Intake::Sample, [Some(0), None])
        );
        assert_eq!(c.open_tick(), None);
        // Tick 1 waits for its sensors; tick 2 has none: one frame finishes both, in order.
        feed(&mut c, &sync(1, true));
        let (intake, ticks) = feed(&mut c, &sync(2, false));
        assert!(
            matches!(
                intake,
                Intake::Opened {
                    finished_prev: true,
                    ..
                }
            ),
            "{intake:?}"
        );
        assert_eq!(ticks, [Some(1), Some(2)]);
        // A sensor frame for no open step, and a frame that fails E2E.
        assert_eq!(
            feed(&mut c, &frame(Message::Mag(mag), 2)).0,
            Intake::Unmatched
        );
        let bad = frame(Message::Mag(mag), 3).with_bit_flipped(3);
        assert_eq!(feed(&mut c, &bad).0, Intake::Rejected);
        // The next answer says frames were rejected; held samples (0.3 s old) are stale now.
        let mut answer = None;
        c.on_frame(&sync(3, false), &NoClock, |a| answer = Some(a));
        let a = answer.expect("tick 3 answered at once");
        assert_ne!(a.faults & fault::FRAMES_REJECTED, 0, "{:#x}", a.faults);
        assert_ne!(a.faults & fault::MAG_STALE, 0, "{:#x}", a.faults);
        assert_eq!(
            (a.mode, a.safe_change, a.m_x_am2),
            (FlightMode::Safe, Some(true), 0.0)
        );
        let kinds: [u16; 2] = core::array::from_fn(|i| {
            let (m, _) = a.messages().nth(i).unwrap();
            m.id()
        });
        assert_eq!(
            kinds,
            [protocol::id::DIPOLE_COMMAND, protocol::id::FLIGHT_STATUS]
        );
    }

    #[test]
    fn a_plant_whose_time_goes_back_is_followed_after_one_dropped_sync() {
        let mut c = core();
        for tick in 10..13 {
            feed(&mut c, &sync(tick, false));
        }
        assert!(matches!(
            feed(&mut c, &sync(0, false)).0,
            Intake::SyncDropped(_)
        ));
        let (intake, ticks) = feed(&mut c, &sync(1, false));
        assert!(
            matches!(intake, Intake::Opened { restart_from: Some((12, t)), .. } if (t - 1.2).abs() < 1e-12),
            "{intake:?}"
        );
        assert_eq!(ticks, [Some(1), None]);
    }
}
