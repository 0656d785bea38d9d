//! The flight firmware (flight/firmware, thumbv7em-none-eabihf) in QEMU's mps2-an386 as the
//! flight node of the loop (`hil run --flight mcu`), against the host flight node.
//!
//! Needs qemu-system-arm (scripts/setup installs it) and the firmware image, built before the
//! tests by scripts/test-all (`cargo build --release -p flight-firmware --target
//! thumbv7em-none-eabihf`; or HIL_MCU_ELF=path). Without them each test fails and says what
//! is missing; MCU_TESTS=0 skips them, loudly.

use hil::mcu::{
    firmware_args, firmware_elf, run_mcu, serve, start_firmware, McuOptions, ServeOptions,
};
use hil::{run_in_process, RunOptions};
use protocol::slcan::{self, Command, LineReader};
use protocol::{decode, encode, CanFrame, Gyro, Mag, Message, Sync};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The image, or `None` when MCU_TESTS=0 (said on stderr).
fn elf(test: &str) -> Option<PathBuf> {
    if std::env::var("MCU_TESTS").as_deref() == Ok("0") {
        eprintln!("SKIPPED {test}: MCU_TESTS=0");
        return None;
    }
    let qemu = std::process::Command::new("qemu-system-arm")
        .arg("--version")
        .output();
    assert!(
        qemu.is_ok_and(|o| o.status.success()),
        "{test}: qemu-system-arm is missing: run scripts/setup (or apt-get install qemu-system-arm), or skip with MCU_TESTS=0"
    );
    Some(firmware_elf(false, true).unwrap_or_else(|e| panic!("{test}: {e}")))
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mcu_loop-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `seconds` of the paper's case with `controller` on the host node and on the firmware;
/// returns both folders and the firmware's timing.
fn both(
    controller: flight::ControllerChoice,
    seconds: f64,
    name: &str,
) -> (PathBuf, PathBuf, hil::mcu::McuTiming) {
    let mut o = RunOptions::paper(controller);
    o.scenario.sim.duration_s = seconds;
    let host = out_dir(&format!("{name}-host"));
    o.out_dir = Some(host.clone());
    run_in_process(&o).expect("host run");
    let mcu = out_dir(&format!("{name}-mcu"));
    o.out_dir = Some(mcu.clone());
    let (s, t) = run_mcu(&McuOptions {
        run: o,
        build_firmware: false,
    })
    .expect("MCU run");
    assert_eq!(s.status, "complete");
    (host, mcu, t)
}

fn same_bus_log(host: &Path, mcu: &Path) {
    let a = std::fs::read(host.join("bus.log")).unwrap();
    let b = std::fs::read(mcu.join("bus.log")).unwrap();
    assert!(a.len() > 1000, "a real log");
    if a != b {
        let (la, lb): (Vec<_>, Vec<_>) = (
            a.split(|&c| c == b'\n').collect(),
            b.split(|&c| c == b'\n').collect(),
        );
        let k = la
            .iter()
            .zip(&lb)
            .position(|(x, y)| x != y)
            .unwrap_or(la.len().min(lb.len()));
        panic!(
            "bus.log differs at line {}: host {:?}, MCU {:?}",
            k + 1,
            la.get(k).map(|l| String::from_utf8_lossy(l)),
            lb.get(k).map(|l| String::from_utf8_lossy(l))
        );
    }
}

#[test]
fn bdot_on_the_mcu_sends_the_host_nodes_frames_byte_for_byte() {
    let Some(_) = elf("bdot_on_the_mcu") else {
        return;
    };
    let (host, mcu, t) = both(flight::ControllerChoice::Bdot, 10.0, "bdot");
    same_bus_log(&host, &mcu);
    assert_eq!(t.steps, 100, "one report per step");
    // B-dot is a few thousand instructions: far inside the 0.1 s period at either clock.
    assert!(
        t.instructions_worst > 500 && t.instructions_worst < 100_000,
        "{t:?}"
    );
    assert!(t.clocks.iter().all(|c| c.deadline_misses == 0), "{t:?}");
    assert_eq!((t.bridge_lines_rejected, t.firmware_lines_rejected), (0, 0));
    let csv = std::fs::read_to_string(mcu.join("mcu_steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 101);
    let _ = std::fs::remove_dir_all(host);
    let _ = std::fs::remove_dir_all(mcu);
}

#[test]
fn mpc_on_the_mcu_sends_the_host_nodes_frames_byte_for_byte_and_is_timed() {
    let Some(_) = elf("mpc_on_the_mcu") else {
        return;
    };
    let (host, mcu, t) = both(flight::ControllerChoice::Mpc, 4.0, "mpc");
    same_bus_log(&host, &mcu);
    assert_eq!(t.steps, 40);
    // The timing is consistent: the same worst step at both clocks, in proportion, and a
    // miss exactly when the worst step's compute at the high CPI exceeds the period.
    let (c80, c168) = (&t.clocks[0], &t.clocks[1]);
    assert!(
        (c80.worst_ms / c168.worst_ms - 168.0 / 80.0).abs() < 1e-9,
        "{t:?}"
    );
    let worst_s = |mhz: f64| t.cycles_worst[1] as f64 / (mhz * 1e6);
    assert!((worst_s(80.0) * 1e3 - c80.worst_ms).abs() < 1e-9);
    for c in &t.clocks {
        assert_eq!(
            c.deadline_misses == 0,
            worst_s(c.mhz) <= t.deadline_s,
            "{t:?}"
        );
    }
    // The MPC costs orders of magnitude more than B-dot (scripts/mcu-cycles: millions).
    assert!(t.instructions_median > 100_000, "{t:?}");
    assert!(t.cycles_worst[0] < t.cycles_worst[1]);
    let _ = std::fs::remove_dir_all(host);
    let _ = std::fs::remove_dir_all(mcu);
}

/// Reads lines from the firmware until a step report; returns the frames, the report and the
/// error replies (BEL) seen.
fn read_step(s: &mut std::net::TcpStream) -> (Vec<CanFrame>, slcan::StepReport, u32) {
    let mut r = LineReader::new();
    let (mut frames, mut bels) = (vec![], 0);
    let t0 = Instant::now();
    let mut b = [0u8; 256];
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "no step report from the firmware"
        );
        let n = match s.read(&mut b) {
            Ok(0) => panic!("QEMU closed the line"),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        for &c in &b[..n] {
            match r.push(c) {
                Some(Ok(Command::Frame(f))) => frames.push(f),
                Some(Ok(Command::StepReport(rep))) => return (frames, rep, bels),
                Some(Ok(Command::ErrorReply)) => bels += 1,
                Some(other) => panic!("unexpected line from the firmware: {other:?}"),
                None => {}
            }
        }
    }
}

#[test]
fn the_firmware_counts_and_skips_bad_serial_input_and_answers_the_next_step() {
    let Some(elf) = elf("firmware_bad_input") else {
        return;
    };
    let (_qemu, mut s) = start_firmware(&elf, "bdot").expect("QEMU");
    let mut input = b"C\rS8\rO\r".to_vec();
    input.extend_from_slice(b"hello world\r"); // garbage
    input.extend_from_slice(&[b'7'; 200]); // an overlong line
    input.extend_from_slice(b"\r");
    input.extend_from_slice(b"t0208AB\r"); // a frame cut mid-line
    input.extend_from_slice(b"t02\xff8\r"); // not ASCII
    input.extend_from_slice(&step_zero_lines());
    s.write_all(&input).unwrap();
    let (frames, report, bels) = read_step(&mut s);
    assert_eq!(bels, 4, "one BEL per bad line");
    assert_eq!(report.tick, 0);
    assert_eq!(report.line_errors, 4, "the firmware counted the bad lines");
    let msgs: Vec<Message> = frames.iter().map(|f| decode(f).unwrap().message).collect();
    assert!(
        matches!(msgs.first(), Some(Message::DipoleCommand(d)) if d.tick == 0 && d.enable),
        "{msgs:?}"
    );
    assert!(matches!(msgs.get(1), Some(Message::FlightStatus(st)) if st.tick == 0));
    assert!(msgs
        .iter()
        .any(|m| matches!(m, Message::FlightHeartbeat(_))));
}

/// One step's slcan lines (Sync, Gyro, Mag of tick 0) for the firmware.
fn step_zero_lines() -> Vec<u8> {
    let sync = Sync {
        tick: 0,
        time_s: 0.0,
        gyro_follows: true,
        mag_follows: true,
        last: false,
    };
    let gyro = Gyro {
        rate_rad_s: [0.1, 0.05, -0.05],
        saturated: [false; 3],
        fresh: true,
    };
    let mag = Mag {
        field_t: [2e-5, -1e-5, 3e-5],
        saturated: [false; 3],
        fresh: true,
    };
    let mut v = vec![];
    for m in [Message::Sync(sync), Message::Gyro(gyro), Message::Mag(mag)] {
        let f = encode::<CanFrame>(&m, 0).unwrap();
        v.extend_from_slice(slcan::emit_frame(&f).as_bytes());
    }
    v
}

#[test]
fn mcu_serve_puts_the_firmware_on_a_pty_with_hil_runs_start_up_options() {
    // `hil mcu-serve --serial pty` (what t09_slcand gives slcand): the firmware answers
    // slcan on the pty it names, a step with its frames and an X report (which the kernel's
    // slcan driver drops), and a stop ends QEMU (the pty closes).
    let Some(_) = elf("mcu_serve_pty") else {
        return;
    };
    // The start-up options are those of `hil run --flight mcu` (one function makes both).
    assert_eq!(firmware_args(flight::ControllerChoice::Bdot, false), "bdot");
    assert_eq!(
        firmware_args(flight::ControllerChoice::Mpc, true),
        "mpc time"
    );
    let dir = out_dir("serve");
    std::fs::create_dir_all(&dir).unwrap();
    let pty_file = dir.join("pty");
    let stop = plant::end::StopFlag::new();
    let o = ServeOptions {
        controller: flight::ControllerChoice::Bdot,
        realtime: false,
        serial: "pty".into(),
        pty_file: Some(pty_file.clone()),
        build_firmware: false,
        quiet: true,
    };
    let st = stop.clone();
    let again = o.clone();
    let server = std::thread::spawn(move || serve(&o, &st));
    let t0 = Instant::now();
    let pty = loop {
        if let Ok(p) = std::fs::read_to_string(&pty_file) {
            break p.trim().to_string();
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no pty file");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(pty.starts_with("/dev/"), "{pty}");
    // Raw: no echo back to the firmware, \r kept.
    let raw = std::process::Command::new("stty")
        .args(["-F", &pty, "raw", "-echo"])
        .status()
        .expect("stty");
    assert!(raw.success());
    let mut w = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&pty)
        .unwrap();
    let mut r = w.try_clone().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<u8>();
    let reader = std::thread::spawn(move || {
        let mut b = [0u8; 256];
        // Ends when QEMU closes the pty (EOF or EIO).
        while let Ok(n @ 1..) = r.read(&mut b) {
            if b[..n].iter().any(|&c| tx.send(c).is_err()) {
                return;
            }
        }
    });
    let mut input = b"V\rC\rS8\rO\r".to_vec();
    input.extend_from_slice(&step_zero_lines());
    w.write_all(&input).unwrap();
    let mut lr = LineReader::new();
    let (mut version, mut frames, mut report) = (false, vec![], None);
    let mut text = vec![];
    while report.is_none() {
        let c = rx
            .recv_timeout(Duration::from_secs(15))
            .expect("the firmware answered within 15 s");
        text.push(c);
        if text.ends_with(b"V0100\r") {
            // The version reply: not a line the reader takes.
            version = true;
            lr = LineReader::new();
            continue;
        }
        match lr.push(c) {
            Some(Ok(Command::Frame(f))) => frames.push(decode(&f).unwrap().message),
            Some(Ok(Command::StepReport(x))) => report = Some(x),
            None => {}
            Some(other) => panic!(
                "unexpected line {other:?} in {:?}",
                String::from_utf8_lossy(&text)
            ),
        }
    }
    assert!(version, "V answered: {:?}", String::from_utf8_lossy(&text));
    assert!(
        matches!(frames.first(), Some(Message::DipoleCommand(d)) if d.tick == 0 && d.enable),
        "{frames:?}"
    );
    assert!(matches!(frames.get(1), Some(Message::FlightStatus(s)) if s.tick == 0));
    assert_eq!(report.map(|x| x.tick), Some(0));
    stop.request(15);
    let end = server.join().unwrap();
    assert_eq!(end, Ok(()), "a stop ends mcu-serve without error");
    drop(w);
    reader.join().unwrap();
    // The pty file of that run is not overwritten by the next one.
    let e = serve(&again, &plant::end::StopFlag::new()).expect_err("refused");
    assert!(e.contains("exists"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// The firmware's per-step logic (`flight_firmware::Node`) run on the host over a bus, with
/// the host node's waits (0.2 s for a step's frames, 10 s for the next step) on virtual time.
async fn run_firmware_logic<B: bus::CanBus>(node: &mut flight_firmware::Node, bus: &mut B) {
    struct Zero;
    impl flight_firmware::Clock for Zero {
        fn ticks(&self) -> u32 {
            0
        }
    }
    loop {
        let wait = if node.open_tick().is_some() {
            0.2
        } else {
            10.0
        };
        let mut answers = vec![];
        let mut finished = false;
        match bus.recv_timeout(Duration::from_secs_f64(wait)).await {
            Ok(Some(f)) => {
                node.on_frame(&f, &Zero, |a| answers.push(*a));
                finished = matches!(decode(&f), Ok(d) if matches!(d.message,
                    Message::PlantHeartbeat(h) if h.0.state == protocol::NodeState::Finished));
            }
            Ok(None) => match node.finish_open(&Zero) {
                Some(a) => answers.push(a),
                None => return,
            },
            Err(e) if e.is_transient() => continue,
            Err(_) => return,
        }
        for a in &answers {
            for f in a.frames() {
                let _ = bus.send(f).await;
            }
        }
        if finished || answers.iter().any(|a| a.last) {
            return;
        }
    }
}

#[test]
fn the_firmware_logic_equals_the_host_node_under_bus_faults() {
    // No QEMU: the no_std logic itself, on the host, against the host node with frames lost
    // and corrupted on both transmit paths (stale samples, safe mode, rejected frames).
    use bus::faults::FaultyBus;
    use bus::virtual_bus::VirtualBus;
    use plant::node::{Outputs, PlantNode, Timing};
    for (controller, law) in [
        (flight::ControllerChoice::Bdot, flight_firmware::Law::Bdot),
        (flight::ControllerChoice::Mpc, flight_firmware::Law::Mpc),
    ] {
        let mut o = RunOptions::paper(controller);
        o.scenario.sim.duration_s = 20.0;
        // Sensor frames lost (stale samples, safe mode); any frame corrupted (rejected).
        o.scenario.faults.bus.drop_ids = vec![(0x030, 0.4), (0x031, 0.4)];
        o.scenario.faults.bus.corrupt = 0.02;
        let host = out_dir(&format!("faults-{law:?}-host"));
        o.out_dir = Some(host.clone());
        run_in_process(&o).expect("host run");
        let host_log = std::fs::read(host.join("bus.log")).unwrap();
        let _ = std::fs::remove_dir_all(&host);

        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::<u8>::new()));
        struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let outputs = Outputs {
            bus_log: Some(bus::candump::Writer::new(
                Box::new(Shared(log.clone())),
                "vcan0",
            )),
            ..Outputs::default()
        };
        let sim = plant::simulation::Simulation::new(&o.scenario).unwrap();
        let mut plant = PlantNode::new(
            sim,
            Timing::Lockstep {
                command_timeout: o.command_timeout,
            },
            outputs,
        )
        .quiet(true);
        let mut node = flight_firmware::Node::new(law, false, 1.0);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let bus = VirtualBus::with_virtual_time();
            let mut pb = FaultyBus::new(bus.connect(), o.scenario.faults.bus_spec(0).unwrap());
            let mut fb = FaultyBus::new(bus.connect(), o.scenario.faults.bus_spec(1).unwrap());
            let (p, _) = tokio::join!(plant.run(&mut pb), run_firmware_logic(&mut node, &mut fb));
            p.expect("plant run");
        });
        drop(plant); // flushes the log
        let fw_log = log.lock().unwrap().clone();
        assert!(
            host_log == fw_log,
            "{law:?}: the firmware logic's bus.log differs from the host node's (lengths {} and {})",
            host_log.len(),
            fw_log.len()
        );
        assert!(
            node.counts().safe_steps > 0,
            "the faults reached safe mode: {:?}",
            node.counts()
        );
        assert!(
            node.checker_counts().rejected() > 0,
            "corrupted frames were rejected"
        );
        assert!(fw_log.len() > 1000);
    }
}

#[test]
fn an_mcu_run_refuses_what_the_firmware_cannot_do() {
    // Checked before QEMU or the image is needed.
    let mut o = RunOptions::paper(flight::ControllerChoice::Mpc);
    o.scenario.faults.bus.drop = 0.1;
    let e = run_mcu(&McuOptions {
        run: o,
        build_firmware: false,
    })
    .expect_err("refused");
    assert!(e.contains("bus faults"), "{e}");
    let mut o = RunOptions::paper(flight::ControllerChoice::Mpc);
    o.flight.mpc.tf_s = 20.0;
    let e = run_mcu(&McuOptions {
        run: o,
        build_firmware: false,
    })
    .expect_err("refused");
    assert!(e.contains("built-in settings"), "{e}");
}
