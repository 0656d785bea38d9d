//! The paper's qualitative results, on the full closed loop (plant + flight on the virtual bus,
//! real encoded frames), on shortened runs so CI stays fast; the 250-minute figures come from
//! `scripts/reproduce`. Each bound states why it is what it is.
use flight::ControllerChoice;
use hil::run::{run_in_process, RunOptions, Summary};

fn run(controller: ControllerChoice, minutes: f64) -> Summary {
    let mut o = RunOptions::paper(controller);
    o.scenario.sim.duration_s = minutes * 60.0;
    run_in_process(&o).expect("run")
}

/// Paper Fig. 1 and eq. 13-14: B-dot with one x torquer cannot touch w_x (no torque on x and
/// the y-z coupling is weak), so after 30 min w_x is still within a few % of 5.73 deg/s.
#[test]
fn bdot_leaves_w_x_undamped() {
    let s = run(ControllerChoice::Bdot, 30.0);
    assert!(
        s.detumble_x_s.is_none() && s.detumble_all_s.is_none(),
        "{}",
        s.table()
    );
    assert!(s.final_rates_deg_s.x.abs() > 5.0, "{}", s.table());
    assert!(
        // The paper's law realises only the x component of -m_max B'/|B'|.
        s.max_abs_m_x_am2 > 1.0,
        "B-dot must have been commanding: {}",
        s.table()
    );
    assert_eq!(s.frames_rejected, 0);
    assert_eq!(s.commands_missed, 0);
    // Nothing detumbled, and the flight software never said it had.
    let d = s.declaration;
    assert!(d.reports > 1000 && d.declared_reports == 0, "{d:?}");
    assert_eq!(d.verdict, plant::node::Verdict::Agrees, "{d:?}");
}

/// The flight software's own detumble decision (FlightStatus `detumbled`), on the paper's run
/// to its detumbling (59.7 min): made after the truth (the smoothing and the 60-s dwell) and
/// within the 5 min the verdict allows, never while a true rate was above 0.2 deg/s.
#[test]
fn mpc_declares_its_detumble_minutes_after_the_truth() {
    let s = run(ControllerChoice::Mpc, 75.0);
    let d = s.declaration;
    let truth = s
        .detumble_all_s
        .expect("the paper's run detumbles by 75 min");
    let lag = d.minus_truth_s.expect("declared at the end");
    assert_eq!(d.verdict, plant::node::Verdict::Agrees, "{d:?}");
    assert!(
        (0.0..300.0).contains(&lag),
        "declared {lag} s after the truth ({truth} s): {d:?}"
    );
    assert_eq!(d.unfounded_reports, 0, "{d:?}");
    assert!(d.max_true_rate_declared_deg_s.is_some_and(|w| w < 0.1));
}

/// Paper Fig. 2-3: MPC drains w_x first, spinning y and z up above their initial 5.73 deg/s
/// (the paper's "intriguing" rise), while v stays > 0 and |m_x| <= m_max.
#[test]
fn mpc_drains_w_x_while_y_z_rise() {
    let s = run(ControllerChoice::Mpc, 30.0);
    let p = s.peak_rates_deg_s;
    assert!(p.y.max(p.z) > 5.73 * 1.2, "y/z did not rise: {}", s.table());
    // w_x drains by more than a factor 10 in 30 min (the 250-min ensemble checks the
    // detumbling itself: one run's exact crossing time is chaotic).
    assert!(
        s.final_rates_deg_s.x.abs() < 0.573,
        "w_x not drained: {}",
        s.table()
    );
    assert!(s.min_v_am2 > 0.0, "v must stay > 0: {}", s.table());
    assert!(s.max_abs_m_x_am2 <= 10.0 + 1e-6, "{}", s.table());
    assert_eq!(s.frames_rejected, 0);
    assert_eq!(s.commands_missed, 0);
}

/// Same scenario and seed: the same truth log and bus log, bit for bit.
#[test]
fn runs_are_deterministic() {
    let dir = std::env::temp_dir().join(format!("hil-det-{}", std::process::id()));
    let mut logs = Vec::new();
    for k in 0..2 {
        let mut o = RunOptions::paper(ControllerChoice::Mpc);
        o.scenario.sim.duration_s = 120.0;
        o.out_dir = Some(dir.join(k.to_string()));
        o.flight_bus_log = true;
        run_in_process(&o).unwrap();
        let d = dir.join(k.to_string());
        logs.push((
            std::fs::read(d.join("truth.csv")).unwrap(),
            std::fs::read(d.join("bus.log")).unwrap(),
            std::fs::read(d.join("flight_bus.log")).unwrap(),
        ));
    }
    assert!(logs[0].1.len() > 1000 && logs[0].2.len() > 1000);
    assert!(logs[0] == logs[1], "two identical runs differ");
    // And a changed initial rate changes them (the test can fail).
    let mut o = RunOptions::paper(ControllerChoice::Mpc);
    o.scenario.sim.duration_s = 120.0;
    o.scenario.initial.omega0_rad_s[0] += 1e-6;
    o.out_dir = Some(dir.join("2"));
    run_in_process(&o).unwrap();
    assert_ne!(std::fs::read(dir.join("2/truth.csv")).unwrap(), logs[0].0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The flight node's own bus log holds the same frames as the plant's: each frame is sent by
/// one node and read by the other, and both log what they send and read.
/// (Quadratic matching over ~3700 frames: a few ms.)
#[test]
fn flight_bus_log_sees_the_frames_the_plant_logged() {
    use bus::candump::Reader;
    let dir = std::env::temp_dir().join(format!("hil-fbl-{}", std::process::id()));
    let mut o = RunOptions::paper(ControllerChoice::Mpc);
    o.scenario.sim.duration_s = 60.0;
    o.out_dir = Some(dir.clone());
    o.flight_bus_log = true;
    run_in_process(&o).unwrap();
    let frames = |name: &str| {
        let f = std::fs::File::open(dir.join(name)).unwrap();
        let mut v: Vec<(u32, Vec<u8>)> = Reader::new(std::io::BufReader::new(f))
            .map(|r| {
                let r = r.unwrap();
                (
                    r.frame.raw_id(),
                    embedded_can::Frame::data(&r.frame).to_vec(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let (plant, flight) = (frames("bus.log"), frames("flight_bus.log"));
    // 600 steps x (Sync, Gyro, Mag, DipoleCommand, FlightStatus, MpcStatus) + heartbeats.
    assert!(plant.len() > 3600, "{}", plant.len());
    // All but the plant's closing heartbeat: the flight node stops at the last Sync.
    let mut only_plant = plant.clone();
    for f in &flight {
        let i = only_plant.iter().position(|p| p == f);
        only_plant.remove(i.expect("a frame the flight node logged that the plant did not"));
    }
    assert_eq!(only_plant.len(), 1, "{only_plant:x?}");
    assert_eq!(only_plant[0].0, u32::from(protocol::id::PLANT_HEARTBEAT));
    let _ = std::fs::remove_dir_all(&dir);
}

/// What triggers a recovery is logged: the old default regime (Tf 25 s, N 10,
/// R2 1e-5) leaves the v > 0 branch in the saturated start-up; every trigger appears in
/// flight_status.csv with its reason and in summary.json's counts, and no update spends more
/// than the budget of F evaluations.
#[test]
fn recovery_triggers_are_logged_with_their_reason() {
    let dir = std::env::temp_dir().join(format!("hil-trig-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(ControllerChoice::Mpc);
    o.scenario.sim.duration_s = 300.0;
    o.flight.mpc.tf_s = 25.0;
    o.flight.mpc.n = 10;
    o.flight.mpc.r2 = 1e-5;
    o.flight.mpc.field_model = flight_core::mpc::FieldModel::Hold;
    o.out_dir = Some(dir.clone());
    let s = run_in_process(&o).unwrap();
    let triggers: u64 = s.recovery_triggers.values().sum();
    assert!(s.recoveries > 0, "this regime recovers: {s:?}");
    assert_eq!(
        triggers, s.recoveries,
        "every trigger started a recovery: {s:?}"
    );
    assert!(s.max_residual_evals as usize <= o.flight.mpc.max_residual_evals.max(4));
    let csv = std::fs::read_to_string(dir.join("flight_status.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "trigger")
        .expect("trigger column");
    let mut logged = std::collections::BTreeMap::<String, u64>::new();
    for line in csv.lines().skip(1) {
        let reason = line.split(',').nth(col).unwrap();
        if reason != "none" {
            *logged.entry(reason.to_string()).or_default() += 1;
        }
    }
    let nonzero: std::collections::BTreeMap<String, u64> = s
        .recovery_triggers
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| (k.clone(), *n))
        .collect();
    assert_eq!(logged, nonzero, "CSV and summary.json agree");
    let _ = std::fs::remove_dir_all(&dir);
}
