//! `hil run`: one closed-loop run into an output folder.

use super::common::{check_terminal, figures_line, load, Common, CspAddrArgs};
use super::{Command, Exit};
use crate::ensemble;
use crate::processes::{run_two_processes, TwoProcesses};
use crate::run::{run_in_process, RunOptions};
use bus::BusChoice;
use clap::ValueEnum;
use plant::end::{RunEnd, StopFlag};
use plant::output;
use std::path::{Path, PathBuf};

/// The files a run writes into its folder (what a later `--force` may delete): the outputs
/// crate's list of run files, less `run.mcap` (an MCAP file is `--mcap`'s, wherever it goes).
fn run_files() -> Vec<&'static str> {
    outputs::KNOWN_RUN_FILES
        .iter()
        .copied()
        .filter(|f| *f != "run.mcap")
        .collect()
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum FlightWhere {
    /// Our flight software (in-process, or the `flight` binary on SocketCAN).
    Internal,
    /// Only the plant runs; another node on the bus must answer.
    External,
    /// The flight firmware for a Cortex-M4F in QEMU, CAN over its UART in slcan lines
    /// (in-process bus only; see hil/src/mcu.rs).
    Mcu,
}

/// `hil run`'s flags.
#[derive(clap::Args)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    common: Common,
    /// Output folder: new or empty (see --force).
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
    /// Reuse --out although an earlier run wrote it: the files that run recorded in its
    /// marker (.hil-run) are deleted first. A folder holding anything else is refused.
    #[arg(long)]
    force: bool,
    /// `virtual` (in-process) or a SocketCAN interface (vcan0, can0).
    #[arg(long, default_value = "virtual")]
    bus: BusChoice,
    /// Who answers the plant.
    #[arg(long, value_enum, default_value = "internal")]
    flight: FlightWhere,
    /// Between the nodes: native 11-bit frames, or the same messages as CSP packets over
    /// CAN (libcsp's CFP on 29-bit ids): csp1 (CSP 1 / CFP 1) or csp2 (CSP 2 / CFP 2).
    /// With --flight external the board must speak CSP too.
    #[arg(long, default_value = "native")]
    transport: bus::csp::Transport,
    #[command(flatten)]
    csp: CspAddrArgs,
    #[command(flatten)]
    pacing: plant::pacing::PacingArgs,
    /// Do not draw the figures.
    #[arg(long)]
    no_plots: bool,
    /// Also write flight_bus.log: every frame the flight node read and sent, as it saw
    /// them (candump -l; stamps = simulated time of the last Sync in lockstep, wall clock
    /// in real time).
    #[arg(long)]
    flight_bus_log: bool,
    /// Also write the bus log in this format at the end (asc, blf, trc, csv): bus.asc,
    /// bus.blf, ... beside bus.log, which stays (replay, mcap and reruns read it), converted
    /// as `hil convert` does.
    #[arg(long, value_parser = bus::formats::Format::from_name)]
    bus_log_format: Option<bus::formats::Format>,
    /// Also write the run as an MCAP file (raw and decoded frames, truth, flight status; see
    /// `hil mcap`) at the end; an existing file only with --force.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Show a live dashboard in this terminal (rates, m_x, mode, ||F||, frames per id,
    /// checker counters, missing and late commands, bus load) instead of the progress bar;
    /// q stops the run. In-process runs only (on SocketCAN: `hil monitor --bus IFACE`).
    #[arg(long)]
    monitor: bool,
    /// Print only errors.
    #[arg(long, short)]
    quiet: bool,
    /// Rerun member K of an ensemble from its record in FILE (a results file of `hil
    /// ensemble`), with every output of a run; checks that the results equal the record
    /// (exit status 1 if not). Takes the scenario, controller and seeds from the record.
    #[arg(long, num_args = 2, value_names = ["FILE", "K"])]
    member: Option<Vec<String>>,
}

impl Command for RunArgs {
    fn validate(&self) -> Result<(), String> {
        let on_virtual = self.bus.is_virtual();
        if self.bus_log_format == Some(bus::formats::Format::Candump) {
            return Err("--bus-log-format candump: bus.log is written in candump's format already (asc, blf, trc or csv add a copy)".into());
        }
        if self.monitor && !on_virtual {
            let b = &self.bus;
            return Err(format!("--monitor watches the in-process bus; for --bus {b} run `hil monitor --bus {b}` in another terminal"));
        }
        if self.member.is_some() {
            let given = self.common.given();
            if !given.is_empty() {
                return Err(format!(
                    "--member takes every setting from the member's record; leave out {}",
                    given.join(", ")
                ));
            }
            if !on_virtual {
                return Err("--member reruns on the in-process bus, as the ensemble ran".into());
            }
        }
        match self.flight {
            FlightWhere::External if self.flight_bus_log => {
                return Err("--flight-bus-log logs our flight node, which --flight external does not start: record the bus with candump instead".into());
            }
            FlightWhere::External if on_virtual => {
                return Err("--flight external needs a real bus: an outside node cannot reach the in-process bus (use --bus vcan0 or can0)".into());
            }
            FlightWhere::Mcu if !on_virtual || self.flight_bus_log || self.monitor => {
                return Err("--flight mcu runs on the in-process bus, without --flight-bus-log (the bridge's frames are in bus.log) or --monitor".into());
            }
            _ => {}
        }
        if let bus::csp::Transport::Csp(v) = self.transport {
            self.csp.addrs().plant(v).validate()?;
        }
        self.pacing.timing()?;
        if let Some(m) = &self.mcap {
            output::check_new_file(m, self.force)?;
        }
        if self.monitor {
            check_terminal()?;
        }
        Ok(())
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil run");
        for f in self.common.inputs() {
            p.input(f);
        }
        if let Some(m) = &self.member {
            p.input(&m[0]);
        }
        p.dir(&self.out, &run_files());
        if let Some(m) = &self.mcap {
            p.file(m);
        }
        if let Some(name) = self.bus_log_copy() {
            p.file(self.out.join(name));
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let rerun = match &self.member {
            Some(v) => Some(ensemble::rerun::member_from_record(
                Path::new(&v[0]),
                &v[1],
            )?),
            None => None,
        };
        let mut opts = match &rerun {
            Some((o, _)) => o.clone(),
            None => load(&self.common)?,
        };
        self.apply_flags(&mut opts)?;
        // The folder's lock is held until the figures are drawn.
        let (end, code, reached, rerun_error, _dir) = match (self.flight, &self.bus) {
            (FlightWhere::Mcu, _) => {
                let dir = self.claim()?;
                let (s, m) = crate::mcu::run_mcu(&crate::mcu::McuOptions {
                    run: opts.clone(),
                    build_firmware: true,
                })?;
                if !self.quiet {
                    print!("{}{}", s.table(), m.table());
                }
                (
                    s.end.clone(),
                    s.exit_code(),
                    Some(s.duration_s),
                    None,
                    Some(dir),
                )
            }
            (_, BusChoice::Virtual) => {
                let dir = self.claim()?;
                let s = run_in_process(&opts)?;
                if !self.quiet {
                    print!("{}", s.table());
                }
                // Checked now, reported after the figures are drawn (the outputs are kept).
                let rerun_error = rerun.as_ref().and_then(|(o, rec)| {
                    match ensemble::rerun::check_rerun(o, rec, &s) {
                        Ok(note) => {
                            eprintln!("hil: {note}");
                            None
                        }
                        Err(e) => Some(e),
                    }
                });
                (
                    s.end.clone(),
                    s.exit_code(),
                    Some(s.duration_s),
                    rerun_error,
                    Some(dir),
                )
            }
            (flight, BusChoice::SocketCan(iface)) => {
                let end = run_two_processes(&TwoProcesses {
                    opts: &opts,
                    flight_settings: self.common.flight_settings.as_deref(),
                    out: &self.out,
                    bus: iface,
                    with_flight: flight == FlightWhere::Internal,
                    claim: &|| self.claim(),
                })?;
                let code = end.exit_code();
                (end, code, None, None, None)
            }
        };
        self.report_end(&end, reached)?;
        self.draw_and_export()?;
        if let Some(e) = rerun_error {
            return Err(e);
        }
        if code == crate::run::FLIGHT_FAULT_EXIT {
            eprintln!("hil: the flight software failed (see summary.json's status_detail); the run's results are not to be trusted");
        }
        Ok(code)
    }
}

impl RunArgs {
    /// Claims the output folder (the rule in docs/OUTPUTS.md) and records in its manifest
    /// every file a run may write there, so that a later `--force` deletes those and nothing
    /// else (an MCAP file inside the folder included).
    fn claim(&self) -> Result<outputs::OutDir, String> {
        let dir = outputs::claim_for(&self.out, self.force, "hil run", &self.plan()?)?;
        for f in run_files() {
            dir.record(f)?;
        }
        if let Some(name) = self.bus_log_copy() {
            dir.record(&name)?;
        }
        if let Some(m) = &self.mcap {
            let (inside, name) = (m.parent().map(outputs::Plan::resolve), m.file_name());
            if let (Some(parent), Some(name)) = (inside, name) {
                if parent == outputs::Plan::resolve(&self.out) {
                    dir.record(&name.to_string_lossy())?;
                }
            }
        }
        Ok(dir)
    }

    /// The name of `--bus-log-format`'s copy of bus.log in the run folder (`bus.asc`, ...).
    fn bus_log_copy(&self) -> Option<String> {
        self.bus_log_format
            .filter(|f| *f != bus::formats::Format::Candump)
            .map(|f| format!("bus.{}", f.name()))
    }

    /// The transport, output, pacing and display flags on top of the loaded settings.
    fn apply_flags(&self, opts: &mut RunOptions) -> Result<(), String> {
        opts.transport = self.transport;
        opts.csp_addrs = self.csp.addrs();
        opts.out_dir = Some(self.out.clone());
        match self.pacing.timing()? {
            plant::node::Timing::Realtime { speed } => opts.realtime_speed = Some(speed),
            plant::node::Timing::Lockstep { command_timeout } => {
                opts.realtime_speed = None;
                opts.command_timeout = command_timeout;
            }
        }
        opts.board_silence = self.pacing.board_silence()?;
        opts.os_realtime = self.pacing.os_realtime();
        if self.bus.is_virtual() {
            // This thread runs both nodes: asked for now, a refused priority leaves --out as
            // it was (over a real bus the plant process applies it, before it writes).
            opts.os_realtime.apply()?;
        }
        opts.quiet = self.quiet;
        opts.progress = !self.quiet;
        opts.flight_bus_log = self.flight_bus_log;
        opts.monitor = self.monitor;
        // Ctrl-C and SIGTERM end the run like its normal end, at the step reached.
        opts.stop =
            Some(StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?);
        Ok(())
    }

    /// Says how a run that did not complete ended; a diverged run is an error.
    fn report_end(&self, end: &RunEnd, reached: Option<f64>) -> Result<(), String> {
        match (end, end.describe()) {
            (RunEnd::Diverged { .. }, Some(m)) => Err(format!(
                "{m}: see {} (the logs hold the states up to there)",
                self.out.join("summary.json").display()
            )),
            (_, Some(m)) => {
                eprintln!(
                    "hil: {m}{}; the outputs in {} go up to there",
                    reached
                        .map(|t| format!(" at t = {t} s"))
                        .unwrap_or_default(),
                    self.out.display()
                );
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The figures and the MCAP file of a finished run.
    fn draw_and_export(&self) -> Result<(), String> {
        let out = &self.out;
        if !self.no_plots && out.join("truth.csv").exists() {
            match plot::plot_run(out, &format!("{}", out.display())) {
                Ok(files) if !self.quiet => println!("{}", figures_line(&files)),
                Ok(_) => {}
                Err(e) => eprintln!("hil: warning: figures not drawn: {e}"),
            }
        }
        if let Some(m) = &self.mcap {
            let r = crate::mcap_export::export(out, m)?;
            if !self.quiet {
                println!("mcap: {} ({})", m.display(), r.describe());
            }
        }
        if let (Some(name), Some(format)) = (self.bus_log_copy(), self.bus_log_format) {
            let log = out.join("bus.log");
            if log.exists() {
                let (copy, candump) = (out.join(&name), bus::formats::Format::Candump);
                let counts =
                    super::convert::convert_file((&log, candump), (&copy, format), None, true)?;
                if !self.quiet {
                    println!("bus log: {} ({counts})", copy.display());
                }
            }
        }
        if !self.quiet {
            println!("output: {}", out.display());
        }
        Ok(())
    }
}
