//! Same scenario and seed: bit-identical runs; another seed: a different run (realistic).

use plant::scenario::SensorMode;
use plant::{Scenario, Simulation, TruthLog, TruthRow};

/// Drive the plant with a single-axis B-dot law on the *measured* field for `steps` control
/// periods, returning truth rows and the raw sensor samples.
fn run(s: &Scenario, steps: usize) -> (Vec<TruthRow>, Vec<[f64; 6]>) {
    let mut sim = Simulation::new(s).unwrap();
    let dt = s.sim.control_period_s;
    let mut prev_bx: Option<f64> = None;
    let (mut rows, mut samples) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let g = sim.sample_gyro();
        let m = sim.sample_mag();
        let bx = m.field_t[0];
        let cmd = prev_bx.map_or(0.0, |p| -1e6 * (bx - p) / dt);
        prev_bx = Some(bx);
        sim.command_dipole(cmd);
        sim.advance(dt).unwrap();
        rows.push(sim.truth());
        let r = g.rate_rad_s;
        samples.push([r[0], r[1], r[2], m.field_t[0], m.field_t[1], m.field_t[2]]);
    }
    (rows, samples)
}

fn realistic(seed: u64) -> Scenario {
    let mut s = Scenario::default();
    s.gyro.mode = SensorMode::Realistic;
    s.magnetometer.mode = SensorMode::Realistic;
    s.actuator.time_constant_s = 0.05;
    s.disturbances.gravity_gradient = true;
    s.disturbances.residual_dipole_am2 = [0.01, -0.02, 0.005];
    s.sim.seed = seed;
    s
}

fn bits(rows: &[TruthRow]) -> Vec<u64> {
    rows.iter()
        .flat_map(|r| r.values().map(f64::to_bits))
        .collect()
}

#[test]
fn same_seed_gives_bit_identical_runs() {
    let s = realistic(5);
    let (a, sa) = run(&s, 3000);
    let (b, sb) = run(&s, 3000);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(sa, sb);
    // And the controller actually acted.
    assert!(a.iter().any(|r| r.mx_am2.abs() > 1.0));
}

#[test]
fn different_seed_gives_a_different_run_in_realistic_mode() {
    let (a, sa) = run(&realistic(5), 1000);
    let (b, sb) = run(&realistic(6), 1000);
    assert_ne!(sa, sb);
    assert_ne!(bits(&a), bits(&b));
    // In ideal mode the seed is irrelevant.
    let mut i5 = Scenario::default();
    let mut i6 = Scenario::default();
    i5.sim.seed = 5;
    i6.sim.seed = 6;
    assert_eq!(bits(&run(&i5, 500).0), bits(&run(&i6, 500).0));
}

#[test]
fn truth_log_writes_header_and_round_trip_exact_rows() {
    let s = Scenario::default();
    let mut sim = Simulation::new(&s).unwrap();
    let mut log = TruthLog::new(Vec::new(), 0.5).unwrap();
    let mut rows = Vec::new();
    log.log_if_due(&sim.truth()).unwrap();
    rows.push(sim.truth());
    for _ in 0..20 {
        sim.command_dipole(3.3);
        sim.advance(0.1).unwrap();
        if log.log_if_due(&sim.truth()).unwrap() {
            rows.push(sim.truth());
        }
    }
    let text = String::from_utf8(log.into_inner()).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,wx_rad_s,wy_rad_s,wz_rad_s,wx_deg_s,wy_deg_s,wz_deg_s,qw,qx,qy,qz,\
         r_eci_x_km,r_eci_y_km,r_eci_z_km,b_eci_x_nt,b_eci_y_nt,b_eci_z_nt,\
         b_body_x_nt,b_body_y_nt,b_body_z_nt,mx_am2,\
         gyro_bias_x_deg_s,gyro_bias_y_deg_s,gyro_bias_z_deg_s"
    );
    let parsed: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(parsed.len(), 5); // t = 0, 0.5, 1.0, 1.5, 2.0
    assert_eq!(rows.len(), 5);
    for (p, r) in parsed.iter().zip(&rows) {
        let v = r.values();
        assert_eq!(p.len(), 24);
        for i in 0..24 {
            assert_eq!(p[i].to_bits(), v[i].to_bits());
        }
    }
    let r = &rows[4];
    assert!((r.w_deg_s[1] - r.w_rad_s[1].to_degrees()).abs() < 1e-15);
    let rn = (r.r_eci_km.iter().map(|x| x * x).sum::<f64>()).sqrt();
    assert!((rn - 6691.6).abs() < 10.0);
}
