//! Record and replay: plays the plant-side frames of a recorded log (candump, Vector ASC or
//! BLF, PEAK TRC, python-can CSV: [`bus::formats`]) (Sync 0x020,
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
//!
//! [`FlightNode`]: flight::FlightNode
//! [`CanBus`]: bus::CanBus

mod compare;
mod options;
mod report;
mod source;
mod transport;

pub use compare::WINDOW;
pub use options::{
    OnError, ReplayArgs, ReplayOptions, Target, Timing, TimingChoice, FLIGHT_IDS, PLANT_SENSOR_IDS,
};
pub use report::{
    Issue, IssueCounts, IssueKind, Latency, ReplayReport, SkippedFrames, StepResult, StepStatus,
    KEEP,
};
pub use source::controller_in_log;

use bus::formats::Format;
use bus::virtual_bus::VirtualBus;
use bus::AnyBus;
use compare::Core;
use flight::{ControllerChoice, FlightConfig};
use source::Source;
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::time::Instant;
use transport::{end_session, play_bus, play_direct, InProcess};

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
/// Replays a log read through `open` (called once per iteration).
// Long: the three targets' session loops side by side, so that they stay the same loop.
pub fn replay_with<F>(
    opts: &ReplayOptions,
    name: &str,
    mut open: F,
) -> Result<ReplayReport, ReplayError>
where
    F: FnMut() -> std::io::Result<Box<dyn BufRead + Send>>,
{
    let wall = Instant::now();
    let format = opts.format.unwrap_or(Format::Candump);
    let open_err = |e: std::io::Error| ReplayError::Io(format!("cannot open {name}: {e}"));
    let mut core = Core::new(opts.clone(), name.to_string())?;
    let in_process = matches!(opts.target, Target::Direct | Target::Virtual);
    let cfg = if in_process {
        let (cfg, from_log) = match &opts.flight {
            Some(c) => (c.clone(), false),
            None => {
                let detected = controller_in_log(format, open().map_err(open_err)?);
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
                    let mut src =
                        Source::new(open().map_err(open_err)?, format, false, opts.from_s);
                    let r = play_direct(&mut core, &mut src, cfg).await;
                    core.n.lines += src.reader.line_no();
                    core.n.events += src.reader.events();
                    core.n.time_base = src.reader.time_base();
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
                    let mut src =
                        Source::new(open().map_err(open_err)?, format, false, opts.from_s);
                    let r = play_bus(&mut core, &mut src, &mut me, Some(&mut flight)).await;
                    core.n.lines += src.reader.line_no();
                    core.n.events += src.reader.events();
                    core.n.time_base = src.reader.time_base();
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
                    let mut src =
                        Source::new(open().map_err(open_err)?, format, strip, opts.from_s);
                    let r = play_bus(&mut core, &mut src, &mut bus, None).await;
                    core.n.lines += src.reader.line_no();
                    core.n.events += src.reader.events();
                    core.n.time_base = src.reader.time_base();
                    r?;
                }
                end_session(&mut core, &mut bus, None).await
            }
        }
    });
    result?;
    core.finish(wall)
}

/// The format of the log at `path`: `explicit`, else its extension's (`.asc`, `.blf`, `.trc`,
/// `.csv`), else candump (`.log` and, as before there were formats, any other name).
pub fn log_format(explicit: Option<Format>, path: &Path) -> Format {
    explicit.unwrap_or_else(|| Format::from_path(path).unwrap_or(Format::Candump))
}

/// Replays the log file at `path` (its format: [`log_format`]).
pub fn replay(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let p = path.to_path_buf();
    let mut opts = opts.clone();
    opts.format = Some(log_format(opts.format, path));
    replay_with(&opts, &path.display().to_string(), move || {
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
/// exit status gates a CI job. `Ok(0)` when it passes; `Ok(130|143)` when a signal ended it
/// (the steps done are reported and written).
pub fn run_replay(args: ReplayArgs) -> Result<u8, String> {
    args.plan()?.check()?;
    let mut opts = ReplayOptions::from_args(&args)?;
    let stop = plant::end::StopFlag::on_signals()
        .map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
    opts.stop = Some(stop.clone());
    let mut report = replay(&args.log, &opts).map_err(|e| e.to_string())?;
    let signal = stop.requested();
    if let Some(sig) = signal {
        report.pass = false;
        report.reason = format!(
            "interrupted by signal {sig} after {} steps (the report covers those)",
            report.steps
        );
    }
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
        outputs::write_file(p, args.force, (json + "\n").as_bytes())?;
    }
    match (signal, report.pass) {
        (Some(sig), _) => Ok((128 + sig).clamp(1, 255) as u8),
        (None, true) => Ok(0),
        (None, false) => Err(format!("replay failed: {}", report.reason)),
    }
}
