//! The flight software node: on each sync frame it gathers that step's gyro and magnetometer
//! frames, runs the controller and answers with the dipole command and its status frames.
//!
//! It never trusts a frame blindly: every frame goes through the E2E [`Checker`]; a sensor
//! frame counts for a step only if its counter equals the step's tick modulo 16; a sample older
//! than `max_sample_age_s`, or one the controller screens out, puts the node in safe mode
//! (torquer off, `enable = false`), with a log line on entry and on exit.
//!
//! A plant that restarts (its step sequence starts again, time going backwards) is followed:
//! the controller, the held samples and the heartbeat schedule are reset, with a log line.
//! Every wait is bounded: the node ends with an error after `wait_start_s` without a first
//! Sync, or `peer_timeout_s` without a next one (the plant stopped, or its frames are lost).
//!
//! The per-step part (sync acceptance, step assembly, held samples and their ages, E2E
//! checks, mode, faults, the frames of an answer) is `flight-step`'s [`StepCore`], the same
//! code the firmware (`flight/firmware/src/lib.rs`) runs; this file adds the async
//! transport, the wall-clock waits, the logs and the report.

use crate::config::{ControllerChoice, FlightConfig};
use bus::{candump, BusError, CanBus, CanFrame, Sent};
use flight_core::mpc::RecoveryReason;
use flight_core::{Controller, Measurement, Output};
use flight_step::{ComputeTime, Intake, StepAnswer, StepCore, StepSettings};
use protocol::{fault, ControllerKind, FlightMode, Message};
use std::io::Write;
use std::time::{Duration, Instant};
// What the tests below name from here.
/// Whether the MPC's recovery fired a trigger on this step. A non-finite output's trigger is
/// the node's verdict, not the MPC's: it is counted in non_finite_steps instead.
fn mpc_triggered(a: &StepAnswer<Instant>) -> bool {
    a.output.trigger != 0 && !a.non_finite
}

/// When the open step and the last step opened (a Sync accepted), or the run started: the
/// step deadline and the plant's silence are measured from them.
struct StepClock {
    opened: Instant,
    last_step: Instant,
}

/// What waiting for a frame gave.
enum Waited {
    /// A frame arrived.
    Frame(CanFrame),
    /// The open step's deadline passed: answer with what arrived.
    Deadline,
    /// A transient bus error, counted and logged: wait again.
    Again,
}

#[cfg(test)]
use {
    flight_step::{turn_with_body, SyncTrack, Track},
    protocol::{DipoleCommand, FlightStatus, Gyro, Mag, Sync},
};

/// The paper's bound on ||F|| (Fig. 4: "less than 1.5"), for the statistics.
pub const F_NORM_PAPER_BOUND: f64 = 1.5;

/// One control step as the flight software saw it (a row of `flight_status.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// Tick of the step.
    pub tick: u16,
    /// Simulated time of the sync, s.
    pub t_s: f64,
    /// Commanded dipole, A m^2.
    pub m_x_am2: f64,
    /// Controller output (v, ||F||, phase, switch, recovery).
    pub output: Output,
    /// Mode reported.
    pub mode: FlightMode,
    /// Fault bits reported.
    pub faults: u8,
    /// Wall-clock compute time of the controller update, s.
    pub compute_time_s: f64,
    /// The node's own detumble decision (FlightStatus `detumbled`).
    pub detumbled: bool,
    /// The estimator's state after the step (with `[flight.estimator]`; its columns are in
    /// the CSV only then).
    pub estimate: Option<flight_core::estimator::Estimate>,
}

/// Columns the per-step CSV adds with the estimator on: the bias estimate and its one-sigma
/// uncertainty per axis (deg/s), the rates the controllers got (deg/s), the magnetometer
/// updates so far, whether the filter runs, the attitude estimate (body to ECI, scalar first),
/// its one-sigma uncertainty (deg) and the last magnetometer innovation (deg).
pub const ESTIMATOR_CSV_HEADER: &str = "bias_x_deg_s,bias_y_deg_s,bias_z_deg_s,bias_sigma_x_deg_s,bias_sigma_y_deg_s,bias_sigma_z_deg_s,est_wx_deg_s,est_wy_deg_s,est_wz_deg_s,est_updates,est_running,est_qw,est_qx,est_qy,est_qz,est_att_sigma_deg,est_innovation_deg";

/// Fields of [`ESTIMATOR_CSV_HEADER`], counted from it.
const ESTIMATOR_CSV_FIELDS: usize = {
    let h = ESTIMATOR_CSV_HEADER.as_bytes();
    let (mut n, mut i) = (1, 0);
    while i < h.len() {
        if h[i] == b',' {
            n += 1;
        }
        i += 1;
    }
    n
};

/// Header of the per-step CSV.
pub const STEP_CSV_HEADER: &str = "tick,t_s,mx_am2,v_am2,f_norm,mode,phase,switched,recovered,gmres_iterations,residual_evals,trigger,faults,detumbled,compute_time_us";

impl StepRecord {
    /// The record as a CSV row matching [`STEP_CSV_HEADER`].
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{:?},{},{},{},{},{},{},{},{},{:.3}",
            self.tick,
            self.t_s,
            self.m_x_am2,
            self.output.v,
            self.output.f_norm,
            self.mode,
            self.output.phase,
            self.output.switched as u8,
            self.output.recovered as u8,
            self.output.gmres_iterations,
            self.output.residual_evals,
            RecoveryReason::from_code(self.output.trigger).name(),
            self.faults,
            self.detumbled as u8,
            // Last: the one measured column, which comparisons of runs strip.
            self.compute_time_s * 1e6
        )
    }

    /// The estimator's columns ([`ESTIMATOR_CSV_HEADER`], with a leading comma); empty
    /// fields on a step where it did not run (stale samples).
    pub fn estimator_csv(&self) -> String {
        let Some(e) = self.estimate else {
            return ",".repeat(ESTIMATOR_CSV_FIELDS);
        };
        let d = |x: f64| x.to_degrees();
        let q = e.q_wxyz;
        format!(
            ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            d(e.bias_rad_s[0]),
            d(e.bias_rad_s[1]),
            d(e.bias_rad_s[2]),
            d(e.bias_sigma_rad_s[0]),
            d(e.bias_sigma_rad_s[1]),
            d(e.bias_sigma_rad_s[2]),
            d(e.omega_rad_s[0]),
            d(e.omega_rad_s[1]),
            d(e.omega_rad_s[2]),
            e.updates,
            e.running as u8,
            q[0],
            q[1],
            q[2],
            q[3],
            d(e.attitude_sigma_rad),
            d(e.innovation_rad)
        )
    }
}

/// What the node did over a run.
#[derive(Debug, Clone, Default)]
pub struct FlightReport {
    /// Steps answered.
    pub steps: u64,
    /// Steps answered in safe mode.
    pub safe_steps: u64,
    /// Entries into safe mode.
    pub safe_entries: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received (all, before checking).
    pub frames_received: u64,
    /// Verdict counts of the E2E checker.
    pub checker: protocol::checker::Counts,
    /// Sensor frames that passed E2E but belonged to no open step (late, misaligned).
    pub unmatched: u64,
    /// Controller recoveries started (MPC re-solves; a recovery spread over several updates
    /// counts once).
    pub recoveries: u64,
    /// Recovery triggers by reason, indexed by [`RecoveryReason::code`] (with the recovery
    /// off, triggers are counted but start nothing).
    pub recovery_triggers: [u64; 7],
    /// Most evaluations of the optimality residual in one update (MPC; 0 for B-dot).
    pub max_residual_evals: u16,
    /// Transient bus errors survived.
    pub bus_errors: u64,
    /// Sync frames dropped because they did not fit the step sequence.
    pub implausible_syncs: u64,
    /// Restarts of the plant followed (a new step sequence with time going backwards).
    pub plant_restarts: u64,
    /// Samples the controller refused (screened out, time not advancing): safe-mode steps.
    pub rejected_samples: u64,
    /// Steps whose controller output was not finite (m_x, v or ||F||): no command, safe mode,
    /// trigger `non_finite` in the step log. A healthy run has none.
    pub non_finite_steps: u64,
    /// Largest ||F|| over all steps, and over steps that were not a weight switch.
    pub max_f_norm: f64,
    /// Largest ||F|| excluding switch instants (and the step right after).
    pub max_f_norm_no_switch: f64,
    /// Steps (away from switches) with ||F|| above the paper's 1.5.
    pub f_norm_over_bound_steps: u64,
    /// The last time ||F|| was above 1.5 away from switches, s.
    pub last_f_norm_over_bound_s: Option<f64>,
    /// Smallest v seen (MPC).
    pub min_v: f64,
    /// Steps in which the MPC's gyro was lost and the fallback B-dot ran.
    pub fallback_steps: u64,
    /// Largest |m_x| commanded.
    pub max_abs_m_x: f64,
}

/// Why the node stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The bus failed for good.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// The per-step log or the bus log could not be written.
    #[error("writing the flight's log: {0}")]
    Log(#[from] std::io::Error),
    /// No Sync that starts a step sequence arrived within `wait_start_s` of starting.
    #[error("no Sync from the plant within {waited_s} s of starting (flight.wait_start_s): is the plant running on this bus?")]
    NoPlant {
        /// The time waited, s.
        waited_s: f64,
    },
    /// The plant had been running but no Sync fitting its step sequence came for
    /// `peer_timeout_s`.
    #[error("no step from the plant for {waited_s} s (flight.peer_timeout_s) since the Sync of tick {tick} (t = {t_s} s): the plant stopped, or its frames (its Finished heartbeat too) were lost")]
    PeerLost {
        /// The time waited, s.
        waited_s: f64,
        /// Tick of the last step.
        tick: u16,
        /// Simulated time of the last step, s.
        t_s: f64,
    },
}

/// `x` seconds as a wait, within [0, `max`]: the config checks the bounds already, this keeps a
/// `FlightConfig` built by hand (its fields are public) from panicking in `Duration` or
/// `Instant` arithmetic.
fn wait_s(x: f64, max: f64) -> Duration {
    Duration::from_secs_f64(if x > 0.0 { x.min(max) } else { 0.0 })
}

/// The host's controller as the core's: `cfg.build_controller()`'s, or one given with
/// [`FlightNode::with_controller`].
struct DynController(Box<dyn Controller + Send>);

impl Controller for DynController {
    fn update(&mut self, m: &Measurement) -> Output {
        self.0.update(m)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

/// The wall clock, for the controller's compute time.
struct WallClock;

impl flight_step::Clock for WallClock {
    type Stamp = Instant;
    fn now(&self) -> Instant {
        Instant::now()
    }
    fn seconds(&self, from: Instant, to: Instant) -> f64 {
        to.duration_since(from).as_secs_f64()
    }
}

/// The flight software node: the shared per-step core ([`StepCore`]) on an async bus, with
/// the logs, the waits and the report.
pub struct FlightNode {
    cfg: FlightConfig,
    core: StepCore<DynController>,
    step_log: Option<Box<dyn Write + Send>>,
    bus_log: Option<BusLog>,
    last_switch_tick: Option<u64>,
    /// The last answer ran the fallback B-dot (for the log's enter/leave lines).
    falling_back: bool,
    report: FlightReport,
    quiet: bool,
}

/// The flight node's own bus log: every frame it reads (before any check) and sends.
struct BusLog {
    writer: candump::Writer<Box<dyn Write + Send>>,
    /// Stamp with the last Sync's simulated time (reproducible) instead of the wall clock.
    sim_time: bool,
}

impl FlightNode {
    /// A node running `cfg`'s controller.
    pub fn new(cfg: FlightConfig) -> Self {
        let controller = DynController(cfg.build_controller());
        let settings = StepSettings {
            law: match cfg.controller {
                ControllerChoice::Bdot => ControllerKind::Bdot,
                ControllerChoice::Mpc => ControllerKind::Mpc,
            },
            max_sample_age_s: cfg.max_sample_age_s,
            schedule: cfg.schedule,
            m_max_am2: match cfg.controller {
                ControllerChoice::Bdot => cfg.bdot.m_max,
                ControllerChoice::Mpc => cfg.mpc.m_max,
            },
            compute_time: ComputeTime::Update,
            declare: cfg.declare,
        };
        let mut core = match cfg.estimator {
            Some(e) => StepCore::new(settings, controller).with_estimator(e.build()),
            None => StepCore::new(settings, controller),
        };
        if let Some(b) = cfg.build_fallback() {
            core = core.with_fallback(b);
        }
        Self {
            cfg,
            core,
            step_log: None,
            bus_log: None,
            last_switch_tick: None,
            falling_back: false,
            report: FlightReport {
                min_v: f64::INFINITY,
                ..Default::default()
            },
            quiet: false,
        }
    }

    /// Runs `controller` instead of the one `cfg` describes (`cfg.controller` still selects
    /// the frames and modes reported: MPC or B-dot).
    pub fn with_controller(mut self, controller: Box<dyn Controller + Send>) -> Self {
        *self.core.controller_mut() = DynController(controller);
        self
    }

    /// Writes every step to `out` as CSV ([`STEP_CSV_HEADER`]).
    pub fn with_step_log(mut self, mut out: Box<dyn Write + Send>) -> std::io::Result<Self> {
        if self.cfg.estimator.is_some() {
            writeln!(out, "{STEP_CSV_HEADER},{ESTIMATOR_CSV_HEADER}")?;
        } else {
            writeln!(out, "{STEP_CSV_HEADER}")?;
        }
        self.step_log = Some(out);
        Ok(self)
    }

    /// Writes every frame the node reads (before any check, so rejected ones too) and sends to
    /// `out` in candump `-l` format, as `interface`. Stamps: the wall clock (Unix time, as
    /// candump), or with `sim_time` the simulated time of the last Sync (seconds since the
    /// scenario's epoch, which the flight node does not know), so that lockstep logs repeat.
    pub fn with_bus_log(
        mut self,
        out: Box<dyn Write + Send>,
        interface: &str,
        sim_time: bool,
    ) -> Self {
        self.bus_log = Some(BusLog {
            writer: candump::Writer::new(out, interface),
            sim_time,
        });
        self
    }

    fn log_frame(&mut self, frame: &CanFrame) -> std::io::Result<()> {
        let sim_s = self.core.last_sync().map(|(_, t)| t).unwrap_or(0.0);
        let Some(l) = self.bus_log.as_mut() else {
            return Ok(());
        };
        let stamp = if l.sim_time {
            Duration::from_secs_f64(sim_s.max(0.0))
        } else {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default()
        };
        l.writer.write(stamp, frame)
    }

    /// Whether status frames carry the measured compute time (default) or 0 (reproducible logs).
    pub fn report_compute_time(mut self, on: bool) -> Self {
        self.core.settings_mut().compute_time = if on {
            ComputeTime::Update
        } else {
            ComputeTime::Off
        };
        self
    }

    /// No log lines on stderr (the harness prints its own summary).
    pub fn quiet(mut self, q: bool) -> Self {
        self.quiet = q;
        self
    }

    /// The report so far.
    pub fn report(&self) -> FlightReport {
        let mut r = self.report.clone();
        r.checker = *self.core.checker_counts();
        if r.min_v == f64::INFINITY {
            r.min_v = 0.0;
        }
        r
    }

    fn log(&self, msg: &str) {
        if !self.quiet {
            eprintln!("flight: {msg}");
        }
    }

    /// Runs until the plant ends the run (a sync with `last`, or a `Finished` heartbeat) or
    /// the bus fails for good. Transient bus errors are logged, counted and survived.
    ///
    /// Every wait is bounded: without a first Sync within `wait_start_s` of this call the run
    /// ends with [`FlightError::NoPlant`]; once steps have come, `peer_timeout_s` without a
    /// next Sync that fits the sequence (frames of other kinds do not count: a plant sending
    /// only stray or implausible frames is not running a loop) ends it with
    /// [`FlightError::PeerLost`]. On a bus with virtual time the wait costs no wall time.
    pub async fn run<B: CanBus>(&mut self, bus: &mut B) -> Result<FlightReport, FlightError> {
        let r = self.run_steps(bus).await;
        // Whatever ended the run, keep what the logs hold.
        let flushed = self.flush_logs();
        let report = r?;
        flushed?;
        Ok(report)
    }

    /// Flushes the step and bus logs (also done at the end of [`FlightNode::run`]).
    pub fn flush_logs(&mut self) -> std::io::Result<()> {
        if let Some(l) = self.step_log.as_mut() {
            l.flush()?;
        }
        if let Some(l) = self.bus_log.as_mut() {
            l.writer.flush()?;
        }
        Ok(())
    }

    async fn run_steps<B: CanBus>(&mut self, bus: &mut B) -> Result<FlightReport, FlightError> {
        let mut clock = StepClock {
            opened: Instant::now(),
            last_step: Instant::now(),
        };
        // At most two a frame (a Sync finishes the open step and may complete its own); one
        // buffer for the run, drained by each frame: no allocation per frame.
        let mut answers = Vec::with_capacity(2);
        loop {
            let frame = match self.wait_frame(bus, &clock).await? {
                Waited::Frame(f) => f,
                Waited::Deadline => {
                    // Deadline: answer with what arrived.
                    let step = self.core.finish_open(&WallClock).expect("open step");
                    if self.answer(bus, step).await? {
                        return Ok(self.report());
                    }
                    continue;
                }
                Waited::Again => continue,
            };
            self.report.frames_received += 1;
            self.log_frame(&frame)?;
            let intake = self.core.on_frame(&frame, &WallClock, |a| answers.push(a));
            if self
                .take_intake(bus, intake, &mut answers, &mut clock)
                .await?
            {
                return Ok(self.report());
            }
        }
    }

    /// Waits for the next frame: until the open step's deadline when one is open, else until
    /// the plant counts as silent (no plant at the start, or the peer lost), which ends the
    /// run with that error. A transient bus error is counted and logged, then waited out.
    async fn wait_frame<B: CanBus>(
        &mut self,
        bus: &mut B,
        clock: &StepClock,
    ) -> Result<Waited, FlightError> {
        let received = if self.core.open_tick().is_some() {
            let deadline = clock.opened
                + wait_s(
                    self.cfg.step_deadline_s,
                    crate::config::limits::STEP_DEADLINE_MS / 1e3,
                );
            // A deadline, not a timeout: no clock read while frames are waiting.
            match bus.recv_until(deadline).await {
                Ok(Some(f)) => Ok(f),
                Ok(None) => return Ok(Waited::Deadline),
                Err(e) => Err(e),
            }
        } else {
            use crate::config::limits::{PEER_TIMEOUT_S, WAIT_START_S};
            let (limit, max) = match self.core.last_sync() {
                None => (self.cfg.wait_start_s, WAIT_START_S),
                Some(_) => (self.cfg.peer_timeout_s, PEER_TIMEOUT_S),
            };
            let deadline = clock.last_step + wait_s(limit, max);
            // Ran out (on the wall clock, or the bus's virtual time fired it).
            let silent = match self.core.last_sync() {
                None => FlightError::NoPlant { waited_s: limit },
                Some((tick, t_s)) => FlightError::PeerLost {
                    waited_s: limit,
                    tick,
                    t_s,
                },
            };
            match bus.recv_until(deadline).await {
                Ok(Some(f)) => Ok(f),
                Ok(None) => return Err(silent),
                Err(e) => Err(e),
            }
        };
        match received {
            Ok(f) => Ok(Waited::Frame(f)),
            Err(e) if e.is_transient() => {
                self.report.bus_errors += 1;
                self.log(&format!("{e} (continuing)"));
                tokio::time::sleep(Duration::from_millis(50)).await;
                Ok(Waited::Again)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Acts on what one frame did to the step sequence and sends the answers it completed.
    /// Returns whether the run ends here.
    async fn take_intake<B: CanBus>(
        &mut self,
        bus: &mut B,
        intake: Intake,
        answers: &mut Vec<StepAnswer<Instant>>,
        clock: &mut StepClock,
    ) -> Result<bool, FlightError> {
        let mut answers = answers.drain(..);
        match intake {
            Intake::SyncDropped(s) => {
                self.report.unmatched += 1;
                self.report.implausible_syncs += 1;
                if self.report.implausible_syncs <= 3 {
                    self.log(&format!(
                        "dropped a Sync that does not fit the step sequence (tick {}, t = {} s)",
                        s.tick, s.time_s
                    ));
                }
            }
            Intake::Opened {
                sync,
                finished_prev,
                restart_from,
            } => {
                let now = Instant::now();
                clock.last_step = now;
                if finished_prev {
                    let prev = answers.next().expect("the closed step's answer");
                    if self.answer(bus, prev).await? {
                        return Ok(true);
                    }
                }
                if let Some(from) = restart_from {
                    self.report.plant_restarts += 1;
                    self.log(&format!(
                        "plant restarted at tick {}, t = {} s (its run had got to tick {}, t = {} s): controller, held samples and heartbeat schedule reset",
                        sync.tick, sync.time_s, from.0, from.1
                    ));
                }
                // This step's deadline runs from after the closed step's answer, if one went.
                clock.opened = if finished_prev { Instant::now() } else { now };
            }
            Intake::Unmatched => self.report.unmatched += 1,
            Intake::PlantFinished => {
                self.log("the plant finished the run");
                for a in answers {
                    self.answer(bus, a).await?;
                }
                return Ok(true);
            }
            // Rejected frames (the checker counts them), samples taken, status frames of
            // other nodes: nothing more to do.
            Intake::Rejected | Intake::Sample | Intake::Other => {}
        }
        for a in answers {
            if self.answer(bus, a).await? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Logs, counts and sends the answer of one step. Returns whether the run ends here.
    async fn answer<B: CanBus>(
        &mut self,
        bus: &mut B,
        a: StepAnswer<Instant>,
    ) -> Result<bool, FlightError> {
        self.log_events(&a);
        for (m, counter) in a.messages() {
            self.send(bus, m, *counter).await?;
        }
        self.tally(&a);
        self.write_step_record(&a)?;
        Ok(a.last)
    }

    /// Logs what one answer changed: safe mode entered or left, an MPC recovery trigger.
    fn log_events(&mut self, a: &StepAnswer<Instant>) {
        let (t, output) = (a.t_s, &a.output);
        match a.safe_change {
            Some(false) => self.log(&format!(
                "t={t:.1} s: sensor data good again, leaving safe mode"
            )),
            Some(true) => {
                let why = if a.stale {
                    "sensor data stale"
                } else if a.non_finite {
                    "the controller's output was not finite"
                } else {
                    "the controller rejected the sample"
                };
                // The faults as they were on entry (before a solver recovery's bit).
                let faults = a.faults & !fault::SOLVER_RECOVERED;
                self.log(&format!(
                    "t={t:.1} s: entering safe mode (torquer off): {why}, faults 0x{faults:02X}"
                ));
            }
            None => {}
        }
        if a.fallback != self.falling_back {
            self.falling_back = a.fallback;
            self.log(&if a.fallback {
                format!("t={t:.1} s: gyro lost: B-dot on the magnetometer until it is back")
            } else {
                format!("t={t:.1} s: gyro back: the MPC again")
            });
        }
        if mpc_triggered(a) {
            self.log(&format!(
                "t={t:.1} s: MPC recovery trigger: {} (||F|| = {:.3e}){}",
                RecoveryReason::from_code(output.trigger).name(),
                output.f_norm,
                if output.recovered {
                    ", re-solving"
                } else {
                    " (recovery off)"
                }
            ));
        }
    }

    /// Adds one answer to the report's counters and extremes.
    fn tally(&mut self, a: &StepAnswer<Instant>) {
        let (t, output) = (a.t_s, &a.output);
        let r = &mut self.report;
        if a.refused {
            r.rejected_samples += 1;
        }
        if a.non_finite {
            r.non_finite_steps += 1;
        }
        if a.safe_change == Some(true) {
            r.safe_entries += 1;
        }
        if a.fallback {
            r.fallback_steps += 1;
        }
        if mpc_triggered(a) {
            let k = usize::from(output.trigger).min(r.recovery_triggers.len() - 1);
            r.recovery_triggers[k] += 1;
            if output.recovered {
                r.recoveries += 1;
            }
        }
        r.max_residual_evals = r.max_residual_evals.max(output.residual_evals);
        let valid = a.mode != FlightMode::Safe;
        r.steps += 1;
        if !valid {
            r.safe_steps += 1;
        }
        let step_no = r.steps;
        if output.switched {
            self.last_switch_tick = Some(step_no);
        }
        r.max_f_norm = r.max_f_norm.max(output.f_norm);
        // The spike of a switch decays over a few steps (zeta dt = 1 per step): exclude 10 steps.
        if self.last_switch_tick.is_none_or(|s| step_no >= s + 10) {
            r.max_f_norm_no_switch = r.max_f_norm_no_switch.max(output.f_norm);
            if output.f_norm > F_NORM_PAPER_BOUND {
                r.f_norm_over_bound_steps += 1;
                r.last_f_norm_over_bound_s = Some(t);
            }
        }
        // The MPC's v, not the fallback B-dot's 0.
        if valid && !a.fallback && self.cfg.controller == ControllerChoice::Mpc {
            r.min_v = r.min_v.min(output.v);
        }
        r.max_abs_m_x = r.max_abs_m_x.max(a.m_x_am2.abs());
    }

    /// One row of flight_status.csv (with the estimator's columns when it runs).
    fn write_step_record(&mut self, a: &StepAnswer<Instant>) -> std::io::Result<()> {
        let Some(out) = self.step_log.as_mut() else {
            return Ok(());
        };
        let rec = StepRecord {
            tick: a.tick,
            t_s: a.t_s,
            m_x_am2: a.m_x_am2,
            output: a.output,
            mode: a.mode,
            faults: a.faults,
            compute_time_s: a.update_s,
            detumbled: a.detumbled,
            estimate: a.estimate,
        };
        if self.cfg.estimator.is_some() {
            writeln!(out, "{}{}", rec.csv_row(), rec.estimator_csv())
        } else {
            writeln!(out, "{}", rec.csv_row())
        }
    }

    async fn send<B: CanBus>(
        &mut self,
        bus: &mut B,
        m: &Message,
        counter: u8,
    ) -> Result<(), FlightError> {
        match bus::send_message::<_, FlightError>(bus, m, counter, |f| self.log_frame(f)).await? {
            Sent::Sent => self.report.frames_sent += 1,
            // Cannot happen for values the node builds (all finite); never send garbage.
            Sent::NotEncoded(e) => self.log(&format!("not sending {}: {e}", m.name())),
            Sent::Dropped(e) => {
                self.report.bus_errors += 1;
                self.log(&format!("send {}: {e} (frame dropped)", m.name()));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sync(tick: u16, time_s: f64) -> Sync {
        Sync {
            tick,
            time_s,
            gyro_follows: true,
            mag_follows: true,
            last: false,
        }
    }

    #[test]
    fn estimator_columns_match_their_header() {
        let mut rec = StepRecord {
            tick: 1,
            t_s: 0.1,
            m_x_am2: 0.0,
            output: Output::default(),
            mode: FlightMode::Init,
            faults: 0,
            compute_time_s: 0.0,
            detumbled: false,
            estimate: None,
        };
        let names: Vec<&str> = ESTIMATOR_CSV_HEADER.split(',').collect();
        let fields = |r: &StepRecord| r.estimator_csv().split(',').skip(1).count();
        assert_eq!(fields(&rec), names.len(), "a step without an estimate");
        rec.estimate = Some(flight_core::estimator::Estimate {
            q_wxyz: [0.5, 0.5, -0.5, 0.5],
            attitude_sigma_rad: 0.5_f64.to_radians(),
            innovation_rad: 2.0_f64.to_radians(),
            ..Default::default()
        });
        let row = rec.estimator_csv();
        let v: Vec<&str> = row.split(',').skip(1).collect();
        assert_eq!(v.len(), names.len());
        let at = |n: &str| v[names.iter().position(|c| *c == n).unwrap()];
        assert_eq!(at("est_qy"), "-0.5");
        let deg = |n: &str| at(n).parse::<f64>().unwrap();
        assert!((deg("est_att_sigma_deg") - 0.5).abs() < 1e-12, "{row}");
        assert!((deg("est_innovation_deg") - 2.0).abs() < 1e-12, "{row}");
    }

    #[test]
    fn a_held_field_turns_opposite_to_the_body() {
        // Body spinning at +0.5 rad/s about z for 1 s: a field along body x is seen turned
        // by -0.5 rad about z.
        let b = turn_with_body([1.0, 0.0, 0.0], [0.0, 0.0, 0.5], 1.0);
        let want = [0.5f64.cos(), -(0.5f64.sin()), 0.0];
        assert!((0..3).all(|i| (b[i] - want[i]).abs() < 1e-15), "{b:?}");
        assert_eq!(
            turn_with_body([1.0, 2.0, 3.0], [0.0; 3], 1.0),
            [1.0, 2.0, 3.0]
        );
    }

    #[test]
    fn a_stray_sync_is_dropped_and_a_restarted_plant_is_followed() {
        let mut t = SyncTrack::default();
        assert_eq!(t.accept(&sync(10, 1.0)), Track::Next);
        assert_eq!(t.accept(&sync(11, 1.1)), Track::Next);
        assert_eq!(
            t.accept(&sync(13, 1.3)),
            Track::Next,
            "a lost sync in between is fine"
        );
        assert_eq!(
            t.accept(&sync(14, 184_806.0)),
            Track::Dropped,
            "time far off"
        );
        assert_eq!(t.accept(&sync(200, 1.4)), Track::Dropped, "tick far off");
        assert_eq!(
            t.accept(&sync(14, 1.4)),
            Track::Next,
            "the real sequence goes on"
        );
        assert_eq!(
            t.accept(&sync(15, 1.4)),
            Track::Dropped,
            "time does not advance"
        );
        // The plant restarts from tick 0: the first sync is dropped, the second continues it
        // and is reported as a new sequence, from where the old one had got to.
        assert_eq!(t.accept(&sync(0, 0.0)), Track::Dropped);
        assert_eq!(t.accept(&sync(1, 0.1)), Track::Resync { from: (14, 1.4) });
        assert_eq!(t.accept(&sync(2, 0.2)), Track::Next);
    }
}

#[cfg(test)]
mod bus_tests {
    //! The node on the virtual bus against a scripted plant.
    use super::*;
    use bus::virtual_bus::{Node, VirtualBus};
    use flight_core::Measurement;
    use protocol::decode;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    async fn send(bus: &mut Node, m: Message, counter: u8) {
        bus.send(&protocol::encode(&m, counter).unwrap())
            .await
            .unwrap();
    }

    /// Sends step `tick` (Sync, Gyro, Mag) and returns the node's DipoleCommand and
    /// FlightStatus for it.
    async fn step(bus: &mut Node, tick: u16, last: bool) -> (DipoleCommand, FlightStatus) {
        let c = (tick & 0x0F) as u8;
        let sync = Sync {
            tick,
            time_s: 0.1 * tick as f64,
            gyro_follows: true,
            mag_follows: true,
            last,
        };
        send(bus, Message::Sync(sync), c).await;
        let gyro = Gyro {
            rate_rad_s: [0.1, 0.05, -0.05],
            saturated: [false; 3],
            fresh: true,
        };
        send(bus, Message::Gyro(gyro), c).await;
        let mag = Mag {
            field_t: [2e-5, -1e-5 + 1e-7 * tick as f64, 3e-5],
            saturated: [false; 3],
            fresh: true,
        };
        send(bus, Message::Mag(mag), c).await;
        let (mut cmd, mut status) = (None, None);
        while cmd.is_none() || status.is_none() {
            let f = bus
                .recv_timeout(Duration::from_secs(5))
                .await
                .unwrap()
                .expect("the node answers every step");
            match decode(&f).unwrap().message {
                Message::DipoleCommand(d) if d.tick == tick => cmd = Some(d),
                Message::FlightStatus(s) if s.tick == tick => status = Some(s),
                _ => {}
            }
        }
        (cmd.unwrap(), status.unwrap())
    }

    /// Silent, but waiting (so that virtual time can fire the node's timeout) until `done`.
    async fn stay_silent(bus: &mut Node, done: tokio::sync::oneshot::Receiver<()>) {
        let wait =
            async { while let Ok(Some(_)) = bus.recv_timeout(Duration::from_secs(3600)).await {} };
        tokio::select! {
            _ = wait => {}
            _ = done => {}
        }
    }

    /// Runs `node` on a virtual-time bus against a plant that sends `steps` steps and then
    /// falls silent; returns the node's result and the wall time it took.
    fn run_against_silent_plant(
        node: &mut FlightNode,
        steps: u16,
    ) -> (Result<FlightReport, FlightError>, Duration) {
        let bus = VirtualBus::with_virtual_time();
        let (mut pb, mut fb) = (bus.connect(), bus.connect());
        let wall = Instant::now();
        let (r, _) = rt().block_on(async {
            let (tx, rx) = tokio::sync::oneshot::channel();
            let flight = async {
                let r = node.run(&mut fb).await;
                let _ = tx.send(());
                r
            };
            let plant = async {
                for tick in 0..steps {
                    step(&mut pb, tick, false).await;
                }
                stay_silent(&mut pb, rx).await;
            };
            tokio::join!(flight, plant)
        });
        (r, wall.elapsed())
    }

    /// Commands 1 A m^2, but refuses every odd sample.
    struct RejectsOdd(u32);

    impl Controller for RejectsOdd {
        fn update(&mut self, _: &Measurement) -> Output {
            self.0 += 1;
            if self.0.is_multiple_of(2) {
                Output::REJECTED
            } else {
                Output {
                    m_x_am2: 1.0,
                    ..Output::ZERO
                }
            }
        }
        fn reset(&mut self) {
            self.0 = 0;
        }
    }

    #[test]
    fn a_rejected_sample_is_reported_as_safe_with_sensor_invalid() {
        let cfg = FlightConfig {
            controller: ControllerChoice::Bdot,
            ..FlightConfig::default()
        };
        let bus = VirtualBus::with_virtual_time();
        let (mut pb, mut fb) = (bus.connect(), bus.connect());
        let mut node = FlightNode::new(cfg)
            .with_controller(Box::new(RejectsOdd(0)))
            .quiet(true);
        let (r, answers) = rt().block_on(async {
            let plant = async {
                let mut a = vec![];
                for tick in 0..6 {
                    a.push(step(&mut pb, tick, tick == 5).await);
                }
                a
            };
            tokio::join!(node.run(&mut fb), plant)
        });
        let r = r.unwrap();
        for (k, (cmd, status)) in answers.iter().enumerate() {
            if k % 2 == 1 {
                assert!(!cmd.enable && cmd.m_x_am2 == 0.0, "step {k}: {cmd:?}");
                assert_eq!(status.mode, FlightMode::Safe, "step {k}");
                assert_ne!(status.faults & fault::SENSOR_INVALID, 0, "step {k}");
            } else {
                assert!(cmd.enable && cmd.m_x_am2 == 1.0, "step {k}: {cmd:?}");
                assert_eq!(status.mode, FlightMode::Detumble, "step {k}");
                assert_eq!(status.faults & fault::SENSOR_INVALID, 0, "step {k}");
            }
        }
        assert_eq!(
            (r.rejected_samples, r.safe_steps, r.safe_entries),
            (3, 3, 3)
        );
    }

    /// Commands 1 A m^2 in condition 1, but at the steps of `bad` puts the value given into
    /// one of its reals (0: m_x, 1: v, 2: ||F||).
    struct NonFiniteAt {
        k: usize,
        bad: Vec<(usize, usize, f64)>,
    }

    impl Controller for NonFiniteAt {
        fn update(&mut self, _: &Measurement) -> Output {
            let mut o = Output {
                m_x_am2: 1.0,
                v: 2.0,
                f_norm: 0.5,
                phase: 1,
                residual_evals: 13,
                ..Output::ZERO
            };
            if let Some(&(_, field, x)) = self.bad.iter().find(|b| b.0 == self.k) {
                *[&mut o.m_x_am2, &mut o.v, &mut o.f_norm][field] = x;
            }
            self.k += 1;
            o
        }
        fn reset(&mut self) {
            self.k = 0;
        }
    }

    /// A step log the test can read after the node wrote it.
    #[derive(Clone, Default)]
    struct SharedLog(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl Write for SharedLog {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_non_finite_output_is_a_counted_safe_step_and_the_node_recovers() {
        let bad = vec![
            (2, 2, f64::NAN),
            (3, 1, f64::INFINITY),
            (6, 0, f64::NEG_INFINITY),
        ];
        let is_bad = |k: usize| bad.iter().any(|b| b.0 == k);
        let log = SharedLog::default();
        let bus = VirtualBus::with_virtual_time();
        let (mut pb, mut fb) = (bus.connect(), bus.connect());
        let mut node = FlightNode::new(FlightConfig::default())
            .with_controller(Box::new(NonFiniteAt {
                k: 0,
                bad: bad.clone(),
            }))
            .with_step_log(Box::new(log.clone()))
            .unwrap()
            .quiet(true);
        let (r, answers) = rt().block_on(async {
            let plant = async {
                let mut a = vec![];
                for tick in 0..9 {
                    a.push(step(&mut pb, tick, tick == 8).await);
                }
                a
            };
            tokio::join!(node.run(&mut fb), plant)
        });
        let r = r.unwrap();
        let csv = String::from_utf8(log.0.lock().unwrap().clone()).unwrap();
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len(), 9, "{csv}");
        for (k, ((cmd, status), row)) in answers.iter().zip(&rows).enumerate() {
            let trigger = row.split(',').nth(11).unwrap();
            if is_bad(k) {
                assert!(!cmd.enable && cmd.m_x_am2 == 0.0, "step {k}: {cmd:?}");
                assert_eq!(status.mode, FlightMode::Safe, "step {k}");
                assert_ne!(status.faults & fault::SENSOR_INVALID, 0, "step {k}");
                assert_eq!(trigger, "non_finite", "step {k}: {row}");
            } else {
                assert!(cmd.enable && cmd.m_x_am2 == 1.0, "step {k}: {cmd:?}");
                assert_eq!(status.mode, FlightMode::MpcCondition1, "step {k}");
                assert_eq!(status.faults & fault::SENSOR_INVALID, 0, "step {k}");
                assert_eq!(trigger, "none", "step {k}: {row}");
            }
            // No NaN or inf reaches the log either.
            assert!(!row.contains("NaN") && !row.contains("inf"), "{row}");
        }
        // Steps 2-3 and 6: three counted steps, two entries into safe mode, every answer sent
        // (the MpcStatus of a bad step too: its ||F|| is 0, not a NaN that cannot be encoded).
        assert_eq!(
            (
                r.non_finite_steps,
                r.safe_steps,
                r.safe_entries,
                r.rejected_samples
            ),
            (3, 3, 2, 0)
        );
        assert_eq!(r.recovery_triggers, [0; 7], "not the MPC's own triggers");
        assert_eq!((r.max_f_norm, r.steps), (0.5, 9));
        assert!(r.frames_sent >= 9 * 3, "{}", r.frames_sent);
    }

    #[test]
    fn a_plant_that_goes_silent_ends_the_run_with_an_error() {
        // Default peer timeout (10 s): virtual time fires it at once.
        // The last Sync and the Finished heartbeat are lost: nothing more comes.
        let mut node = FlightNode::new(FlightConfig::default()).quiet(true);
        let (r, wall) = run_against_silent_plant(&mut node, 3);
        let e = r.unwrap_err();
        assert!(
            matches!(e, FlightError::PeerLost { waited_s, tick: 2, .. } if waited_s == 10.0),
            "{e:?}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains("10 s") && msg.contains("flight.peer_timeout_s"),
            "{msg}"
        );
        assert!(wall < Duration::from_secs(5), "virtual time");
        assert_eq!(node.report().steps, 3);
    }

    #[test]
    fn no_plant_at_all_ends_the_run_after_wait_start_s() {
        let mut node = FlightNode::new(FlightConfig::default()).quiet(true);
        let (r, wall) = run_against_silent_plant(&mut node, 0);
        assert!(wall < Duration::from_secs(5), "virtual time");
        let e = r.unwrap_err();
        assert!(
            matches!(e, FlightError::NoPlant { waited_s } if waited_s == 60.0),
            "{e:?}"
        );
        assert!(e.to_string().contains("flight.wait_start_s"), "{e}");
    }

    #[test]
    fn the_peer_timeout_runs_on_the_wall_clock_too() {
        // A bus without virtual time, and a peer that is not even waiting.
        let cfg = FlightConfig {
            peer_timeout_s: 0.3,
            ..FlightConfig::default()
        };
        let bus = VirtualBus::new();
        let (mut pb, mut fb) = (bus.connect(), bus.connect());
        let mut node = FlightNode::new(cfg).quiet(true);
        let wall = Instant::now();
        let r = rt().block_on(async {
            let plant = async {
                step(&mut pb, 0, false).await;
                pb
            };
            let (r, pb) = tokio::join!(node.run(&mut fb), plant);
            drop(pb);
            r
        });
        let waited = wall.elapsed();
        assert!(matches!(r, Err(FlightError::PeerLost { .. })), "{r:?}");
        assert!(
            waited >= Duration::from_millis(300) && waited < Duration::from_secs(3),
            "{waited:?}"
        );
    }
}
