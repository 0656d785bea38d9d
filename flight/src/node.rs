//! The flight software node: on each sync frame it gathers that step's gyro and magnetometer
//! frames, runs the controller and answers with the dipole command and its status frames.
//!
//! It never trusts a frame blindly: every frame goes through the E2E [`Checker`]; a sensor
//! frame counts for a step only if its counter equals the step's tick modulo 16; a sample older
//! than `max_sample_age_s`, or one the controller screens out, puts the node in safe mode
//! (torquer off, `enable = false`), with a log line on entry and on exit.

use crate::config::{ControllerChoice, FlightConfig};
use bus::{candump, BusError, CanBus, CanFrame, Sent};
use flight_core::{Controller, Measurement, Output};
use protocol::checker::Checker;
use protocol::{
    fault, ControllerKind, DipoleCommand, FlightHeartbeat, FlightMode, FlightStatus, Gyro,
    Heartbeat, Mag, Message, MpcStatus, NodeState, Sync,
};
use std::io::Write;
use std::time::{Duration, Instant};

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
}

/// Header of the per-step CSV.
pub const STEP_CSV_HEADER: &str = "tick,t_s,mx_am2,v_am2,f_norm,mode,phase,switched,recovered,gmres_iterations,faults,compute_time_us";

impl StepRecord {
    /// The record as a CSV row matching [`STEP_CSV_HEADER`].
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{:?},{},{},{},{},{},{:.3}",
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
            self.faults,
            self.compute_time_s * 1e6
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
    /// Controller recoveries (MPC re-solves).
    pub recoveries: u64,
    /// Transient bus errors survived.
    pub bus_errors: u64,
    /// Sync frames dropped because they did not fit the step sequence.
    pub implausible_syncs: u64,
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
}

struct OpenStep {
    sync: Sync,
    gyro: Option<Gyro>,
    mag: Option<Mag>,
    opened: Instant,
}

impl OpenStep {
    fn complete(&self) -> bool {
        (!self.sync.gyro_follows || self.gyro.is_some())
            && (!self.sync.mag_follows || self.mag.is_some())
    }
}

/// The flight software node.
pub struct FlightNode {
    cfg: FlightConfig,
    controller: Box<dyn Controller + Send>,
    checker: Checker,
    step_log: Option<Box<dyn Write + Send>>,
    bus_log: Option<BusLog>,
    /// Put the measured compute time in the status frames (off: 0, for bit-reproducible bus logs).
    report_compute_time: bool,
    last_gyro: Option<(f64, Gyro)>,
    last_mag: Option<(f64, Mag)>,
    safe: bool,
    hb_counter: u8,
    next_heartbeat_s: f64,
    last_switch_tick: Option<u64>,
    report: FlightReport,
    rejected_since_report: bool,
    quiet: bool,
    syncs: SyncTrack,
}

/// The flight node's own bus log: every frame it reads (before any check) and sends.
struct BusLog {
    writer: candump::Writer<Box<dyn Write + Send>>,
    /// Stamp with the last Sync's simulated time (reproducible) instead of the wall clock.
    sim_time: bool,
}

/// Plausibility of the step sequence. The CRC-8 and the 4-bit counter let one forged or stray
/// frame in 256 x 16 through; a Sync is also the frame that can end the run, so it must fit the
/// sequence: tick 1..=16 ahead of the last one and simulated time advancing by the same period.
/// A Sync that does not fit is dropped, unless the next one continues it (the plant restarted).
#[derive(Default)]
struct SyncTrack {
    last: Option<(u16, f64)>,
    period: Option<f64>,
    candidate: Option<(u16, f64)>,
}

impl SyncTrack {
    fn fits(&self, from: (u16, f64), s: &Sync) -> bool {
        let d = s.tick.wrapping_sub(from.0);
        let dt = s.time_s - from.1;
        (1..=16).contains(&d)
            && dt > 0.0
            && self
                .period
                .is_none_or(|p| (dt - d as f64 * p).abs() <= 0.5 * p)
    }

    fn accept(&mut self, s: &Sync) -> bool {
        let ok = match self.last {
            None => true,
            Some(last) => self.fits(last, s) || self.candidate.is_some_and(|c| self.fits(c, s)),
        };
        if ok {
            if let Some(last) = self.last.filter(|l| self.fits(*l, s)) {
                let d = s.tick.wrapping_sub(last.0) as f64;
                self.period.get_or_insert((s.time_s - last.1) / d);
            }
            self.last = Some((s.tick, s.time_s));
            self.candidate = None;
        } else {
            self.candidate = Some((s.tick, s.time_s));
        }
        ok
    }
}

impl FlightNode {
    /// A node running `cfg`'s controller.
    pub fn new(cfg: FlightConfig) -> Self {
        let controller = cfg.build_controller();
        Self {
            cfg,
            controller,
            checker: Checker::default().with_own_ids(&[
                protocol::id::DIPOLE_COMMAND,
                protocol::id::FLIGHT_STATUS,
                protocol::id::MPC_STATUS,
                protocol::id::FLIGHT_HEARTBEAT,
            ]),
            step_log: None,
            bus_log: None,
            report_compute_time: true,
            last_gyro: None,
            last_mag: None,
            safe: false,
            hb_counter: 0,
            next_heartbeat_s: 0.0,
            last_switch_tick: None,
            report: FlightReport {
                min_v: f64::INFINITY,
                ..Default::default()
            },
            rejected_since_report: false,
            quiet: false,
            syncs: SyncTrack::default(),
        }
    }

    /// Writes every step to `out` as CSV ([`STEP_CSV_HEADER`]).
    pub fn with_step_log(mut self, mut out: Box<dyn Write + Send>) -> std::io::Result<Self> {
        writeln!(out, "{STEP_CSV_HEADER}")?;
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
        let sim_s = self.syncs.last.map(|(_, t)| t).unwrap_or(0.0);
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
        self.report_compute_time = on;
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
        r.checker = *self.checker.counts();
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
        let mut open: Option<OpenStep> = None;
        loop {
            let received = match &open {
                Some(step) => {
                    let deadline = Duration::from_secs_f64(self.cfg.step_deadline_s)
                        .saturating_sub(step.opened.elapsed());
                    match bus.recv_timeout(deadline).await {
                        Ok(Some(f)) => Ok(f),
                        Err(e) => Err(e),
                        Ok(None) => {
                            // Deadline: answer with what arrived.
                            let step = open.take().expect("open step");
                            if self.finish_step(bus, step).await? {
                                return Ok(self.report());
                            }
                            continue;
                        }
                    }
                }
                None => bus.recv().await,
            };
            let frame = match received {
                Ok(f) => f,
                Err(e) if e.is_transient() => {
                    self.report.bus_errors += 1;
                    self.log(&format!("{e} (continuing)"));
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            self.report.frames_received += 1;
            self.log_frame(&frame)?;
            let checked = self.checker.check(&frame);
            let Some(d) = checked.accepted() else {
                self.rejected_since_report = true;
                continue;
            };
            let counter = d.counter;
            match d.message {
                Message::Sync(s) if !self.syncs.accept(&s) => {
                    self.report.unmatched += 1;
                    self.report.implausible_syncs += 1;
                    if self.report.implausible_syncs <= 3 {
                        self.log(&format!("dropped a Sync that does not fit the step sequence (tick {}, t = {} s)", s.tick, s.time_s));
                    }
                }
                Message::Sync(s) => {
                    if let Some(prev) = open.take() {
                        if self.finish_step(bus, prev).await? {
                            return Ok(self.report());
                        }
                    }
                    let step = OpenStep {
                        sync: s,
                        gyro: None,
                        mag: None,
                        opened: Instant::now(),
                    };
                    open = Some(step);
                }
                Message::Gyro(g) => match open.as_mut() {
                    Some(step) if counter == (step.sync.tick & 0x0F) as u8 => step.gyro = Some(g),
                    _ => self.report.unmatched += 1,
                },
                Message::Mag(m) => match open.as_mut() {
                    Some(step) if counter == (step.sync.tick & 0x0F) as u8 => step.mag = Some(m),
                    _ => self.report.unmatched += 1,
                },
                // The end of the run, but only from a heartbeat whose tick fits the steps seen.
                Message::PlantHeartbeat(hb)
                    if hb.0.state == NodeState::Finished
                        && self
                            .syncs
                            .last
                            .is_none_or(|(t, _)| hb.0.tick.wrapping_sub(t) <= 2) =>
                {
                    self.log("the plant finished the run");
                    if let Some(prev) = open.take() {
                        self.finish_step(bus, prev).await?;
                    }
                    return Ok(self.report());
                }
                // Status frames of other nodes: nothing to act on.
                _ => {}
            }
            if open.as_ref().is_some_and(|s| s.complete()) {
                let step = open.take().expect("open step");
                if self.finish_step(bus, step).await? {
                    return Ok(self.report());
                }
            }
        }
    }

    /// Computes and sends the answer of one step. Returns whether the run ends here.
    async fn finish_step<B: CanBus>(
        &mut self,
        bus: &mut B,
        step: OpenStep,
    ) -> Result<bool, FlightError> {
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
        let age_ok =
            |s: Option<f64>| s.is_some_and(|ts| t - ts <= self.cfg.max_sample_age_s + 1e-9);
        let needs_gyro = self.cfg.controller == ControllerChoice::Mpc;
        if needs_gyro && !age_ok(self.last_gyro.map(|x| x.0)) {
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
            // Clipped values are still used (the sign is right), but reported.
            faults |= fault::SENSOR_INVALID;
        }
        if self.rejected_since_report {
            faults |= fault::FRAMES_REJECTED;
            self.rejected_since_report = false;
        }
        let stale = faults & (fault::GYRO_STALE | fault::MAG_STALE) != 0;
        let mut output = Output::ZERO;
        let mut compute = 0.0;
        let mut valid = !stale;
        if valid {
            let meas = Measurement {
                t_s: t,
                omega_rad_s: self.last_gyro.map(|g| g.1.rate_rad_s).unwrap_or([0.0; 3]),
                b_body_t: self.last_mag.map(|m| m.1.field_t).unwrap_or([0.0; 3]),
            };
            let bdot_held =
                self.cfg.controller == ControllerChoice::Bdot && step.mag.is_some_and(|m| !m.fresh);
            if !bdot_held {
                let start = Instant::now();
                output = self.controller.update(&meas);
                compute = start.elapsed().as_secs_f64();
            }
            if !output.m_x_am2.is_finite() {
                output = Output::ZERO;
                valid = false;
                faults |= fault::SENSOR_INVALID;
            }
        }
        if valid == self.safe {
            if valid {
                self.log(&format!(
                    "t={t:.1} s: sensor data good again, leaving safe mode"
                ));
            } else {
                self.report.safe_entries += 1;
                self.log(&format!(
                    "t={t:.1} s: entering safe mode (torquer off): faults 0x{faults:02X}"
                ));
            }
            self.safe = !valid;
        }
        if output.recovered {
            faults |= fault::SOLVER_RECOVERED;
            self.report.recoveries += 1;
        }
        let mode = if !valid {
            FlightMode::Safe
        } else {
            match (self.cfg.controller, output.phase) {
                (ControllerChoice::Mpc, 1) => FlightMode::MpcCondition1,
                (ControllerChoice::Mpc, 2) => FlightMode::MpcCondition2,
                _ => FlightMode::Detumble,
            }
        };
        let m_x = if valid { output.m_x_am2 } else { 0.0 };
        let counter = (tick & 0x0F) as u8;
        let reported_compute = if self.report_compute_time {
            compute
        } else {
            0.0
        };
        let controller = match self.cfg.controller {
            ControllerChoice::Bdot => ControllerKind::Bdot,
            ControllerChoice::Mpc => ControllerKind::Mpc,
        };
        let mut msgs = vec![
            Message::DipoleCommand(DipoleCommand {
                tick,
                m_x_am2: m_x,
                enable: valid,
                saturated: false,
            }),
            Message::FlightStatus(FlightStatus {
                tick,
                mode,
                controller,
                faults,
                compute_time_s: reported_compute,
                compute_time_saturated: false,
            }),
        ];
        if self.cfg.controller == ControllerChoice::Mpc {
            msgs.push(Message::MpcStatus(MpcStatus {
                f_norm: output.f_norm as f32,
                v_am2: output.v,
                switched: output.switched,
                recovered: output.recovered,
                v_saturated: false,
            }));
        }
        for m in &msgs {
            self.send(bus, m, counter).await?;
        }
        if t + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = t + 1.0;
            let state = if self.safe {
                NodeState::Safe
            } else {
                NodeState::Running
            };
            let hb = Heartbeat {
                state,
                faults,
                rejected: self.checker.counts().rejected().min(u16::MAX as u32) as u16,
                tick,
            };
            let c = self.hb_counter;
            self.hb_counter = (self.hb_counter + 1) & 0x0F;
            self.send(bus, &Message::FlightHeartbeat(FlightHeartbeat(hb)), c)
                .await?;
        }
        // Statistics.
        self.report.steps += 1;
        if !valid {
            self.report.safe_steps += 1;
        }
        let step_no = self.report.steps;
        if output.switched {
            self.last_switch_tick = Some(step_no);
        }
        self.report.max_f_norm = self.report.max_f_norm.max(output.f_norm);
        // The spike of a switch decays over a few steps (zeta dt = 1 per step): exclude 10 steps.
        if self.last_switch_tick.is_none_or(|s| step_no >= s + 10) {
            self.report.max_f_norm_no_switch = self.report.max_f_norm_no_switch.max(output.f_norm);
            if output.f_norm > F_NORM_PAPER_BOUND {
                self.report.f_norm_over_bound_steps += 1;
                self.report.last_f_norm_over_bound_s = Some(t);
            }
        }
        if valid && self.cfg.controller == ControllerChoice::Mpc {
            self.report.min_v = self.report.min_v.min(output.v);
        }
        self.report.max_abs_m_x = self.report.max_abs_m_x.max(m_x.abs());
        let rec = StepRecord {
            tick,
            t_s: t,
            m_x_am2: m_x,
            output,
            mode,
            faults,
            compute_time_s: compute,
        };
        if let Some(out) = self.step_log.as_mut() {
            writeln!(out, "{}", rec.csv_row())?;
        }
        Ok(step.sync.last)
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
    fn a_stray_sync_is_dropped_and_a_restarted_plant_is_followed() {
        let mut t = SyncTrack::default();
        assert!(t.accept(&sync(10, 1.0)));
        assert!(t.accept(&sync(11, 1.1)));
        assert!(t.accept(&sync(13, 1.3)), "a lost sync in between is fine");
        assert!(!t.accept(&sync(14, 184_806.0)), "time far off");
        assert!(!t.accept(&sync(200, 1.4)), "tick far off");
        assert!(t.accept(&sync(14, 1.4)), "the real sequence goes on");
        assert!(!t.accept(&sync(15, 1.4)), "time does not advance");
        // The plant restarts from tick 0: the first sync is dropped, the second continues it.
        assert!(!t.accept(&sync(0, 0.0)));
        assert!(t.accept(&sync(1, 0.1)));
        assert!(t.accept(&sync(2, 0.2)));
    }
}
