//! The `hil` command line: arguments, loading a scenario with the flags on top, and
//! dispatching each subcommand to the library.
use crate::ensemble::{self, records, Ensemble, Perturbation, Record};
use crate::processes::run_two_processes;
use crate::run::{run_in_process, RunOptions};
use clap::{Parser, Subcommand, ValueEnum};
use flight::{ControllerChoice, FlightConfig};
use plant::end::{RunEnd, StopFlag};
use plant::output;
use plant::scenario::Scenario;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Hardware-in-the-loop detumbling bench for the Q-Li CubeSat (one x-axis magnetorquer).
///
/// `hil run` runs the plant and the flight software together: by default both in this
/// process on the in-process virtual bus (real encoded frames, any machine); with `--bus vcan0`
/// as two processes on SocketCAN; with `--flight external` only the plant, waiting for an
/// outside node (a real OBC) to answer.
///
/// Output folders are never silently mixed: `--out` must be new or empty; a folder an earlier
/// run wrote, or any other non-empty one, is refused unless `--force`, which deletes its
/// contents first. A lock file (DIR/.hil.lock) stops two runs writing one folder at once.
/// summary.json's `status` says how the run ended: complete, interrupted (Ctrl-C or SIGTERM:
/// the logs are flushed up to the time reached; exit status 130 or 143), diverged (the
/// simulated state went non-finite; exit status 1) or failed (an error; exit status 1).
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FlightWhere {
    /// Our flight software (in-process, or the `flight` binary on SocketCAN).
    Internal,
    /// Only the plant runs; another node on the bus must answer.
    External,
    /// The flight firmware for a Cortex-M4F in QEMU, CAN over its UART in slcan lines
    /// (in-process bus only; see hil/src/mcu.rs).
    Mcu,
}

#[derive(clap::Args, Clone)]
pub(crate) struct Common {
    /// Scenario file (TOML); default: the paper's case (scenarios/paper.toml).
    #[arg(long)]
    scenario: Option<PathBuf>,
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
    /// The flags given, by name (a member rerun takes all of them from its record).
    fn given(&self) -> Vec<&'static str> {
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
}

impl CspAddrArgs {
    /// The addresses as the bus layer takes them.
    pub fn addrs(&self) -> bus::csp::CspAddrs {
        bus::csp::CspAddrs {
            plant: self.csp_plant_addr,
            flight: self.csp_flight_addr,
            ..Default::default()
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// One closed-loop run; writes truth.csv, bus.log, flight_status.csv, summary.json, figures.
    Run {
        #[command(flatten)]
        common: Common,
        /// Output folder: new or empty (see --force).
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Use --out even if it is not empty (an earlier run's folder, or any other): its
        /// contents are deleted first.
        #[arg(long)]
        force: bool,
        /// `virtual` (in-process) or a SocketCAN interface (vcan0, can0).
        #[arg(long, default_value = "virtual")]
        bus: String,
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
    },
    /// Writes a run folder (truth.csv, bus.log, flight_status.csv) as one MCAP file for
    /// Foxglove or PlotJuggler: raw CAN frames, every frame decoded into its signals, the
    /// truth state and the flight status, as JSON channels with JSON schemas.
    Mcap {
        /// The run folder (of `hil run` or `plant`).
        run_dir: PathBuf,
        /// The MCAP file (default: RUN_DIR/run.mcap); an existing one only with --force.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
    },
    /// A live dashboard of the frames on a SocketCAN interface (a run of `hil run --bus`,
    /// `plant` or a real OBC): it only listens. Ends at the plant's last step, or on q.
    Monitor {
        /// The CAN interface (vcan0, can0).
        #[arg(long, default_value = "vcan0")]
        bus: String,
        /// The run's transport: native, or csp1 / csp2 (CFP frames are decoded back to the
        /// native frames they carry).
        #[arg(long, default_value = "native")]
        transport: bus::csp::Transport,
        #[command(flatten)]
        csp: CspAddrArgs,
    },
    /// The flight firmware in QEMU (mps2-an386) with its UART0 on a serial device, no bridge:
    /// e.g. `--serial pty` for `slcand` to make a SocketCAN interface of (docs/OBC_GUIDE.md
    /// section 10). Prints the pty's path; runs until SIGINT/SIGTERM.
    McuServe {
        /// Control law of the firmware.
        #[arg(long, value_enum, default_value = "mpc")]
        controller: ControllerChoice,
        /// The plant runs in real time: the start-up options of `hil run --flight mcu
        /// --realtime` (the compute time in FlightStatus).
        #[arg(long)]
        realtime: bool,
        /// QEMU's -serial device for UART0: pty, tcp:HOST:PORT,server=on,wait=off,
        /// unix:PATH,server=on,wait=off, /dev/ttyUSB0, ...
        #[arg(long, default_value = "pty")]
        serial: String,
        /// Also write the pty's path into this file (once QEMU has made it); it must not exist.
        #[arg(long)]
        pty_file: Option<PathBuf>,
        /// Do not build the firmware first (use the image built before, or $HIL_MCU_ELF).
        #[arg(long)]
        no_build: bool,
        /// Print only errors.
        #[arg(short, long)]
        quiet: bool,
    },
    /// A seeded ensemble: N runs with perturbed initial rates (and the dispersions of the
    /// scenario's [ensemble] table), in parallel; one JSON line each, with the member's inputs.
    /// A progress bar on stderr (when a terminal); the statistics on stdout with --out (on
    /// stderr without, where stdout carries the lines). Exit status 1 if a member failed (its
    /// line says why).
    Ensemble {
        #[command(flatten)]
        common: Common,
        /// Members.
        #[arg(long, default_value_t = 8)]
        runs: usize,
        /// Standard deviation of the initial-rate perturbation per axis, rad/s (at most 1).
        #[arg(long, default_value_t = 1e-3)]
        sigma_rad_s: f64,
        /// Also vary the noise seed per member.
        #[arg(long)]
        vary_seed: bool,
        /// Run only shard i of n (members with index = i mod n).
        #[arg(long)]
        shard: Option<String>,
        /// Parallel runs (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// JSON-lines output file (default: stdout); an existing one only with --force.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
        /// Check the settings and make every member's inputs, run nothing; prints the
        /// ensemble's settings record (JSON).
        #[arg(long)]
        dry_run: bool,
    },
    /// Draws the comparison figure of two run folders (a B-dot and an MPC run, in any order):
    /// each panel is labelled with the controller its run's summary.json names, B-dot on top.
    Compare {
        /// Output folder of one run.
        a: PathBuf,
        /// Output folder of the other run.
        b: PathBuf,
        /// Where to write comparison.png/.svg (existing ones only with --force).
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Overwrite an existing comparison.png/.svg.
        #[arg(long)]
        force: bool,
    },
    /// Replays a recorded candump log's sensor frames into flight software and compares its
    /// answers with the recorded commands (exit status 1 on a mismatch).
    Replay(crate::replay::ReplayArgs),
    /// Decodes a candump log of a CSP run (its 29-bit CFP frames, e.g. `candump -L vcan0`)
    /// into the native frames its packets carry between plant and flight, written as a candump
    /// log to stdout (each stamped with the time of its packet's last frame); counts on stderr.
    CspDecode {
        /// The candump log (`candump -l` or `-L` format).
        log: PathBuf,
        /// csp1 or csp2: the run's transport.
        #[arg(long)]
        transport: bus::csp::Transport,
        #[command(flatten)]
        csp: CspAddrArgs,
    },
    /// Merges ensemble JSON-lines files (shards) and prints the statistics as JSON. Refuses
    /// shards of different ensembles and members recorded twice; failed or missing members
    /// are named on stderr and make the exit status 1 (unless --allow-incomplete).
    Merge {
        /// Files written by `hil ensemble`.
        files: Vec<PathBuf>,
        /// Exit status 0 even when members failed or are missing (still reported).
        #[arg(long)]
        allow_incomplete: bool,
    },
    /// Draws the detumble-time distribution (CDF, one curve per ensemble, e.g. per controller)
    /// of ensemble results files: DIR/detumble_cdf.png and .svg.
    EnsemblePlot {
        /// Files written by `hil ensemble` (shards of one or more ensembles).
        files: Vec<PathBuf>,
        /// Output folder (created); existing figures only with --force.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Overwrite existing detumble_cdf.png/.svg.
        #[arg(long)]
        force: bool,
    },
}

/// A scenario file and its `[ensemble]` table (read by `hil ensemble` only; the plant does
/// not know it, so it is taken out before the scenario is parsed).
fn read_scenario(p: &std::path::Path) -> Result<(Scenario, Option<toml::Value>), String> {
    let text =
        std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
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
struct Loaded {
    opts: RunOptions,
    /// The scenario's `[ensemble]` table.
    ensemble: Option<toml::Value>,
    /// The `--flight-settings` file's text.
    flight_settings_toml: Option<String>,
}

fn load(common: &Common) -> Result<RunOptions, String> {
    let l = load_all(common)?;
    if l.ensemble.is_some() {
        eprintln!("hil: note: the scenario's [ensemble] table is for `hil ensemble`; this run uses the nominal values");
    }
    Ok(l.opts)
}

fn load_all(common: &Common) -> Result<Loaded, String> {
    let (scenario, ensemble) = match &common.scenario {
        Some(p) => read_scenario(p)?,
        None => (Scenario::default(), None),
    };
    let flight_settings_toml = match &common.flight_settings {
        Some(p) => Some(
            std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?,
        ),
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
fn figures_line(files: &[PathBuf]) -> String {
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    format!("figures: {}", names.join(", "))
}

/// The dashboard needs a terminal on stdin and stdout (keys in, screen out).
fn check_terminal() -> Result<(), String> {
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

/// The exit status of a command that did not fail.
type Exit = u8;

fn run_cmd(cmd: Cmd) -> Result<Exit, String> {
    match cmd {
        Cmd::Run {
            common,
            out,
            force,
            bus,
            flight,
            transport,
            csp,
            pacing,
            no_plots,
            flight_bus_log,
            mcap,
            monitor,
            quiet,
            member,
        } => {
            if let Some(m) = &mcap {
                output::check_new_file(m, force)?;
            }
            if monitor {
                if bus != "virtual" {
                    return Err(format!("--monitor watches the in-process bus; for --bus {bus} run `hil monitor --bus {bus}` in another terminal"));
                }
                check_terminal()?;
            }
            let rerun = match &member {
                Some(v) => {
                    let given = common.given();
                    if !given.is_empty() {
                        return Err(format!(
                            "--member takes every setting from the member's record; leave out {}",
                            given.join(", ")
                        ));
                    }
                    if bus != "virtual" {
                        return Err(
                            "--member reruns on the in-process bus, as the ensemble ran".into()
                        );
                    }
                    Some(ensemble::rerun::member_from_record(
                        std::path::Path::new(&v[0]),
                        &v[1],
                    )?)
                }
                None => None,
            };
            let mut opts = match &rerun {
                Some((o, _)) => o.clone(),
                None => load(&common)?,
            };
            opts.transport = transport;
            opts.csp_addrs = csp.addrs();
            if let bus::csp::Transport::Csp(v) = transport {
                opts.csp_addrs.plant(v).validate()?;
            }
            opts.out_dir = Some(out.clone());
            match pacing.timing()? {
                plant::node::Timing::Realtime { speed } => opts.realtime_speed = Some(speed),
                plant::node::Timing::Lockstep { command_timeout } => {
                    opts.realtime_speed = None;
                    opts.command_timeout = command_timeout;
                }
            }
            opts.quiet = quiet;
            opts.progress = !quiet;
            if flight_bus_log && flight == FlightWhere::External {
                return Err("--flight-bus-log logs our flight node, which --flight external does not start: record the bus with candump instead".into());
            }
            opts.flight_bus_log = flight_bus_log;
            opts.monitor = monitor;
            if bus == "virtual" && flight == FlightWhere::External {
                return Err("--flight external needs a real bus: an outside node cannot reach the in-process bus (use --bus vcan0 or can0)".into());
            }
            // Ctrl-C and SIGTERM end the run like its normal end, at the step reached.
            opts.stop = Some(
                StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?,
            );
            // The folder's lock is held until the figures are drawn.
            let mut reached = None;
            let mut rerun_error = None;
            let (end, _dir) = if flight == FlightWhere::Mcu {
                if bus != "virtual" || flight_bus_log || monitor {
                    return Err("--flight mcu runs on the in-process bus, without --flight-bus-log (the bridge's frames are in bus.log) or --monitor".into());
                }
                let dir = output::claim(&out, force, "hil run")?;
                let (s, m) = crate::mcu::run_mcu(&crate::mcu::McuOptions {
                    run: opts.clone(),
                    build_firmware: true,
                })?;
                if !quiet {
                    print!("{}{}", s.table(), m.table());
                }
                reached = Some(s.duration_s);
                (s.end, Some(dir))
            } else if bus == "virtual" {
                let dir = output::claim(&out, force, "hil run")?;
                let s = run_in_process(&opts)?;
                if !quiet {
                    print!("{}", s.table());
                }
                reached = Some(s.duration_s);
                // Checked now, reported after the figures are drawn (the outputs are kept).
                if let Some((o, rec)) = &rerun {
                    match ensemble::rerun::check_rerun(o, rec, &s) {
                        Ok(note) => eprintln!("hil: {note}"),
                        Err(e) => rerun_error = Some(e),
                    }
                }
                (s.end, Some(dir))
            } else {
                let end = run_two_processes(
                    &opts,
                    &common,
                    &out,
                    &bus,
                    flight == FlightWhere::Internal,
                    force,
                )?;
                (end, None)
            };
            match (&end, end.describe()) {
                (RunEnd::Diverged { .. }, Some(m)) => {
                    return Err(format!(
                        "{m}: see {} (the logs hold the states up to there)",
                        out.join("summary.json").display()
                    ))
                }
                (_, Some(m)) => eprintln!(
                    "hil: {m}{}; the outputs in {} go up to there",
                    reached
                        .map(|t| format!(" at t = {t} s"))
                        .unwrap_or_default(),
                    out.display()
                ),
                _ => {}
            }
            if !no_plots && out.join("truth.csv").exists() {
                match plot::plot_run(&out, &format!("{}", out.display())) {
                    Ok(files) if !quiet => println!("{}", figures_line(&files)),
                    Ok(_) => {}
                    Err(e) => eprintln!("hil: warning: figures not drawn: {e}"),
                }
            }
            if let Some(m) = &mcap {
                let r = crate::mcap_export::export(&out, m)?;
                if !quiet {
                    println!("mcap: {} ({})", m.display(), r.describe());
                }
            }
            if !quiet {
                println!("output: {}", out.display());
            }
            if let Some(e) = rerun_error {
                return Err(e);
            }
            Ok(end.exit_code())
        }
        Cmd::Ensemble {
            common,
            runs,
            sigma_rad_s,
            vary_seed,
            shard,
            jobs,
            out,
            force,
            dry_run,
        } => {
            let loaded = load_all(&common)?;
            let base = loaded.opts;
            // A perturbation, not a new initial condition: 1 rad/s keeps every member (within
            // 5 sigma) under the 20 rad/s limit of a scenario's initial rate.
            if !(sigma_rad_s.is_finite() && (0.0..=1.0).contains(&sigma_rad_s)) {
                return Err(format!(
                    "--sigma-rad-s must be within 0..=1 rad/s, got {sigma_rad_s}"
                ));
            }
            let dispersions = match loaded.ensemble {
                Some(v) => {
                    let d = ensemble::dispersion::Dispersions::from_value(v).map_err(|e| {
                        format!(
                            "{}: {e}",
                            common
                                .scenario
                                .as_deref()
                                .unwrap_or(std::path::Path::new(""))
                                .display()
                        )
                    })?;
                    d.check_keys(&base.scenario)?;
                    Some(d)
                }
                None => None,
            };
            if let Some(path) = &out {
                output::check_new_file(path, force)?;
            }
            let (i, n) = match &shard {
                Some(s) => ensemble::parse_shard(s)?,
                None => (0, 1),
            };
            let indices: Vec<usize> = (0..runs).filter(|k| k % n == i).collect();
            let jobs = jobs.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            let e = Ensemble {
                dispersions,
                flight_settings_toml: loaded.flight_settings_toml,
                ..Ensemble::new(
                    base,
                    Perturbation {
                        omega_sigma_rad_s: sigma_rad_s,
                        vary_seed,
                    },
                    runs,
                )
            };
            // Every member's inputs are made (and checked) before the file is created.
            for &k in &indices {
                e.member(k)?;
            }
            if dry_run {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&e.info()).map_err(|e| e.to_string())?
                );
                return Ok(0);
            }
            let mut sink: Box<dyn Write + Send> = match &out {
                Some(path) => Box::new(
                    std::fs::File::create(path)
                        .map_err(|e| format!("cannot create {}: {e}", path.display()))?,
                ),
                None => Box::new(std::io::stdout()),
            };
            let bar = member_progress(indices.len());
            let mut write_error = None;
            let records = ensemble::run_ensemble(&e, &indices, jobs, |r| {
                let line = r.to_line().and_then(|line| {
                    writeln!(sink, "{line}")
                        .and_then(|()| sink.flush())
                        .map_err(|e| e.to_string())
                });
                if let (Err(err), None) = (line, &write_error) {
                    write_error = Some(err);
                }
                if let Some(b) = &bar {
                    b.inc(1);
                }
            })?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            if let Some(err) = write_error {
                return Err(format!("cannot write the results: {err}"));
            }
            let done: Vec<_> = records
                .iter()
                .filter_map(|r| match r {
                    Record::Done(m) => Some(m.clone()),
                    Record::Failed(_) => None,
                })
                .collect();
            let st = ensemble::stats(&done);
            let text = serde_json::to_string_pretty(&st).map_err(|e| e.to_string())?;
            if out.is_some() {
                println!("{text}");
            } else {
                eprintln!("{text}");
            }
            if st.diverged > 0 {
                eprintln!(
                    "hil: {} of {} members diverged (their state went non-finite; `\"diverged\": true` in their lines)",
                    st.diverged, st.runs
                );
            }
            let failed: Vec<String> = records
                .iter()
                .filter_map(|r| match r {
                    Record::Failed(f) => Some(format!("member {}: {}", f.index, f.failed)),
                    Record::Done(_) => None,
                })
                .collect();
            if !failed.is_empty() {
                return Err(format!(
                    "{} of {} members failed (their lines say why; `hil run --member FILE K` reruns one): {}",
                    failed.len(),
                    records.len(),
                    failed.join("; ")
                ));
            }
            Ok(0)
        }
        Cmd::Compare { a, b, out, force } => {
            for f in ["comparison.png", "comparison.svg"] {
                output::check_new_file(&out.join(f), force)?;
            }
            let files = crate::compare::compare_runs(&a, &b, &out)?;
            println!("{}", figures_line(&files));
            Ok(0)
        }
        Cmd::Mcap {
            run_dir,
            out,
            force,
        } => {
            let out = out.unwrap_or_else(|| run_dir.join("run.mcap"));
            output::check_new_file(&out, force)?;
            let r = crate::mcap_export::export(&run_dir, &out)?;
            println!("{}: {}", out.display(), r.describe());
            Ok(0)
        }
        Cmd::Monitor {
            bus,
            transport,
            csp,
        } => {
            let csp = crate::monitor::sniffer(transport, csp.addrs())?;
            check_terminal()?;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| e.to_string())?;
            let s = rt.block_on(async {
                let mut b = bus::AnyBus::open_socketcan(&bus, &[]).map_err(|e| e.to_string())?;
                crate::monitor::watch(&mut b, &bus, None, std::time::Duration::from_secs(1), csp)
                    .await
            })?;
            let c = s.checker.counts();
            println!(
                "hil monitor: {bus}: {} frames ({} accepted), {} commands missing, {} late",
                s.ids.values().map(|c| c.total).sum::<u64>(),
                c.ok,
                s.commands_missing,
                s.commands_late
            );
            Ok(0)
        }
        Cmd::McuServe {
            controller,
            realtime,
            serial,
            pty_file,
            no_build,
            quiet,
        } => {
            let stop =
                StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
            let o = crate::mcu::ServeOptions {
                controller,
                realtime,
                serial,
                pty_file,
                build_firmware: !no_build,
                quiet,
            };
            crate::mcu::serve(&o, &stop).map(|()| 0)
        }
        Cmd::Replay(args) => crate::replay::run_replay(args).map(|()| 0),
        Cmd::CspDecode {
            log,
            transport,
            csp,
        } => {
            let bus::csp::Transport::Csp(version) = transport else {
                return Err("csp-decode: --transport must be csp1 or csp2".into());
            };
            let addrs = csp.addrs();
            let file = std::fs::File::open(&log)
                .map_err(|e| format!("cannot open {}: {e}", log.display()))?;
            let stdout = std::io::stdout().lock();
            let counts = crate::csp_decode::decode(
                std::io::BufReader::new(file),
                std::io::BufWriter::new(stdout),
                version,
                addrs,
            )
            .map_err(|e| format!("{}: {e}", log.display()))?;
            eprintln!("{counts}");
            Ok(0)
        }
        Cmd::Merge {
            files,
            allow_incomplete,
        } => {
            if files.is_empty() {
                return Err("merge: give the JSON-lines files of the shards".into());
            }
            let m = records::merge(records::read_files(&files)?)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&ensemble::stats(&m.results))
                    .map_err(|e| e.to_string())?
            );
            match m.incomplete() {
                Some(why) if allow_incomplete => {
                    eprintln!("hil: merge: incomplete ensemble: {why}");
                    Ok(0)
                }
                Some(why) => Err(format!(
                    "incomplete ensemble (the statistics above are over the {} members that ran): {why}",
                    m.results.len()
                )),
                None => Ok(0),
            }
        }
        Cmd::EnsemblePlot { files, out, force } => {
            if files.is_empty() {
                return Err("ensemble-plot: give the JSON-lines files of the ensembles".into());
            }
            for f in ["detumble_cdf.png", "detumble_cdf.svg"] {
                output::check_new_file(&out.join(f), force)?;
            }
            let curves = cdf_curves(records::read_files(&files)?)?;
            let files = plot::plot_detumble_cdf(&curves, &out).map_err(|e| e.to_string())?;
            println!("{}", figures_line(&files));
            Ok(0)
        }
    }
}

/// One CDF curve per ensemble in `all` (grouped by their settings, each checked as by merge).
fn cdf_curves(all: Vec<records::Located>) -> Result<Vec<plot::CdfCurve>, String> {
    let mut groups: Vec<(Option<ensemble::EnsembleInfo>, Vec<records::Located>)> = Vec::new();
    for l in all {
        let info = l.record.ensemble().cloned();
        match groups.iter_mut().find(|(i, _)| *i == info) {
            Some((_, v)) => v.push(l),
            None => groups.push((info, vec![l])),
        }
    }
    let mut curves = Vec::new();
    for (_, g) in groups {
        let m = records::merge(g)?;
        if let Some(why) = m.incomplete() {
            eprintln!("hil: ensemble-plot: incomplete ensemble: {why}");
        }
        let (controller, duration_s) = match &m.info {
            Some(i) => (i.controller.clone(), i.duration_s),
            None => (
                m.results
                    .first()
                    .map(|r| r.controller.clone())
                    .unwrap_or_default(),
                m.results
                    .iter()
                    .filter_map(|r| r.detumble_all_s)
                    .fold(0.0, f64::max),
            ),
        };
        let st = ensemble::stats(&m.results);
        curves.push(plot::CdfCurve {
            name: format!(
                "{controller} ({}/{} detumbled{})",
                st.detumbled,
                st.runs,
                m.info
                    .as_ref()
                    .map(|i| format!(
                        ", sigma {} rad/s{}, scenario {}",
                        i.sigma_rad_s,
                        if i.dispersions_hash == "none" {
                            ""
                        } else {
                            ", dispersed"
                        },
                        &i.scenario_hash[..8.min(i.scenario_hash.len())]
                    ))
                    .unwrap_or_default()
            ),
            times_min: m
                .results
                .iter()
                .filter(|r| !r.diverged)
                .filter_map(|r| r.detumble_all_s.map(|t| t / 60.0))
                .collect(),
            members: m.results.len() + m.failed.len() + m.missing.len(),
            horizon_min: duration_s / 60.0,
        });
    }
    Ok(curves)
}

/// A progress bar of members done on stderr (hidden when stderr is not a terminal).
fn member_progress(n: usize) -> Option<indicatif::ProgressBar> {
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(n as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} members  {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(pb)
}

/// Parses the command line and runs it; the `hil` binary is this function.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run_cmd(cli.cmd) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("hil: error: {e}");
            ExitCode::FAILURE
        }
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
        let d = ensemble::dispersion::Dispersions::from_value(ens.unwrap()).unwrap();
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
