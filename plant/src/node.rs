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

use crate::end::{RunEnd, StopFlag};
use crate::simulation::Simulation;
use crate::truth_log::{TruthLog, TruthRow};
use bus::candump;
use bus::{BusError, CanBus, CanFrame, Sent};
use protocol::checker::{Checker, Counts, Verdict};
use protocol::{
    fault, DecodeError, Gyro, Heartbeat, Mag, Message, NodeState, PlantHeartbeat, Sync,
};
use std::io::Write;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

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

/// When the angular rates first fell, and stayed, below a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DetumbleStats {
    /// Threshold, rad/s.
    pub threshold_rad_s: f64,
    /// Start of the current stretch with |w_x| below the threshold, s.
    pub x_below_since_s: Option<f64>,
    /// Start of the current stretch with all |w_i| below the threshold, s.
    pub all_below_since_s: Option<f64>,
    /// Largest |w_i| seen per axis, rad/s.
    pub peak_rad_s: [f64; 3],
    /// Rates at the end, rad/s.
    pub final_rad_s: [f64; 3],
}

impl DetumbleStats {
    fn update(&mut self, t: f64, w: [f64; 3]) {
        for (p, x) in self.peak_rad_s.iter_mut().zip(w) {
            *p = p.max(x.abs());
        }
        self.final_rad_s = w;
        let thr = self.threshold_rad_s;
        self.x_below_since_s = if w[0].abs() < thr {
            self.x_below_since_s.or(Some(t))
        } else {
            None
        };
        self.all_below_since_s = if w.iter().all(|x| x.abs() < thr) {
            self.all_below_since_s.or(Some(t))
        } else {
            None
        };
    }
}

/// What the plant did over a run.
#[derive(Debug, Clone, Default)]
pub struct PlantReport {
    /// Control steps simulated.
    pub steps: u64,
    /// Simulated time at the end, s.
    pub sim_time_s: f64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received (all, before checking).
    pub frames_received: u64,
    /// Verdict counts of the E2E checker.
    pub checker: Counts,
    /// Commands applied in their own step.
    pub commands_on_time: u64,
    /// Commands for the previous tick (real time: applied if the step's own command has not
    /// arrived yet, else ignored; lockstep: ignored).
    pub commands_late: u64,
    /// Commands that passed the checker but echo neither the current nor the previous tick
    /// (a foreign node, or a board echoing the wrong tick): never applied.
    pub commands_foreign_tick: u64,
    /// Steps with no command of their own.
    pub commands_missed: u64,
    /// DipoleCommand frames (id 0x010) the E2E checker rejected (also in `checker`).
    pub commands_rejected: u64,
    /// Steps in which the actuator's watchdog had zeroed the dipole.
    pub actuator_timeout_steps: u64,
    /// Transient bus errors survived.
    pub bus_errors: u64,
    /// Detumble statistics from the true rates.
    pub detumble: DetumbleStats,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// How the run ended (complete, interrupted, diverged).
    pub end: RunEnd,
}

/// The contents of `plant_report.json` (field names are an interface: scripts read them).
#[derive(Debug, Clone, serde::Serialize)]
struct ReportJson {
    /// "complete", "interrupted" or "diverged" ([`RunEnd::status`]).
    status: &'static str,
    /// Why it did not complete, for people (absent when complete).
    #[serde(skip_serializing_if = "Option::is_none")]
    status_detail: Option<String>,
    steps: u64,
    sim_time_s: f64,
    frames_sent: u64,
    frames_received: u64,
    frames_rejected: u32,
    /// The checker's verdicts (`Counts::rejected_by_reason`; keys sorted).
    frames_rejected_by_reason: serde_json::Map<String, serde_json::Value>,
    frames_lost: u32,
    commands_on_time: u64,
    commands_late: u64,
    commands_foreign_tick: u64,
    commands_missed: u64,
    commands_rejected: u64,
    actuator_timeout_steps: u64,
    bus_errors: u64,
    detumble_x_s: Option<f64>,
    detumble_all_s: Option<f64>,
    wall_time_s: f64,
}

impl PlantReport {
    /// `plant_report.json`: one JSON object, with the rejected frames also split by the
    /// checker's verdict (`frames_rejected_by_reason`).
    pub fn to_json(&self) -> String {
        let r = ReportJson {
            status: self.end.status(),
            status_detail: self.end.describe(),
            steps: self.steps,
            sim_time_s: self.sim_time_s,
            frames_sent: self.frames_sent,
            frames_received: self.frames_received,
            frames_rejected: self.checker.rejected(),
            frames_rejected_by_reason: self
                .checker
                .rejected_by_reason()
                .iter()
                .map(|(k, n)| (k.to_string(), (*n).into()))
                .collect(),
            frames_lost: self.checker.lost,
            commands_on_time: self.commands_on_time,
            commands_late: self.commands_late,
            commands_foreign_tick: self.commands_foreign_tick,
            commands_missed: self.commands_missed,
            commands_rejected: self.commands_rejected,
            actuator_timeout_steps: self.actuator_timeout_steps,
            bus_errors: self.bus_errors,
            detumble_x_s: self.detumble.x_below_since_s,
            detumble_all_s: self.detumble.all_below_since_s,
            wall_time_s: self.wall_time_s,
        };
        // Serialising plain numbers and options cannot fail.
        serde_json::to_string(&r).unwrap_or_default() + "\n"
    }
}

/// A DipoleCommand frame the checker rejected, as far as its bytes can be read.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RejectedCommand {
    verdict: Verdict,
    /// Counter nibble of byte 1 (as received: unchecked when the CRC failed).
    counter: Option<u8>,
    /// Tick echo of bytes 2..3 (as received).
    tick: Option<u16>,
    error: Option<DecodeError>,
}

impl RejectedCommand {
    fn read(frame: &CanFrame, checked: &protocol::checker::Checked) -> Self {
        use embedded_can::Frame;
        let d = frame.data();
        let (counter, tick) = match checked.decoded {
            Some(dec) => (
                Some(dec.counter),
                match dec.message {
                    Message::DipoleCommand(c) => Some(c.tick),
                    _ => None,
                },
            ),
            None => (
                d.get(1).map(|b| b & 0x0F),
                (d.len() >= 4).then(|| u16::from_le_bytes([d[2], d[3]])),
            ),
        };
        Self {
            verdict: checked.verdict,
            counter,
            tick,
            error: checked.error,
        }
    }

    /// "DipoleCommand (id 0x010, tick echo 7, counter 7) rejected: WrongSequence (...)".
    fn describe(&self) -> String {
        let opt = |v: Option<String>| v.unwrap_or_else(|| "?".into());
        let why = match self.verdict {
            Verdict::Repeated => {
                "same counter as the last accepted DipoleCommand (a duplicate)".to_string()
            }
            Verdict::WrongSequence => "counter more than 4 ahead of the last accepted DipoleCommand's, or behind it: use counter = tick mod 16".to_string(),
            Verdict::CrcError => match self.error {
                Some(DecodeError::Crc { expected, got, .. }) => format!("byte 0 is 0x{got:02X}, the CRC-8 of the id and bytes 1..7 is 0x{expected:02X}"),
                _ => "CRC mismatch".to_string(),
            },
            Verdict::WrongLength => match self.error {
                Some(DecodeError::WrongLength { len, .. }) => format!("DLC {len}, must be 8"),
                _ => "DLC must be 8".to_string(),
            },
            _ => match self.error {
                Some(DecodeError::InvalidValue { field, .. }) => format!("field {field}: value the protocol does not define (enable = 0 needs m_x = 0; flag bits 6-7 must be 0)"),
                Some(e) => e.to_string(),
                None => "contents not valid".to_string(),
            },
        };
        format!(
            "DipoleCommand (id 0x{:03X}, tick echo {}, counter {}) rejected: {:?} ({why})",
            protocol::id::DIPOLE_COMMAND,
            opt(self.tick.map(|t| t.to_string())),
            opt(self.counter.map(|c| c.to_string())),
            self.verdict,
        )
    }
}

/// What arrived for the current step besides an accepted command of its own tick.
#[derive(Debug, Default)]
struct StepAnswers {
    /// The last rejected DipoleCommand frame, and how many were rejected.
    rejected: Option<RejectedCommand>,
    rejected_n: u32,
    /// The tick echo of the last accepted command for another tick.
    other_tick: Option<u16>,
}

/// Which step an accepted DipoleCommand's tick echo belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CommandTick {
    /// The current step's: applied.
    Current,
    /// The previous step's, late: applied in real time only while the current one is missing.
    Previous,
    /// Any other tick: never applied.
    Foreign,
}

impl CommandTick {
    /// The class of tick echo `t` for step `k` (tick `tick`).
    fn of(t: u16, tick: u16, k: u64) -> Self {
        if t == tick {
            CommandTick::Current
        } else if k > 0 && t == tick.wrapping_sub(1) {
            CommandTick::Previous
        } else {
            CommandTick::Foreign
        }
    }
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
    stuck_gyro: Option<[f64; 3]>,
    stuck_mag: Option<[f64; 3]>,
    gaps: GapLog,
    answers: StepAnswers,
    log_sink: Option<LogSink>,
    stop: Option<StopFlag>,
}

/// Where the node's log lines go instead of stderr (see [`PlantNode::with_log`]).
pub type LogSink = Box<dyn FnMut(&str) + Send>;

/// Gaps in the dipole commands, for the log (the counts are in the report).
#[derive(Debug, Default)]
struct GapLog {
    in_a_row: u64,
    episodes: u64,
    held_episodes: u64,
    held_steps: u64,
    since: Option<Instant>,
}

impl GapLog {
    const VERBOSE_EPISODES: u64 = 10;
    const SUMMARY_EVERY: Duration = Duration::from_secs(5);

    /// The summary of the gaps not told one by one, when one is due (or `force`d).
    fn summary(&mut self, tick: u16, force: bool) -> Option<String> {
        if self.held_steps == 0 {
            return None;
        }
        let since = *self.since.get_or_insert_with(Instant::now);
        if !force && since.elapsed() < Self::SUMMARY_EVERY {
            return None;
        }
        let m = format!(
            "{} more gaps in the commands, {} steps without one, in the last {:.0} s (up to tick {tick}): is the flight software too slow for this control rate?",
            self.held_episodes,
            self.held_steps,
            since.elapsed().as_secs_f64()
        );
        self.held_episodes = 0;
        self.held_steps = 0;
        self.since = Some(Instant::now());
        Some(m)
    }
}

/// Stuck (hold the value at the window's start), spikes and bias steps, re-quantised as the
/// protocol would encode them.
fn apply_sensor_fault(
    f: &crate::faults::SensorFaults,
    t: f64,
    dt: f64,
    v: &mut [f64; 3],
    stuck: &mut Option<[f64; 3]>,
    lsb: f64,
) {
    if f.stuck(t) {
        *v = *stuck.get_or_insert(*v);
    } else {
        *stuck = None;
    }
    let o = f.offset(t, dt);
    if o != [0.0; 3] {
        for (x, d) in v.iter_mut().zip(o) {
            *x = protocol::scale::roundtrip_i16(*x + d, lsb);
        }
    }
}

impl PlantNode {
    /// A node over `sim`, pacing as `timing`.
    pub fn new(sim: Simulation, timing: Timing, outputs: Outputs) -> Self {
        let epoch_unix_s = sim.scenario().epoch_unix_s().unwrap_or(0.0);
        Self {
            sim,
            timing,
            outputs,
            checker: Checker::default().with_own_ids(&[
                protocol::id::SYNC,
                protocol::id::GYRO,
                protocol::id::MAG,
                protocol::id::PLANT_HEARTBEAT,
            ]),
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
        }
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

    async fn publish<B: CanBus>(
        &mut self,
        bus: &mut B,
        tick: u16,
        last: bool,
    ) -> Result<(), PlantError> {
        let t = self.sim.time_s();
        let dt = self.sim.scenario().sim.control_period_s;
        let mut g = self.sim.sample_gyro();
        let mut m = self.sim.sample_mag();
        // Borrowed, not cloned: `self.sim` and the stuck values are separate fields.
        let f = &self.sim.scenario().faults;
        // Sensor faults act on what the sensor reports, before it is encoded.
        apply_sensor_fault(
            &f.gyro,
            t,
            dt,
            &mut g.rate_rad_s,
            &mut self.stuck_gyro,
            protocol::scale::RATE_LSB_RAD_S,
        );
        apply_sensor_fault(
            &f.magnetometer,
            t,
            dt,
            &mut m.field_t,
            &mut self.stuck_mag,
            protocol::scale::FIELD_LSB_T,
        );
        let (gyro_on, mag_on) = (!f.gyro.dead(t), !f.magnetometer.dead(t));
        let counter = (tick & 0x0F) as u8;
        let sync = Sync {
            tick,
            time_s: t,
            gyro_follows: gyro_on,
            mag_follows: mag_on,
            last,
        };
        let gyro = Message::Gyro(Gyro {
            rate_rad_s: g.rate_rad_s,
            saturated: g.saturated,
            fresh: g.fresh,
        });
        let mag = Message::Mag(Mag {
            field_t: m.field_t,
            saturated: m.saturated,
            fresh: m.fresh,
        });
        // Sync first, then the step's samples of the sensors that are alive.
        for (msg, on) in [(Message::Sync(sync), true), (gyro, gyro_on), (mag, mag_on)] {
            if on {
                self.send(bus, &msg, counter).await?;
            }
        }
        Ok(())
    }

    /// Counts a step's answer or its absence, and says so on the first miss, every 10th of a
    /// run of misses, and when answers come back: a silent wait would look like a stall.
    fn note_answer(&mut self, answered: bool, tick: u16, timeout: Option<Duration>) {
        let g = &mut self.gaps;
        if !answered {
            self.report.commands_missed += 1;
            g.in_a_row += 1;
            if g.in_a_row == 1 {
                g.episodes += 1;
            }
        }
        // The first gaps are told one by one; after that (a flight node too slow for the
        // control rate misses every few steps) one summary every few seconds, so the log stays
        // readable. Long outages are still told every 10 steps, or every 100 after that.
        let verbose = g.episodes <= GapLog::VERBOSE_EPISODES;
        let mut msgs = Vec::new();
        if answered {
            if g.in_a_row > 0 && verbose {
                msgs.push(format!(
                    "commands back at tick {tick} after {} missed steps",
                    g.in_a_row
                ));
            }
            g.in_a_row = 0;
        } else {
            if !verbose {
                g.held_steps += 1;
                if g.in_a_row == 1 {
                    g.held_episodes += 1;
                    if g.episodes == GapLog::VERBOSE_EPISODES + 1 {
                        msgs.push(format!(
                            "more than {} gaps in the commands: further ones are summarised every {} s",
                            GapLog::VERBOSE_EPISODES,
                            GapLog::SUMMARY_EVERY.as_secs()
                        ));
                    }
                }
            }
            let every = if verbose { 10 } else { 100 };
            if (verbose && g.in_a_row == 1) || g.in_a_row.is_multiple_of(every) {
                let wait = timeout
                    .map(|t| format!(" within {} ms", t.as_millis()))
                    .unwrap_or_default();
                let a = &self.answers;
                msgs.push(match (a.rejected, a.other_tick) {
                    // The board answered, but the checker dropped its frame: say which and why.
                    (Some(r), _) => format!(
                        "step {tick}: {}{}; no valid DipoleCommand for tick {tick}{wait} ({} in a row)",
                        r.describe(),
                        if a.rejected_n > 1 {
                            format!(" (the last of {} rejected in this step)", a.rejected_n)
                        } else {
                            String::new()
                        },
                        g.in_a_row
                    ),
                    (None, Some(t)) => format!(
                        "no DipoleCommand for tick {tick}{wait} ({} in a row): the last one received echoed tick {t} (late)",
                        g.in_a_row
                    ),
                    (None, None) => format!(
                        "no DipoleCommand for tick {tick}{wait} ({} in a row): is the flight software running?",
                        g.in_a_row
                    ),
                });
            }
        }
        self.answers = StepAnswers::default();
        if let Some(m) = g.summary(tick, false) {
            msgs.push(m);
        }
        for m in msgs {
            self.log(&m);
        }
    }

    /// Classifies the tick echo `t` of an accepted command received in step `k` (tick `tick`)
    /// and counts it if it is not the current one.
    fn command_tick(&mut self, t: u16, tick: u16, k: u64) -> CommandTick {
        let class = CommandTick::of(t, tick, k);
        if class != CommandTick::Current {
            self.answers.other_tick = Some(t);
        }
        match class {
            CommandTick::Current => {}
            CommandTick::Previous => self.report.commands_late += 1,
            CommandTick::Foreign => self.report.commands_foreign_tick += 1,
        }
        class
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

    async fn recv_until<B: CanBus>(
        &mut self,
        bus: &mut B,
        deadline: Instant,
    ) -> Result<Option<CanFrame>, PlantError> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match bus.recv_timeout(left).await {
                Ok(None) => return Ok(None),
                Ok(Some(f)) => return Ok(Some(f)),
                Err(e) if e.is_transient() => {
                    self.report.bus_errors += 1;
                    self.log(&format!("{e} (continuing)"));
                    tokio::time::sleep(Duration::from_millis(50).min(left)).await;
                }
                Err(e) => return Err(e.into()),
            }
        }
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
            self.publish(bus, tick, last).await?;
            if k % hb_every == 0 && k > 0 {
                self.heartbeat(bus, NodeState::Running, tick).await?;
            }
            match self.timing {
                Timing::Lockstep { command_timeout } => {
                    let deadline = Instant::now() + command_timeout;
                    let mut answered = false;
                    while let Some(f) = self.recv_until(bus, deadline).await? {
                        if let Some((t, m)) = self.receive(&f, tick, k)? {
                            // Only this step's own command: a late one is not applied.
                            if self.command_tick(t, tick, k) == CommandTick::Current {
                                self.command(m);
                                self.report.commands_on_time += 1;
                                answered = true;
                                break;
                            }
                        }
                    }
                    self.note_answer(answered, tick, Some(command_timeout));
                }
                Timing::Realtime { speed } => {
                    next_tick_at += Duration::from_secs_f64(dt / speed.max(1e-6));
                    let mut answered = false;
                    while let Some(f) = self.recv_until(bus, next_tick_at).await? {
                        if let Some((t, m)) = self.receive(&f, tick, k)? {
                            // The newest command of this step, or the previous step's answer
                            // arriving late while this step's has not come yet. Anything else
                            // (counted in `command_tick`) is not applied.
                            match self.command_tick(t, tick, k) {
                                CommandTick::Current => {
                                    self.command(m);
                                    if !answered {
                                        self.report.commands_on_time += 1;
                                    }
                                    answered = true;
                                }
                                CommandTick::Previous if !answered => self.command(m),
                                CommandTick::Previous | CommandTick::Foreign => {}
                            }
                        }
                    }
                    self.note_answer(answered, tick, None);
                    if Instant::now() > next_tick_at + Duration::from_secs_f64(dt / speed.max(1e-6))
                    {
                        // Fell more than a period behind (machine too slow for this speed): do
                        // not try to catch up in a burst.
                        next_tick_at = Instant::now();
                    }
                }
            }
            if self.sim.actuator_timed_out() {
                self.report.actuator_timeout_steps += 1;
            }
            self.sim.advance(dt)?;
            self.report.steps += 1;
        }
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

#[cfg(test)]
mod tests {
    use super::GapLog;

    #[test]
    fn gap_summary_tells_the_held_counts_once() {
        let mut g = GapLog {
            held_episodes: 3,
            held_steps: 7,
            ..Default::default()
        };
        // Not due yet: the first call only starts the period.
        assert!(g.summary(5, false).is_none());
        let m = g.summary(5, true).expect("forced summary");
        assert!(m.contains("3 more gaps") && m.contains("7 steps"), "{m}");
        assert!(g.summary(6, true).is_none(), "counts reset after a summary");
    }
}
