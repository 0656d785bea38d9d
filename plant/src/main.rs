//! `plant`: the satellite simulator as a process on a SocketCAN bus.
use clap::Parser;
use plant::end::{RunEnd, StopFlag};
use plant::node::{Outputs, PlantNode};
use plant::output;
use plant::{Scenario, Simulation, TruthLog};
use std::path::PathBuf;
use std::process::ExitCode;

/// Satellite plant of the Q-Li detumbling HIL bench.
///
/// Simulates attitude, orbit, the IGRF-14 field and the sensors; opens each control step with
/// a sync frame, publishes gyro and magnetometer frames and applies the dipole command it
/// receives from whatever node answers (our `flight`, or a real OBC). Writes the truth log,
/// the bus log (candump -l format) and a JSON report into --out.
///
/// --out must be new or empty; a folder an earlier run wrote is refused unless --force (which
/// deletes exactly the files that run recorded in DIR/.hil-run) or --shared-out; any other
/// non-empty folder is refused. A lock file
/// (DIR/.hil.lock) stops two runs writing one folder at once. Ctrl-C or SIGTERM ends the run at
/// the step reached, like its normal end (logs flushed, plant_report.json with
/// "status": "interrupted"; exit status 130 or 143); a state that goes non-finite ends it with
/// "status": "diverged" and exit status 1.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Args {
    /// Scenario file (TOML); default: the paper's case.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// CAN interface (SocketCAN), e.g. vcan0 or can0.
    #[arg(long, default_value = "vcan0")]
    bus: bus::BusChoice,
    /// Output folder for truth.csv, bus.log and plant_report.json.
    #[arg(long, default_value = "out/plant")]
    out: PathBuf,
    /// Reuse --out although an earlier run wrote it: the files that run recorded in its
    /// marker (.hil-run) are deleted first; a folder holding anything else is refused.
    #[arg(long)]
    force: bool,
    /// --out also holds other processes' files (a flight status log, captured stderr): keep
    /// them; refuse only if the plant's own outputs of an earlier run are there (--force
    /// deletes just those).
    #[arg(long)]
    shared_out: bool,
    #[command(flatten)]
    pacing: plant::pacing::PacingArgs,
    /// Simulated duration in minutes (overrides sim.duration_s).
    #[arg(long)]
    minutes: Option<f64>,
    /// No log lines on stderr.
    #[arg(long, short)]
    quiet: bool,
    /// native (11-bit frames) or the same messages as CSP packets over CAN (libcsp's CFP on
    /// 29-bit ids): csp1 or csp2. The bus log shows the native frames either way.
    #[arg(long, default_value = "native")]
    transport: bus::csp::Transport,
    /// The plant's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::PLANT_ADDR)]
    csp_addr: u16,
    /// The flight computer's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::FLIGHT_ADDR)]
    csp_peer: u16,
    /// The CSP port of each message (with --transport csp1/csp2): the default plan (ports
    /// 8..15, point to point) changed by `name=PORT[:broadcast|:peer]` items; `legacy` first
    /// starts from the old plan (16..23). See PROTOCOL.md.
    #[arg(long, default_value_t = bus::csp::PortMap::default())]
    csp_ports: bus::csp::PortMap,
}

/// The plant's own files in --out.
const OWN_FILES: [&str; 3] = ["truth.csv", "bus.log", "plant_report.json"];

/// The scenario file (or the paper's case) with --minutes on top.
fn scenario(a: &Args) -> Result<Scenario, String> {
    let mut sc = match &a.scenario {
        Some(p) => Scenario::from_path(p).map_err(|e| format!("{}: {e}", p.display()))?,
        None => Scenario::default(),
    };
    if sc.ensemble.take().is_some() {
        eprintln!("plant: note: the scenario's [ensemble] table is for `hil ensemble`; this run uses the nominal values");
    }
    if let Some(m) = a.minutes {
        if !(m.is_finite() && m > 0.0) {
            return Err(format!("--minutes must be > 0, got {m}"));
        }
        sc.sim.duration_s = m * 60.0;
        sc.validate().map_err(|e| format!("--minutes {m}: {e}"))?;
    }
    Ok(sc)
}

fn run(a: Args) -> Result<RunEnd, String> {
    let sc = scenario(&a)?;
    let timing = a.pacing.timing()?;
    let board_silence = a.pacing.board_silence()?;
    let os_realtime = a.pacing.os_realtime();
    let Some(iface) = a.bus.interface() else {
        return Err("the in-process virtual bus exists only inside one process: run `hil run` for a single-process loop, or give a CAN interface (--bus vcan0)".into());
    };
    let mut plan = outputs::Plan::new("plant");
    if let Some(p) = &a.scenario {
        plan.input(p);
    }
    // Its own files, not the folder: under `hil run --bus` the scenario it reads is the run
    // folder's scenario.toml (the folder is checked and claimed by the parent).
    for f in OWN_FILES {
        plan.file(a.out.join(f));
    }
    plan.check()?;
    let sim = Simulation::new(&sc).map_err(|e| e.to_string())?;
    let stop = StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
    // Before anything is opened or written: a refused priority leaves --out as it was. The
    // runtime below runs the steps on this thread.
    os_realtime.apply()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    // The bus first: a bus that does not open leaves --out as it was.
    let bus = rt
        .block_on(async { bus::AnyBus::open_socketcan(iface, &[]) })
        .map_err(|e| e.to_string())?;
    let mut bus = bus::csp::TransportBus::new(bus, a.transport, |version| bus::csp::CspConfig {
        version,
        local: a.csp_addr,
        peer: a.csp_peer,
        ports: a.csp_ports,
        ..bus::csp::CspConfig::plant(version)
    })?;
    let _dir = if a.shared_out {
        output::claim_shared(&a.out, &OWN_FILES, a.force, "plant")?
    } else {
        let dir = output::claim(&a.out, a.force, "plant")?;
        // The manifest: what a later --force may delete.
        for f in OWN_FILES {
            dir.record(f)?;
        }
        dir
    };
    let report = rt.block_on(async {
        let outputs = Outputs {
            truth: Some(
                TruthLog::new(
                    output::create_line_log(&a.out, "truth.csv")?,
                    sc.log.interval_s,
                )
                .map_err(|e| e.to_string())?,
            ),
            bus_log: Some(bus::candump::Writer::new(
                output::create_log(&a.out, "bus.log")?,
                iface,
            )),
        };
        let mut node = PlantNode::new(sim, timing, outputs)
            .quiet(a.quiet)
            .with_stop(stop)
            .with_board_silence(board_silence);
        node.run(&mut bus).await.map_err(|e| e.to_string())
    });
    finish(&a, report)
}

/// Writes plant_report.json (a failed run's too, best effort) and says how the run went.
fn finish(a: &Args, report: Result<plant::node::PlantReport, String>) -> Result<RunEnd, String> {
    let path = a.out.join("plant_report.json");
    let report = match report {
        Ok(r) => r,
        Err(e) => {
            // The node and its writers are gone: cut the logs back to whole lines, and say
            // what happened (best effort: the disk may be full).
            for f in ["truth.csv", "bus.log"] {
                let _ = output::trim_to_whole_lines(&a.out.join(f));
            }
            let failed = serde_json::json!({ "status": "failed", "error": e });
            output::write_or_remove(&path, &format!("{failed}\n"));
            return Err(e);
        }
    };
    std::fs::write(&path, report.to_json())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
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
    if let Some(m) = report.end.describe() {
        eprintln!(
            "plant: {m} at t = {} s; the outputs in {} go up to there",
            report.sim_time_s,
            a.out.display()
        );
    }
    Ok(report.end)
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(end) => ExitCode::from(end.exit_code()),
        Err(e) => {
            eprintln!("plant: error: {e}");
            ExitCode::FAILURE
        }
    }
}
