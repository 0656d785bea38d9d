//! The plant as a bus node: opens each control step with a sync frame, publishes the gyro and
//! magnetometer frames, applies the dipole command it receives, and advances the simulation.
//!
//! It assumes nothing about the flight software beyond the protocol: any node that answers a
//! sync with a [`DipoleCommand`] of the same tick drives it (ours, or a real OBC on can0).
//!
//! Timing modes:
//! * lockstep: after publishing step k the plant waits for the command of tick k (or a
//!   wall-clock timeout), then advances. Deterministic, as fast as the loop allows.
//! * real time: steps follow the wall clock (period / speed); the newest command received
//!   during a period whose tick echo is the current tick (or the previous one, answered late,
//!   as long as the current one has not arrived) is applied for the next period, and a step
//!   without its own answer counts as missed.
//!
//! In both modes a command that passed the E2E checker but echoes any other tick is counted
//! (`commands_foreign_tick`) and never applied: the CRC is public and the counter window is
//! +-4, so a foreign node's random frames do pass the checker now and then (about 1 in 8000),
//! and one that computes the CRC passes it often; only the tick echo ties a command to a step.
//!
//! In both modes, once the flight side has sent a frame, a silence longer than the
//! board-silence limit ends the run ([`RunEnd::BoardLost`]): a board that has gone would
//! otherwise cost a command timeout for every remaining step.
//!
//! Where each job is: the step loop and the frames in and out here; the timing modes as the
//! wait for one step's command in `wait.rs`; the sensor samples and their faults in
//! `publish.rs`; the report in `report.rs` (the wall-clock timing of the steps in
//! `step_timing.rs`); rejected commands in `rejected.rs`; the log of
//! the gaps in the commands in `gaps.rs`.

mod declaration;
mod gaps;
mod publish;
mod rejected;
mod report;
mod step_timing;
mod wait;

pub use declaration::{
    Declaration, DeclarationStats, Verdict, DECLARATION_TOLERANCE_S, UNFOUNDED_FACTOR,
};
pub use report::{DetumbleStats, PlantReport};
pub use step_timing::{Percentiles, StepTiming};

use crate::end::{RunEnd, StopFlag};
use crate::simulation::Simulation;
use crate::truth_log::{TruthLog, TruthRow};
use bus::candump;
use bus::{BusError, CanBus, CanFrame, Sent};
use gaps::GapLog;
use protocol::checker::Checker;
use protocol::{fault, Heartbeat, Message, NodeState, PlantHeartbeat};
use rejected::{RejectedCommand, StepAnswers};
use std::io::Write;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use wait::{BoardWatch, CommandTick};

/// How the plant paces its steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// Wait for each step's command, up to `command_timeout` of wall time.
    Lockstep {
        /// Longest wait for a command.
        command_timeout: Duration,
    },
    /// Steps on the wall clock, `speed` times faster than real time.
    Realtime {
        /// Speed factor (1 = real time).
        speed: f64,
    },
}

/// Where the plant's outputs go.
#[derive(Default)]
pub struct Outputs {
    /// Truth CSV.
    pub truth: Option<TruthLog<Box<dyn Write + Send>>>,
    /// Bus log (candump -l format) of every frame the plant sends and receives.
    pub bus_log: Option<candump::Writer<Box<dyn Write + Send>>>,
}

/// Why the plant stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// The bus failed for good.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// A log could not be written.
    #[error("writing a log: {0}")]
    Log(#[from] std::io::Error),
    /// The simulation refused a step.
    #[error("simulation: {0}")]
    Sim(#[from] crate::Error),
}

/// Progress callback: simulated time and true rates, called once per simulated minute and
/// besides whenever [`PROGRESS_WALL_INTERVAL`] of wall time has passed since the last call (so
/// that a run in real time, a simulated minute a wall minute, still moves).
pub type Progress = Box<dyn FnMut(f64, [f64; 3]) + Send>;

/// The longest wall time between two calls of a [`Progress`] callback (checked every step).
pub const PROGRESS_WALL_INTERVAL: Duration = Duration::from_millis(250);

/// The plant node.
pub struct PlantNode {
    sim: Simulation,
    timing: Timing,
    outputs: Outputs,
    checker: Checker,
    epoch_unix_s: f64,
    report: PlantReport,
    hb_counter: u8,
    rejected_flag: bool,
    progress: Option<Progress>,
    quiet: bool,
    stuck_gyro: Option<publish::Reading>,
    stuck_mag: Option<publish::Reading>,
    gaps: GapLog,
    answers: StepAnswers,
    log_sink: Option<LogSink>,
    stop: Option<StopFlag>,
    board: BoardWatch,
}

/// The ids the plant sends itself; any other frame comes from the flight side.
const OWN_IDS: [u16; 4] = [
    protocol::id::SYNC,
    protocol::id::GYRO,
    protocol::id::MAG,
    protocol::id::PLANT_HEARTBEAT,
];

/// Where the node's log lines go instead of stderr (see [`PlantNode::with_log`]).
pub type LogSink = Box<dyn FnMut(&str) + Send>;

impl PlantNode {
    /// A node over `sim`, pacing as `timing`.
    pub fn new(sim: Simulation, timing: Timing, outputs: Outputs) -> Self {
        let epoch_unix_s = sim.scenario().epoch_unix_s().unwrap_or(0.0);
        Self {
            sim,
            timing,
            outputs,
            checker: Checker::default().with_own_ids(&OWN_IDS),
            epoch_unix_s,
            report: PlantReport {
                detumble: DetumbleStats {
                    threshold_rad_s: 0.1f64.to_radians(),
                    ..Default::default()
                },
                ..Default::default()
            },
            hb_counter: 0,
            rejected_flag: false,
            progress: None,
            quiet: false,
            stuck_gyro: None,
            stuck_mag: None,
            gaps: GapLog::default(),
            answers: StepAnswers::default(),
            log_sink: None,
            stop: None,
            board: BoardWatch::new(Some(Duration::from_secs_f64(
                crate::pacing::DEFAULT_BOARD_SILENCE_S,
            ))),
        }
    }

    /// Ends the run ([`RunEnd::BoardLost`]) once the flight side, having sent frames, has
    /// sent none for `limit` of wall time; `None`: never (default
    /// [`crate::pacing::DEFAULT_BOARD_SILENCE_S`]). Checked when a step's wait ends without
    /// its command, so a lockstep command timeout longer than `limit` is still waited out.
    pub fn with_board_silence(mut self, limit: Option<Duration>) -> Self {
        self.board = BoardWatch::new(limit);
        self
    }

    /// Calls `p` about once per simulated minute.
    pub fn with_progress(mut self, p: Progress) -> Self {
        self.progress = Some(p);
        self
    }

    /// Ends the run early, the way its normal end does, once `stop` is requested (checked at
    /// the start of every control step).
    pub fn with_stop(mut self, stop: StopFlag) -> Self {
        self.stop = Some(stop);
        self
    }

    /// No log lines on stderr.
    pub fn quiet(mut self, q: bool) -> Self {
        self.quiet = q;
        self
    }

    /// The simulation (for inspection after a run).
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// Sends the log lines to `sink` (without the `plant: ` prefix) instead of stderr, even
    /// when quiet.
    pub fn with_log(mut self, sink: LogSink) -> Self {
        self.log_sink = Some(sink);
        self
    }

    fn log(&mut self, msg: &str) {
        if let Some(s) = self.log_sink.as_mut() {
            s(msg);
        } else if !self.quiet {
            eprintln!("plant: {msg}");
        }
    }

    fn stamp(&self) -> Duration {
        match self.timing {
            // Simulated time on the scenario's epoch: bus logs repeat bit for bit.
            Timing::Lockstep { .. } => {
                Duration::from_secs_f64((self.epoch_unix_s + self.sim.time_s()).max(0.0))
            }
            Timing::Realtime { .. } => SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap_or_default(),
        }
    }

    async fn send<B: CanBus>(
        &mut self,
        bus: &mut B,
        m: &Message,
        counter: u8,
    ) -> Result<(), PlantError> {
        let stamp = self.stamp();
        let log = &mut self.outputs.bus_log;
        let record = |f: &CanFrame| log.as_mut().map_or(Ok(()), |w| w.write(stamp, f));
        match bus::send_message::<_, PlantError>(bus, m, counter, record).await? {
            Sent::Sent => self.report.frames_sent += 1,
            Sent::NotEncoded(e) => self.log(&format!("not sending {}: {e}", m.name())),
            Sent::Dropped(e) => {
                self.report.bus_errors += 1;
                if self.report.bus_errors <= 3 || self.report.bus_errors.is_multiple_of(100) {
                    self.log(&format!(
                        "send {}: {e} (frame dropped; {} so far)",
                        m.name(),
                        self.report.bus_errors
                    ));
                }
            }
        }
        Ok(())
    }

    /// Handles one received frame in step `k` (tick `tick`); returns the dipole command's
    /// (tick, m_x) if it is one.
    fn receive(
        &mut self,
        frame: &CanFrame,
        tick: u16,
        k: u64,
    ) -> Result<Option<(u16, f64)>, PlantError> {
        self.report.frames_received += 1;
        if !frame.standard_id().is_some_and(|id| OWN_IDS.contains(&id)) {
            self.board.heard();
        }
        let stamp = self.stamp();
        if let Some(w) = self.outputs.bus_log.as_mut() {
            w.write(stamp, frame)?;
        }
        // A command echoing neither this step's tick nor the previous one's is not applied
        // (`command_tick`) and must not become the counter reference either: a foreign node
        // with the public CRC would otherwise get the board's next command rejected.
        let checked = self.checker.check_then(frame, |d| match d.message {
            Message::DipoleCommand(c) => CommandTick::of(c.tick, tick, k) != CommandTick::Foreign,
            _ => true,
        });
        match checked.accepted() {
            Some(d) => match d.message {
                Message::DipoleCommand(c) => {
                    Ok(Some((c.tick, if c.enable { c.m_x_am2 } else { 0.0 })))
                }
                Message::FlightStatus(s) => {
                    // The true rates of the step being answered (logged at its start).
                    let d = &self.report.detumble;
                    let (w, thr) = (d.final_rad_s, d.threshold_rad_s);
                    let t = self.sim.time_s();
                    self.report.declaration.note(t, s.detumbled, w, thr);
                    Ok(None)
                }
                _ => Ok(None),
            },
            None => {
                self.rejected_flag = true;
                if frame.standard_id() == Some(protocol::id::DIPOLE_COMMAND) {
                    self.report.commands_rejected += 1;
                    self.answers.rejected = Some(RejectedCommand::read(frame, &checked));
                    self.answers.rejected_n += 1;
                }
                Ok(None)
            }
        }
    }

    /// Applies the command through the actuator faults, then to the simulation.
    fn command(&mut self, m: f64) {
        let sc = self.sim.scenario();
        let applied = sc
            .faults
            .actuator
            .apply(self.sim.time_s(), m, sc.actuator.m_max_am2);
        self.sim.command_dipole(applied);
    }

    /// Sends the plant's heartbeat (`state`, at `tick`) with its fault bits: the actuator's
    /// watchdog, and whether frames were rejected since the last one.
    async fn heartbeat<B: CanBus>(
        &mut self,
        bus: &mut B,
        state: NodeState,
        tick: u16,
    ) -> Result<(), PlantError> {
        let mut faults = 0;
        if self.sim.actuator_timed_out() {
            faults |= fault::COMMAND_TIMEOUT;
        }
        if std::mem::take(&mut self.rejected_flag) {
            faults |= fault::FRAMES_REJECTED;
        }
        let hb = Heartbeat {
            state,
            faults,
            rejected: self.checker.counts().rejected().min(u16::MAX as u32) as u16,
            tick,
            version: protocol::PROTOCOL_VERSION,
        };
        let c = self.hb_counter;
        self.hb_counter = (c + 1) & 0x0F;
        self.send(bus, &Message::PlantHeartbeat(PlantHeartbeat(hb)), c)
            .await
    }

    /// Logs the true state (`force`: whether due or not); `None`, logging nothing, if it is no
    /// longer finite (the run has diverged: `report.end` says where).
    fn log_truth(&mut self, force: bool) -> Result<Option<TruthRow>, PlantError> {
        let row = self.sim.truth();
        if let Some(quantity) = crate::end::non_finite(&row) {
            self.report.end = RunEnd::Diverged {
                t_s: row.t_s,
                quantity,
            };
            return Ok(None);
        }
        if let Some(t) = self.outputs.truth.as_mut() {
            if force {
                t.write_row(&row)?;
            } else {
                t.log_if_due(&row)?;
            }
        }
        Ok(Some(row))
    }

    /// Runs the scenario to its end on `bus`, or until the stop flag is set or the state
    /// diverges (see [`PlantReport::end`]). If a log or the bus fails, the plant still tells
    /// the other nodes that the run is over (a `Finished` heartbeat, not logged), so that they
    /// do not wait for it, and flushes what it can.
    pub async fn run<B: CanBus>(&mut self, bus: &mut B) -> Result<PlantReport, PlantError> {
        let r = self.run_steps(bus).await;
        if r.is_err() {
            // Best effort: the bus log may be what failed, so this heartbeat is not logged.
            let log = self.outputs.bus_log.take();
            let _ = self
                .heartbeat(
                    bus,
                    NodeState::Finished,
                    (self.report.steps & 0xFFFF) as u16,
                )
                .await;
            self.outputs.bus_log = log;
            if let Some(t) = self.outputs.truth.as_mut() {
                let _ = t.flush();
            }
            if let Some(w) = self.outputs.bus_log.as_mut() {
                let _ = w.flush();
            }
        }
        r
    }

    /// The step loop: each step logs the truth, publishes the samples, waits for the command
    /// as the timing mode says, and advances the simulation.
    async fn run_steps<B: CanBus>(&mut self, bus: &mut B) -> Result<PlantReport, PlantError> {
        let wall = Instant::now();
        let sc = self.sim.scenario().clone();
        let dt = sc.sim.control_period_s;
        let steps = (sc.sim.duration_s / dt + 1e-9).round() as u64;
        let hb_every = (1.0 / dt).round().max(1.0) as u64;
        let progress_every = (60.0 / dt).round().max(1.0) as u64;
        let mut last_progress = Instant::now();
        let mut next_tick_at = Instant::now();
        self.heartbeat(bus, NodeState::Running, 0).await?;
        for k in 0..steps {
            if let Some(signal) = self.stop.as_ref().and_then(StopFlag::requested) {
                self.report.end = RunEnd::Interrupted { signal };
                break;
            }
            let tick = (k & 0xFFFF) as u16;
            let last = k + 1 == steps;
            let Some(row) = self.log_truth(false)? else {
                break;
            };
            self.report.detumble.update(row.t_s, row.w_rad_s);
            if let Some(p) = self.progress.as_mut() {
                if k % progress_every == 0 || last_progress.elapsed() >= PROGRESS_WALL_INTERVAL {
                    last_progress = Instant::now();
                    p(row.t_s, row.w_rad_s);
                }
            }
            let scheduled = matches!(self.timing, Timing::Realtime { .. }).then_some(next_tick_at);
            self.publish(bus, tick, last, scheduled).await?;
            if k % hb_every == 0 && k > 0 {
                self.heartbeat(bus, NodeState::Running, tick).await?;
            }
            match self.timing {
                Timing::Lockstep { command_timeout } => {
                    let answered = self.wait_lockstep(bus, tick, k, command_timeout).await?;
                    self.note_answer(answered, tick, Some(command_timeout));
                }
                Timing::Realtime { speed } => {
                    let period = Duration::from_secs_f64(dt / speed.max(1e-6));
                    let answered = self
                        .wait_realtime(bus, tick, k, &mut next_tick_at, period)
                        .await?;
                    self.note_answer(answered, tick, None);
                }
            }
            // Judged before the step is finished, ended after: the last truth row is then a
            // new one, as after a stop request.
            let lost = self.board.lost().filter(|_| !last);
            if self.sim.actuator_timed_out() {
                self.report.actuator_timeout_steps += 1;
            }
            self.sim.advance(dt)?;
            self.report.steps += 1;
            if let Some(silent) = lost {
                self.report.end = RunEnd::BoardLost {
                    t_s: self.sim.time_s(),
                    silent_s: silent.as_secs_f64(),
                };
                break;
            }
        }
        self.finish(bus, wall).await
    }

    /// Ends a run, whichever way it ended: the gap summary, the last truth row (not after a
    /// divergence: there is no number to write), the `Finished` heartbeat, what the flight
    /// software still says after the last step, then the logs flushed and the report.
    async fn finish<B: CanBus>(
        &mut self,
        bus: &mut B,
        wall: Instant,
    ) -> Result<PlantReport, PlantError> {
        // The steps done: all of them, unless stopped or diverged.
        let done = (self.report.steps & 0xFFFF) as u16;
        if let Some(m) = self.gaps.summary(done, true) {
            self.log(&m);
        }
        if !matches!(self.report.end, RunEnd::Diverged { .. }) {
            if let Some(row) = self.log_truth(true)? {
                self.report.detumble.update(row.t_s, row.w_rad_s);
            }
        }
        if let Some(m) = self.report.end.describe() {
            self.log(&format!("{m} (after {} steps)", self.report.steps));
        }
        self.heartbeat(bus, NodeState::Finished, done).await?;
        // Collect what the flight software still says after the last step (its status frames).
        let drain_until = Instant::now() + Duration::from_millis(20);
        // (No step is open: the tick `done` has no command to follow.)
        while let Some(f) = self.recv_until(bus, drain_until).await? {
            self.receive(&f, done, 0)?;
        }
        if let Some(t) = self.outputs.truth.as_mut() {
            t.flush()?;
        }
        if let Some(w) = self.outputs.bus_log.as_mut() {
            w.flush()?;
        }
        self.report.sim_time_s = self.sim.time_s();
        self.report.checker = *self.checker.counts();
        self.report.wall_time_s = wall.elapsed().as_secs_f64();
        Ok(self.report.clone())
    }
}
