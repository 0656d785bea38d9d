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
//!   during a period is applied for the next one, and a step without its own answer counts as
//!   missed.

use crate::simulation::Simulation;
use crate::truth_log::{TruthLog, TruthRow};
use bus::candump;
use bus::{BusError, CanBus, CanFrame, Sent};
use protocol::checker::{Checker, Counts};
use protocol::{fault, Gyro, Heartbeat, Mag, Message, NodeState, PlantHeartbeat, Sync};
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
    /// Commands that arrived for an older tick (real time: applied; lockstep: ignored).
    pub commands_late: u64,
    /// Steps with no command of their own.
    pub commands_missed: u64,
    /// Steps in which the actuator's watchdog had zeroed the dipole.
    pub actuator_timeout_steps: u64,
    /// Transient bus errors survived.
    pub bus_errors: u64,
    /// Detumble statistics from the true rates.
    pub detumble: DetumbleStats,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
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

/// Progress callback: simulated time and true rates, called about once per simulated minute.
pub type Progress = Box<dyn FnMut(f64, [f64; 3]) + Send>;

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
}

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
        }
    }

    /// Calls `p` about once per simulated minute.
    pub fn with_progress(mut self, p: Progress) -> Self {
        self.progress = Some(p);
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

    fn log(&self, msg: &str) {
        if !self.quiet {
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

    /// Handles one received frame; returns the dipole command's (tick, m_x) if it is one.
    fn receive(&mut self, frame: &CanFrame) -> Result<Option<(u16, f64)>, PlantError> {
        self.report.frames_received += 1;
        let stamp = self.stamp();
        if let Some(w) = self.outputs.bus_log.as_mut() {
            w.write(stamp, frame)?;
        }
        let checked = self.checker.check(frame);
        match checked.accepted() {
            Some(d) => match d.message {
                Message::DipoleCommand(c) => {
                    Ok(Some((c.tick, if c.enable { c.m_x_am2 } else { 0.0 })))
                }
                _ => Ok(None),
            },
            None => {
                self.rejected_flag = true;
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
        self.send(bus, &Message::Sync(sync), counter).await?;
        if gyro_on {
            self.send(
                bus,
                &Message::Gyro(Gyro {
                    rate_rad_s: g.rate_rad_s,
                    saturated: g.saturated,
                    fresh: g.fresh,
                }),
                counter,
            )
            .await?;
        }
        if mag_on {
            self.send(
                bus,
                &Message::Mag(Mag {
                    field_t: m.field_t,
                    saturated: m.saturated,
                    fresh: m.fresh,
                }),
                counter,
            )
            .await?;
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
                msgs.push(format!(
                    "no DipoleCommand for tick {tick}{wait} ({} in a row): is the flight software running?",
                    g.in_a_row
                ));
            }
        }
        if let Some(m) = g.summary(tick, false) {
            msgs.push(m);
        }
        for m in msgs {
            self.log(&m);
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

    fn log_truth(&mut self, force: bool) -> Result<TruthRow, PlantError> {
        let row = self.sim.truth();
        if let Some(t) = self.outputs.truth.as_mut() {
            if force {
                t.write_row(&row)?;
            } else {
                t.log_if_due(&row)?;
            }
        }
        Ok(row)
    }

    /// Runs the scenario to its end on `bus`.
    pub async fn run<B: CanBus>(&mut self, bus: &mut B) -> Result<PlantReport, PlantError> {
        let wall = Instant::now();
        let sc = self.sim.scenario().clone();
        let dt = sc.sim.control_period_s;
        let steps = (sc.sim.duration_s / dt + 1e-9).round() as u64;
        let hb_every = (1.0 / dt).round().max(1.0) as u64;
        let progress_every = (60.0 / dt).round().max(1.0) as u64;
        let mut next_tick_at = Instant::now();
        self.heartbeat(bus, NodeState::Running, 0).await?;
        for k in 0..steps {
            let tick = (k & 0xFFFF) as u16;
            let last = k + 1 == steps;
            let row = self.log_truth(false)?;
            self.report.detumble.update(row.t_s, row.w_rad_s);
            if k % progress_every == 0 {
                if let Some(p) = self.progress.as_mut() {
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
                        if let Some((t, m)) = self.receive(&f)? {
                            if t == tick {
                                self.command(m);
                                self.report.commands_on_time += 1;
                                answered = true;
                                break;
                            }
                            self.report.commands_late += 1;
                        }
                    }
                    self.note_answer(answered, tick, Some(command_timeout));
                }
                Timing::Realtime { speed } => {
                    next_tick_at += Duration::from_secs_f64(dt / speed.max(1e-6));
                    let mut answered = false;
                    while let Some(f) = self.recv_until(bus, next_tick_at).await? {
                        if let Some((t, m)) = self.receive(&f)? {
                            self.command(m);
                            if t == tick {
                                self.report.commands_on_time += 1;
                                answered = true;
                            } else {
                                self.report.commands_late += 1;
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
        if let Some(m) = self.gaps.summary((steps & 0xFFFF) as u16, true) {
            self.log(&m);
        }
        let row = self.log_truth(true)?;
        self.report.detumble.update(row.t_s, row.w_rad_s);
        self.heartbeat(bus, NodeState::Finished, (steps & 0xFFFF) as u16)
            .await?;
        // Collect what the flight software still says after the last step (its status frames).
        let drain_until = Instant::now() + Duration::from_millis(20);
        while let Some(f) = self.recv_until(bus, drain_until).await? {
            self.receive(&f)?;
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
