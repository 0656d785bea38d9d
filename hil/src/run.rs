//! One closed-loop run and its summary.

mod eager;

use bus::candump;
use bus::csp::{CspAddrs, Transport, TransportBus};
use bus::faults::{FaultCounts, FaultyBus};
use bus::virtual_bus::VirtualBus;
use flight::{ControllerChoice, FlightConfig, FlightNode, FlightReport};
use plant::end::{RunEnd, StopFlag};
use plant::node::{Outputs, PlantNode, PlantReport, Progress, Timing};
use plant::output::{create_line_log, create_log as create, trim_to_whole_lines, write_or_remove};
use plant::scenario::Scenario;
use plant::simulation::Simulation;
use plant::truth_log::TruthLog;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How to run the loop.
#[derive(Clone)]
pub struct RunOptions {
    /// The scenario (plant side).
    pub scenario: Scenario,
    /// The flight settings.
    pub flight: FlightConfig,
    /// Output folder (created); `None`: no files, summary only.
    pub out_dir: Option<PathBuf>,
    /// Real-time pacing with this speed factor; `None` = lockstep.
    pub realtime_speed: Option<f64>,
    /// SCHED_FIFO priority and locked memory for the stepping thread (real time).
    pub os_realtime: plant::pacing::OsRealtime,
    /// Lockstep: longest wall-clock wait for a command.
    pub command_timeout: Duration,
    /// Print nothing.
    pub quiet: bool,
    /// Show a progress bar (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Also write the flight node's own bus log, `flight_bus.log` (needs `out_dir`).
    pub flight_bus_log: bool,
    /// Ends the run early (status "interrupted") once requested, e.g. by a signal.
    pub stop: Option<StopFlag>,
    /// Native frames (the default) or CSP packets over CFP v1/v2 between the two nodes.
    pub transport: Transport,
    /// The nodes' CSP addresses (with a CSP transport; default plant 2, flight 1).
    pub csp_addrs: CspAddrs,
    /// Show the live terminal dashboard (`crate::monitor`) instead of the progress bar.
    pub monitor: bool,
    /// End the run (`board_lost`) after this much wall time without a frame from the flight
    /// side; `None`: never.
    pub board_silence: Option<Duration>,
}

impl RunOptions {
    /// The paper's case with `controller`, no output files.
    pub fn paper(controller: ControllerChoice) -> Self {
        let flight = FlightConfig {
            controller,
            ..FlightConfig::default()
        };
        Self {
            scenario: Scenario::default(),
            flight,
            out_dir: None,
            realtime_speed: None,
            os_realtime: Default::default(),
            command_timeout: Duration::from_secs(2),
            quiet: true,
            progress: false,
            flight_bus_log: false,
            stop: None,
            transport: Transport::Native,
            csp_addrs: CspAddrs::default(),
            monitor: false,
            board_silence: Some(Duration::from_secs_f64(
                plant::pacing::DEFAULT_BOARD_SILENCE_S,
            )),
        }
    }
}

/// Rates in deg/s, per axis.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Rates {
    /// About x.
    pub x: f64,
    /// About y.
    pub y: f64,
    /// About z.
    pub z: f64,
}

impl From<[f64; 3]> for Rates {
    fn from(w: [f64; 3]) -> Self {
        Self {
            x: w[0].to_degrees(),
            y: w[1].to_degrees(),
            z: w[2].to_degrees(),
        }
    }
}

/// Faults injected by the bus wrappers, per sender.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct FaultsInjected {
    /// On frames the plant sent.
    pub plant: InjectedCounts,
    /// On frames the flight software sent.
    pub flight: InjectedCounts,
}

/// One sender's injected faults.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct InjectedCounts {
    /// Dropped (random and burst).
    pub dropped: u64,
    /// Duplicated.
    pub duplicated: u64,
    /// Corrupted (one bit).
    pub corrupted: u64,
    /// Truncated DLC.
    pub truncated: u64,
    /// Delayed (out of order).
    pub delayed: u64,
}

impl From<FaultCounts> for InjectedCounts {
    fn from(c: FaultCounts) -> Self {
        Self {
            dropped: c.dropped + c.burst_dropped,
            duplicated: c.duplicated,
            corrupted: c.corrupted,
            truncated: c.truncated,
            delayed: c.delayed,
        }
    }
}

impl From<(FaultCounts, FaultCounts)> for FaultsInjected {
    fn from((p, f): (FaultCounts, FaultCounts)) -> Self {
        Self {
            plant: p.into(),
            flight: f.into(),
        }
    }
}

/// The log files of a run folder, cut back to whole lines after a failed run.
pub const LOG_FILES: [&str; 4] = [
    "truth.csv",
    "bus.log",
    "flight_status.csv",
    "flight_bus.log",
];

/// The keys of summary.json that only an MPC run has: a B-dot run writes them as `null`
/// ([`Summary::to_json`]), since no residual, dummy input or recovery exists there.
pub const MPC_ONLY_KEYS: [&str; 8] = [
    "max_f_norm",
    "max_f_norm_no_switch",
    "f_norm_over_1_5_steps",
    "last_f_norm_over_1_5_s",
    "min_v_am2",
    "recoveries",
    "recovery_triggers",
    "max_residual_evals",
];

/// `summary.json` (written with [`Summary::to_json`]; docs/OUTPUTS.md says what each key means).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// How the run ended:
    /// * "complete": it ran to `sim.duration_s`;
    /// * "interrupted": stopped early (SIGINT, SIGTERM); the logs end, in whole lines, at
    ///   `duration_s`, the simulated time reached;
    /// * "diverged": the simulated state (omega, quaternion or position) stopped being finite
    ///   at `duration_s`; the logs hold the last finite state;
    /// * "failed": the run ended with an error (a log could not be written, the bus failed).
    ///   Such a summary.json holds only `status` and `error` (best effort: the disk may be
    ///   full);
    /// * "flight_fault": ran to its end, but the flight software's output was not finite in
    ///   some steps, or it answered no step at all;
    /// * "board_lost": the flight side went silent and the plant ended the run.
    pub status: String,
    /// Why the run did not complete, for people (absent when complete).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status_detail: Option<String>,
    /// Steps in which the flight software's output (m_x, ||F||, v) was not finite: each was
    /// commanded 0 in safe mode, and any makes the status `flight_fault`.
    pub non_finite_steps: u64,
    /// Version of the `hil` tool that wrote the summary (its crate version).
    pub hil_version: String,
    /// Git commit `hil` was built from ("unknown" when built without git).
    pub git_commit: String,
    /// How the run ended, as the plant reported it.
    #[serde(skip)]
    pub end: RunEnd,
    /// The scenario's `sim.duration_s`, s.
    pub planned_duration_s: f64,
    /// "bdot" or "mpc".
    pub controller: String,
    /// Scenario seed.
    pub seed: u64,
    /// Simulated duration reached, s (less than `planned_duration_s` when not complete).
    pub duration_s: f64,
    /// Detumble threshold, deg/s.
    pub threshold_deg_s: f64,
    /// Time at which |w_x| fell and stayed below the threshold, s (null: never).
    pub detumble_x_s: Option<f64>,
    /// Time at which all |w_i| fell and stayed below the threshold, s (null: never).
    pub detumble_all_s: Option<f64>,
    /// The flight software's own detumble decision (FlightStatus `detumbled`) against the
    /// truth: its verdict (`agrees`, `early`, `late`, `never`, `unfounded`, `not_reported`),
    /// when it was made, and the true rates while it was held.
    pub declaration: plant::node::Declaration,
    /// Rates at the end, deg/s.
    pub final_rates_deg_s: Rates,
    /// Peak |w_i|, deg/s.
    pub peak_rates_deg_s: Rates,
    /// Largest ||F||.
    pub max_f_norm: f64,
    /// Largest ||F|| away from weight-switch instants.
    pub max_f_norm_no_switch: f64,
    /// Steps away from switches with ||F|| > 1.5 (the paper's bound).
    pub f_norm_over_1_5_steps: u64,
    /// The last time ||F|| was above 1.5 away from switches, s.
    pub last_f_norm_over_1_5_s: Option<f64>,
    /// Smallest v (MPC).
    pub min_v_am2: f64,
    /// Largest |m_x| commanded.
    pub max_abs_m_x_am2: f64,
    /// MPC recoveries started (a re-solve spread over several updates counts once).
    pub recoveries: u64,
    /// MPC recovery triggers by reason (`non_finite`, `negative_v`, `out_of_bounds`,
    /// `residual`, `gap`, `commanded`); with the recovery off they are counted and ignored.
    pub recovery_triggers: std::collections::BTreeMap<String, u64>,
    /// Most evaluations of the optimality residual F in one update (the per-update budget
    /// bounds it; 0 for B-dot).
    pub max_residual_evals: u16,
    /// Steps in safe mode.
    pub safe_steps: u64,
    /// Steps in which the MPC's gyro was lost and the fallback B-dot ran on the
    /// magnetometer (`flight.gyro_fallback`; 0 for B-dot).
    pub fallback_steps: u64,
    /// Frames sent by the plant and the flight software.
    pub frames_sent: u64,
    /// Frames rejected by either receiver.
    pub frames_rejected: u64,
    /// Commands missing in their step (plant's view).
    pub commands_missed: u64,
    /// Bus faults injected on each node's transmit path.
    pub faults_injected: FaultsInjected,
    /// The plant's receiver verdicts.
    pub plant_checker: protocol::checker::Counts,
    /// The flight software's receiver verdicts.
    pub flight_checker: protocol::checker::Counts,
    /// Entries into safe mode.
    pub safe_entries: u64,
    /// Steps in which the plant's actuator watchdog had zeroed the dipole.
    pub actuator_timeout_steps: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// Real time (`--realtime`): how late each Sync left against its wall-clock schedule, us
    /// (`n`, `median_us`, `p99_us`, `max_us`; null in lockstep).
    pub sync_lateness_us: Option<plant::node::Percentiles>,
    /// From each Sync to the first accepted command of its tick, us (null when none came).
    pub answer_latency_us: Option<plant::node::Percentiles>,
    /// The scenario in full.
    pub scenario: serde_json::Value,
    /// The flight settings in force (`FlightConfig`: controller, node timing, the B-dot and
    /// MPC settings), as structured JSON.
    pub settings: serde_json::Value,
}

/// The run's status word and, when not complete, why: the plant's end first (interrupted,
/// diverged, board lost), then the flight software's health (a run that ran to its end is
/// `flight_fault` if its outputs were not finite or it answered nothing).
fn health(p: &PlantReport, f: &FlightReport) -> (&'static str, Option<String>) {
    if p.end != RunEnd::Complete {
        return (p.end.status(), p.end.describe());
    }
    if f.non_finite_steps > 0 {
        return (
            FLIGHT_FAULT,
            Some(format!(
                "the flight software's output was not finite in {} of {} steps (each commanded 0 in safe mode)",
                f.non_finite_steps, p.steps
            )),
        );
    }
    if p.steps > 0 && p.commands_on_time + p.commands_late == 0 {
        return (
            FLIGHT_FAULT,
            Some(format!(
                "the flight software answered none of the {} steps",
                p.steps
            )),
        );
    }
    ("complete", None)
}

/// The status of a run whose flight software failed while the plant ran to its end.
pub const FLIGHT_FAULT: &str = "flight_fault";

/// The exit status of a `flight_fault` run.
pub const FLIGHT_FAULT_EXIT: u8 = 3;

impl Summary {
    /// The conventional exit status of the run: the plant's end's, or
    /// [`FLIGHT_FAULT_EXIT`] for a `flight_fault` run.
    pub fn exit_code(&self) -> u8 {
        if self.status == FLIGHT_FAULT {
            FLIGHT_FAULT_EXIT
        } else {
            self.end.exit_code()
        }
    }

    /// Builds the summary from the two reports.
    pub fn from_reports(opts: &RunOptions, p: &PlantReport, f: &FlightReport) -> Self {
        let d = &p.detumble;
        Self {
            status: health(p, f).0.into(),
            status_detail: health(p, f).1,
            non_finite_steps: f.non_finite_steps,
            hil_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: env!("HIL_GIT_COMMIT").into(),
            end: p.end.clone(),
            planned_duration_s: opts.scenario.sim.duration_s,
            controller: match opts.flight.controller {
                ControllerChoice::Bdot => "bdot".into(),
                ControllerChoice::Mpc => "mpc".into(),
            },
            seed: opts.scenario.sim.seed,
            duration_s: p.sim_time_s,
            threshold_deg_s: d.threshold_rad_s.to_degrees(),
            detumble_x_s: d.x_below_since_s,
            detumble_all_s: d.all_below_since_s,
            declaration: p.declaration(),
            final_rates_deg_s: d.final_rad_s.into(),
            peak_rates_deg_s: d.peak_rad_s.into(),
            max_f_norm: f.max_f_norm,
            max_f_norm_no_switch: f.max_f_norm_no_switch,
            f_norm_over_1_5_steps: f.f_norm_over_bound_steps,
            last_f_norm_over_1_5_s: f.last_f_norm_over_bound_s,
            min_v_am2: f.min_v,
            max_abs_m_x_am2: f.max_abs_m_x,
            recoveries: f.recoveries,
            recovery_triggers: (1..f.recovery_triggers.len())
                .map(|k| {
                    let name = flight_core::mpc::RecoveryReason::from_code(k as u8).name();
                    (name.to_string(), f.recovery_triggers[k])
                })
                .collect(),
            max_residual_evals: f.max_residual_evals,
            safe_steps: f.safe_steps,
            fallback_steps: f.fallback_steps,
            frames_sent: p.frames_sent + f.frames_sent,
            frames_rejected: (p.checker.rejected() + f.checker.rejected()) as u64,
            commands_missed: p.commands_missed,
            faults_injected: FaultsInjected::default(),
            plant_checker: p.checker,
            flight_checker: f.checker,
            safe_entries: f.safe_entries,
            actuator_timeout_steps: p.actuator_timeout_steps,
            wall_time_s: p.wall_time_s,
            realtime_factor: if p.wall_time_s > 0.0 {
                p.sim_time_s / p.wall_time_s
            } else {
                0.0
            },
            sync_lateness_us: p.timing.sync_lateness(),
            answer_latency_us: p.timing.answer_latency(),
            scenario: serde_json::to_value(&opts.scenario).unwrap_or(serde_json::Value::Null),
            settings: serde_json::to_value(&opts.flight).unwrap_or(serde_json::Value::Null),
        }
    }

    /// The contents of summary.json: every field, with the [`MPC_ONLY_KEYS`] `null` in a
    /// B-dot run (where they do not apply).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if self.controller != "mpc" {
            if let Some(m) = v.as_object_mut() {
                for k in MPC_ONLY_KEYS {
                    if let Some(x) = m.get_mut(k) {
                        *x = serde_json::Value::Null;
                    }
                }
            }
        }
        v
    }

    /// The declaration in a few words: when, and against the truth.
    fn declaration_line(&self) -> String {
        let d = &self.declaration;
        let verdict = d.verdict.name();
        match (d.declared_s, d.minus_truth_s) {
            (Some(t), Some(dt)) => format!(
                "{:.1} min, {:+.1} min from the truth ({verdict})",
                t / 60.0,
                dt / 60.0
            ),
            (Some(t), None) => format!("{:.1} min ({verdict})", t / 60.0),
            (None, _) => format!("not at the end ({verdict})"),
        }
    }

    /// The short table printed at the end of a run.
    pub fn table(&self) -> String {
        let t = |x: Option<f64>| {
            x.map(|s| format!("{:.1} min", s / 60.0))
                .unwrap_or_else(|| "not reached".into())
        };
        let r = |r: &Rates| format!("{:+.4} {:+.4} {:+.4}", r.x, r.y, r.z);
        let mut s = String::new();
        s += &format!("controller           {}\n", self.controller);
        s += &format!(
            "simulated            {:.1} min (seed {})\n",
            self.duration_s / 60.0,
            self.seed
        );
        s += &format!(
            "|w_x| < {} deg/s     {}\n",
            self.threshold_deg_s,
            t(self.detumble_x_s)
        );
        s += &format!(
            "all |w| < {} deg/s   {}\n",
            self.threshold_deg_s,
            t(self.detumble_all_s)
        );
        s += &format!("flight declared      {}\n", self.declaration_line());
        s += &format!("final rates deg/s    {}\n", r(&self.final_rates_deg_s));
        s += &format!("peak |w| deg/s       {}\n", r(&self.peak_rates_deg_s));
        if self.controller == "mpc" {
            s += &format!(
                "max ||F||            {:.3} ({:.3} away from switches)\n",
                self.max_f_norm, self.max_f_norm_no_switch
            );
            if let Some(t) = self.last_f_norm_over_1_5_s {
                s += &format!(
                    "||F|| > 1.5          {} steps, the last at {:.1} min\n",
                    self.f_norm_over_1_5_steps,
                    t / 60.0
                );
            }
            s += &format!("min v                {:.4} A m^2\n", self.min_v_am2);
            s += &format!("recoveries           {}\n", self.recoveries);
        }
        s += &format!("max |m_x|            {:.3} A m^2\n", self.max_abs_m_x_am2);
        s += &format!(
            "frames sent/rejected {} / {}\n",
            self.frames_sent, self.frames_rejected
        );
        s += &format!(
            "wall time            {:.2} s ({:.0}x real time)\n",
            self.wall_time_s, self.realtime_factor
        );
        let us = |p: &plant::node::Percentiles| {
            format!("{} / {} / {} us", p.median_us, p.p99_us, p.max_us)
        };
        if let Some(p) = &self.sync_lateness_us {
            s += &format!("sync lateness        {} (median / p99 / max)\n", us(p));
        }
        if let Some(p) = &self.answer_latency_us {
            s += &format!("answer latency       {} (median / p99 / max)\n", us(p));
        }
        s
    }
}

/// The progress bar (on stderr) and the plant's callback that moves it. Its length is the
/// simulated duration in seconds, so that it moves with every call (a call at least every
/// `PROGRESS_WALL_INTERVAL` of wall time), not only once per simulated minute.
fn progress_bar(opts: &RunOptions) -> Option<(Progress, indicatif::ProgressBar)> {
    if !opts.progress || opts.quiet || opts.monitor {
        return None;
    }
    let total_s = opts.scenario.sim.duration_s;
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(total_s.ceil() as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    pb.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let bar = pb.clone();
    let total_min = total_s / 60.0;
    let callback: Progress = Box::new(move |t, w| {
        pb.set_position(t as u64);
        let d = w.map(f64::to_degrees);
        pb.set_message(format!(
            "{:.1}/{total_min:.1} sim min  w = [{:+.3} {:+.3} {:+.3}] deg/s",
            t / 60.0,
            d[0],
            d[1],
            d[2]
        ));
    });
    Some((callback, bar))
}

/// The plant's logs of a run in `dir` (created if missing): truth.csv and bus.log.
pub(crate) fn plant_outputs(dir: &Path, opts: &RunOptions) -> Result<Outputs, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    Ok(Outputs {
        truth: Some(
            TruthLog::new(
                create_line_log(dir, "truth.csv")?,
                opts.scenario.log.interval_s,
            )
            .map_err(|e| e.to_string())?,
        ),
        bus_log: Some(candump::Writer::new(create(dir, "bus.log")?, "vcan0")),
    })
}

/// Runs plant and flight in this process on the virtual bus and writes the output folder.
///
/// An interrupted or diverged run is not an error: its summary says so (`Summary::status`).
/// An error (a log that cannot be written, a failed bus) ends both nodes; the logs are then
/// cut back to whole lines and summary.json says "failed" with the error (both best effort).
pub fn run_in_process(opts: &RunOptions) -> Result<Summary, String> {
    let r = run_nodes(opts);
    if let (Err(e), Some(dir)) = (&r, &opts.out_dir) {
        // The nodes and their writers are gone by now: nothing is written after this.
        for f in LOG_FILES {
            let _ = trim_to_whole_lines(&dir.join(f));
        }
        let failed = serde_json::json!({ "status": "failed", "error": e });
        write_or_remove(&dir.join("summary.json"), &format!("{failed:#}\n"));
    }
    r
}

fn run_nodes(opts: &RunOptions) -> Result<Summary, String> {
    let (mut plant, mut flight, bar) = make_nodes(opts)?;
    // Also set when the flight node fails, so that the plant ends the run rather than going on
    // without answers.
    let stop = opts.stop.clone().unwrap_or_default();
    plant = plant.with_stop(stop.clone());
    // Both nodes run on this thread (the runtime below is current-thread).
    opts.os_realtime.apply()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let wall = Instant::now();
    let (p, f, injected) = rt.block_on(run_on_bus(opts, &mut plant, &mut flight, &stop))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    // The plant's error first: it usually causes the flight node's.
    let mut p = p?;
    let f = f?;
    p.wall_time_s = wall.elapsed().as_secs_f64();
    let mut summary = Summary::from_reports(opts, &p, &f);
    summary.faults_injected = FaultsInjected::from(injected);
    if let Some(dir) = &opts.out_dir {
        drop(flight); // flushes flight_status.csv
        let json = serde_json::to_string_pretty(&summary.to_json()).map_err(|e| e.to_string())?;
        let path = dir.join("summary.json");
        std::fs::write(&path, json + "\n")
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(summary)
}

/// The two nodes of a run with their logs in the output folder, and the progress bar.
fn make_nodes(
    opts: &RunOptions,
) -> Result<(PlantNode, FlightNode, Option<indicatif::ProgressBar>), String> {
    let sim = Simulation::new(&opts.scenario).map_err(|e| e.to_string())?;
    let mut outputs = Outputs::default();
    // Under the monitor, log lines on stderr would tear its screen.
    let quiet_nodes = opts.quiet || opts.monitor;
    let mut flight = FlightNode::new(opts.flight.clone())
        .quiet(quiet_nodes)
        .report_compute_time(opts.realtime_speed.is_some());
    if let Some(dir) = &opts.out_dir {
        outputs = plant_outputs(dir, opts)?;
        flight = flight
            .with_step_log(create(dir, "flight_status.csv")?)
            .map_err(|e| e.to_string())?;
        if opts.flight_bus_log {
            let lockstep = opts.realtime_speed.is_none();
            flight = flight.with_bus_log(create(dir, "flight_bus.log")?, "vcan0", lockstep);
        }
    }
    let timing = match opts.realtime_speed {
        Some(speed) => Timing::Realtime { speed },
        None => Timing::Lockstep {
            command_timeout: opts.command_timeout,
        },
    };
    let mut plant = PlantNode::new(sim, timing, outputs)
        .quiet(quiet_nodes)
        .with_board_silence(opts.board_silence);
    let mut bar = None;
    if let Some((p, b)) = progress_bar(opts) {
        plant = plant.with_progress(p);
        bar = Some(b);
    }
    Ok((plant, flight, bar))
}

/// What the two nodes reported, and the faults each transmit path injected.
type NodeResults = (
    Result<PlantReport, String>,
    Result<FlightReport, String>,
    (bus::faults::FaultCounts, bus::faults::FaultCounts),
);

/// Both nodes on one virtual bus (each behind its fault injector and transport), with the
/// monitor listening when asked, until both have ended.
async fn run_on_bus(
    opts: &RunOptions,
    plant: &mut PlantNode,
    flight: &mut FlightNode,
    stop: &StopFlag,
) -> Result<NodeResults, String> {
    // Lockstep runs on virtual time: a lost frame costs no wall time and the run does not
    // depend on the machine's speed.
    let bus = if opts.realtime_speed.is_some() {
        VirtualBus::new()
    } else {
        VirtualBus::with_virtual_time()
    };
    // Bus faults on each node's transmit path, with separate seeded streams; under CSP they
    // hit the CFP frames on the wire.
    let spec_p = opts.scenario.faults.bus_spec(0)?;
    let spec_f = opts.scenario.faults.bus_spec(1)?;
    let mut pb = TransportBus::new(FaultyBus::new(bus.connect(), spec_p), opts.transport, |v| {
        opts.csp_addrs.plant(v)
    })?;
    let mut fb = TransportBus::new(FaultyBus::new(bus.connect(), spec_f), opts.transport, |v| {
        opts.csp_addrs.flight(v)
    })?;
    // The monitor only listens: the run is the same with it (under CSP it sees the CFP
    // frames of the wire, not native ones).
    let monitor_node = opts.monitor.then(|| bus.connect());
    let nodes = eager::Eager::new(both_nodes(plant, flight, &mut pb, &mut fb, stop));
    let (p, f) = match monitor_node {
        None => nodes.await,
        Some(mut node) => {
            tokio::pin!(nodes);
            let stop = stop.clone();
            // Owns the node: when the monitor ends, it leaves the bus (a node nobody reads
            // would queue every frame and stop virtual time).
            // Under CSP the monitor decodes the CFP frames back to native ones.
            let csp = crate::monitor::sniffer(opts.transport, opts.csp_addrs)?;
            let watch = async move {
                let name = "in-process run";
                crate::monitor::watch(&mut node, name, Some(stop), Duration::from_secs(1), csp)
                    .await
            };
            tokio::select! {
                r = &mut nodes => r,
                w = watch => {
                    // The monitor ended (the plant's last step, or it failed): the run
                    // goes on to its end without it.
                    if let Err(e) = w {
                        eprintln!("hil: {e}");
                    }
                    nodes.await
                }
            }
        }
    };
    let p = p.map_err(|e| format!("the plant node failed: {e}"));
    if !opts.quiet {
        print_csp_counts(opts, &pb, &fb);
    }
    Ok((p, f, (pb.inner().counts(), fb.inner().counts())))
}

/// The plant and the flight node until both end. Whichever ends first, the other one must
/// end too: a node that waits for ever on a bus nobody else uses any more would hang the run.
async fn both_nodes<B: bus::CanBus>(
    plant: &mut PlantNode,
    flight: &mut FlightNode,
    pb: &mut B,
    fb: &mut B,
    stop: &StopFlag,
) -> (
    Result<PlantReport, plant::node::PlantError>,
    Result<FlightReport, String>,
) {
    let pf = plant.run(pb);
    let ff = flight.run(fb);
    tokio::pin!(pf, ff);
    tokio::select! {
        p = &mut pf => {
            // The plant's `Finished` heartbeat (also sent after an error) ends the flight
            // node; if it was lost, do not wait for ever.
            let f = match tokio::time::timeout(Duration::from_secs(10), &mut ff).await {
                Ok(f) => f.map_err(|e| format!("the flight node failed: {e}")),
                Err(_) => Err("the flight node did not end after the plant's last step".into()),
            };
            (p, f)
        }
        f = &mut ff => {
            if f.is_err() {
                stop.request(0);
            }
            (pf.await, f.map_err(|e| format!("the flight node failed: {e}")))
        }
    }
}

/// The CSP transports' counters of both nodes, on stderr.
fn print_csp_counts<B: bus::CanBus>(opts: &RunOptions, pb: &TransportBus<B>, fb: &TransportBus<B>) {
    for (node, b) in [("plant", pb), ("flight", fb)] {
        if let Some((s, rx)) = b.csp_counts() {
            eprintln!(
                "{} {node}: sent {} packets in {} frames (refused {}), received {}, refused {}, native frames ignored {}; CFP reassembly: rx_error {}, frame {}, evicted {}",
                opts.transport,
                s.packets_sent,
                s.frames_sent,
                s.send_refused,
                s.packets_received,
                s.packets_rejected,
                s.native_ignored,
                rx.rx_error,
                rx.frame,
                rx.evicted
            );
        }
    }
}
