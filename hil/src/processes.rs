//! `hil run --bus IFACE`: the plant and the flight software as two processes on SocketCAN
//! (the `plant` and `flight` binaries, looked for beside `hil`).

use crate::run::RunOptions;
use flight::ControllerChoice;
use plant::end::{RunEnd, StopFlag};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn cannot_start(name: &str, e: &std::io::Error) -> String {
    format!(
        "cannot start the `{name}` binary ({}): {e}; build it with `cargo build --release -p {name}` (it is looked for beside `hil`, then on PATH)",
        sibling(name).display()
    )
}

fn sibling(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join(name)))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from(name))
}

/// What [`run_two_processes`] starts.
pub(crate) struct TwoProcesses<'a> {
    /// The run's settings.
    pub opts: &'a RunOptions,
    /// The flight settings file, passed on to the `flight` process.
    pub flight_settings: Option<&'a Path>,
    /// The output folder.
    pub out: &'a Path,
    /// The SocketCAN interface.
    pub bus: &'a str,
    /// Start our `flight` process too (else an outside node answers).
    pub with_flight: bool,
    /// Claims the output folder; called once the bus is known to open, so that a bus that
    /// does not open leaves the folder as it was.
    pub claim: &'a dyn Fn() -> Result<outputs::OutDir, String>,
}

/// Two processes on SocketCAN: the `plant` and `flight` binaries, started from beside this one.
/// Both in process groups of their own, so that a Ctrl-C reaches only this process, which
/// passes it on to the plant once (the plant ends the run; its `Finished` heartbeat ends the
/// flight process). The flight process's exit status counts: non-zero fails the run.
pub(crate) fn run_two_processes(t: &TwoProcesses) -> Result<RunEnd, String> {
    // One clear message up front rather than one from each child process.
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?
        .block_on(async { bus::AnyBus::open_socketcan(t.bus, &[]).map(drop) })
        .map_err(|e| e.to_string())?;
    // Only now, with the bus known to open, touch the folder. The plant child sees the lock
    // held by its parent and writes into the folder as it is.
    let _dir = (t.claim)()?;
    let scenario_file = t.out.join("scenario.toml");
    std::fs::write(&scenario_file, t.opts.scenario.to_toml_string()).map_err(|e| e.to_string())?;
    let flight_child = match t.with_flight {
        true => Some(start_flight(t)?),
        false => None,
    };
    let mut plant = match plant_command(t, &scenario_file).spawn() {
        Ok(c) => c,
        Err(e) => {
            if let Some(mut f) = flight_child {
                let _ = f.kill();
                let _ = f.wait();
            }
            return Err(cannot_start("plant", &e));
        }
    };
    let status = wait_forwarding_signals(&mut plant, t.opts.stop.as_ref())?;
    let flight_failed = match flight_child {
        Some(f) => flight_end(f)?,
        None => None,
    };
    let end = match status.code() {
        Some(0) => Ok(RunEnd::Complete),
        Some(c @ (130 | 143)) => Ok(RunEnd::Interrupted { signal: c - 128 }),
        Some(c) if c == i32::from(plant::end::EXIT_BOARD_LOST) => Ok(RunEnd::BoardLost {
            t_s: f64::NAN,
            silent_s: t.opts.board_silence.map_or(0.0, |d| d.as_secs_f64()),
        }),
        _ => Err(format!(
            "plant exited with {status}{}",
            match std::fs::read_to_string(t.out.join("plant_report.json")) {
                Ok(r) if r.contains("\"diverged\"") =>
                    " (the simulation diverged: see plant_report.json)",
                _ => "",
            }
        )),
    };
    match (end, flight_failed) {
        (Ok(RunEnd::Interrupted { signal }), _) => Ok(RunEnd::Interrupted { signal }),
        (Ok(e), None) => Ok(e),
        (Ok(_), Some(f)) => Err(f),
        (Err(p), None) => Err(p),
        (Err(p), Some(f)) => Err(format!("{p}; {f}")),
    }
}

/// Starts the `flight` process and waits (30 s at most) until its socket listens: a first
/// sync sent before that goes unanswered and the run is no longer the same as the in-process
/// one.
fn start_flight(t: &TwoProcesses) -> Result<std::process::Child, String> {
    use std::os::unix::process::CommandExt;
    let opts = t.opts;
    let mut c = std::process::Command::new(sibling("flight"));
    c.process_group(0);
    c.arg("--bus")
        .arg(t.bus)
        .arg("--status-log")
        .arg(t.out.join("flight_status.csv"));
    c.arg("--controller").arg(match opts.flight.controller {
        ControllerChoice::Bdot => "bdot",
        ControllerChoice::Mpc => "mpc",
    });
    if let Some(p) = t.flight_settings {
        c.arg("--settings").arg(p);
    }
    if opts.realtime_speed.is_none() {
        c.arg("--reproducible");
    }
    if opts.flight_bus_log {
        c.arg("--bus-log").arg(t.out.join("flight_bus.log"));
    }
    if opts.quiet {
        c.arg("--quiet");
    }
    c.arg("--transport").arg(opts.transport.to_string());
    c.arg("--csp-addr").arg(opts.csp_addrs.flight.to_string());
    c.arg("--csp-peer").arg(opts.csp_addrs.plant.to_string());
    c.arg("--csp-ports").arg(opts.csp_addrs.ports.to_string());
    let ready = t.out.join("flight.ready");
    let _ = std::fs::remove_file(&ready);
    c.arg("--ready-file").arg(&ready);
    let mut child = c.spawn().map_err(|e| cannot_start("flight", &e))?;
    let since = std::time::Instant::now();
    while !ready.exists() {
        if let Some(st) = child.try_wait().map_err(|e| e.to_string())? {
            return Err(format!(
                "the flight process exited ({st}) before its bus was open"
            ));
        }
        if since.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!(
                "the flight process did not open its bus within 30 s (no {})",
                ready.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = std::fs::remove_file(&ready);
    Ok(child)
}

/// The `plant` command line of the run.
fn plant_command(t: &TwoProcesses, scenario_file: &Path) -> std::process::Command {
    use std::os::unix::process::CommandExt;
    let opts = t.opts;
    let mut p = std::process::Command::new(sibling("plant"));
    p.process_group(0);
    p.arg("--scenario")
        .arg(scenario_file)
        .arg("--bus")
        .arg(t.bus)
        .arg("--out")
        .arg(t.out);
    p.arg("--command-timeout-ms")
        .arg(opts.command_timeout.as_millis().to_string());
    p.arg("--board-silence-s").arg(
        opts.board_silence
            .map_or(0.0, |d| d.as_secs_f64())
            .to_string(),
    );
    if let Some(s) = opts.realtime_speed {
        p.arg("--realtime").arg("--speed").arg(s.to_string());
        // The plant paces the steps: its thread is the one to prioritise.
        if let Some(prio) = opts.os_realtime.priority {
            p.arg("--rt-priority").arg(prio.to_string());
        }
        if opts.os_realtime.lock_memory {
            p.arg("--lock-memory");
        }
    }
    if opts.quiet {
        p.arg("--quiet");
    }
    p.arg("--transport").arg(opts.transport.to_string());
    p.arg("--csp-addr").arg(opts.csp_addrs.plant.to_string());
    p.arg("--csp-peer").arg(opts.csp_addrs.flight.to_string());
    p.arg("--csp-ports").arg(opts.csp_addrs.ports.to_string());
    p
}

/// Waits for the plant, passing a stop request (a signal) on to it once.
fn wait_forwarding_signals(
    plant: &mut std::process::Child,
    stop: Option<&StopFlag>,
) -> Result<std::process::ExitStatus, String> {
    let mut forwarded = false;
    loop {
        if let Some(st) = plant.try_wait().map_err(|e| e.to_string())? {
            return Ok(st);
        }
        if let Some(sig) = stop.and_then(StopFlag::requested) {
            if !forwarded && sig > 0 {
                // SAFETY: kill(2) on our own child's pid; it has not been waited for yet.
                unsafe { libc::kill(plant.id() as libc::pid_t, sig) };
                forwarded = true;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The flight process exits on the plant's last sync or its `Finished` heartbeat: given 5 s,
/// then stopped. `Some(why)` when it failed.
fn flight_end(mut f: std::process::Child) -> Result<Option<String>, String> {
    let mut st = None;
    for _ in 0..50 {
        st = f.try_wait().map_err(|e| e.to_string())?;
        if st.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(match st {
        Some(st) if st.success() => None,
        Some(st) => Some(format!("the flight process exited with {st}")),
        None => {
            let _ = f.kill();
            let _ = f.wait();
            Some("the flight process did not end within 5 s of the plant (stopped it)".into())
        }
    })
}
