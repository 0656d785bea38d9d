//! `flight`: the reference flight software as a process on a SocketCAN bus.
use clap::Parser;
use flight::{ControllerChoice, FlightConfig, FlightNode};
use std::path::PathBuf;
use std::process::ExitCode;

/// Reference flight software of the Q-Li detumbling HIL bench.
///
/// Listens for the plant's sync, gyro and magnetometer frames on a CAN interface, runs B-dot
/// or C/GMRES MPC each step and answers with the x-axis dipole command and status frames.
/// Exits when the plant ends the run; exits with an error when no plant starts within
/// --wait-start-s, or a running plant goes quiet for flight.peer_timeout_s (default 10 s). For a
/// loop in one process, use `hil run` instead.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Args {
    /// CAN interface (SocketCAN), e.g. vcan0 or can0.
    #[arg(long, default_value = "vcan0")]
    bus: bus::BusChoice,
    /// Control law (overrides the settings file).
    #[arg(long, value_enum)]
    controller: Option<ControllerChoice>,
    /// Flight settings (TOML: the keys of a scenario's [flight] table at top level).
    #[arg(long)]
    settings: Option<PathBuf>,
    /// Write every step (m_x, v, ||F||, mode, compute time) to this CSV file.
    #[arg(long)]
    status_log: Option<PathBuf>,
    /// Write every frame this node reads (rejected ones too) and sends to this file, in
    /// candump -l format: the OBC's-eye view of the bus, to compare with the plant's bus.log.
    #[arg(long)]
    bus_log: Option<PathBuf>,
    /// Overwrite an existing --status-log or --bus-log file (never the --settings file).
    #[arg(long)]
    force: bool,
    /// Report 0 as the compute time in status frames, and stamp --bus-log with the simulated
    /// time of the last Sync instead of the wall clock, so logs repeat bit for bit.
    #[arg(long)]
    reproducible: bool,
    /// No log lines on stderr.
    #[arg(long, short)]
    quiet: bool,
    /// Create this file once the CAN socket is open and listening, so a script or `hil run` can
    /// start the plant only then (a sync sent before would go unanswered).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// Longest wait for the plant's first Sync, s (overrides flight.wait_start_s, default 60;
    /// at most 86400). Once the plant runs, flight.peer_timeout_s bounds every silence.
    #[arg(long)]
    wait_start_s: Option<f64>,
    /// native (11-bit frames) or the same messages as CSP packets over CAN (libcsp's CFP on
    /// 29-bit ids): csp1 or csp2. --bus-log shows the native frames either way.
    #[arg(long, default_value = "native")]
    transport: bus::csp::Transport,
    /// The flight computer's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::FLIGHT_ADDR)]
    csp_addr: u16,
    /// The plant's CSP address (with --transport csp1/csp2).
    #[arg(long, default_value_t = bus::csp::PLANT_ADDR)]
    csp_peer: u16,
    /// The CSP port of each message (with --transport csp1/csp2): the default plan (ports
    /// 8..15, point to point) changed by `name=PORT[:broadcast|:peer]` items; `legacy` first
    /// starts from the old plan (16..23). See PROTOCOL.md.
    #[arg(long, default_value_t = bus::csp::PortMap::default())]
    csp_ports: bus::csp::PortMap,
}

/// What this process reads and writes (the output-safety rule); existing logs only with
/// --force.
fn plan(args: &Args) -> Result<outputs::Plan, String> {
    let mut p = outputs::Plan::new("flight");
    if let Some(f) = &args.settings {
        p.input(f);
    }
    for f in [&args.status_log, &args.bus_log].into_iter().flatten() {
        outputs::check_new_file(f, args.force)?;
        p.file(f);
    }
    if let Some(f) = &args.ready_file {
        p.file(f);
    }
    Ok(p)
}

fn run(args: Args) -> Result<(), String> {
    let mut cfg = match &args.settings {
        Some(p) => FlightConfig::from_path(p).map_err(|e| e.to_string())?,
        None => FlightConfig::default(),
    };
    if let Some(c) = args.controller {
        cfg.controller = c;
    }
    cfg.set_wait_start_s(args.wait_start_s)
        .map_err(|e| format!("--wait-start-s: {e}"))?;
    let Some(iface) = args.bus.interface() else {
        return Err("the in-process virtual bus exists only inside one process: run `hil run` for a single-process loop, or give a CAN interface (--bus vcan0)".into());
    };
    plan(&args)?.check()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    rt.block_on(async {
        let bus = bus::AnyBus::open_socketcan(iface, &[]).map_err(|e| e.to_string())?;
        let mut bus = bus::csp::TransportBus::new(bus, args.transport, |version| bus::csp::CspConfig {
            version,
            local: args.csp_addr,
            peer: args.csp_peer,
            ports: args.csp_ports,
            ..bus::csp::CspConfig::flight(version)
        })?;
        let mut node = FlightNode::new(cfg).quiet(args.quiet).report_compute_time(!args.reproducible);
        if let Some(p) = &args.status_log {
            let f = std::fs::File::create(p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
            node = node.with_step_log(Box::new(std::io::BufWriter::new(f))).map_err(|e| e.to_string())?;
        }
        if let Some(p) = &args.bus_log {
            let f = std::fs::File::create(p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
            node = node.with_bus_log(Box::new(std::io::BufWriter::new(f)), iface, args.reproducible);
        }
        if let Some(p) = &args.ready_file {
            std::fs::write(p, format!("{}\n", std::process::id()))
                .map_err(|e| format!("cannot create the ready file {}: {e}", p.display()))?;
        }
        let report = tokio::select! {
            r = node.run(&mut bus) => r.map_err(|e| e.to_string())?,
            _ = tokio::signal::ctrl_c() => { eprintln!("flight: interrupted"); node.report() }
        };
        node.flush_logs().map_err(|e| format!("writing the flight's logs: {e}"))?;
        drop(node);
        if !args.quiet {
            eprintln!(
                "flight: {} steps ({} in safe mode), {} frames sent, {} received, {} rejected, {} unmatched, {} bus errors, {} recoveries",
                report.steps,
                report.safe_steps,
                report.frames_sent,
                report.frames_received,
                report.checker.rejected(),
                report.unmatched,
                report.bus_errors,
                report.recoveries
            );
        }
        Ok(())
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flight: error: {e}");
            ExitCode::FAILURE
        }
    }
}
