//! `hil run --flight mcu`: the flight firmware (`flight/firmware`, built for
//! thumbv7em-none-eabihf) in QEMU's `mps2-an386` as the flight node of the loop.
//!
//! QEMU's UART0 is a TCP client of a socket here (`-serial tcp:127.0.0.1:PORT`); the slcan
//! bridge ([`bus::slcan`]) connects it to the in-process bus the plant runs on, as a USB-CAN
//! adapter would connect a board's UART to a CAN bus.
//!
//! Timing: QEMU runs with `-icount shift=8`: every guest instruction advances the guest's
//! clock by exactly 256 ns, so the 25 MHz APB timer the firmware reads around each step moves
//! by exactly 6.4 ticks per instruction. The firmware reports each step's ticks in its `X`
//! line; here they become instructions (exact) and cycles at the CPI range of the Cortex-M4
//! model of `scripts/mcu-cycles` (1.2-1.6, the high end for the deadline), and the deadline
//! misses at 80 and 168 MHz against the control period. The guest's clock runs by
//! instructions, not by the wall, so this holds however loaded the host is.
//!
//! The bus runs on the wall clock here (not the in-process bus's virtual time: the bus cannot
//! see that QEMU is computing and would fire the plant's command timeout at once); the plant
//! still waits in lockstep for each command, so the frames and their order are those of the
//! host node's run (`tests/tests/mcu_loop.rs` checks bus.log byte for byte).

use crate::run::{RunOptions, Summary};
use bus::slcan::{bridge, BridgeOptions, BridgeReport};
use bus::virtual_bus::VirtualBus;
use bus::CanBus;
use flight::{ControllerChoice, FlightReport};
use plant::node::{Outputs, PlantNode, Timing};
use plant::output::create_log;
use plant::simulation::Simulation;
use protocol::{decode, fault, ControllerKind, FlightMode, Message};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Timer ticks per instruction under `-icount shift=8` (25 MHz x 256 ns).
pub const TICKS_PER_INSTRUCTION: f64 = 6.4;
/// CPI range of the Cortex-M4 model of `scripts/mcu-cycles` (0-wait-state memory).
pub const CPI_RANGE: (f64, f64) = (1.2, 1.6);
/// The clocks the deadline is checked at, MHz.
pub const CLOCKS_MHZ: [f64; 2] = [80.0, 168.0];
/// The firmware's build target.
pub const TARGET: &str = "thumbv7em-none-eabihf";

/// Where cargo puts the firmware image: `$CARGO_TARGET_DIR` (default `target/` of the source
/// tree this `hil` was built from), then `thumbv7em-none-eabihf/release/flight-firmware`.
pub fn default_elf() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
        .join(TARGET)
        .join("release")
        .join("flight-firmware")
}

/// The firmware image: `$HIL_MCU_ELF` if set, else [`default_elf`], built first with cargo
/// (from the source tree this `hil` was built from) when `build`.
pub fn firmware_elf(build: bool, quiet: bool) -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("HIL_MCU_ELF") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("HIL_MCU_ELF={}: no such file", p.display()))
        };
    }
    let elf = default_elf();
    if build {
        if !quiet {
            eprintln!("hil: building the flight firmware (cargo build --release -p flight-firmware --target {TARGET})");
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let st = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
            .args(["build", "-q", "--release", "-p", "flight-firmware", "--target", TARGET])
            .current_dir(&root)
            .status()
            .map_err(|e| format!("cannot run cargo to build the flight firmware: {e} (or set HIL_MCU_ELF to a built image)"))?;
        if !st.success() {
            return Err(format!("building the flight firmware failed ({st}); is the target installed? rustup target add {TARGET}"));
        }
    }
    if elf.is_file() {
        Ok(elf)
    } else {
        Err(format!("no firmware image at {}: build it with cargo build --release -p flight-firmware --target {TARGET} (or set HIL_MCU_ELF)", elf.display()))
    }
}

/// QEMU running the firmware, ended when dropped.
pub struct Qemu(Child);

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The firmware's semihosting start-up line (see `flight/firmware/src/main.rs`): the control
/// law, and `time` (the compute time in FlightStatus) when the plant runs in real time.
pub fn firmware_args(controller: ControllerChoice, realtime: bool) -> String {
    let mut args = match controller {
        ControllerChoice::Bdot => "bdot".to_string(),
        ControllerChoice::Mpc => "mpc".to_string(),
    };
    if realtime {
        args += " time";
    }
    args
}

/// Starts the firmware `elf` in QEMU with the semihosting arguments `args` (see
/// [`firmware_args`]) and returns it with the TCP stream of its UART0 (non-blocking).
pub fn start_firmware(elf: &Path, args: &str) -> Result<(Qemu, std::net::TcpStream), String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")
        .map_err(|e| format!("cannot open a local port for QEMU's serial line: {e}"))?;
    let port = listener.local_addr().map_err(|e| e.to_string())?.port();
    let serial = format!("tcp:127.0.0.1:{port}");
    let qemu = Qemu(start_qemu(
        elf,
        &serial,
        args,
        (Stdio::inherit(), Stdio::null()),
    )?);
    let stream = accept_within(&listener, Duration::from_secs(20))?;
    Ok((qemu, stream))
}

/// QEMU's line for the firmware, its UART0 on `serial` (a QEMU `-serial` device: `tcp:...`,
/// `pty`, `unix:...`, `/dev/ttyUSB0`).
fn start_qemu(
    elf: &Path,
    serial: &str,
    args: &str,
    (stdout, stderr): (Stdio, Stdio),
) -> Result<Child, String> {
    Command::new("qemu-system-arm")
        .args(["-M", "mps2-an386", "-display", "none", "-monitor", "none", "-nodefaults"])
        .args(["-nic", "none", "-icount", "shift=8"])
        .args(["-semihosting-config", &format!("enable=on,target=native,arg={args}")])
        .args(["-serial", serial])
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(|e| {
            format!("cannot start qemu-system-arm: {e} (install it: apt-get install qemu-system-arm, or scripts/setup)")
        })
}

/// `hil mcu-serve`: the firmware in QEMU with its UART0 on a serial device of the caller's,
/// no bridge: e.g. a pty that `slcand` makes a SocketCAN interface of.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// The control law.
    pub controller: ControllerChoice,
    /// The plant runs in real time (the start-up options of `hil run --flight mcu --realtime`).
    pub realtime: bool,
    /// QEMU's `-serial` device for UART0 (`pty`, `tcp:HOST:PORT,server=on,wait=off`, ...).
    pub serial: String,
    /// Where to write the pty's path (with `serial` = `pty`) once QEMU has made it; refused
    /// if the file exists.
    pub pty_file: Option<PathBuf>,
    /// Build the firmware with cargo first.
    pub build_firmware: bool,
    /// Print only errors.
    pub quiet: bool,
}

/// QEMU's message naming the device it made (`-serial pty`).
const PTY_MESSAGE: &str = "char device redirected to ";

/// Runs the firmware in QEMU until `stop` is requested (then `Ok`) or QEMU ends (an error:
/// the firmware never ends by itself). With a pty, prints its path on stdout (and writes it
/// to [`ServeOptions::pty_file`]).
pub fn serve(o: &ServeOptions, stop: &plant::end::StopFlag) -> Result<(), String> {
    if let Some(f) = o.pty_file.as_ref().filter(|f| f.exists()) {
        return Err(format!(
            "--pty-file {}: the file exists (from an earlier run?): delete it first",
            f.display()
        ));
    }
    let elf = firmware_elf(o.build_firmware, o.quiet)?;
    let args = firmware_args(o.controller, o.realtime);
    let mut child = start_qemu(&elf, &o.serial, &args, (Stdio::piped(), Stdio::piped()))?;
    // QEMU's output (its message naming the pty comes on stdout): the pty's path is sent
    // here, the rest passed on to stderr.
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let out: [Option<Box<dyn std::io::Read + Send>>; 2] = [
        child.stdout.take().map(|r| Box::new(r) as _),
        child.stderr.take().map(|r| Box::new(r) as _),
    ];
    for r in out.into_iter().flatten() {
        let tx = tx.clone();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(r).lines().map_while(Result::ok) {
                match line.strip_prefix(PTY_MESSAGE) {
                    Some(rest) => {
                        let dev = rest.split(' ').next().unwrap_or(rest).to_string();
                        let _ = tx.send(dev);
                    }
                    None => eprintln!("{line}"),
                }
            }
        });
    }
    let mut qemu = Qemu(child);
    if !o.quiet {
        eprintln!(
            "hil: flight firmware {} ({args}) in QEMU, UART0 on -serial {}; SIGINT/SIGTERM ends it",
            elf.display(),
            o.serial
        );
    }
    loop {
        if let Ok(dev) = rx.try_recv() {
            println!("{dev}");
            let _ = std::io::stdout().flush();
            if let Some(f) = &o.pty_file {
                // Written whole, then renamed: a reader never sees half a path.
                let mut tmp = f.clone().into_os_string();
                tmp.push(".part");
                std::fs::write(&tmp, format!("{dev}\n"))
                    .and_then(|()| std::fs::rename(&tmp, f))
                    .map_err(|e| format!("cannot write {}: {e}", f.display()))?;
            }
        }
        if stop.requested().is_some() {
            return Ok(());
        }
        match qemu.0.try_wait() {
            Ok(Some(st)) => {
                return Err(format!(
                    "QEMU ended ({st}): the firmware stopped (see its output above)"
                ))
            }
            Ok(None) => {}
            Err(e) => return Err(format!("cannot wait for QEMU: {e}")),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The firmware keeps its own counts; the summary's flight fields come from its frames.
const FLIGHT_FIELDS: &str = "from the firmware's frames on the bus: steps, safe_steps, fallback_steps, max_abs_m_x, max_f_norm, min_v, recoveries; not reported by the firmware (0 here): flight_checker, safe_entries, recovery_triggers, max_residual_evals, max_f_norm_no_switch";

/// Per-step compute of the firmware, and what it means at the clocks checked.
#[derive(Debug, Clone, Serialize)]
pub struct McuTiming {
    /// The firmware image run.
    pub elf: String,
    /// Steps reported.
    pub steps: u64,
    /// Instructions of a step (exact, from the timer under `-icount shift=8`): median.
    pub instructions_median: u64,
    /// The worst step's instructions.
    pub instructions_worst: u64,
    /// Tick of the worst step.
    pub worst_tick: u16,
    /// Cycles of the worst step at the low and high CPI of [`CPI_RANGE`].
    pub cycles_worst: [u64; 2],
    /// The CPI range assumed.
    pub cpi_range: [f64; 2],
    /// The deadline of a step: the control period, s.
    pub deadline_s: f64,
    /// Per clock checked.
    pub clocks: Vec<ClockCheck>,
    /// Serial lines the bridge refused, by reason.
    pub bridge_lines_rejected: u32,
    /// Serial lines the firmware refused (its last report).
    pub firmware_lines_rejected: u16,
    /// What the summary's flight fields hold in an MCU run.
    pub flight_fields: &'static str,
}

/// The worst step and the misses at one clock.
#[derive(Debug, Clone, Serialize)]
pub struct ClockCheck {
    /// Clock, MHz.
    pub mhz: f64,
    /// The worst step's compute time at the high CPI, ms.
    pub worst_ms: f64,
    /// That as a share of the deadline.
    pub worst_share: f64,
    /// Steps whose compute (at the high CPI) took longer than the deadline.
    pub deadline_misses: u64,
}

impl McuTiming {
    fn from_reports(elf: &Path, b: &BridgeReport, deadline_s: f64) -> Self {
        let insn: Vec<u64> = b
            .steps
            .iter()
            .map(|s| (s.ticks as f64 / TICKS_PER_INSTRUCTION).round() as u64)
            .collect();
        let mut sorted = insn.clone();
        sorted.sort_unstable();
        let (worst_k, worst) = insn
            .iter()
            .enumerate()
            .max_by_key(|(_, &x)| x)
            .map(|(k, &x)| (k, x))
            .unwrap_or((0, 0));
        let cyc = |cpi: f64, n: u64| (n as f64 * cpi).round() as u64;
        let clocks = CLOCKS_MHZ
            .iter()
            .map(|&mhz| {
                let t = |n: u64| cyc(CPI_RANGE.1, n) as f64 / (mhz * 1e6);
                ClockCheck {
                    mhz,
                    worst_ms: t(worst) * 1e3,
                    worst_share: t(worst) / deadline_s,
                    deadline_misses: insn.iter().filter(|&&n| t(n) > deadline_s).count() as u64,
                }
            })
            .collect();
        Self {
            elf: elf.display().to_string(),
            steps: insn.len() as u64,
            instructions_median: sorted.get(sorted.len() / 2).copied().unwrap_or(0),
            instructions_worst: worst,
            worst_tick: b.steps.get(worst_k).map(|s| s.tick).unwrap_or(0),
            cycles_worst: [cyc(CPI_RANGE.0, worst), cyc(CPI_RANGE.1, worst)],
            cpi_range: [CPI_RANGE.0, CPI_RANGE.1],
            deadline_s,
            clocks,
            bridge_lines_rejected: b.lines.rejected(),
            firmware_lines_rejected: b.steps.last().map(|s| s.line_errors).unwrap_or(0),
            flight_fields: FLIGHT_FIELDS,
        }
    }

    /// The lines printed after the run's table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "MCU steps            {} (instructions median {}, worst {} at tick {})\n",
            self.steps, self.instructions_median, self.instructions_worst, self.worst_tick
        );
        s += &format!(
            "MCU worst cycles     {} - {} (CPI {} - {})\n",
            self.cycles_worst[0], self.cycles_worst[1], self.cpi_range[0], self.cpi_range[1]
        );
        for c in &self.clocks {
            s += &format!(
                "MCU at {:>3} MHz       worst {:.2} ms = {:.1} % of {} s, {} deadline misses\n",
                c.mhz,
                c.worst_ms,
                100.0 * c.worst_share,
                self.deadline_s,
                c.deadline_misses
            );
        }
        s
    }
}

/// What the flight frames on the bus say, as the host node's report would (the firmware's
/// own counts stay on the MCU).
#[derive(Default)]
struct Watch {
    report: FlightReport,
}

impl Watch {
    fn see(&mut self, f: &bus::CanFrame) {
        let Ok(d) = decode(f) else { return };
        let r = &mut self.report;
        match d.message {
            Message::DipoleCommand(c) => {
                r.frames_sent += 1;
                r.max_abs_m_x = r.max_abs_m_x.max(c.m_x_am2.abs());
            }
            Message::FlightStatus(s) => {
                r.frames_sent += 1;
                r.steps += 1;
                if s.mode == FlightMode::Safe {
                    r.safe_steps += 1;
                }
                // An MPC firmware reporting B-dot with a stale gyro ran its fallback.
                if s.controller == ControllerKind::Bdot && s.faults & fault::GYRO_STALE != 0 {
                    r.fallback_steps += 1;
                }
            }
            Message::MpcStatus(m) => {
                r.frames_sent += 1;
                r.max_f_norm = r.max_f_norm.max(m.f_norm as f64);
                r.min_v = r.min_v.min(m.v_am2);
                r.recoveries += m.recovered as u64;
            }
            Message::FlightHeartbeat(_) => r.frames_sent += 1,
            _ => {}
        }
    }
}

/// The firmware runs the defaults only: refuse a run whose flight settings differ.
fn check_settings(opts: &RunOptions) -> Result<(), String> {
    let d = flight::FlightConfig::default();
    let f = &opts.flight;
    if f.bdot != d.bdot
        || f.mpc != d.mpc
        || f.mpc_precision != d.mpc_precision
        || f.max_sample_age_s != d.max_sample_age_s
        || f.schedule != d.schedule
        || f.estimator != d.estimator
        || f.declare != d.declare
        || f.gyro_fallback != d.gyro_fallback
    {
        return Err("--flight mcu runs the firmware's built-in settings (the defaults of FlightConfig): this run's [flight] settings differ; drop them, or change flight/firmware".into());
    }
    // The bus runs on the wall clock here, so seeded bus faults would not repeat: refused
    // rather than silently left out.
    if opts.scenario.faults.bus.is_active() {
        return Err("--flight mcu does not inject bus faults ([faults.bus] / --drop ...): run without them (sensor and actuator faults work)".into());
    }
    Ok(())
}

/// A run against the firmware.
#[derive(Clone)]
pub struct McuOptions {
    /// The run (plant, flight settings, output folder).
    pub run: RunOptions,
    /// Build the firmware with cargo first (`hil run`); tests use the image built before.
    pub build_firmware: bool,
}

/// Runs the plant against the firmware in QEMU and writes the output folder (truth.csv,
/// bus.log, mcu_steps.csv, summary.json with an `mcu` section).
// Long: the firmware run's set-up, bridge, plant and report in sequence; each step needs the
// previous one's handles.
pub fn run_mcu(opts: &McuOptions) -> Result<(Summary, McuTiming), String> {
    let build = opts.build_firmware;
    let opts = &opts.run;
    check_settings(opts)?;
    let elf = firmware_elf(build, opts.quiet)?;
    let sim = Simulation::new(&opts.scenario).map_err(|e| e.to_string())?;
    let outputs = match &opts.out_dir {
        Some(dir) => crate::run::plant_outputs(dir, opts)?,
        None => Outputs::default(),
    };
    let timing = match opts.realtime_speed {
        Some(speed) => Timing::Realtime { speed },
        None => Timing::Lockstep {
            command_timeout: opts.command_timeout.max(Duration::from_secs(10)),
        },
    };
    let stop = opts.stop.clone().unwrap_or_default();
    let mut plant = PlantNode::new(sim, timing, outputs)
        .quiet(opts.quiet)
        .with_stop(stop.clone());
    let args = firmware_args(opts.flight.controller, opts.realtime_speed.is_some());
    let (qemu, stream) = start_firmware(&elf, &args)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let wall = Instant::now();
    let mut breport = BridgeReport::default();
    let mut watch = Watch::default();
    watch.report.min_v = f64::INFINITY;
    let p = rt.block_on(async {
        let mut line = tokio::net::TcpStream::from_std(stream).map_err(|e| e.to_string())?;
        let bus = VirtualBus::new();
        let mut pb = bus.connect();
        let mut bb = bus.connect();
        let mut wb = bus.connect();
        let pf = plant.run(&mut pb);
        let bf = bridge(&mut line, &mut bb, BridgeOptions::default(), &mut breport);
        let watched = &mut watch;
        let wf = async {
            while let Ok(f) = wb.recv().await {
                watched.see(&f);
            }
        };
        let (mut pf, mut bf, mut wf) = (Box::pin(pf), Box::pin(bf), Box::pin(wf));
        let r = tokio::select! {
            p = &mut pf => p.map_err(|e| format!("the plant node failed: {e}")),
            b = &mut bf => {
                stop.request(0);
                let p = (&mut pf).await;
                match (b, p) {
                    (Err(e), _) => Err(format!("the slcan bridge to QEMU failed: {e}")),
                    (Ok(()), _) => Err("QEMU closed its serial line (the firmware stopped: see its output above)".into()),
                }
            }
            _ = &mut wf => Err("the bus closed".into()),
        };
        drop((pf, bf, wf));
        // Frames of the last step still in flight to the watcher.
        while let Ok(Some(f)) = wb.recv_timeout(Duration::ZERO).await {
            watch.see(&f);
        }
        r
    });
    drop(qemu);
    let mut p = p?;
    p.wall_time_s = wall.elapsed().as_secs_f64();
    if watch.report.min_v == f64::INFINITY {
        watch.report.min_v = 0.0;
    }
    let summary = Summary::from_reports(opts, &p, &watch.report);
    let timing = McuTiming::from_reports(&elf, &breport, opts.scenario.sim.control_period_s);
    if let Some(dir) = &opts.out_dir {
        let mut csv = create_log(dir, "mcu_steps.csv")?;
        let mut w = || -> std::io::Result<()> {
            writeln!(csv, "tick,timer_ticks,instructions,firmware_lines_rejected")?;
            for s in &breport.steps {
                let n = (s.ticks as f64 / TICKS_PER_INSTRUCTION).round() as u64;
                writeln!(csv, "{},{},{},{}", s.tick, s.ticks, n, s.line_errors)?;
            }
            csv.flush()
        };
        w().map_err(|e| format!("writing mcu_steps.csv: {e}"))?;
        let mut json = serde_json::to_value(&summary).map_err(|e| e.to_string())?;
        json["mcu"] = serde_json::to_value(&timing).map_err(|e| e.to_string())?;
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
        std::fs::write(&path, text + "\n")
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok((summary, timing))
}

fn accept_within(
    l: &std::net::TcpListener,
    limit: Duration,
) -> Result<std::net::TcpStream, String> {
    l.set_nonblocking(true).map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    loop {
        match l.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(true).map_err(|e| e.to_string())?;
                let _ = s.set_nodelay(true);
                return Ok(s);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if t0.elapsed() > limit {
                    return Err(format!(
                        "QEMU did not connect its serial line within {} s",
                        limit.as_secs()
                    ));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => return Err(format!("accepting QEMU's serial line: {e}")),
        }
    }
}
