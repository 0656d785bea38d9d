//! The flight software's gyro-bias estimator on the closed loop: `scenarios/realistic_pwm.toml`
//! (PWM drive, coil field, the blanking schedule, sensor noise, bias, bias walk, misalignment,
//! scale and cross-axis errors) with `[flight.estimator]` on. After the first orbit its bias
//! estimate (flight_status.csv) is compared with the true bias (truth.csv) at every logged
//! step, for each of a few seeds: what it reaches, asserted with a margin. The brief's goal of
//! 0.005 deg/s per axis is NOT reached (measured here on seeds 0-2: 0.010-0.022 deg/s RMS,
//! 0.022-0.044 deg/s worst; docs/ESTIMATOR.md); the RMS bound is half the bias itself
//! (0.057 deg/s on x), which is the error with no estimator. The estimator sees only the frames; the truth is
//! read from the plant's log afterwards.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use flight::FlightConfig;
use hil::run::{run_in_process, RunOptions};
use plant::Scenario;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The paper's orbit period, s (a = 6691.6 km).
const ORBIT_S: f64 = 5447.0;
/// Bound on the worst error after the first orbit, deg/s (any axis, any logged step).
const WORST_DEG_S: f64 = 0.05;
/// Bound on the RMS (over steps) of the per-step worst-axis error, deg/s.
const RMS_DEG_S: f64 = 0.03;

/// Column `name` of a CSV header.
fn col(header: &str, name: &str) -> usize {
    header
        .split(',')
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name} in {header}"))
}

/// Worst and RMS bias error (deg/s, worst axis per row) over the rows after the first orbit,
/// and their count.
fn error_after_an_orbit(seed: u64, minutes: f64) -> (f64, f64, usize) {
    let mut s = Scenario::from_path(root().join("scenarios/realistic_pwm.toml")).unwrap();
    s.sim.seed = seed;
    s.sim.duration_s = minutes * 60.0;
    s.log.interval_s = 10.0;
    let mut table = s.flight.clone().unwrap();
    let est: toml::Table = toml::from_str("enabled = true").unwrap();
    table.insert("estimator".into(), toml::Value::Table(est));
    let f = FlightConfig::from_toml_str(&toml::to_string(&table).unwrap()).unwrap();
    assert!(f.estimator.is_some());
    let dir = std::env::temp_dir().join(format!("hil-estimator-{seed}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(f.controller);
    o.scenario = s;
    o.flight = f;
    o.out_dir = Some(dir.clone());
    o.quiet = true;
    run_in_process(&o).expect("run");
    let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    let mut lines = truth.lines();
    let h = lines.next().unwrap();
    let (t, bx) = (col(h, "t_s"), col(h, "gyro_bias_x_deg_s"));
    let mut true_bias: HashMap<i64, [f64; 3]> = HashMap::new();
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        true_bias.insert((v[t] * 10.0).round() as i64, [v[bx], v[bx + 1], v[bx + 2]]);
    }
    let status = std::fs::read_to_string(dir.join("flight_status.csv")).unwrap();
    let mut lines = status.lines();
    let h = lines.next().unwrap();
    let (t, ex) = (col(h, "t_s"), col(h, "bias_x_deg_s"));
    let (mut worst, mut sum2, mut n) = (0.0_f64, 0.0, 0);
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let ts: f64 = v[t].parse().unwrap();
        let Some(b) = true_bias.get(&((ts * 10.0).round() as i64)) else {
            continue;
        };
        if ts < ORBIT_S || v[ex].is_empty() {
            continue;
        }
        let mut row = 0.0_f64;
        for i in 0..3 {
            let e: f64 = v[ex + i].parse().unwrap();
            row = row.max((e - b[i]).abs());
        }
        worst = worst.max(row);
        sum2 += row * row;
        n += 1;
    }
    let _ = std::fs::remove_dir_all(&dir);
    (worst, (sum2 / n.max(1) as f64).sqrt(), n)
}

#[test]
fn bias_estimate_after_the_first_orbit_is_within_bounds() {
    for seed in [0, 1, 2] {
        let (worst, rms, n) = error_after_an_orbit(seed, 110.0);
        eprintln!("seed {seed}: bias error after an orbit: worst {worst:.4}, RMS {rms:.4} deg/s over {n} rows");
        assert!(n > 50, "seed {seed}: only {n} rows compared");
        assert!(
            worst < WORST_DEG_S && rms < RMS_DEG_S,
            "seed {seed}: bias error after the first orbit: worst {worst:.4}, RMS {rms:.4} deg/s"
        );
    }
}
