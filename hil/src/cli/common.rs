//! What several subcommands share: the scenario flags ([`Common`]) and their loading, the
//! CSP address flags, and small helpers for what they print.

use crate::run::RunOptions;
use flight::{ControllerChoice, FlightConfig};
use plant::scenario::Scenario;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone)]
pub(crate) struct Common {
    /// Scenario file (TOML); default: the paper's case (scenarios/paper.toml).
    #[arg(long)]
    pub(crate) scenario: Option<PathBuf>,
    /// Control law (overrides the scenario's [flight] table).
    #[arg(long, value_enum)]
    controller: Option<ControllerChoice>,
    /// Flight settings file (TOML, the [flight] keys at top level); overrides the scenario's.
    #[arg(long)]
    pub(crate) flight_settings: Option<PathBuf>,
    /// Simulated duration in minutes (overrides sim.duration_s).
    #[arg(long)]
    minutes: Option<f64>,
    /// Seed of the sensor noise (overrides sim.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Bus fault: probability of dropping each frame (both nodes' transmit paths).
    #[arg(long)]
    drop: Option<f64>,
    /// Bus fault: probability of sending a frame twice.
    #[arg(long)]
    duplicate: Option<f64>,
    /// Bus fault: probability of flipping one bit of a frame.
    #[arg(long)]
    corrupt: Option<f64>,
    /// Bus fault: probability of cutting a frame's DLC to 4.
    #[arg(long)]
    truncate: Option<f64>,
    /// Bus fault: probability of delaying a frame behind --delay-frames later ones.
    #[arg(long)]
    delay: Option<f64>,
    /// Frames that overtake a delayed one.
    #[arg(long)]
    delay_frames: Option<usize>,
    /// Seed of the bus fault generators.
    #[arg(long)]
    fault_seed: Option<u64>,
}

impl Common {
    /// The files these flags name (inputs of the command).
    pub(crate) fn inputs(&self) -> impl Iterator<Item = &Path> {
        self.scenario
            .iter()
            .chain(&self.flight_settings)
            .map(PathBuf::as_path)
    }

    /// The flags given, by name (a member rerun takes all of them from its record).
    pub(crate) fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut add = |set: bool, name| {
            if set {
                v.push(name)
            }
        };
        add(self.scenario.is_some(), "--scenario");
        add(self.controller.is_some(), "--controller");
        add(self.flight_settings.is_some(), "--flight-settings");
        add(self.minutes.is_some(), "--minutes");
        add(self.seed.is_some(), "--seed");
        add(self.drop.is_some(), "--drop");
        add(self.duplicate.is_some(), "--duplicate");
        add(self.corrupt.is_some(), "--corrupt");
        add(self.truncate.is_some(), "--truncate");
        add(self.delay.is_some(), "--delay");
        add(self.delay_frames.is_some(), "--delay-frames");
        add(self.fault_seed.is_some(), "--fault-seed");
        v
    }
}

/// The nodes' CSP addresses (`--csp-plant-addr`, `--csp-flight-addr`), used with
/// `--transport csp1|csp2`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct CspAddrArgs {
    /// The plant's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::PLANT_ADDR)]
    csp_plant_addr: u16,
    /// The flight computer's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::FLIGHT_ADDR)]
    csp_flight_addr: u16,
    /// The CSP port of each message (with --transport csp1/csp2): the default plan
    /// (ports 8..15, point to point, which a stock libcsp delivers) changed by
    /// `name=PORT[:broadcast|:peer]` items, e.g. `sync=20,gyro=21`; a first item `legacy`
    /// starts from the old plan (16..23, Sync and PlantHeartbeat broadcast). See PROTOCOL.md.
    #[arg(long, default_value_t = bus::csp::PortMap::default())]
    csp_ports: bus::csp::PortMap,
}

impl CspAddrArgs {
    /// The addresses as the bus layer takes them.
    pub fn addrs(&self) -> bus::csp::CspAddrs {
        bus::csp::CspAddrs {
            plant: self.csp_plant_addr,
            flight: self.csp_flight_addr,
            ports: self.csp_ports,
        }
    }
}

/// Largest scenario or flight settings file, bytes (a real one is a few kB).
const MAX_SETTINGS_BYTES: u64 = 1 << 20;

/// A scenario file and its `[ensemble]` table (read by `hil ensemble` only; the plant does
/// not know it, so it is taken out before the scenario is parsed).
pub(crate) fn read_scenario(p: &Path) -> Result<(Scenario, Option<toml::Value>), String> {
    let text = outputs::read_to_string_limited(p, MAX_SETTINGS_BYTES)?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?;
    let Some(ens) = table.remove("ensemble") else {
        return Scenario::from_toml_str(&text)
            .map(|s| (s, None))
            .map_err(|e| format!("{}: {e}", p.display()));
    };
    let rest = toml::to_string(&table).map_err(|e| e.to_string())?;
    Scenario::from_toml_str(&rest)
        .map(|s| (s, Some(ens)))
        .map_err(|e| format!("{} (read without its [ensemble] table): {e}", p.display()))
}

/// What `load` read.
pub(crate) struct Loaded {
    pub(crate) opts: RunOptions,
    /// The scenario's `[ensemble]` table.
    pub(crate) ensemble: Option<toml::Value>,
    /// The `--flight-settings` file's text.
    pub(crate) flight_settings_toml: Option<String>,
}

pub(crate) fn load(common: &Common) -> Result<RunOptions, String> {
    let l = load_all(common)?;
    if l.ensemble.is_some() {
        eprintln!("hil: note: the scenario's [ensemble] table is for `hil ensemble`; this run uses the nominal values");
    }
    Ok(l.opts)
}

pub(crate) fn load_all(common: &Common) -> Result<Loaded, String> {
    let (scenario, ensemble) = match &common.scenario {
        Some(p) => read_scenario(p)?,
        None => (Scenario::default(), None),
    };
    let flight_settings_toml = match &common.flight_settings {
        Some(p) => Some(outputs::read_to_string_limited(p, MAX_SETTINGS_BYTES)?),
        None => None,
    };
    let mut flight = match (&common.flight_settings, &scenario.flight) {
        (Some(p), _) => FlightConfig::from_path(p).map_err(|e| e.to_string())?,
        (None, Some(t)) => {
            FlightConfig::from_toml_str(&toml::to_string(t).map_err(|e| e.to_string())?)
                .map_err(|e| e.to_string())?
        }
        (None, None) => FlightConfig::default(),
    };
    if let Some(c) = common.controller {
        flight.controller = c;
    }
    let mut scenario = scenario;
    if let Some(m) = common.minutes {
        if !(m.is_finite() && m > 0.0) {
            return Err(format!("--minutes must be > 0, got {m}"));
        }
        scenario.sim.duration_s = m * 60.0;
    }
    if let Some(s) = common.seed {
        scenario.sim.seed = s;
    }
    let b = &mut scenario.faults.bus;
    for (v, dst) in [
        (common.drop, &mut b.drop),
        (common.duplicate, &mut b.duplicate),
        (common.corrupt, &mut b.corrupt),
        (common.truncate, &mut b.truncate),
        (common.delay, &mut b.delay),
    ] {
        if let Some(p) = v {
            *dst = p;
        }
    }
    if let Some(k) = common.delay_frames {
        b.delay_frames = k;
    }
    if let Some(s) = common.fault_seed {
        b.seed = s;
    }
    scenario.validate().map_err(|e| e.to_string())?;
    // The flight software's model takes the plant's inertia and m_max unless set explicitly.
    Ok(Loaded {
        opts: RunOptions {
            scenario,
            flight,
            ..RunOptions::paper(ControllerChoice::Mpc)
        },
        ensemble,
        flight_settings_toml,
    })
}

/// "figures: a.png, a.svg, ..." for the files drawn.
pub(crate) fn figures_line(files: &[PathBuf]) -> String {
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    format!("figures: {}", names.join(", "))
}

/// The dashboard needs a terminal on stdin and stdout (keys in, screen out).
pub(crate) fn check_terminal() -> Result<(), String> {
    use std::io::IsTerminal;
    if std::io::stdout().is_terminal() && std::io::stdin().is_terminal() {
        Ok(())
    } else {
        Err(
            "the monitor needs a terminal (stdin and stdout): run it in one, not through a pipe"
                .into(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("hil-cli-{name}-{}.toml", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn the_ensemble_table_is_taken_out_of_the_scenario() {
        let p = file(
            "ens",
            "[orbit]\nmean_anomaly_deg = 12.5\n[ensemble]\nvary_seed = true\n[ensemble.dispersions]\n\"orbit.raan_deg\" = { uniform = [0, 10] }\n",
        );
        let (s, ens) = read_scenario(&p).unwrap();
        assert_eq!(s.orbit.mean_anomaly_deg, 12.5);
        let d = crate::ensemble::dispersion::Dispersions::from_value(ens.unwrap()).unwrap();
        assert!(d.vary_seed && d.dispersions.contains_key("orbit.raan_deg"));
        // A bad scenario key is still the plant's error, naming the file.
        let q = file(
            "bad",
            "[orbit]\nmean_anomaly = 1.0\n[ensemble]\nvary_seed = true\n",
        );
        let e = read_scenario(&q).unwrap_err();
        assert!(
            e.contains(&q.display().to_string()) && e.contains("mean_anomaly"),
            "{e}"
        );
        // Without the table the file is read as before.
        let r = file("plain", "[orbit]\nmean_anomaly_deg = 3.0\n");
        let (s, ens) = read_scenario(&r).unwrap();
        assert_eq!((s.orbit.mean_anomaly_deg, ens), (3.0, None));
        for f in [p, q, r] {
            let _ = std::fs::remove_file(f);
        }
    }
}
