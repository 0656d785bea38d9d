//! `hil run --bus IFACE`: the plant and the flight software as two processes on SocketCAN
//! (the `plant` and `flight` binaries, looked for beside `hil`).

use crate::cli::Common;
use crate::run::RunOptions;
use flight::ControllerChoice;
use plant::end::{RunEnd, StopFlag};
use plant::output;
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

/// Two processes on SocketCAN: the `plant` and `flight` binaries, started from beside this one.
/// Both in process groups of their own, so that a Ctrl-C reaches only this process, which
/// passes it on to the plant once (the plant ends the run; its `Finished` heartbeat ends the
/// flight process). The flight process's exit status counts: non-zero fails the run.
pub(crate) fn run_two_processes(
    opts: &RunOptions,
    common: &Common,
    out: &Path,
    bus: &str,
    with_flight: bool,
    force: bool,
) -> Result<RunEnd, String> {
    use std::os::unix::process::CommandExt;
    let (realtime, quiet) = (opts.realtime_speed, opts.quiet);
    let timeout_ms = opts.command_timeout.as_millis();
    // One clear message up front rather than one from each child process.
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?
        .block_on(async { bus::AnyBus::open_socketcan(bus, &[]).map(drop) })
        .map_err(|e| e.to_string())?;
    // Only now, with the bus known to open, touch the folder. The plant child sees the lock
    // held by its parent and writes into the folder as it is.
    let _dir = output::claim(out, force, "hil run")?;
    let scenario_file = out.join("scenario.toml");
    std::fs::write(&scenario_file, opts.scenario.to_toml_string()).map_err(|e| e.to_string())?;
    let mut flight_child = None;
    if with_flight {
        let mut c = std::process::Command::new(sibling("flight"));
        c.process_group(0);
        c.arg("--bus")
            .arg(bus)
            .arg("--status-log")
            .arg(out.join("flight_status.csv"));
        c.arg("--controller").arg(match opts.flight.controller {
            ControllerChoice::Bdot => "bdot",
            ControllerChoice::Mpc => "mpc",
        });
        if let Some(p) = &common.flight_settings {
            c.arg("--settings").arg(p);
        }
        if realtime.is_none() {
            c.arg("--reproducible");
        }
        if opts.flight_bus_log {
            c.arg("--bus-log").arg(out.join("flight_bus.log"));
        }
        if quiet {
            c.arg("--quiet");
        }
        c.arg("--transport").arg(opts.transport.to_string());
        c.arg("--csp-addr").arg(opts.csp_addrs.flight.to_string());
        c.arg("--csp-peer").arg(opts.csp_addrs.plant.to_string());
        let ready = out.join("flight.ready");
        let _ = std::fs::remove_file(&ready);
        c.arg("--ready-file").arg(&ready);
        let mut child = c.spawn().map_err(|e| cannot_start("flight", &e))?;
        // Start the plant only once the flight socket listens: a first sync sent before that
        // goes unanswered and the run is no longer the same as the in-process one.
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
        flight_child = Some(child);
    }
    let mut p = std::process::Command::new(sibling("plant"));
    p.process_group(0);
    p.arg("--scenario")
        .arg(&scenario_file)
        .arg("--bus")
        .arg(bus)
        .arg("--out")
        .arg(out);
    p.arg("--command-timeout-ms").arg(timeout_ms.to_string());
    if let Some(s) = realtime {
        p.arg("--realtime").arg("--speed").arg(s.to_string());
    }
    if quiet {
        p.arg("--quiet");
    }
    p.arg("--transport").arg(opts.transport.to_string());
    p.arg("--csp-addr").arg(opts.csp_addrs.plant.to_string());
    p.arg("--csp-peer").arg(opts.csp_addrs.flight.to_string());
    let mut plant = match p.spawn() {
        Ok(c) => c,
        Err(e) => {
            if let Some(mut f) = flight_child {
                let _ = f.kill();
                let _ = f.wait();
            }
            return Err(cannot_start("plant", &e));
        }
    };
    let mut forwarded = false;
    let status = loop {
        if let Some(st) = plant.try_wait().map_err(|e| e.to_string())? {
            break st;
        }
        if let Some(sig) = opts.stop.as_ref().and_then(StopFlag::requested) {
            if !forwarded && sig > 0 {
                // SAFETY: kill(2) on our own child's pid; it has not been waited for yet.
                unsafe { libc::kill(plant.id() as libc::pid_t, sig) };
                forwarded = true;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut flight_failed = None;
    if let Some(mut f) = flight_child {
        // The flight process exits on the plant's last sync or its `Finished` heartbeat; give
        // it a moment, then stop it.
        let mut st = None;
        for _ in 0..50 {
            st = f.try_wait().map_err(|e| e.to_string())?;
            if st.is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        flight_failed = match st {
            Some(st) if st.success() => None,
            Some(st) => Some(format!("the flight process exited with {st}")),
            None => {
                let _ = f.kill();
                let _ = f.wait();
                Some("the flight process did not end within 5 s of the plant (stopped it)".into())
            }
        };
    }
    let end = match status.code() {
        Some(0) => Ok(RunEnd::Complete),
        Some(c @ (130 | 143)) => Ok(RunEnd::Interrupted { signal: c - 128 }),
        _ => Err(format!(
            "plant exited with {status}{}",
            match std::fs::read_to_string(out.join("plant_report.json")) {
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
