//! The `hil` command line: arguments, loading a scenario with the flags on top, and
//! dispatching each subcommand to the library.
use crate::ensemble::{self, MemberResult, Perturbation};
use crate::processes::run_two_processes;
use crate::run::{run_in_process, RunOptions};
use clap::{Parser, Subcommand, ValueEnum};
use flight::{ControllerChoice, FlightConfig};
use plant::end::{RunEnd, StopFlag};
use plant::output;
use plant::scenario::Scenario;
use std::io::{BufRead, Write};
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
        /// Print only errors.
        #[arg(long, short)]
        quiet: bool,
    },
    /// A seeded ensemble: N runs with perturbed initial rates, in parallel; one JSON line each.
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
    },
    /// Draws the B-dot versus MPC comparison figure from two run folders.
    Compare {
        /// Output folder of a B-dot run.
        bdot: PathBuf,
        /// Output folder of an MPC run.
        mpc: PathBuf,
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
    /// Merges ensemble JSON-lines files (shards) and prints the statistics as JSON.
    Merge {
        /// Files written by `hil ensemble`.
        files: Vec<PathBuf>,
    },
}

fn load(common: &Common) -> Result<RunOptions, String> {
    let scenario = match &common.scenario {
        Some(p) => Scenario::from_path(p).map_err(|e| format!("{}: {e}", p.display()))?,
        None => Scenario::default(),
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
    Ok(RunOptions {
        scenario,
        flight,
        ..RunOptions::paper(ControllerChoice::Mpc)
    })
}

/// "figures: a.png, a.svg, ..." for the files drawn.
fn figures_line(files: &[PathBuf]) -> String {
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    format!("figures: {}", names.join(", "))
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
            pacing,
            no_plots,
            flight_bus_log,
            quiet,
        } => {
            let mut opts = load(&common)?;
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
            if bus == "virtual" && flight == FlightWhere::External {
                return Err("--flight external needs a real bus: an outside node cannot reach the in-process bus (use --bus vcan0 or can0)".into());
            }
            // Ctrl-C and SIGTERM end the run like its normal end, at the step reached.
            opts.stop = Some(
                StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?,
            );
            // The folder's lock is held until the figures are drawn.
            let mut reached = None;
            let (end, _dir) = if flight == FlightWhere::Mcu {
                if bus != "virtual" || flight_bus_log {
                    return Err("--flight mcu runs on the in-process bus, without --flight-bus-log (the bridge's frames are in bus.log)".into());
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
            if !quiet {
                println!("output: {}", out.display());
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
        } => {
            let base = load(&common)?;
            // A perturbation, not a new initial condition: 1 rad/s keeps every member (within
            // 5 sigma) under the 20 rad/s limit of a scenario's initial rate.
            if !(sigma_rad_s.is_finite() && (0.0..=1.0).contains(&sigma_rad_s)) {
                return Err(format!(
                    "--sigma-rad-s must be within 0..=1 rad/s, got {sigma_rad_s}"
                ));
            }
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
            let p = Perturbation {
                omega_sigma_rad_s: sigma_rad_s,
                vary_seed,
            };
            let mut sink: Box<dyn Write + Send> = match &out {
                Some(path) => Box::new(
                    std::fs::File::create(path)
                        .map_err(|e| format!("cannot create {}: {e}", path.display()))?,
                ),
                None => Box::new(std::io::stdout()),
            };
            let results = ensemble::run_members(&base, &p, &indices, jobs, |r| {
                if let Ok(line) = serde_json::to_string(r) {
                    let _ = writeln!(sink, "{line}");
                    let _ = sink.flush();
                }
            })?;
            let st = ensemble::stats(&results);
            eprintln!(
                "{}",
                serde_json::to_string_pretty(&st).map_err(|e| e.to_string())?
            );
            if st.diverged > 0 {
                eprintln!(
                    "hil: {} of {} members diverged (their state went non-finite; `\"diverged\": true` in their lines)",
                    st.diverged, st.runs
                );
            }
            Ok(0)
        }
        Cmd::Compare {
            bdot,
            mpc,
            out,
            force,
        } => {
            for f in ["comparison.png", "comparison.svg"] {
                output::check_new_file(&out.join(f), force)?;
            }
            let files = plot::plot_comparison(&bdot, &mpc, &out).map_err(|e| e.to_string())?;
            println!("{}", figures_line(&files));
            Ok(0)
        }
        Cmd::Replay(args) => crate::replay::run_replay(args).map(|()| 0),
        Cmd::Merge { files } => {
            if files.is_empty() {
                return Err("merge: give the JSON-lines files of the shards".into());
            }
            let mut all: Vec<MemberResult> = Vec::new();
            for f in &files {
                let file = std::fs::File::open(f)
                    .map_err(|e| format!("cannot open {}: {e}", f.display()))?;
                for (k, line) in std::io::BufReader::new(file).lines().enumerate() {
                    let line = line.map_err(|e| format!("{}:{}: {e}", f.display(), k + 1))?;
                    if line.trim().is_empty() {
                        continue;
                    }
                    all.push(serde_json::from_str(&line).map_err(|e| {
                        format!("{}:{}: not an ensemble result: {e}", f.display(), k + 1)
                    })?);
                }
            }
            all.sort_by_key(|m| m.index);
            all.dedup_by_key(|m| m.index);
            println!(
                "{}",
                serde_json::to_string_pretty(&ensemble::stats(&all)).map_err(|e| e.to_string())?
            );
            Ok(0)
        }
    }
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
