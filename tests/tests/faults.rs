//! Faults, bad input and recovery: each required behaviour, shown on the closed loop.
//! (Bad input on the `hil` command line: hil/tests/cli.rs, where the binary is visible.)
mod common;
use bus::virtual_bus::VirtualBus;
use bus::{BusError, CanBus, CanFrame};
use flight::{ControllerChoice, FlightConfig, FlightNode};
use hil::ensemble::{run_members, stats, Perturbation};
use hil::run::{run_in_process, RunOptions};
use std::time::Duration;

fn paper(controller: ControllerChoice, minutes: f64) -> RunOptions {
    let mut o = RunOptions::paper(controller);
    o.scenario.sim.duration_s = minutes * 60.0;
    o
}

/// Every corrupted, repeated and wrongly sized frame is detected and counted by its receiver
/// (100 % on a seeded run), and the counts match what was injected.
#[test]
fn injected_faults_are_all_detected() {
    let mut o = paper(ControllerChoice::Mpc, 5.0);
    let b = &mut o.scenario.faults.bus;
    (b.corrupt, b.duplicate, b.truncate, b.seed) = (0.02, 0.02, 0.02, 11);
    let s = run_in_process(&o).unwrap();
    let (fp, ff) = (s.faults_injected.plant, s.faults_injected.flight);
    assert!(
        fp.corrupted > 50 && ff.corrupted > 50,
        "{:?}",
        s.faults_injected
    );
    // The plant reads the bus to the end: exact.
    let pc = s.plant_checker;
    assert_eq!(
        (
            pc.crc_error as u64,
            pc.wrong_length as u64,
            pc.repeated as u64
        ),
        (ff.corrupted, ff.truncated, ff.duplicated),
        "plant vs flight's faults"
    );
    // The flight node stops after the last step; the plant's last frames (at most the final
    // step's three and its last heartbeat) may go unread.
    let fc = s.flight_checker;
    for (got, want) in [
        (fc.crc_error as u64, fp.corrupted),
        (fc.wrong_length as u64, fp.truncated),
        (fc.repeated as u64, fp.duplicated),
    ] {
        assert!(
            got <= want && want - got <= 4,
            "flight saw {got} of {want}: {:?} {:?}",
            fc,
            s.faults_injected
        );
    }
}

/// With 5 % random frame loss on all ids (fault seed 0), MPC still detumbles the paper's case:
/// all 8 members (the README's figure; the run is deterministic, so this is exact).
#[test]
fn mpc_detumbles_with_5_percent_frame_loss() {
    let mut base = RunOptions::paper(ControllerChoice::Mpc);
    base.scenario.faults.bus.drop = 0.05;
    let idx: Vec<usize> = (0..8).collect();
    let jobs = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let r = run_members(
        &base,
        &Perturbation {
            omega_sigma_rad_s: 1e-3,
            vary_seed: false,
        },
        &idx,
        jobs,
        |_| {},
    )
    .unwrap();
    let st = stats(&r);
    eprintln!("5% loss ensemble: {st:?}");
    assert_eq!(st.detumbled, 8, "{st:?}");
}

/// With `gyro_fallback = "off"` (the default) the flight software goes to safe mode while the
/// gyro is dead, and comes back after.
#[test]
fn safe_mode_while_a_sensor_is_dead() {
    let mut o = paper(ControllerChoice::Mpc, 1.0);
    o.flight.gyro_fallback = flight::config::GyroFallback::Off;
    o.scenario.faults.gyro.dead_s = Some([30.0, 40.0]);
    let dir = std::env::temp_dir().join(format!("hil-safe-{}", std::process::id()));
    o.out_dir = Some(dir.clone());
    let s = run_in_process(&o).unwrap();
    assert_eq!(s.safe_entries, 1, "{}", s.table());
    let csv = std::fs::read_to_string(dir.join("flight_status.csv")).unwrap();
    let rows: Vec<(f64, String, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[1].parse().unwrap(),
                c[5].to_string(),
                c[2].parse().unwrap(),
            )
        })
        .collect();
    for (t, mode, mx) in &rows {
        // The last good sample (t = 29.9 s) is used while younger than max_sample_age_s =
        // 0.25 s, then the node is safe until the gyro is back at 40 s. The first frame back
        // jumps the counter by more than max_delta, so the E2E checker rejects it and
        // re-synchronises: the node leaves safe mode one step later, at 40.1 s.
        let expect_safe = *t > 29.9 + 0.25 + 1e-9 && *t < 40.1 - 1e-9;
        assert_eq!(mode == "Safe", expect_safe, "t = {t}: mode {mode}");
        if expect_safe {
            assert_eq!(*mx, 0.0, "t = {t}: torquer must be off in safe mode");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// With `gyro_fallback = "bdot"`: while the MPC's gyro is dead, the fallback B-dot commands from the
/// magnetometer (FlightStatus: controller B-dot, mode Detumble, the gyro-stale fault), never
/// safe mode; the MPC is back once the gyro is (one step after its first frame, which the
/// E2E checker rejects as a counter jump).
#[test]
fn bdot_on_the_magnetometer_while_the_gyro_is_dead() {
    let mut o = paper(ControllerChoice::Mpc, 1.0);
    o.flight.gyro_fallback = flight::config::GyroFallback::Bdot;
    o.scenario.faults.gyro.dead_s = Some([30.0, 40.0]);
    let dir = std::env::temp_dir().join(format!("hil-fallback-{}", std::process::id()));
    o.out_dir = Some(dir.clone());
    let s = run_in_process(&o).unwrap();
    assert_eq!(s.safe_entries, 0, "{}", s.table());
    // 30.2 s (the last sample too old) to 40.0 s inclusive.
    assert_eq!(s.fallback_steps, 99, "{}", s.table());
    assert!(s.min_v_am2 > 0.0, "the MPC's v, not the fallback's 0");
    let bus = std::fs::read_to_string(dir.join("bus.log")).unwrap();
    let mut commanding = 0;
    for line in bus.lines() {
        let Ok(r) = bus::candump::parse_line(line, 0) else {
            continue;
        };
        let Ok(d) = protocol::decode(&r.frame) else {
            continue;
        };
        if let protocol::Message::FlightStatus(st) = d.message {
            let t = st.tick as f64 * 0.1;
            let lost = t > 29.9 + 0.25 + 1e-9 && t < 40.1 - 1e-9;
            let want = if lost {
                protocol::ControllerKind::Bdot
            } else {
                protocol::ControllerKind::Mpc
            };
            assert_eq!(st.controller, want, "t = {t}: {st:?}");
            assert_eq!(
                st.faults & protocol::fault::GYRO_STALE != 0,
                lost,
                "t = {t}: {st:?}"
            );
            assert_ne!(st.mode, protocol::FlightMode::Safe, "t = {t}");
            if lost {
                assert_eq!(st.mode, protocol::FlightMode::Detumble, "t = {t}");
            }
        }
        if let protocol::Message::DipoleCommand(c) = d.message {
            let t = c.tick as f64 * 0.1;
            if t > 30.3 && t < 40.0 && c.enable && c.m_x_am2 != 0.0 {
                commanding += 1;
            }
        }
    }
    // B-dot's first step only primes its difference; it commands from the second on.
    assert!(
        commanding > 90,
        "only {commanding} non-zero commands during the fallback"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bus that lets a node live only during [from_s, until_s) of simulated time: before, it
/// hears nothing (not yet started); after, its bus fails (the process was killed).
struct Lifetime<B> {
    inner: B,
    from_s: f64,
    until_s: f64,
}

impl<B: CanBus> Lifetime<B> {
    fn alive(&self, f: &CanFrame) -> Result<bool, BusError> {
        if let Ok(d) = protocol::decode(f) {
            if let protocol::Message::Sync(s) = d.message {
                if s.time_s >= self.until_s {
                    return Err(BusError::Closed);
                }
                return Ok(s.time_s >= self.from_s);
            }
        }
        Ok(true)
    }
}

impl<B: CanBus> CanBus for Lifetime<B> {
    async fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        self.inner.send(f).await
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            let f = self.inner.recv().await?;
            if self.alive(&f)? {
                return Ok(f);
            }
        }
    }
    async fn recv_timeout(&mut self, t: Duration) -> Result<Option<CanFrame>, BusError> {
        loop {
            match self.inner.recv_timeout(t).await? {
                Some(f) if self.alive(&f)? => return Ok(Some(f)),
                Some(_) => continue,
                None => return Ok(None),
            }
        }
    }
    fn interface(&self) -> &str {
        "lifetime"
    }
}

/// The flight process is killed at 60 s and restarted at 65 s: the plant keeps simulating
/// (lockstep: each step waits out its timeout), zeroes the dipole once commands have stopped for
/// the actuator timeout (1 s), reports it, and the detumbling carries on after the restart.
#[test]
fn flight_killed_and_restarted_mid_run() {
    let mut sc = plant::Scenario::default();
    sc.sim.duration_s = 30.0 * 60.0;
    let (mut plant, truth) = common::plant_with_truth(&sc, 0.1);
    let cfg = FlightConfig {
        controller: ControllerChoice::Mpc,
        ..FlightConfig::default()
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (p, first, second) = rt.block_on(async {
        let bus = VirtualBus::with_virtual_time();
        let mut pb = bus.connect();
        let a = Lifetime {
            inner: bus.connect(),
            from_s: 0.0,
            until_s: 60.0,
        };
        let b = Lifetime {
            inner: bus.connect(),
            from_s: 65.0,
            until_s: f64::INFINITY,
        };
        let first = async move {
            let mut a = a;
            let r = FlightNode::new(cfg.clone()).quiet(true).run(&mut a).await;
            drop(a); // the killed process leaves the bus
            r.map(|r| r.steps).map_err(|e| e.to_string())
        };
        let second = async move {
            let mut b = b;
            FlightNode::new(FlightConfig {
                controller: ControllerChoice::Mpc,
                ..FlightConfig::default()
            })
            .quiet(true)
            .run(&mut b)
            .await
            .map(|r| r.steps)
        };
        let (p, f1, f2) = tokio::join!(plant.run(&mut pb), first, second);
        (p.unwrap(), f1, f2.unwrap())
    });
    assert!(
        first.is_err(),
        "the first flight node must have been killed: {first:?}"
    );
    assert_eq!(p.commands_missed, 50, "60..65 s at 10 Hz: {p:?}");
    assert!(
        second > 17_000,
        "the restarted node answered {second} steps"
    );
    // Watchdog: dipole held for 1 s after the last command (ZOH), then forced to zero.
    assert!(
        (35..=45).contains(&p.actuator_timeout_steps),
        "{}",
        p.actuator_timeout_steps
    );
    let csv = String::from_utf8(truth.bytes()).unwrap();
    let mx_at = |t0: f64| -> f64 {
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|c| (c[0].parse::<f64>().unwrap() - t0).abs() < 1e-6)
            .map(|c| c[20].parse().unwrap())
            .unwrap()
    };
    assert_eq!(mx_at(62.0), 0.0);
    assert_eq!(mx_at(64.5), 0.0);
    // Detumbling carries on: w_x drained by more than a factor 10 at 30 min.
    assert!(
        p.detumble.final_rad_s[0].to_degrees().abs() < 0.573,
        "{:?}",
        p.detumble
    );
}
