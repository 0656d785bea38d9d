//! PWM torquer + magnetometer blanking on the full closed loop (plant + flight on the virtual
//! bus): with the measure/actuate schedule the magnetometer samples the flight software uses
//! are the true field; without it they carry the coil's field; the status frame flags the
//! measure phase; both laws run. Short runs (30-60 simulated s) keep it cheap.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use flight::{ControllerChoice, FlightConfig};
use hil::run::{run_in_process, RunOptions, Summary};
use nalgebra::Vector3;
use plant::Scenario;
use protocol::Message;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// scenarios/realistic_pwm.toml with an ideal magnetometer without its error matrix (so a
/// clean sample is the true field to the bus LSB), the coil coupling kept, truth every step.
fn scenario(seconds: f64) -> (Scenario, FlightConfig) {
    let mut s = Scenario::from_path(root().join("scenarios/realistic_pwm.toml")).unwrap();
    s.magnetometer.mode = plant::scenario::SensorMode::Ideal;
    s.magnetometer.errors = None;
    s.sim.duration_s = seconds;
    s.log.interval_s = 0.1;
    let table = toml::to_string(s.flight.as_ref().unwrap()).unwrap();
    (s, FlightConfig::from_toml_str(&table).unwrap())
}

struct Run {
    summary: Summary,
    /// Per tick: the Mag sample sent with its Sync, the command answering it, the status's
    /// measuring flag.
    mag: HashMap<u16, [f64; 3]>,
    cmd: HashMap<u16, f64>,
    measuring: HashMap<u16, bool>,
    /// Truth by tick (rows every 0.1 s): body field (T) and applied dipole.
    truth: HashMap<u16, (Vector3<f64>, f64)>,
}

fn run(name: &str, s: Scenario, mut f: FlightConfig, controller: ControllerChoice) -> Run {
    f.controller = controller;
    let dir = std::env::temp_dir().join(format!("hil-pwm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(controller);
    o.scenario = s;
    o.flight = f;
    o.out_dir = Some(dir.clone());
    o.quiet = true;
    let summary = run_in_process(&o).expect("run");
    let (mut mag, mut cmd, mut measuring, mut truth) = (
        HashMap::new(),
        HashMap::new(),
        HashMap::new(),
        HashMap::new(),
    );
    let log = std::fs::File::open(dir.join("bus.log")).unwrap();
    let mut tick = 0u16;
    for r in bus::candump::Reader::new(std::io::BufReader::new(log)) {
        let r = r.unwrap();
        match protocol::decode(&r.frame).unwrap().message {
            Message::Sync(s) => tick = s.tick,
            Message::Mag(m) => {
                mag.insert(tick, m.field_t);
            }
            Message::DipoleCommand(c) => {
                cmd.insert(c.tick, c.m_x_am2);
            }
            Message::FlightStatus(st) => {
                measuring.insert(st.tick, st.measuring);
            }
            _ => {}
        }
    }
    let csv = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    for line in csv.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let k = (v[0] / 0.1).round() as u16;
        truth.insert(k, (Vector3::new(v[17], v[18], v[19]) * 1e-9, v[20]));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Run {
        summary,
        mag,
        cmd,
        measuring,
        truth,
    }
}

/// The coil's field at the magnetometer for an applied dipole (coupling / dipole per amp).
fn coil_field(s: &Scenario, m_x: f64) -> Vector3<f64> {
    let k = s.actuator.pwm.as_ref().unwrap().dipole_per_amp_am2_per_a;
    Vector3::from(s.magnetometer.coil_coupling.as_ref().unwrap().t_per_a) * (m_x / k)
}

const LSB: f64 = protocol::scale::FIELD_LSB_T;

#[test]
fn with_blanking_the_used_samples_are_the_true_field_and_without_it_they_carry_the_coil_s() {
    let (s, f) = scenario(30.0);
    let r = run("blank", s.clone(), f, ControllerChoice::Mpc);
    assert_eq!(r.summary.frames_rejected, 0);
    let (mut clean, mut dirty, mut measure) = (0, 0, 0);
    for (&k, m) in &r.mag {
        let Some(&(b, mx)) = r.truth.get(&k) else {
            continue;
        };
        let err = Vector3::from(*m) - b;
        // What the coil adds at the sample instant (the truth row's applied dipole, same t).
        let coil = coil_field(&s, mx);
        assert!(
            (err - coil).amax() <= 1.01 * LSB,
            "tick {k}: error {err:?} vs coil {coil:?}"
        );
        let prev_cmd = if k == 0 {
            Some(0.0)
        } else {
            r.cmd.get(&(k - 1)).copied()
        };
        if prev_cmd == Some(0.0) {
            // The samples the flight software uses: a whole period off before them.
            assert!(
                err.amax() <= 1.01 * LSB,
                "tick {k}: blanked sample error {err:?}"
            );
            clean += 1;
        } else if coil.norm() > 1e-6 {
            dirty += 1;
        }
    }
    for (&k, &on) in &r.measuring {
        // Ticks 0, 1 of every 10 (the flight's cycle starts at the first step, tick 0).
        assert_eq!(on, k % 10 < 2, "tick {k}");
        if on {
            measure += 1;
            assert_eq!(
                r.cmd[&k], 0.0,
                "tick {k}: the torquer must be off while measuring"
            );
        }
    }
    assert!(
        clean >= 55 && measure >= 55,
        "clean {clean}, measure {measure}"
    );
    assert!(
        dirty > 100,
        "the actuate phases must drive the coil: {dirty}"
    );
    // Duty scaling: the actuate phases use the full torquer (8 A m^2 law limit / 0.8).
    assert!(
        r.summary.max_abs_m_x_am2 > 8.0 + 1e-6,
        "{}",
        r.summary.table()
    );
    assert!(r.summary.max_abs_m_x_am2 <= 10.0 + 1e-6);

    // Without the schedule every sample after a driven period carries the coil's field.
    let (mut s2, _) = scenario(30.0);
    s2.flight = None;
    let r2 = run(
        "noblank",
        s2.clone(),
        FlightConfig::default(),
        ControllerChoice::Mpc,
    );
    let mut worst: f64 = 0.0;
    for (&k, m) in &r2.mag {
        let Some(&(b, mx)) = r2.truth.get(&k) else {
            continue;
        };
        let err = Vector3::from(*m) - b;
        assert!((err - coil_field(&s2, mx)).amax() <= 1.01 * LSB, "tick {k}");
        worst = worst.max(err.norm());
    }
    assert!(worst > 2e-6, "the coil's field must show: {worst:e} T");
    assert!(r2.measuring.values().all(|&m| !m));
}

#[test]
fn b_dot_runs_with_the_schedule_and_commands_only_in_actuate_phases() {
    let (s, f) = scenario(30.0);
    let r = run("bdot", s, f, ControllerChoice::Bdot);
    assert_eq!(r.summary.frames_rejected, 0);
    assert_eq!(r.summary.commands_missed, 0);
    let driven = r.cmd.values().filter(|m| m.abs() > 1.0).count();
    assert!(
        driven > 100,
        "B-dot must command in actuate phases: {driven}"
    );
    for (&k, &m) in &r.cmd {
        if k % 10 < 2 {
            assert_eq!(m, 0.0, "tick {k}");
        }
    }
    // The law's command holds over the actuate phase (it runs on clean samples only).
    for c in 0..3u16 {
        let k0 = 10 * c + 3;
        assert!(
            (3..10).all(|i| r.cmd[&(10 * c + i)] == r.cmd[&k0]),
            "cycle {c}"
        );
    }
}
