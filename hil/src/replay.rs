//! Record and replay: plays the plant-side frames of a recorded candump log (Sync 0x020,
//! Gyro 0x030, Mag 0x031) into flight software and compares its answers with the commands
//! recorded in the log.
//!
//! # Targets
//!
//! * `--bus virtual`: our [`FlightNode`] in this process, on a [`VirtualBus`], with real
//!   timing (lockstep with a wall-clock timeout, or the log's timing at a speed factor).
//! * `--bus none`: straight into the flight library, no bus, no timers: the fastest regression
//!   test. The replayer itself implements [`CanBus`] and the unchanged [`FlightNode`] pulls the
//!   log's frames from it one by one (its `recv`) and hands back its answers (its `send`). So
//!   the step assembly is the node's own (sync, then the announced gyro and mag frames whose
//!   counter equals `tick & 0xF`), the E2E checker and safe-mode logic are the node's own, and
//!   nothing is re-implemented here. Chosen over driving `flight_core` controllers with
//!   measurements assembled from the log because a second step assembly could silently differ
//!   from the node's. Pull-based delivery is lockstep by construction; answers are never late.
//! * any other name: a SocketCAN interface (`vcan0`, `can0`) with a real OBC or our `flight`
//!   process on it.
//!
//! # Steps and comparison
//!
//! A step of the log is a decodable Sync frame and every line after it up to the next
//! decodable Sync. The played frames of the step go out in log order; the DipoleCommand frames
//! (0x010) recorded in it are the reference. Answers and references are matched to steps by
//! their tick echo, among the last [`WINDOW`] steps (the counter period), so a late answer in
//! the log or from the target still finds its step. A step is then: *matched* (|dm_x| within
//! the tolerance and the same enable flag), *mismatched*, *late* (right value, but after the
//! lockstep timeout or, with the log's timing, after the next sync went out), *missing* (no
//! answer), or *unreferenced* (the log holds no command for it). The run passes when at least
//! one step was compared and none is mismatched, late or missing.
//!
//! # Bad logs
//!
//! Malformed lines, a truncated last line, frames of ids the protocol does not define (and
//! that `--only` does not name), and gaps (a sync whose tick does not follow the previous one,
//! or whose simulated time jumps by more than `--max-gap-s`, or goes backwards) are reported
//! with their line number. `--on-error skip` (default) counts them and goes on (a gap's step
//! is still played); `--on-error stop` ends the replay with an error naming the line. A read
//! error (unreadable file, not UTF-8) always stops. Issues before `--from` are counted but
//! never stop. The log is streamed line by line: memory does not grow with its length.
//!
//! # Loops and windows
//!
//! Each `--loop` iteration re-reads the log from the start. In-process targets get a fresh
//! flight node per iteration (so every iteration must match the log); a SocketCAN target keeps
//! its state, and the `last` flag of the final sync is cleared in all but the final iteration
//! so our `flight` process does not stop early. `--from`/`--to` select whole steps by the time
//! stamp of their sync, relative to the first frame of the log; a window that starts mid-run
//! starts the flight software mid-run, so stateful controllers need not match there. After the
//! playback the replayer sends a PlantHeartbeat(Finished), as the plant does at its end.
//!
//! Output: a short text table, JSON (`--json`), a per-step CSV (`--steps-csv`) and a candump
//! log of the replay session (`--record`: frames played and answers received).

use bus::candump::{self, ReadError, Reader};
use bus::virtual_bus::VirtualBus;
use bus::{AnyBus, BusError, CanBus, CanFrame};
use flight::{ControllerChoice, FlightConfig, FlightNode, FlightReport};
use protocol::{
    decode, encode, ControllerKind, Heartbeat, Message, NodeState, PlantHeartbeat, Sync,
};
use serde::Serialize;
use std::collections::VecDeque;
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Steps an answer or a recorded command can lag behind its sync and still be matched (one
/// period of the 4-bit alive counter).
pub const WINDOW: usize = 16;

/// Issues and problem steps kept in full in the report (all are counted).
pub const KEEP: usize = 100;

/// The ids played by default: the plant's per-step frames.
pub const PLANT_SENSOR_IDS: [u16; 3] = [protocol::id::SYNC, protocol::id::GYRO, protocol::id::MAG];

/// Ids the flight software sends: never played (the replay compares them instead).
pub const FLIGHT_IDS: [u16; 4] = [
    protocol::id::DIPOLE_COMMAND,
    protocol::id::FLIGHT_STATUS,
    protocol::id::MPC_STATUS,
    protocol::id::FLIGHT_HEARTBEAT,
];

/// What to do with a bad line, an unknown id or a gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OnError {
    /// Count it, report it and go on.
    #[default]
    Skip,
    /// End the replay with an error naming the line.
    Stop,
}

/// How frames are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum TimingChoice {
    /// Send a step (a sync and the frames after it), wait for its DipoleCommand or a timeout.
    #[default]
    Lockstep,
    /// The log's time stamps, divided by `--speed`.
    Original,
}

/// `hil replay`: play a recorded candump log's sensor frames into flight software and compare
/// its answers with the recorded commands (exit status non-zero on a mismatch).
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The candump log (`candump -l` format: ours, can-utils' or python-can's), e.g. out/mpc/bus.log.
    pub log: PathBuf,
    /// `virtual`: our flight node in-process on the virtual bus; `none`: straight into the
    /// flight library (no bus, fastest); anything else: a SocketCAN interface (vcan0, can0)
    /// with a real OBC or the `flight` process on it. Default: `virtual`, or the target of --map.
    #[arg(long)]
    pub bus: Option<String>,
    /// Play the frames the log shows on interface LOG onto BUS (`LOG=BUS`, repeatable; all
    /// targets must be the same bus). With a map, frames of unmapped log interfaces are not
    /// played. Note the order: log name first (canplayer writes the target first).
    #[arg(long = "map", value_name = "LOG=BUS", value_parser = parse_map)]
    pub map: Vec<(String, String)>,
    /// Pacing: lockstep (wait for each step's answer) or the log's original timing.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub timing: TimingChoice,
    /// Speed factor of `--timing original` (2 = twice as fast as recorded).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Lockstep: longest wall-clock wait for a step's DipoleCommand, ms.
    #[arg(long, default_value_t = 2000)]
    pub timeout_ms: u64,
    /// Start of the window, s after the log's first frame (whole steps, by their sync).
    #[arg(long)]
    pub from: Option<f64>,
    /// End of the window (exclusive), s after the log's first frame.
    #[arg(long)]
    pub to: Option<f64>,
    /// Play the log this many times.
    #[arg(long = "loop", default_value_t = 1)]
    pub loops: u32,
    /// Play only these ids (hex, comma-separated, e.g. `020,031`); replaces the default set
    /// 020,030,031 (a PlantHeartbeat 700 or a foreign id may be named here too).
    #[arg(long, value_delimiter = ',', value_parser = parse_id)]
    pub only: Vec<u16>,
    /// Do not play these ids (hex, comma-separated).
    #[arg(long, value_delimiter = ',', value_parser = parse_id)]
    pub exclude: Vec<u16>,
    /// On a malformed line, a truncated file, an unknown id or a gap: skip (count, go on) or stop.
    #[arg(long, value_enum, default_value = "skip")]
    pub on_error: OnError,
    /// Largest |m_x(replay) - m_x(log)| that still matches, A m^2 (1 LSB = 1e-6).
    #[arg(long, default_value_t = 1e-6)]
    pub tolerance_am2: f64,
    /// A sync more than this much simulated time after the previous one is a gap, s.
    #[arg(long, default_value_t = 0.15)]
    pub max_gap_s: f64,
    /// Control law of the in-process flight software (default: as recorded in the log's
    /// FlightStatus frames, else mpc).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerChoice>,
    /// Flight settings file (TOML, the [flight] keys at top level) for the in-process flight software.
    #[arg(long)]
    pub flight_settings: Option<PathBuf>,
    /// Scenario file whose [flight] table configures the in-process flight software.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV row per step here.
    #[arg(long)]
    pub steps_csv: Option<PathBuf>,
    /// Record the replay session (frames played and answers received) as a candump log here.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print only the result line (and errors).
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_id(s: &str) -> Result<u16, String> {
    let t = s.trim();
    let h = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(t);
    match u16::from_str_radix(h, 16) {
        Ok(v) if v <= 0x7FF && !h.is_empty() => Ok(v),
        _ => Err(format!("{s:?} is not an 11-bit hex id (e.g. 030 or 0x030)")),
    }
}

fn parse_map(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((a, b)) if !a.trim().is_empty() && !b.trim().is_empty() => {
            Ok((a.trim().to_string(), b.trim().to_string()))
        }
        _ => Err(format!("{s:?}: expected LOG=BUS, e.g. vcan0=can0")),
    }
}

/// Where the frames go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// Our flight node through an in-memory pull bus (no bus, no timers).
    Direct,
    /// Our flight node in-process on the virtual bus.
    Virtual,
    /// A SocketCAN interface.
    SocketCan(String),
}

impl Target {
    /// `none`, `virtual` or an interface name.
    pub fn from_name(name: &str) -> Self {
        match name {
            "none" | "direct" => Target::Direct,
            "virtual" => Target::Virtual,
            other => Target::SocketCan(other.to_string()),
        }
    }

    fn name(&self) -> &str {
        match self {
            Target::Direct => "none",
            Target::Virtual => "virtual",
            Target::SocketCan(n) => n,
        }
    }
}

/// Pacing of a bus target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// Send a step, wait up to `timeout` (wall clock) for its DipoleCommand.
    Lockstep {
        /// Longest wait.
        timeout: Duration,
    },
    /// The log's time stamps divided by `speed`.
    Original {
        /// Speed factor (> 0).
        speed: f64,
    },
}

/// Every setting of a replay (the library side of [`ReplayArgs`]).
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Where the frames go.
    pub target: Target,
    /// Pacing (ignored by [`Target::Direct`]).
    pub timing: Timing,
    /// Log interface -> bus; empty: every interface is played.
    pub map: Vec<(String, String)>,
    /// Window start, s after the first frame.
    pub from_s: f64,
    /// Window end (exclusive), s after the first frame.
    pub to_s: f64,
    /// Iterations (>= 1).
    pub loops: u32,
    /// Ids played.
    pub play_ids: Vec<u16>,
    /// Ids named by `--only`: not reported as unknown even if the protocol does not define them.
    pub explicit_ids: Vec<u16>,
    /// Skip or stop on log issues.
    pub on_error: OnError,
    /// Match tolerance on m_x, A m^2.
    pub tolerance_am2: f64,
    /// Gap threshold between syncs, s of simulated time.
    pub max_gap_s: f64,
    /// Flight settings of an in-process target; `None`: the default settings with the
    /// controller recorded in the log (mpc if none is).
    pub flight: Option<FlightConfig>,
    /// Per-step CSV.
    pub steps_csv: Option<PathBuf>,
    /// Candump log of the session.
    pub record: Option<PathBuf>,
}

impl ReplayOptions {
    /// Lockstep (2 s timeout) into `target`, the whole log once, default ids, skip on errors,
    /// 1 LSB tolerance.
    pub fn new(target: Target) -> Self {
        Self {
            target,
            timing: Timing::Lockstep {
                timeout: Duration::from_secs(2),
            },
            map: Vec::new(),
            from_s: 0.0,
            to_s: f64::INFINITY,
            loops: 1,
            play_ids: PLANT_SENSOR_IDS.to_vec(),
            explicit_ids: Vec::new(),
            on_error: OnError::Skip,
            tolerance_am2: protocol::scale::DIPOLE_LSB_AM2,
            max_gap_s: 0.15,
            flight: None,
            steps_csv: None,
            record: None,
        }
    }

    /// Checks and resolves the command line.
    pub fn from_args(a: &ReplayArgs) -> Result<Self, String> {
        let map_bus = a.map.first().map(|m| m.1.clone());
        if let Some(m) = a.map.iter().find(|m| Some(&m.1) != map_bus.as_ref()) {
            return Err(format!(
                "--map: all targets must be one bus, got {} and {}",
                map_bus.unwrap_or_default(),
                m.1
            ));
        }
        let bus = match (&a.bus, map_bus) {
            (Some(b), Some(m)) if *b != m => {
                return Err(format!("--bus {b} but --map targets {m}"));
            }
            (Some(b), _) => b.clone(),
            (None, Some(m)) => m,
            (None, None) => "virtual".into(),
        };
        let mut o = Self::new(Target::from_name(&bus));
        o.map = a.map.clone();
        o.timing = match a.timing {
            TimingChoice::Lockstep => Timing::Lockstep {
                timeout: Duration::from_millis(a.timeout_ms),
            },
            TimingChoice::Original => {
                if !(a.speed.is_finite() && a.speed > 0.0) {
                    return Err(format!("--speed must be > 0, got {}", a.speed));
                }
                Timing::Original { speed: a.speed }
            }
        };
        o.from_s = a.from.unwrap_or(0.0);
        o.to_s = a.to.unwrap_or(f64::INFINITY);
        if !(o.from_s >= 0.0 && o.to_s > o.from_s) || o.from_s.is_nan() {
            return Err(format!(
                "--from/--to: need 0 <= from < to, got {} and {}",
                o.from_s, o.to_s
            ));
        }
        if a.loops == 0 {
            return Err("--loop must be >= 1".into());
        }
        o.loops = a.loops;
        if let Some(id) = a.only.iter().find(|i| FLIGHT_IDS.contains(i)) {
            return Err(format!(
                "--only {id:03X}: that is a flight-side id; the replay plays the plant side and compares the flight side"
            ));
        }
        if !a.only.is_empty() {
            o.play_ids = a.only.clone();
            o.explicit_ids = a.only.clone();
        }
        o.play_ids.retain(|i| !a.exclude.contains(i));
        o.on_error = a.on_error;
        if !(a.tolerance_am2.is_finite() && a.tolerance_am2 >= 0.0) {
            return Err(format!(
                "--tolerance-am2 must be >= 0, got {}",
                a.tolerance_am2
            ));
        }
        o.tolerance_am2 = a.tolerance_am2;
        if !(a.max_gap_s.is_finite() && a.max_gap_s > 0.0) {
            return Err(format!("--max-gap-s must be > 0, got {}", a.max_gap_s));
        }
        o.max_gap_s = a.max_gap_s;
        let mut flight = match (&a.flight_settings, &a.scenario) {
            (Some(p), _) => Some(FlightConfig::from_path(p).map_err(|e| e.to_string())?),
            (None, Some(p)) => {
                let sc = plant::scenario::Scenario::from_path(p)
                    .map_err(|e| format!("{}: {e}", p.display()))?;
                match &sc.flight {
                    Some(t) => Some(
                        FlightConfig::from_toml_str(
                            &toml::to_string(t).map_err(|e| e.to_string())?,
                        )
                        .map_err(|e| e.to_string())?,
                    ),
                    None => None,
                }
            }
            (None, None) => None,
        };
        if let Some(c) = a.controller {
            flight.get_or_insert_with(FlightConfig::default).controller = c;
        }
        o.flight = flight;
        o.steps_csv = a.steps_csv.clone();
        o.record = a.record.clone();
        Ok(o)
    }
}

/// The kind of a log issue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IssueKind {
    /// Not a candump record.
    Malformed,
    /// The last line ends without a newline and does not parse.
    Truncated,
    /// The file could not be read (always stops).
    ReadError,
    /// An id the protocol does not define (or a 29-bit id).
    UnknownId,
    /// A sync that does not follow the previous one (tick skipped, time jump or backwards).
    Gap,
}

impl fmt::Display for IssueKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IssueKind::Malformed => "malformed line",
            IssueKind::Truncated => "truncated",
            IssueKind::ReadError => "read error",
            IssueKind::UnknownId => "unknown id",
            IssueKind::Gap => "gap",
        })
    }
}

/// One problem of the log, at a line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Issue {
    /// 1-based line number.
    pub line: u64,
    /// What kind.
    pub kind: IssueKind,
    /// Details.
    pub message: String,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}: {}", self.line, self.kind, self.message)
    }
}

/// Issue counts by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct IssueCounts {
    /// Malformed lines.
    pub malformed: u64,
    /// Truncated last line.
    pub truncated: u64,
    /// Read errors.
    pub read_error: u64,
    /// Unknown ids.
    pub unknown_id: u64,
    /// Gaps.
    pub gap: u64,
}

impl IssueCounts {
    /// All issues.
    pub fn total(&self) -> u64 {
        self.malformed + self.truncated + self.read_error + self.unknown_id + self.gap
    }
}

/// Why a replay ended with an error (rather than a pass or fail verdict).
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayError {
    /// `--on-error stop` hit a log issue (or a read error).
    Log(Issue),
    /// A file could not be opened or written.
    Io(String),
    /// The bus failed for good.
    Bus(String),
    /// The in-process flight software failed.
    Flight(String),
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::Log(i) => write!(f, "replay stopped at {i}"),
            ReplayError::Io(e) => write!(f, "{e}"),
            ReplayError::Bus(e) => write!(f, "bus: {e}"),
            ReplayError::Flight(e) => write!(f, "flight software: {e}"),
        }
    }
}

impl std::error::Error for ReplayError {}

/// The verdict on one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    /// Within tolerance, same enable flag, on time.
    Matched,
    /// Off by more than the tolerance, or a different enable flag.
    Mismatched,
    /// The right value, but after the deadline.
    Late,
    /// No answer at all.
    Missing,
    /// Answered, but the log holds no command to compare with.
    Unreferenced,
}

/// One step's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct StepResult {
    /// Iteration (0-based).
    pub iteration: u32,
    /// Line of the step's sync.
    pub line: u64,
    /// Tick.
    pub tick: u16,
    /// Simulated time of the sync, s.
    pub t_s: f64,
    /// Verdict.
    pub status: StepStatus,
    /// m_x the log recorded (0 if disabled), A m^2.
    pub logged_m_x_am2: Option<f64>,
    /// m_x the target answered (0 if disabled), A m^2.
    pub replay_m_x_am2: Option<f64>,
    /// replay - logged, A m^2.
    pub diff_am2: Option<f64>,
    /// The two DipoleCommand frames are identical byte for byte.
    pub identical: bool,
    /// Wall-clock time from sending the sync to receiving the answer, ms.
    pub latency_ms: Option<f64>,
}

/// Latency statistics, ms.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Latency {
    /// Answers measured.
    pub count: u64,
    /// Mean.
    pub mean_ms: f64,
    /// Median (upper edge of its histogram bin, 10 bins per decade).
    pub p50_ms: f64,
    /// 99th percentile (upper edge of its bin).
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

/// What a replay did and found.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The log.
    pub log: String,
    /// Target: `none`, `virtual` or the interface.
    pub bus: String,
    /// `lockstep`, `original xS` or `direct`.
    pub timing: String,
    /// In-process flight software: its controller ("bdot"/"mpc"); null for SocketCAN.
    pub controller: Option<String>,
    /// Whether the controller was taken from the log's FlightStatus frames.
    pub controller_from_log: bool,
    /// Iterations played.
    pub iterations: u32,
    /// Steps played (syncs sent).
    pub steps: u64,
    /// Steps with both an answer and a recorded command.
    pub compared: u64,
    /// Steps whose answer frame equals the recorded one byte for byte.
    pub identical: u64,
    /// Matched steps.
    pub matched: u64,
    /// Mismatched steps.
    pub mismatched: u64,
    /// Late steps (right value).
    pub late: u64,
    /// Steps without an answer.
    pub missing: u64,
    /// Answered steps the log has no command for.
    pub unreferenced: u64,
    /// Answers that matched no open step (duplicates, or too late to match).
    pub unmatched_answers: u64,
    /// Largest |dm_x| over compared steps, A m^2.
    pub max_abs_diff_am2: f64,
    /// Tolerance, A m^2.
    pub tolerance_am2: f64,
    /// Answer latency.
    pub latency: Latency,
    /// Frames sent to the target.
    pub frames_played: u64,
    /// Frames received from the target.
    pub frames_received: u64,
    /// Log lines read (all iterations).
    pub lines_read: u64,
    /// Records not played (other ids, other interfaces, outside the window).
    pub records_not_played: u64,
    /// Played frames that do not decode (CRC, length ...): played as recorded anyway.
    pub undecodable_played: u64,
    /// Recorded DipoleCommands that do not decode (not used as reference).
    pub undecodable_logged: u64,
    /// Log issues by kind.
    pub issue_counts: IssueCounts,
    /// The first issues in full.
    pub issues: Vec<Issue>,
    /// The first problem steps (not matched, not unreferenced) in full.
    pub problems: Vec<StepResult>,
    /// Frames the in-process flight software rejected (its E2E checker).
    pub flight_rejected: u64,
    /// In-process flight nodes started (one per iteration, more if a run ended mid-log).
    pub flight_starts: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Frames played per wall second.
    pub frames_per_s: f64,
    /// The verdict.
    pub pass: bool,
    /// Why it failed (empty on a pass).
    pub reason: String,
}

impl ReplayReport {
    /// The short table printed at the end of a replay.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let ctl = self
            .controller
            .as_ref()
            .map(|c| {
                format!(
                    " (flight in-process: {c}{})",
                    if self.controller_from_log {
                        ", as recorded"
                    } else {
                        ""
                    }
                )
            })
            .unwrap_or_default();
        s += &format!("replay           {} -> {}{ctl}\n", self.log, self.bus);
        s += &format!(
            "timing           {}, {} iteration(s)\n",
            self.timing, self.iterations
        );
        s += &format!(
            "steps            {} (compared {}, identical bytes {})\n",
            self.steps, self.compared, self.identical
        );
        s += &format!(
            "matched          {} (max |dm_x| {:.3e} A m^2, tolerance {:.1e})\n",
            self.matched, self.max_abs_diff_am2, self.tolerance_am2
        );
        s += &format!(
            "mismatched/late/missing  {} / {} / {}\n",
            self.mismatched, self.late, self.missing
        );
        if self.unreferenced + self.unmatched_answers > 0 {
            s += &format!(
                "unreferenced     {} (answers matching no step: {})\n",
                self.unreferenced, self.unmatched_answers
            );
        }
        let l = &self.latency;
        if l.count > 0 {
            s += &format!(
                "latency ms       mean {:.3}, p50 {:.3}, p99 {:.3}, max {:.3}\n",
                l.mean_ms, l.p50_ms, l.p99_ms, l.max_ms
            );
        }
        let c = &self.issue_counts;
        s += &format!(
            "log issues       {} (malformed {}, truncated {}, unknown id {}, gap {}, read {})\n",
            c.total(),
            c.malformed,
            c.truncated,
            c.unknown_id,
            c.gap,
            c.read_error
        );
        for i in self.issues.iter().take(10) {
            s += &format!("  {i}\n");
        }
        if self.issues.len() > 10 || c.total() > self.issues.len() as u64 {
            s += &format!(
                "  ... {} more\n",
                c.total() - self.issues.len().min(10) as u64
            );
        }
        for p in self.problems.iter().take(10) {
            let f = |x: Option<f64>| x.map(|v| format!("{v:+.6}")).unwrap_or("-".into());
            s += &format!(
                "  line {} tick {} t={:.1} s: {:?}: log {} replay {}{}\n",
                p.line,
                p.tick,
                p.t_s,
                p.status,
                f(p.logged_m_x_am2),
                f(p.replay_m_x_am2),
                p.latency_ms
                    .map(|l| format!(" ({l:.1} ms)"))
                    .unwrap_or_default()
            );
        }
        s += &format!(
            "frames           played {}, received {} (flight rejected {})\n",
            self.frames_played, self.frames_received, self.flight_rejected
        );
        s += &format!(
            "speed            {:.2} s wall, {:.0} frames/s\n",
            self.wall_time_s, self.frames_per_s
        );
        s += &format!(
            "result           {}\n",
            if self.pass {
                "PASS".to_string()
            } else {
                format!("FAIL: {}", self.reason)
            }
        );
        s
    }
}

// ---------------------------------------------------------------------------------------------
// Reading the log into steps.

/// A frame to play.
#[derive(Debug, Clone)]
struct Played {
    frame: CanFrame,
    time: Duration,
    is_sync: bool,
}

/// A command recorded in the log.
#[derive(Debug, Clone, Copy)]
struct Cmd {
    tick: u16,
    m_x: f64,
    enable: bool,
    frame: CanFrame,
}

#[derive(Debug, Clone)]
struct Step {
    /// Sync (if played: the step is compared), its line and time.
    sync: Option<(Sync, u64)>,
    frames: Vec<Played>,
    logged: Vec<Cmd>,
}

struct IssueLog {
    counts: IssueCounts,
    first: Vec<Issue>,
    on_error: OnError,
}

impl IssueLog {
    fn report(&mut self, issue: Issue, in_window: bool) -> Result<(), ReplayError> {
        let c = &mut self.counts;
        match issue.kind {
            IssueKind::Malformed => c.malformed += 1,
            IssueKind::Truncated => c.truncated += 1,
            IssueKind::ReadError => c.read_error += 1,
            IssueKind::UnknownId => c.unknown_id += 1,
            IssueKind::Gap => c.gap += 1,
        }
        let stop =
            issue.kind == IssueKind::ReadError || (in_window && self.on_error == OnError::Stop);
        if stop {
            return Err(ReplayError::Log(issue));
        }
        if self.first.len() < KEEP {
            self.first.push(issue);
        }
        Ok(())
    }
}

type Input = Box<dyn BufRead + Send>;

struct Source {
    reader: Reader<Input>,
    first_time: Option<Duration>,
    current: Option<Step>,
    /// The previous sync (tick, time, line), for the gap check.
    prev_sync: Option<(u16, f64)>,
    in_window: bool,
    done: bool,
    strip_last: bool,
}

struct Counters {
    lines: u64,
    not_played: u64,
    undecodable_played: u64,
    undecodable_logged: u64,
}

impl Source {
    fn new(input: Input, strip_last: bool, from_s: f64) -> Self {
        Self {
            reader: Reader::new(input),
            first_time: None,
            current: None,
            prev_sync: None,
            in_window: from_s <= 0.0,
            done: false,
            strip_last,
        }
    }

    /// The next step (or the frames before the first sync), `None` at the end of the log.
    fn next_step(
        &mut self,
        o: &ReplayOptions,
        issues: &mut IssueLog,
        n: &mut Counters,
    ) -> Result<Option<Step>, ReplayError> {
        while !self.done {
            let Some(item) = self.reader.next() else {
                self.done = true;
                break;
            };
            let rec = match item {
                Ok(r) => r,
                Err(e) => {
                    let issue = match e {
                        ReadError::Parse(candump::ParseError::Malformed {
                            line,
                            what,
                            text,
                            ..
                        }) => Issue {
                            line,
                            kind: IssueKind::Malformed,
                            message: format!("{what}: {text:?}"),
                        },
                        ReadError::Truncated { line } => Issue {
                            line,
                            kind: IssueKind::Truncated,
                            message: "the file ends in the middle of a record (truncated log?)"
                                .into(),
                        },
                        ReadError::Io { line, message } => Issue {
                            line,
                            kind: IssueKind::ReadError,
                            message,
                        },
                    };
                    issues.report(issue, self.in_window)?;
                    continue;
                }
            };
            let line = self.reader.line_no();
            let first = *self.first_time.get_or_insert(rec.time);
            let rel = rec.time.saturating_sub(first).as_secs_f64();
            if !o.map.is_empty() && !o.map.iter().any(|m| m.0 == rec.interface) {
                n.not_played += 1;
                continue;
            }
            let id = rec.frame.standard_id();
            let known =
                id.is_some_and(|i| protocol::id::ALL.contains(&i) || o.explicit_ids.contains(&i));
            if !known {
                let what = match id {
                    Some(i) => format!("id 0x{i:03X} is not a frame of the protocol"),
                    None => format!(
                        "29-bit id 0x{:08X} (the protocol uses 11-bit ids)",
                        rec.frame.raw_id()
                    ),
                };
                issues.report(
                    Issue {
                        line,
                        kind: IssueKind::UnknownId,
                        message: what,
                    },
                    self.in_window,
                )?;
                continue;
            }
            let id = id.unwrap_or_default();
            let decoded = decode(&rec.frame);
            let mut frame = rec.frame;
            let mut boundary = None;
            if let Ok(d) = &decoded {
                if let Message::Sync(s) = d.message {
                    boundary = Some(s);
                    if self.strip_last && s.last {
                        let s2 = Sync { last: false, ..s };
                        if let Ok(f) = encode::<CanFrame>(&Message::Sync(s2), d.counter) {
                            frame = f;
                        }
                    }
                }
            }
            if let Some(s) = boundary {
                if rel >= o.to_s {
                    self.done = true;
                    break;
                }
                self.in_window = rel >= o.from_s;
                if self.in_window {
                    if let Some((pt, ptime)) = self.prev_sync {
                        let dt = s.time_s - ptime;
                        let why = if s.tick != pt.wrapping_add(1) {
                            Some(format!(
                                "sync tick {} (t={:.4} s) follows tick {pt} (t={ptime:.4} s)",
                                s.tick, s.time_s
                            ))
                        } else if dt > o.max_gap_s + 1e-9 {
                            Some(format!(
                                "sync tick {} jumps {dt:.4} s of simulated time (more than {} s)",
                                s.tick, o.max_gap_s
                            ))
                        } else if dt < 0.0 {
                            Some(format!(
                                "sync tick {} goes back {:.4} s in simulated time",
                                s.tick, -dt
                            ))
                        } else {
                            None
                        };
                        if let Some(message) = why {
                            self.prev_sync = Some((s.tick, s.time_s));
                            issues.report(
                                Issue {
                                    line,
                                    kind: IssueKind::Gap,
                                    message,
                                },
                                true,
                            )?;
                        }
                    }
                }
                self.prev_sync = Some((s.tick, s.time_s));
                let played = self.in_window && o.play_ids.contains(&id);
                let step = Step {
                    sync: played.then_some((s, line)),
                    frames: Vec::with_capacity(4),
                    logged: Vec::new(),
                };
                let done = if self.in_window {
                    self.current.replace(step)
                } else {
                    self.current.take()
                };
                if played {
                    self.current
                        .as_mut()
                        .expect("just set")
                        .frames
                        .push(Played {
                            frame,
                            time: rec.time,
                            is_sync: true,
                        });
                } else {
                    n.not_played += 1;
                }
                if done.is_some() {
                    return Ok(done);
                }
                continue;
            }
            // Frames before the first sync: the window is judged frame by frame.
            if self.prev_sync.is_none() {
                self.in_window = rel >= o.from_s && rel < o.to_s;
            }
            if !self.in_window {
                n.not_played += 1;
                continue;
            }
            let step = self.current.get_or_insert_with(|| Step {
                sync: None,
                frames: Vec::new(),
                logged: Vec::new(),
            });
            if id == protocol::id::DIPOLE_COMMAND {
                match decoded {
                    Ok(d) => {
                        if let Message::DipoleCommand(c) = d.message {
                            step.logged.push(Cmd {
                                tick: c.tick,
                                m_x: if c.enable { c.m_x_am2 } else { 0.0 },
                                enable: c.enable,
                                frame,
                            });
                        }
                    }
                    Err(_) => n.undecodable_logged += 1,
                }
                n.not_played += 1;
            } else if o.play_ids.contains(&id) {
                if decoded.is_err() {
                    n.undecodable_played += 1;
                }
                step.frames.push(Played {
                    frame,
                    time: rec.time,
                    is_sync: false,
                });
            } else {
                n.not_played += 1;
            }
        }
        Ok(self.current.take())
    }
}

/// Reads the controller kind from the first FlightStatus frames of a log.
pub fn controller_in_log(input: impl BufRead) -> Option<ControllerChoice> {
    for r in Reader::new(input).take(5000).flatten() {
        if let Ok(d) = decode(&r.frame) {
            if let Message::FlightStatus(s) = d.message {
                match s.controller {
                    ControllerKind::Bdot => return Some(ControllerChoice::Bdot),
                    ControllerKind::Mpc => return Some(ControllerChoice::Mpc),
                    _ => {}
                }
            }
        }
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Comparison.

#[derive(Debug, Clone, Copy)]
struct Answer {
    m_x: f64,
    enable: bool,
    frame: CanFrame,
    latency_s: Option<f64>,
    late: bool,
}

struct Pending {
    iteration: u32,
    line: u64,
    tick: u16,
    t_s: f64,
    log_time: Duration,
    sent_at: Option<Instant>,
    closed: bool,
    reference: Option<Cmd>,
    answer: Option<Answer>,
}

/// Histogram of latencies: 10 bins per decade from 1 us.
struct Histogram {
    bins: Vec<u64>,
    count: u64,
    sum: f64,
    max: f64,
}

impl Histogram {
    const BINS: usize = 100;
    fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS],
            count: 0,
            sum: 0.0,
            max: 0.0,
        }
    }
    fn add(&mut self, s: f64) {
        let us = (s * 1e6).max(1.0);
        let k = ((us.log10() * 10.0).floor() as usize).min(Self::BINS - 1);
        self.bins[k] += 1;
        self.count += 1;
        self.sum += s;
        self.max = self.max.max(s);
    }
    fn quantile_ms(&self, q: f64) -> f64 {
        let want = (q * self.count as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (k, &c) in self.bins.iter().enumerate() {
            acc += c;
            if acc >= want {
                return (10f64.powf((k + 1) as f64 / 10.0) * 1e-3).min(self.max * 1e3);
            }
        }
        self.max * 1e3
    }
    fn summary(&self) -> Latency {
        if self.count == 0 {
            return Latency::default();
        }
        Latency {
            count: self.count,
            mean_ms: self.sum / self.count as f64 * 1e3,
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            max_ms: self.max * 1e3,
        }
    }
}

struct Core {
    o: ReplayOptions,
    issues: IssueLog,
    n: Counters,
    pending: VecDeque<Pending>,
    iteration: u32,
    report: ReplayReport,
    latency: Histogram,
    steps_csv: Option<BufWriter<File>>,
    record: Option<candump::Writer<BufWriter<File>>>,
    /// Time stamp for recorded frames in lockstep: the current step's log time.
    stamp: Duration,
    realtime_stamps: bool,
    /// Whether answers can be late (not for the pull bus).
    track_late: bool,
    /// Counter of the next PlantHeartbeat the replayer sends.
    hb_counter: u8,
}

fn create(p: &Path) -> Result<BufWriter<File>, ReplayError> {
    File::create(p)
        .map(|f| BufWriter::with_capacity(1 << 16, f))
        .map_err(|e| ReplayError::Io(format!("cannot create {}: {e}", p.display())))
}

fn wall_now() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

impl Core {
    fn new(o: ReplayOptions, log: String) -> Result<Self, ReplayError> {
        let steps_csv = match &o.steps_csv {
            Some(p) => {
                let mut w = create(p)?;
                writeln!(w, "iteration,line,tick,t_s,status,logged_mx_am2,replay_mx_am2,diff_am2,identical,latency_ms")
                    .map_err(|e| ReplayError::Io(e.to_string()))?;
                Some(w)
            }
            None => None,
        };
        let record = match &o.record {
            Some(p) => Some(candump::Writer::new(create(p)?, o.target.name())),
            None => None,
        };
        let track_late = o.target != Target::Direct;
        let realtime_stamps =
            matches!(o.timing, Timing::Original { .. }) && o.target != Target::Direct;
        let timing = match (&o.target, o.timing) {
            (Target::Direct, _) => "direct (pull, no bus)".to_string(),
            (_, Timing::Lockstep { timeout }) => {
                format!("lockstep, timeout {} ms", timeout.as_millis())
            }
            (_, Timing::Original { speed }) => format!("original x{speed}"),
        };
        let report = ReplayReport {
            log,
            bus: o.target.name().to_string(),
            timing,
            controller: None,
            controller_from_log: false,
            iterations: 0,
            steps: 0,
            compared: 0,
            identical: 0,
            matched: 0,
            mismatched: 0,
            late: 0,
            missing: 0,
            unreferenced: 0,
            unmatched_answers: 0,
            max_abs_diff_am2: 0.0,
            tolerance_am2: o.tolerance_am2,
            latency: Latency::default(),
            frames_played: 0,
            frames_received: 0,
            lines_read: 0,
            records_not_played: 0,
            undecodable_played: 0,
            undecodable_logged: 0,
            issue_counts: IssueCounts::default(),
            issues: Vec::new(),
            problems: Vec::new(),
            flight_rejected: 0,
            flight_starts: 0,
            wall_time_s: 0.0,
            frames_per_s: 0.0,
            pass: false,
            reason: String::new(),
        };
        Ok(Self {
            issues: IssueLog {
                counts: IssueCounts::default(),
                first: Vec::new(),
                on_error: o.on_error,
            },
            o,
            n: Counters {
                lines: 0,
                not_played: 0,
                undecodable_played: 0,
                undecodable_logged: 0,
            },
            pending: VecDeque::with_capacity(WINDOW + 1),
            iteration: 0,
            report,
            latency: Histogram::new(),
            steps_csv,
            record,
            stamp: Duration::ZERO,
            realtime_stamps,
            track_late,
            hb_counter: 0,
        })
    }

    fn next_step(&mut self, src: &mut Source) -> Result<Option<Step>, ReplayError> {
        src.next_step(&self.o, &mut self.issues, &mut self.n)
    }

    /// Registers a step about to be played: a pending comparison if its sync is played, and
    /// the commands the log recorded in it.
    fn open_step(&mut self, step: &Step) -> Result<(), ReplayError> {
        if let Some((s, line)) = step.sync {
            let log_time = step.frames.first().map(|f| f.time).unwrap_or_default();
            self.pending.push_back(Pending {
                iteration: self.iteration,
                line,
                tick: s.tick,
                t_s: s.time_s,
                log_time,
                sent_at: None,
                closed: false,
                reference: None,
                answer: None,
            });
            self.report.steps += 1;
            if self.pending.len() > WINDOW {
                let p = self.pending.pop_front().expect("non-empty");
                self.finalize(p)?;
            }
        }
        for c in &step.logged {
            if let Some(p) = self
                .pending
                .iter_mut()
                .rev()
                .find(|p| p.tick == c.tick && p.reference.is_none())
            {
                p.reference = Some(*c);
            }
        }
        Ok(())
    }

    /// A frame is about to go out.
    fn sending(&mut self, p: &Played) -> Result<(), ReplayError> {
        if !self.realtime_stamps {
            self.stamp = p.time;
        }
        if p.is_sync {
            // The newest pending step is this sync's (open_step ran before); with real timing
            // the earlier steps are now past their deadline.
            if self.track_late {
                for q in self.pending.iter_mut() {
                    q.closed = true;
                }
            }
            if let Some(q) = self.pending.back_mut() {
                q.closed = false;
                q.sent_at = Some(Instant::now());
                if !self.realtime_stamps {
                    self.stamp = q.log_time;
                }
            }
        }
        self.report.frames_played += 1;
        if let Some(w) = self.record.as_mut() {
            let t = if self.realtime_stamps {
                wall_now()
            } else {
                self.stamp
            };
            w.write(t, &p.frame)
                .map_err(|e| ReplayError::Io(format!("--record: {e}")))?;
        }
        Ok(())
    }

    /// A frame came from the target.
    fn received(&mut self, f: &CanFrame) -> Result<(), ReplayError> {
        let now = Instant::now();
        self.report.frames_received += 1;
        if let Some(w) = self.record.as_mut() {
            let t = if self.realtime_stamps {
                wall_now()
            } else {
                self.stamp
            };
            w.write(t, f)
                .map_err(|e| ReplayError::Io(format!("--record: {e}")))?;
        }
        let Ok(d) = decode(f) else { return Ok(()) };
        let Message::DipoleCommand(c) = d.message else {
            return Ok(());
        };
        match self
            .pending
            .iter_mut()
            .rev()
            .find(|p| p.tick == c.tick && p.answer.is_none())
        {
            Some(p) => {
                p.answer = Some(Answer {
                    m_x: if c.enable { c.m_x_am2 } else { 0.0 },
                    enable: c.enable,
                    frame: *f,
                    latency_s: p.sent_at.map(|t| (now - t).as_secs_f64()),
                    late: p.closed,
                });
            }
            None => self.report.unmatched_answers += 1,
        }
        Ok(())
    }

    /// Whether the newest step has its answer.
    fn answered(&self) -> bool {
        self.pending.back().is_none_or(|p| p.answer.is_some())
    }

    /// Marks every step as past its deadline (lockstep timeout).
    fn close_all(&mut self) {
        for p in self.pending.iter_mut() {
            p.closed = true;
        }
    }

    fn finalize(&mut self, p: Pending) -> Result<(), ReplayError> {
        let tol = self.o.tolerance_am2 * (1.0 + 1e-9) + 1e-15;
        let (status, diff, identical) = match (&p.answer, &p.reference) {
            (None, _) => (StepStatus::Missing, None, false),
            (Some(_), None) => (StepStatus::Unreferenced, None, false),
            (Some(a), Some(r)) => {
                let d = a.m_x - r.m_x;
                let ok = d.abs() <= tol && a.enable == r.enable;
                let s = if !ok {
                    StepStatus::Mismatched
                } else if a.late {
                    StepStatus::Late
                } else {
                    StepStatus::Matched
                };
                (s, Some(d), a.frame == r.frame)
            }
        };
        let r = &mut self.report;
        if let Some(a) = &p.answer {
            if let Some(l) = a.latency_s {
                self.latency.add(l);
            }
        }
        if let Some(d) = diff {
            r.compared += 1;
            r.max_abs_diff_am2 = r.max_abs_diff_am2.max(d.abs());
            if identical {
                r.identical += 1;
            }
        }
        match status {
            StepStatus::Matched => r.matched += 1,
            StepStatus::Mismatched => r.mismatched += 1,
            StepStatus::Late => r.late += 1,
            StepStatus::Missing => r.missing += 1,
            StepStatus::Unreferenced => r.unreferenced += 1,
        }
        let keep = !matches!(status, StepStatus::Matched | StepStatus::Unreferenced)
            && r.problems.len() < KEEP;
        if keep || self.steps_csv.is_some() {
            let res = StepResult {
                iteration: p.iteration,
                line: p.line,
                tick: p.tick,
                t_s: p.t_s,
                status,
                logged_m_x_am2: p.reference.map(|c| c.m_x),
                replay_m_x_am2: p.answer.map(|a| a.m_x),
                diff_am2: diff,
                identical,
                latency_ms: p.answer.and_then(|a| a.latency_s).map(|l| l * 1e3),
            };
            if let Some(w) = self.steps_csv.as_mut() {
                let f = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{}",
                    res.iteration,
                    res.line,
                    res.tick,
                    res.t_s,
                    serde_json::to_value(res.status)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default(),
                    f(res.logged_m_x_am2),
                    f(res.replay_m_x_am2),
                    f(res.diff_am2),
                    res.identical as u8,
                    f(res.latency_ms)
                )
                .map_err(|e| ReplayError::Io(format!("--steps-csv: {e}")))?;
            }
            if keep {
                r.problems.push(res);
            }
        }
        Ok(())
    }

    fn finalize_all(&mut self) -> Result<(), ReplayError> {
        while let Some(p) = self.pending.pop_front() {
            self.finalize(p)?;
        }
        Ok(())
    }

    fn finished_heartbeat(&mut self) -> CanFrame {
        let hb = Message::PlantHeartbeat(PlantHeartbeat(Heartbeat {
            state: NodeState::Finished,
            faults: 0,
            rejected: 0,
            tick: self
                .pending
                .back()
                .map(|p| p.tick.wrapping_add(1))
                .unwrap_or(0),
        }));
        let c = self.hb_counter;
        self.hb_counter = (c + 1) & 0x0F;
        encode(&hb, c).expect("a heartbeat always encodes")
    }

    /// Tracks the counter of played PlantHeartbeats so the final one follows them.
    fn note_played(&mut self, p: &Played) {
        if p.frame.standard_id() == Some(protocol::id::PLANT_HEARTBEAT) {
            if let Ok(d) = decode(&p.frame) {
                self.hb_counter = (d.counter + 1) & 0x0F;
            }
        }
    }

    fn finish(mut self, wall: Instant) -> Result<ReplayReport, ReplayError> {
        self.finalize_all()?;
        if let Some(w) = self.steps_csv.as_mut() {
            w.flush().map_err(|e| ReplayError::Io(e.to_string()))?;
        }
        if let Some(w) = self.record.as_mut() {
            w.flush().map_err(|e| ReplayError::Io(e.to_string()))?;
        }
        let mut r = self.report;
        r.latency = self.latency.summary();
        r.lines_read = self.n.lines;
        r.records_not_played = self.n.not_played;
        r.undecodable_played = self.n.undecodable_played;
        r.undecodable_logged = self.n.undecodable_logged;
        r.issue_counts = self.issues.counts;
        r.issues = self.issues.first;
        r.wall_time_s = wall.elapsed().as_secs_f64();
        r.frames_per_s = if r.wall_time_s > 0.0 {
            r.frames_played as f64 / r.wall_time_s
        } else {
            0.0
        };
        let mut why = Vec::new();
        if r.compared == 0 {
            why.push("no step compared (does the log hold DipoleCommand frames?)".to_string());
        }
        for (n, what) in [
            (r.mismatched, "mismatched"),
            (r.late, "late"),
            (r.missing, "missing"),
        ] {
            if n > 0 {
                why.push(format!("{n} {what}"));
            }
        }
        r.pass = why.is_empty();
        r.reason = why.join(", ");
        Ok(r)
    }
}

// ---------------------------------------------------------------------------------------------
// Targets.

/// The in-memory pull bus of [`Target::Direct`]: the flight node's `recv` reads the next
/// played frame of the log, its `send` is compared at once.
struct DirectBus<'a> {
    core: &'a mut Core,
    src: &'a mut Source,
    queue: VecDeque<Played>,
    exhausted: bool,
    finished_sent: bool,
    error: Option<ReplayError>,
}

impl CanBus for DirectBus<'_> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if let Err(e) = self.core.received(frame) {
            self.error.get_or_insert(e);
            return Err(BusError::Closed);
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            if let Some(p) = self.queue.pop_front() {
                self.core.note_played(&p);
                if let Err(e) = self.core.sending(&p) {
                    self.error.get_or_insert(e);
                    return Err(BusError::Closed);
                }
                return Ok(p.frame);
            }
            if self.exhausted {
                if !self.finished_sent {
                    self.finished_sent = true;
                    return Ok(self.core.finished_heartbeat());
                }
                return Err(BusError::Closed);
            }
            if !self.pull() {
                return Err(BusError::Closed);
            }
        }
    }

    fn interface(&self) -> &str {
        "direct"
    }
}

impl DirectBus<'_> {
    /// Reads the next step into the queue; false on a stopping error.
    fn pull(&mut self) -> bool {
        match self.core.next_step(self.src) {
            Ok(Some(step)) => {
                if let Err(e) = self.core.open_step(&step) {
                    self.error.get_or_insert(e);
                    return false;
                }
                self.queue.extend(step.frames);
                true
            }
            Ok(None) => {
                self.exhausted = true;
                true
            }
            Err(e) => {
                self.error.get_or_insert(e);
                false
            }
        }
    }
}

fn flight_node(cfg: &FlightConfig) -> FlightNode {
    FlightNode::new(cfg.clone())
        .quiet(true)
        .report_compute_time(false)
}

fn add_flight_report(core: &mut Core, f: &FlightReport) {
    core.report.flight_rejected += f.checker.rejected() as u64;
}

async fn play_direct(
    core: &mut Core,
    src: &mut Source,
    cfg: &FlightConfig,
) -> Result<(), ReplayError> {
    let mut bus = DirectBus {
        core,
        src,
        queue: VecDeque::new(),
        exhausted: false,
        finished_sent: false,
        error: None,
    };
    loop {
        let mut node = flight_node(cfg);
        bus.core.report.flight_starts += 1;
        let r = node.run(&mut bus).await;
        if let Some(e) = bus.error.take() {
            return Err(e);
        }
        match r {
            Ok(f) => add_flight_report(bus.core, &f),
            Err(flight::node::FlightError::Bus(BusError::Closed)) => {
                add_flight_report(bus.core, &node.report());
            }
            Err(e) => return Err(ReplayError::Flight(e.to_string())),
        }
        // The node ended on a `last` sync: go on with a new one if the log holds more steps.
        while bus.queue.is_empty() && !bus.exhausted {
            if !bus.pull() {
                return Err(bus
                    .error
                    .take()
                    .unwrap_or(ReplayError::Bus("closed".into())));
            }
        }
        if bus.queue.is_empty() {
            return Ok(());
        }
    }
}

/// Our flight node in this process, restarted when it ends before the log does.
struct InProcess {
    bus: VirtualBus,
    cfg: FlightConfig,
    task: Option<tokio::task::JoinHandle<Result<FlightReport, String>>>,
}

impl InProcess {
    async fn collect(&mut self, core: &mut Core) -> Result<(), ReplayError> {
        if let Some(t) = self.task.take() {
            match t.await {
                Ok(Ok(f)) => add_flight_report(core, &f),
                Ok(Err(e)) => return Err(ReplayError::Flight(e)),
                Err(e) => return Err(ReplayError::Flight(e.to_string())),
            }
        }
        Ok(())
    }

    async fn ensure_running(&mut self, core: &mut Core) -> Result<(), ReplayError> {
        if self.task.as_ref().is_some_and(|t| !t.is_finished()) {
            return Ok(());
        }
        self.collect(core).await?;
        let mut node = self.bus.connect();
        let mut f = flight_node(&self.cfg);
        core.report.flight_starts += 1;
        self.task = Some(tokio::spawn(async move {
            f.run(&mut node).await.map_err(|e| e.to_string())
        }));
        Ok(())
    }
}

async fn handle_recv(core: &mut Core, r: Result<CanFrame, BusError>) -> Result<(), ReplayError> {
    match r {
        Ok(f) => core.received(&f),
        Err(e) if e.is_transient() => {
            // Error frames and a full queue are the target's problem: go on.
            tokio::time::sleep(Duration::from_millis(1)).await;
            Ok(())
        }
        Err(e) => Err(ReplayError::Bus(e.to_string())),
    }
}

async fn send_frame<B: CanBus>(bus: &mut B, f: &CanFrame) -> Result<(), ReplayError> {
    match bus.send(f).await {
        Ok(()) => Ok(()),
        Err(e) if e.is_transient() => Ok(()),
        Err(e) => Err(ReplayError::Bus(e.to_string())),
    }
}

/// Handles the frames already waiting, without waiting (no timer: a timer in the past still
/// costs up to a millisecond tick of tokio's wheel).
async fn drain_ready<B: CanBus>(core: &mut Core, bus: &mut B) -> Result<(), ReplayError> {
    // Let an in-process flight node (same thread) answer what it already has.
    tokio::task::yield_now().await;
    loop {
        let r = tokio::select! {
            biased;
            r = bus.recv() => Some(r),
            _ = std::future::ready(()) => None,
        };
        match r {
            Some(r) => handle_recv(core, r).await?,
            None => return Ok(()),
        }
    }
}

/// Receives (and compares) until `deadline`, or until the newest step is answered if
/// `until_answered`.
async fn recv_until<B: CanBus>(
    core: &mut Core,
    bus: &mut B,
    deadline: tokio::time::Instant,
    until_answered: bool,
) -> Result<(), ReplayError> {
    loop {
        if until_answered && core.answered() {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            return drain_ready(core, bus).await;
        }
        match tokio::time::timeout_at(deadline, bus.recv()).await {
            Err(_) => return Ok(()),
            Ok(r) => handle_recv(core, r).await?,
        }
    }
}

/// One iteration over a bus (virtual or SocketCAN).
async fn play_bus<B: CanBus>(
    core: &mut Core,
    src: &mut Source,
    bus: &mut B,
    mut flight: Option<&mut InProcess>,
) -> Result<(), ReplayError> {
    let start = tokio::time::Instant::now();
    let mut t0: Option<Duration> = None;
    while let Some(step) = core.next_step(src)? {
        if let Some(f) = flight.as_deref_mut() {
            f.ensure_running(core).await?;
        }
        core.open_step(&step)?;
        match core.o.timing {
            Timing::Lockstep { timeout } => {
                // Status frames of the previous step are taken during this step's wait.
                for p in &step.frames {
                    core.note_played(p);
                    core.sending(p)?;
                    send_frame(bus, &p.frame).await?;
                }
                if step.sync.is_some() {
                    let deadline = tokio::time::Instant::now() + timeout;
                    recv_until(core, bus, deadline, true).await?;
                    core.close_all();
                }
            }
            Timing::Original { speed } => {
                for p in &step.frames {
                    let t0 = *t0.get_or_insert(p.time);
                    let due = start + p.time.saturating_sub(t0).div_f64(speed);
                    recv_until(core, bus, due, false).await?;
                    core.note_played(p);
                    core.sending(p)?;
                    send_frame(bus, &p.frame).await?;
                }
            }
        }
    }
    // The last answers (and status frames).
    let last_wait = match core.o.timing {
        Timing::Lockstep { .. } => Duration::from_millis(20),
        Timing::Original { .. } => Duration::from_millis(500),
    };
    let deadline = tokio::time::Instant::now() + last_wait;
    recv_until(core, bus, deadline, false).await?;
    Ok(())
}

async fn end_session<B: CanBus>(
    core: &mut Core,
    bus: &mut B,
    flight: Option<&mut InProcess>,
) -> Result<(), ReplayError> {
    let hb = core.finished_heartbeat();
    send_frame(bus, &hb).await?;
    if let Some(f) = flight {
        let wait_until = tokio::time::Instant::now() + Duration::from_secs(2);
        let running = |f: &InProcess| f.task.as_ref().is_some_and(|t| !t.is_finished());
        while running(f) && tokio::time::Instant::now() < wait_until {
            recv_until(
                core,
                bus,
                tokio::time::Instant::now() + Duration::from_millis(5),
                false,
            )
            .await?;
        }
        if running(f) {
            // It did not take the end of the session: stop it (its report is lost).
            if let Some(t) = f.task.take() {
                t.abort();
            }
        }
        f.collect(core).await?;
    }
    // Anything still in flight.
    recv_until(
        core,
        bus,
        tokio::time::Instant::now() + Duration::from_millis(10),
        false,
    )
    .await
}

/// Replays a log read through `open` (called once per iteration).
pub fn replay_with<F>(
    opts: &ReplayOptions,
    name: &str,
    mut open: F,
) -> Result<ReplayReport, ReplayError>
where
    F: FnMut() -> std::io::Result<Box<dyn BufRead + Send>>,
{
    let wall = Instant::now();
    let open_err = |e: std::io::Error| ReplayError::Io(format!("cannot open {name}: {e}"));
    let mut core = Core::new(opts.clone(), name.to_string())?;
    let in_process = matches!(opts.target, Target::Direct | Target::Virtual);
    let cfg = if in_process {
        let (cfg, from_log) = match &opts.flight {
            Some(c) => (c.clone(), false),
            None => {
                let detected = controller_in_log(open().map_err(open_err)?);
                let controller = detected.unwrap_or(ControllerChoice::Mpc);
                (
                    FlightConfig {
                        controller,
                        ..FlightConfig::default()
                    },
                    detected.is_some(),
                )
            }
        };
        core.report.controller = Some(
            match cfg.controller {
                ControllerChoice::Bdot => "bdot",
                ControllerChoice::Mpc => "mpc",
            }
            .into(),
        );
        core.report.controller_from_log = from_log;
        Some(cfg)
    } else {
        None
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ReplayError::Io(e.to_string()))?;
    let result: Result<(), ReplayError> = rt.block_on(async {
        match &opts.target {
            Target::Direct => {
                let cfg = cfg.as_ref().expect("in-process");
                for it in 0..opts.loops {
                    core.iteration = it;
                    core.report.iterations = it + 1;
                    let mut src = Source::new(open().map_err(open_err)?, false, opts.from_s);
                    let r = play_direct(&mut core, &mut src, cfg).await;
                    core.n.lines += src.reader.line_no();
                    r?;
                }
                Ok(())
            }
            Target::Virtual => {
                let vbus = VirtualBus::new();
                let mut me = vbus.connect();
                let mut flight = InProcess {
                    bus: vbus,
                    cfg: cfg.clone().expect("in-process"),
                    task: None,
                };
                for it in 0..opts.loops {
                    core.iteration = it;
                    core.report.iterations = it + 1;
                    let mut src = Source::new(open().map_err(open_err)?, false, opts.from_s);
                    let r = play_bus(&mut core, &mut src, &mut me, Some(&mut flight)).await;
                    core.n.lines += src.reader.line_no();
                    r?;
                    end_session(&mut core, &mut me, Some(&mut flight)).await?;
                }
                Ok(())
            }
            Target::SocketCan(name) => {
                let mut bus = AnyBus::open_socketcan(name, &FLIGHT_IDS)
                    .map_err(|e| ReplayError::Bus(e.to_string()))?;
                for it in 0..opts.loops {
                    core.iteration = it;
                    core.report.iterations = it + 1;
                    let strip = it + 1 < opts.loops;
                    let mut src = Source::new(open().map_err(open_err)?, strip, opts.from_s);
                    let r = play_bus(&mut core, &mut src, &mut bus, None).await;
                    core.n.lines += src.reader.line_no();
                    r?;
                }
                end_session(&mut core, &mut bus, None).await
            }
        }
    });
    result?;
    core.finish(wall)
}

/// Replays the log file at `path`.
pub fn replay(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let p = path.to_path_buf();
    replay_with(opts, &path.display().to_string(), move || {
        File::open(&p)
            .map(|f| Box::new(BufReader::with_capacity(1 << 16, f)) as Box<dyn BufRead + Send>)
    })
}

/// Replays an in-memory log (for tests): `text` in candump -l format.
pub fn replay_str(text: &str, opts: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let owned = text.to_string();
    replay_with(opts, "<memory>", move || {
        Ok(Box::new(std::io::Cursor::new(owned.clone().into_bytes())) as Box<dyn BufRead + Send>)
    })
}

/// `hil replay`: runs the replay, prints the table (or the result line with `--quiet`),
/// writes `--json`, and returns an error on a failed comparison or a stopped replay, so the
/// exit status gates a CI job.
pub fn run_replay(args: ReplayArgs) -> Result<(), String> {
    let opts = ReplayOptions::from_args(&args)?;
    let report = replay(&args.log, &opts).map_err(|e| e.to_string())?;
    if args.quiet {
        println!(
            "replay {}: {} steps, {} compared, {} identical{}",
            if report.pass { "PASS" } else { "FAIL" },
            report.steps,
            report.compared,
            report.identical,
            if report.pass {
                String::new()
            } else {
                format!(": {}", report.reason)
            }
        );
    } else {
        print!("{}", report.table());
    }
    if let Some(p) = &args.json {
        let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        std::fs::write(p, json + "\n").map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    if report.pass {
        Ok(())
    } else {
        Err(format!("replay failed: {}", report.reason))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_maps_parse() {
        assert_eq!(parse_id("030"), Ok(0x030));
        assert_eq!(parse_id("0x7FF"), Ok(0x7FF));
        assert_eq!(parse_id("31"), Ok(0x031));
        assert!(parse_id("800").is_err() && parse_id("").is_err() && parse_id("0x").is_err());
        assert_eq!(parse_map("can0=vcan0"), Ok(("can0".into(), "vcan0".into())));
        assert!(parse_map("can0").is_err() && parse_map("=x").is_err());
    }

    #[test]
    fn latency_quantiles_are_bin_edges() {
        let mut h = Histogram::new();
        for _ in 0..99 {
            h.add(50e-6);
        }
        h.add(0.2);
        let l = h.summary();
        assert_eq!(l.count, 100);
        assert!(l.p50_ms >= 0.05 && l.p50_ms < 0.05 * 1.26, "{l:?}");
        assert!(l.p99_ms < 0.07, "{l:?}");
        assert!((l.max_ms - 200.0).abs() < 1e-9);
    }

    #[test]
    fn steps_are_a_sync_and_the_lines_after_it() {
        let sync = |tick: u16| {
            let m = Message::Sync(Sync {
                tick,
                time_s: tick as f64 * 0.1,
                gyro_follows: false,
                mag_follows: false,
                last: false,
            });
            let f: CanFrame = encode(&m, (tick & 0xF) as u8).unwrap();
            candump::format_record(Duration::from_millis(100 * tick as u64), "vcan0", &f)
        };
        let text = format!(
            "{}\n{}\n(0.150000) vcan0 701#00\n{}\n",
            sync(0),
            sync(1),
            sync(3)
        );
        let o = ReplayOptions::new(Target::Direct);
        let mut issues = IssueLog {
            counts: IssueCounts::default(),
            first: Vec::new(),
            on_error: OnError::Skip,
        };
        let mut n = Counters {
            lines: 0,
            not_played: 0,
            undecodable_played: 0,
            undecodable_logged: 0,
        };
        let mut src = Source::new(
            Box::new(std::io::Cursor::new(text.into_bytes())),
            false,
            0.0,
        );
        let mut ticks = Vec::new();
        while let Some(s) = src.next_step(&o, &mut issues, &mut n).unwrap() {
            ticks.push((s.sync.map(|x| x.0.tick), s.frames.len()));
        }
        assert_eq!(ticks, vec![(Some(0), 1), (Some(1), 1), (Some(3), 1)]);
        assert_eq!(n.not_played, 1);
        assert_eq!(issues.counts.gap, 1);
        assert_eq!(issues.first[0].line, 4);
    }
}
