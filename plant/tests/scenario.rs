//! Scenario parsing, the shipped paper case, and rejection messages.

use plant::{Error, Scenario};

const PAPER: &str = include_str!("../../scenarios/paper.toml");

#[test]
fn paper_toml_is_exactly_the_default() {
    let s = Scenario::from_toml_str(PAPER).unwrap();
    assert_eq!(s, Scenario::default());
    // And it spells out every key: its table equals the serialised default.
    let file: toml::Table = toml::from_str(PAPER).unwrap();
    let default: toml::Table = toml::from_str(&Scenario::default().to_toml_string()).unwrap();
    assert_eq!(file, default);
    // The paper's numbers, stated independently of the Default impl.
    assert_eq!(s.spacecraft.inertia_kg_m2, [0.0045870, 0.031420, 0.031249]);
    assert_eq!(s.actuator.m_max_am2, 10.0);
    assert_eq!(s.initial.omega0_rad_s, [0.1; 3]);
    assert_eq!(s.orbit.semi_major_axis_km, 6691.6);
    assert_eq!(s.orbit.eccentricity, 0.00046440);
    assert_eq!(s.orbit.inclination_deg, 96.700);
    assert_eq!(s.orbit.raan_deg, 100.90);
    assert_eq!(s.orbit.arg_perigee_deg, 119.70);
    assert_eq!(s.orbit.mean_anomaly_deg, 240.49);
    assert_eq!(s.sim.duration_s, 250.0 * 60.0);
    assert_eq!(s.gyro.range_rad_s, protocol::scale::RATE_MAX_RAD_S);
    assert_eq!(s.magnetometer.range_t, protocol::scale::FIELD_MAX_T);
}

#[test]
fn paper_toml_loads_from_path() {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml");
    assert_eq!(Scenario::from_path(p).unwrap(), Scenario::default());
    let e = Scenario::from_path("/nonexistent/x.toml").unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e}");
}

#[test]
fn partial_scenario_takes_defaults_and_flight_table_is_carried() {
    let s =
        Scenario::from_toml_str("[sim]\nseed = 99\n[flight]\ncontroller = \"bdot\"\ngain = 2.5\n")
            .unwrap();
    assert_eq!(s.sim.seed, 99);
    assert_eq!(s.spacecraft, Scenario::default().spacecraft);
    let f = s.flight.as_ref().unwrap();
    assert_eq!(f["controller"].as_str(), Some("bdot"));
    assert_eq!(f["gain"].as_float(), Some(2.5));
    // Round trip through TOML text keeps everything, flight included.
    assert_eq!(Scenario::from_toml_str(&s.to_toml_string()).unwrap(), s);
}

/// A scenario with `hil ensemble`'s `[ensemble]` table loads in the plant too (carried, not
/// interpreted): the same file serves `hil ensemble` and a plant run of the nominal case.
#[test]
fn an_ensemble_table_is_carried() {
    let text = "[sim]\nseed = 3\n[ensemble.dispersions]\n\"orbit.mean_anomaly_deg\" = { uniform = [0, 360] }\n";
    let s = Scenario::from_toml_str(text).unwrap();
    assert_eq!(s.sim.seed, 3);
    assert!(s.ensemble.as_ref().unwrap().contains_key("dispersions"));
    assert_eq!(Scenario::from_toml_str(&s.to_toml_string()).unwrap(), s);
}

fn rejects(toml_text: &str, want: &str) {
    match Scenario::from_toml_str(toml_text) {
        Ok(_) => panic!("accepted: {toml_text}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(want), "message {msg:?} lacks {want:?}");
        }
    }
}

#[test]
fn invalid_values_are_rejected_naming_the_key() {
    rejects(
        "[spacecraft]\ninertia_kg_m2 = [-1.0, 0.03, 0.03]",
        "spacecraft.inertia_kg_m2: must be > 0, got -1",
    );
    rejects(
        "[spacecraft]\ninertia_kg_m2 = [0.0, 0.03, 0.03]",
        "spacecraft.inertia_kg_m2: must be > 0, got 0",
    );
    rejects(
        "[spacecraft]\ninertia_kg_m2 = [1.0, 0.03, 0.03]",
        "spacecraft.inertia_kg_m2: violates the triangle",
    );
    rejects(
        "[actuator]\nm_max_am2 = 0.0",
        "actuator.m_max_am2: must be > 0, got 0",
    );
    rejects(
        "[actuator]\nm_max_am2 = -3.0",
        "actuator.m_max_am2: must be > 0, got -3",
    );
    rejects(
        "[orbit]\nepoch = \"1899-12-31T00:00:00Z\"",
        "orbit.epoch: run 1899-12-31T00:00:00Z",
    );
    rejects(
        "[orbit]\nepoch = \"2029-12-31T23:00:00Z\"",
        "IGRF-14 validity",
    );
    rejects(
        "[orbit]\nepoch = \"2025-01-01\"",
        "orbit.epoch: expected YYYY-MM-DDTHH:MM:SS",
    );
    rejects(
        "[initial]\nq0_wxyz = [1.0, 0.1, 0.0, 0.0]",
        "initial.q0_wxyz: must be a unit quaternion",
    );
    rejects(
        "[initial]\nomega0_rad_s = [nan, 0.0, 0.0]",
        "initial.omega0_rad_s: must be finite, got NaN",
    );
    rejects(
        "[orbit]\nsemi_major_axis_km = inf",
        "orbit.semi_major_axis_km: must be finite, got inf",
    );
    rejects(
        "[orbit]\neccentricity = 1.0",
        "orbit.eccentricity: must be < 1",
    );
    rejects(
        "[orbit]\nsemi_major_axis_km = 6000.0",
        "orbit.semi_major_axis_km: perigee radius",
    );
    rejects(
        "[sim]\nintegrator_step_s = 0.0",
        "sim.integrator_step_s: must be in [0.00001, 60], got 0",
    );
    rejects(
        "[sim]\ncontrol_period_s = -0.1",
        "sim.control_period_s: must be in [0.001, 60], got -0.1",
    );
    // Values that would make a run hang (1e11 integrator steps per control period) or a
    // step meaningless.
    rejects(
        "[sim]\nintegrator_step_s = 1e-12",
        "sim.integrator_step_s: must be in [0.00001, 60], got 0.000000000001",
    );
    rejects(
        "[sim]\ncontrol_period_s = 1e300",
        "sim.control_period_s: must be in [0.001, 60]",
    );
    rejects(
        "[field]\neval_interval_s = 1e-300",
        "field.eval_interval_s: must be in [0.00001, 3600]",
    );
    rejects("[sim]\nduration_s = 0.0", "sim.duration_s: must be > 0");
    rejects(
        "[sim]\nintegrator_step_s = 0.03",
        "sim.integrator_step_s: must divide sim.control_period_s",
    );
    rejects(
        "[gyro]\nsample_period_s = 0.05",
        "gyro.sample_period_s: must be an integer multiple",
    );
    rejects(
        "[gyro]\nnoise_sigma_rad_s = -1e-4",
        "gyro.noise_sigma_rad_s: must be >= 0",
    );
    rejects(
        "[magnetometer]\nrange_t = 0.0",
        "magnetometer.range_t: must be > 0",
    );
    rejects(
        "[field]\neval_interval_s = 0.0",
        "field.eval_interval_s: must be in [0.00001, 3600], got 0",
    );
    rejects("[log]\ninterval_s = -1.0", "log.interval_s: must be > 0");
    rejects(
        "[actuator]\ntime_constant_s = -0.5",
        "actuator.time_constant_s: must be >= 0",
    );
    rejects(
        "[disturbances]\nresidual_dipole_am2 = [0.0, inf, 0.0]",
        "disturbances.residual_dipole_am2: must be finite",
    );
}

/// Settings that parse and pass their own range check but cannot mean what they say for the
/// run they are in: refused, naming the key.
#[test]
fn settings_the_run_cannot_honour_are_rejected_naming_the_key() {
    // No step at all (what `--minutes 1e-9` asked for), and less than one period.
    rejects(
        "[sim]\nduration_s = 6e-8",
        "sim.duration_s: must be at least one control period (sim.control_period_s = 0.1 s), got 0.00000006 s",
    );
    rejects(
        "[sim]\nduration_s = 0.09",
        "sim.duration_s: must be at least one control period",
    );
    // Exactly one period is one step (with a truth-log interval that fits in it).
    let one = Scenario::from_toml_str("[sim]\nduration_s = 0.1\n[log]\ninterval_s = 0.1").unwrap();
    assert_eq!(one.sim.duration_s, 0.1);
    // Intervals longer than the run.
    rejects(
        "[sim]\nduration_s = 10.0\n[log]\ninterval_s = 20.0",
        "log.interval_s: must not be longer than the run (sim.duration_s = 10 s), got 20 s",
    );
    rejects(
        "[sim]\nduration_s = 10.0\n[gyro]\nsample_period_s = 12.0",
        "gyro.sample_period_s: must not be longer than the run",
    );
    rejects(
        "[sim]\nduration_s = 10.0\n[magnetometer]\nsample_period_s = 10.2",
        "magnetometer.sample_period_s: must not be longer than the run",
    );
    Scenario::from_toml_str("[sim]\nduration_s = 10.0\n[log]\ninterval_s = 10.0").unwrap();
    // Faults that the run never reaches.
    rejects(
        "[sim]\nduration_s = 300.0\n[faults.gyro]\ndead_s = [400.0, 500.0]",
        "faults.gyro.dead_s: starts at 400 s, at or after the run's end (sim.duration_s = 300 s): the fault would never happen",
    );
    rejects(
        "[sim]\nduration_s = 300.0\n[faults.magnetometer]\nstuck_s = [300.0, 310.0]",
        "faults.magnetometer.stuck_s: starts at 300 s, at or after the run's end",
    );
    rejects(
        "[sim]\nduration_s = 300.0\n[faults.actuator]\nstuck_s = [301.0, 302.0]",
        "faults.actuator.stuck_s: starts at 301 s",
    );
    rejects(
        "[sim]\nduration_s = 300.0\n[faults.gyro]\nbias_step_at_s = 300.0\nbias_step = [0.1, 0.0, 0.0]",
        "faults.gyro.bias_step_at_s: 300 s is at or after the run's end",
    );
    rejects(
        "[sim]\nduration_s = 300.0\n[faults.magnetometer]\nspike_every_s = 600.0\nspike = [1e-5, 0.0, 0.0]",
        "faults.magnetometer.spike_every_s: the first spike comes at 600 s",
    );
    // A window that opens before the end and closes after it is fine: it is cut by the end.
    Scenario::from_toml_str("[sim]\nduration_s = 300.0\n[faults.gyro]\ndead_s = [200.0, 900.0]")
        .unwrap();
}

/// `log.truth_log` is only ever truth.csv: the default (or spelling it out) loads, any other
/// name is refused instead of being ignored while summary.json echoes it.
#[test]
fn a_truth_log_name_other_than_truth_csv_is_refused() {
    Scenario::from_toml_str("[log]\ntruth_log = \"truth.csv\"").unwrap();
    rejects(
        "[log]\ntruth_log = \"x.csv\"",
        "log.truth_log: the truth log is always \"truth.csv\" in the run's output folder",
    );
    rejects("[log]\ntruth_log = \"\"", "got \"\": leave the key out");
}

#[test]
fn toml_errors_keep_line_column_and_key() {
    // Unknown key: toml reports where and which.
    let e = Scenario::from_toml_str("[sim]\nseed = 1\nintegrator_stp_s = 0.01\n").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, Error::Toml(_)));
    assert!(
        msg.contains("line 3") && msg.contains("integrator_stp_s"),
        "{msg}"
    );
    // Wrong type.
    let msg = Scenario::from_toml_str("[actuator]\nm_max_am2 = \"ten\"\n")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("line 2") && msg.contains("m_max_am2"), "{msg}");
    // Unknown section.
    let msg = Scenario::from_toml_str("[sensorz]\nx = 1\n")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("sensorz"), "{msg}");
    // Bad enum value.
    let msg = Scenario::from_toml_str("[gyro]\nmode = \"perfect\"\n")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("perfect") && msg.contains("line 2"), "{msg}");
}
