//! `plant`: the satellite simulator as a process on a SocketCAN bus.
use clap::Parser;
use plant::node::{Outputs, PlantNode, Timing};
use plant::{Scenario, Simulation, TruthLog};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Satellite plant of the Q-Li detumbling HIL bench.
///
/// Simulates attitude, orbit, the IGRF-14 field and the sensors; opens each control step with
/// a sync frame, publishes gyro and magnetometer frames and applies the dipole command it
/// receives from whatever node answers (our `flight`, or a real OBC). Writes the truth log,
/// the bus log (candump -l format) and a JSON report into --out.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Args {
    /// Scenario file (TOML); default: the paper's case.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// CAN interface (SocketCAN), e.g. vcan0 or can0.
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// Output folder for truth.csv, bus.log and plant_report.json.
    #[arg(long, default_value = "out/plant")]
    out: PathBuf,
    /// Pace on the wall clock instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Speed factor of --realtime.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Lockstep: longest wait for each step's command, ms.
    #[arg(long, default_value_t = 2000)]
    command_timeout_ms: u64,
    /// Simulated duration in minutes (overrides sim.duration_s).
    #[arg(long)]
    minutes: Option<f64>,
    /// No log lines on stderr.
    #[arg(long, short)]
    quiet: bool,
}

fn file(out: &std::path::Path, name: &str) -> Result<Box<dyn Write + Send>, String> {
    let p = out.join(name);
    let f = std::fs::File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
    Ok(Box::new(BufWriter::with_capacity(1 << 16, f)))
}

fn run(a: Args) -> Result<(), String> {
    let mut sc = match &a.scenario {
        Some(p) => Scenario::from_path(p).map_err(|e| format!("{}: {e}", p.display()))?,
        None => Scenario::default(),
    };
    if let Some(m) = a.minutes {
        if !(m.is_finite() && m > 0.0) {
            return Err(format!("--minutes must be > 0, got {m}"));
        }
        sc.sim.duration_s = m * 60.0;
    }
    if a.realtime && !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(format!("--speed must be > 0, got {}", a.speed));
    }
    if a.bus == "virtual" {
        return Err("the in-process virtual bus exists only inside one process: run `hil run` for a single-process loop, or give a CAN interface (--bus vcan0)".into());
    }
    let sim = Simulation::new(&sc).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| format!("cannot create {}: {e}", a.out.display()))?;
    let outputs = Outputs {
        truth: Some(
            TruthLog::new(file(&a.out, "truth.csv")?, sc.log.interval_s)
                .map_err(|e| e.to_string())?,
        ),
        bus_log: Some(bus::candump::Writer::new(file(&a.out, "bus.log")?, &a.bus)),
    };
    let timing = if a.realtime {
        Timing::Realtime { speed: a.speed }
    } else {
        Timing::Lockstep {
            command_timeout: Duration::from_millis(a.command_timeout_ms),
        }
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let report = rt.block_on(async {
        let mut bus = bus::AnyBus::open_socketcan(&a.bus, &[]).map_err(|e| e.to_string())?;
        let mut node = PlantNode::new(sim, timing, outputs).quiet(a.quiet);
        node.run(&mut bus).await.map_err(|e| e.to_string())
    })?;
    let json = report.to_json();
    std::fs::write(a.out.join("plant_report.json"), json).map_err(|e| e.to_string())?;
    if !a.quiet {
        eprintln!(
            "plant: {} steps, {} commands on time, {} late, {} missed, {} frames rejected, {} bus errors, {:.1} s wall",
            report.steps,
            report.commands_on_time,
            report.commands_late,
            report.commands_missed,
            report.checker.rejected(),
            report.bus_errors,
            report.wall_time_s
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plant: error: {e}");
            ExitCode::FAILURE
        }
    }
}
