//! The options of a replay: the command line ([`ReplayArgs`]), its checks, and the resolved
//! settings ([`ReplayOptions`]).

use flight::{ControllerChoice, FlightConfig};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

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
    /// The log, e.g. out/mpc/bus.log: candump (`-l`/`-L`: ours, can-utils' or python-can's),
    /// Vector ASC or BLF, PEAK TRC, python-can CSV.
    pub log: PathBuf,
    /// The log's format: candump, asc, blf, trc or csv. Default: from the extension (.asc,
    /// .blf, .trc, .csv; .log and any other: candump).
    #[arg(long, value_parser = bus::formats::Format::from_name)]
    pub format: Option<bus::formats::Format>,
    /// Play only this channel of a log that has several (candump: the interface name; ASC,
    /// BLF, TRC: the channel number); the others' frames are counted as "other channel".
    #[arg(long)]
    pub channel: Option<String>,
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
    /// Write the report as JSON here (an existing file only with --force).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV row per step here (an existing file only with --force).
    #[arg(long)]
    pub steps_csv: Option<PathBuf>,
    /// Record the replay session (frames played and answers received) as a candump log here
    /// (an existing file only with --force).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Overwrite existing --json, --steps-csv and --record files (never the log replayed).
    #[arg(long)]
    pub force: bool,
    /// Print only the result line (and errors).
    #[arg(long, short)]
    pub quiet: bool,
}

impl ReplayArgs {
    /// The files a replay reads and writes, for the output-safety rule; also refuses an
    /// existing output file without `--force`.
    pub fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil replay");
        p.input(&self.log);
        for f in self.flight_settings.iter().chain(&self.scenario) {
            p.input(f);
        }
        for f in [&self.json, &self.steps_csv, &self.record]
            .into_iter()
            .flatten()
        {
            plant::output::check_new_file(f, self.force)?;
            p.file(f);
        }
        Ok(p)
    }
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

    pub(super) fn name(&self) -> &str {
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
    /// The log's format (`None`: from the file name, see [`super::log_format`]).
    pub format: Option<bus::formats::Format>,
    /// The one channel played (`None`: all).
    pub channel: Option<String>,
    /// Ends the replay at the next frame once requested (a signal): the steps done are
    /// reported, the outputs flushed.
    pub stop: Option<plant::end::StopFlag>,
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
            format: None,
            channel: None,
            stop: None,
        }
    }

    /// Checks and resolves the command line.
    // Long: one check per flag, in the order of ReplayArgs, each with its own message.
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
        o.format = a.format;
        o.channel = a.channel.clone();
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
}
