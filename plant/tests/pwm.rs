//! PWM magnetorquer drive, the coil's field at the magnetometer, and sensor error matrices,
//! through the Simulation API. References are closed forms written here, not the plant's code.

use nalgebra::Vector3;
use plant::attitude::{angular_momentum_eci, body_to_eci};
use plant::scenario::{CoilCoupling, PwmSettings, SensorErrors, SensorMode};
use plant::{Scenario, Simulation};

/// The paper's scenario, at rest, with the default PWM drive (200 Hz, 256 steps, 5 V, 25 ohm,
/// 0.125 H: L/R = 5 ms, 0.2 A, 10 A m^2 at full duty).
fn pwm_scenario() -> Scenario {
    let mut s = Scenario::default();
    s.initial.omega0_rad_s = [0.0; 3];
    s.actuator.pwm = Some(PwmSettings::default());
    s
}

/// Body field now, T.
fn b_body(sim: &Simulation) -> Vector3<f64> {
    Vector3::from(sim.truth().b_body_nt) * 1e-9
}

#[test]
fn the_coil_current_reaches_the_periodic_steady_state_of_the_l_r_circuit() {
    let s = pwm_scenario();
    let p = PwmSettings::default();
    let (tau, period, full) = (p.time_constant_s(), p.period_s(), p.full_dipole_am2());
    let mut sim = Simulation::new(&s).unwrap();
    let cmd = 3.7;
    sim.command_dipole(cmd);
    sim.advance(0.1).unwrap(); // 20 time constants: the start transient is e^-20
    let duty = sim.pwm_duty();
    assert!((duty * 256.0 - (cmd / full * 256.0).round()).abs() < 1e-12);
    // Periodic solution of L di/dt = V u(t) - R i with u = 1 for duty*T, then 0: at the end of
    // a period (the off phase ends) m = full (1 - e^-on/tau) e^-off/tau / (1 - e^-T/tau).
    let (on, off) = (duty * period, (1.0 - duty) * period);
    let want =
        full * (1.0 - (-on / tau).exp()) * (-off / tau).exp() / (1.0 - (-period / tau).exp());
    let got = sim.applied_dipole_am2();
    assert!(
        (got - want).abs() < 1e-9 * full,
        "end-of-period dipole {got} vs {want}"
    );
    assert!((sim.coil_current_a() - got / p.dipole_per_amp_am2_per_a).abs() < 1e-15);
    // Mid on-phase the dipole is higher: the ripple is resolved, not averaged away.
    sim.advance(0.5 * on).unwrap();
    assert!(sim.applied_dipole_am2() > got + 0.1);
}

#[test]
fn a_pwm_period_s_mean_torque_is_the_commanded_dipole_s_within_the_duty_resolution() {
    let p = PwmSettings::default();
    let (period, full) = (p.period_s(), p.full_dipole_am2());
    for cmd in [3.7, -6.25, 0.04, 9.99] {
        let mut sim = Simulation::new(&pwm_scenario()).unwrap();
        let j = Vector3::from(sim.scenario().spacecraft.inertia_kg_m2);
        sim.command_dipole(cmd);
        sim.advance(0.1).unwrap();
        // Angular momentum gained over one PWM period = integral of the torque (no other
        // torque acts; the body turns by < 1e-4 rad and the field by less over 5 ms).
        let h0 = angular_momentum_eci(&j, &sim.attitude());
        let b = b_body(&sim);
        let q = sim.attitude().q;
        sim.advance(period).unwrap();
        let dh = angular_momentum_eci(&j, &sim.attitude()) - h0;
        let torque_of = |m: f64| body_to_eci(&q, &Vector3::new(m, 0.0, 0.0).cross(&b)) * period;
        let want = torque_of(cmd);
        let resolution = torque_of(full / (2.0 * 256.0)).norm();
        assert!(
            (dh - want).norm() <= resolution * 1.01,
            "cmd {cmd}: dH {dh:?} vs {want:?} (resolution {resolution:e})"
        );
        // And exactly the rounded duty's mean (the periodic L/R solution has the drive's mean).
        let exact = torque_of(cmd.signum() * sim.pwm_duty() * full);
        assert!(
            (dh - exact).norm() <= 1e-3 * exact.norm(),
            "cmd {cmd}: dH {dh:?} vs rounded duty {exact:?}"
        );
    }
}

#[test]
fn the_magnetometer_sees_the_coil_field_while_the_torquer_is_on_and_truth_after_it_is_off() {
    let mut s = pwm_scenario();
    s.magnetometer.coil_coupling = Some(CoilCoupling::default());
    let k = Vector3::from(CoilCoupling::default().t_per_a);
    let lsb = protocol::scale::FIELD_LSB_T;
    let mut sim = Simulation::new(&s).unwrap();
    sim.command_dipole(-8.0);
    sim.advance(0.1).unwrap();
    let i = sim.coil_current_a();
    assert!(i.abs() > 0.05, "coil current {i}");
    let m = sim.sample_mag();
    let err = Vector3::from(m.field_t) - b_body(&sim);
    let coil = k * i;
    assert!(
        (err - coil).amax() <= lsb,
        "error {err:?} vs coil field {coil:?}"
    );
    // One control period off (20 L/R): the sample is the true field.
    sim.command_dipole(0.0);
    sim.advance(0.1).unwrap();
    let m = sim.sample_mag();
    let err = Vector3::from(m.field_t) - b_body(&sim);
    assert!(err.amax() <= lsb, "blanked sample error {err:?}");
}

#[test]
fn sensor_errors_are_seeded_and_shape_the_measurement_as_configured() {
    let mut s = Scenario::default();
    s.initial.omega0_rad_s = [0.05, -0.02, 0.03];
    let w = Vector3::from(s.initial.omega0_rad_s);
    let lsb = protocol::scale::RATE_LSB_RAD_S;
    let measure =
        |s: &Scenario| Vector3::from(Simulation::new(s).unwrap().sample_gyro().rate_rad_s);
    // Misalignment only: a rotation, so the norm is kept but the direction is not.
    s.gyro.errors = Some(SensorErrors {
        misalignment_sigma_rad: 0.02,
        scale_factor_sigma: 0.0,
        cross_axis_sigma: 0.0,
    });
    let g = measure(&s);
    assert!((g.norm() - w.norm()).abs() < 2.0 * lsb, "{g:?}");
    let angle = g.angle(&w);
    assert!(angle > 1e-3 && angle < 0.1, "misalignment angle {angle}");
    assert_eq!(g, measure(&s), "the same seed gives the same matrix");
    s.sim.seed = 2;
    assert_ne!(g, measure(&s), "another seed gives another");
    // Scale only: each axis scaled by its own factor, no cross-talk.
    s.gyro.errors = Some(SensorErrors {
        misalignment_sigma_rad: 0.0,
        scale_factor_sigma: 0.01,
        cross_axis_sigma: 0.0,
    });
    let g = measure(&s);
    s.initial.omega0_rad_s = [0.05, 0.0, 0.0];
    let gx = measure(&s);
    assert!(
        gx.y == 0.0 && gx.z == 0.0 && (gx.x - 0.05).abs() > lsb,
        "{gx:?}"
    );
    assert!((gx.x - g.x).abs() <= lsb);
    // The magnetometer's own matrix, on its own stream: the gyro's is unchanged by it.
    s.magnetometer.errors = Some(SensorErrors::default());
    assert_eq!(gx, measure(&s));
    let sim = Simulation::new(&s).unwrap();
    let mut sim2 = sim.clone();
    let b = b_body(&sim);
    let mm = Vector3::from(sim2.sample_mag().field_t);
    let rel = (mm - b).norm() / b.norm();
    assert!(rel > 1e-4 && rel < 0.1, "magnetometer error {rel}");
    // Realistic noise streams are not shifted by the error matrices.
    let mut r = Scenario::default();
    r.gyro.mode = SensorMode::Realistic;
    let a = measure(&r);
    r.magnetometer.errors = Some(SensorErrors::default());
    assert_eq!(a, measure(&r));
}

#[test]
fn bad_pwm_and_error_settings_name_their_key() {
    let base = plant::scenario::Scenario::default().to_toml_string();
    for (extra, key) in [
        (
            "[actuator.pwm]\nfrequency_hz = 0.0\n",
            "actuator.pwm.frequency_hz",
        ),
        (
            "[actuator.pwm]\nfrequency_hz = 123.0\n",
            "actuator.pwm.frequency_hz",
        ),
        (
            "[actuator.pwm]\nduty_steps = 1\n",
            "actuator.pwm.duty_steps",
        ),
        (
            "[actuator.pwm]\ncoil_inductance_h = -1.0\n",
            "actuator.pwm.coil_inductance_h",
        ),
        ("[actuator.pwm]\nsupply_v = nan\n", "actuator.pwm.supply_v"),
        ("[actuator.pwm]\nvolts = 5.0\n", "volts"),
        (
            "[magnetometer.coil_coupling]\nt_per_a = [1e-5, 0.0, 0.0]\n",
            "magnetometer.coil_coupling",
        ),
        (
            "[gyro.errors]\nscale_factor_sigma = 0.5\n",
            "gyro.errors.scale_factor_sigma",
        ),
        (
            "[magnetometer.errors]\nmisalignment_sigma_rad = -0.1\n",
            "magnetometer.errors.misalignment_sigma_rad",
        ),
    ] {
        let text = format!("{base}\n{extra}");
        let e = Scenario::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains(key), "{extra}: {e}");
    }
    let mut s = pwm_scenario();
    s.actuator.time_constant_s = 0.1;
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("actuator.time_constant_s"), "{e}");
    let mut s = pwm_scenario();
    s.magnetometer.mode = SensorMode::Realistic;
    s.magnetometer.coil_coupling = Some(CoilCoupling::default());
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("torquer_coupling_t_per_am2"), "{e}");
    // The shipped scenario parses, and the new tables survive a round trip.
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/realistic_pwm.toml"
    );
    let r = Scenario::from_path(shipped).unwrap();
    assert!(r.actuator.pwm.is_some() && r.magnetometer.coil_coupling.is_some());
    assert_eq!(Scenario::from_toml_str(&r.to_toml_string()).unwrap(), r);
}

#[test]
fn a_pwm_run_with_sensor_errors_repeats_bit_for_bit() {
    let mut s = pwm_scenario();
    s.initial.omega0_rad_s = [0.1, 0.1, 0.1];
    s.gyro.mode = SensorMode::Realistic;
    s.gyro.errors = Some(SensorErrors::default());
    s.magnetometer.errors = Some(SensorErrors::default());
    s.magnetometer.coil_coupling = Some(CoilCoupling::default());
    s.magnetometer.torquer_coupling_t_per_am2 = 0.0;
    let run = |s: &Scenario| {
        let mut sim = Simulation::new(s).unwrap();
        let mut out = Vec::new();
        for k in 0..50 {
            sim.command_dipole(if k % 10 < 2 {
                0.0
            } else {
                7.3 - 0.3 * k as f64
            });
            sim.advance(0.1).unwrap();
            let t = sim.truth();
            out.push((
                t.w_rad_s,
                t.mx_am2,
                sim.sample_gyro().rate_rad_s,
                sim.sample_mag().field_t,
            ));
        }
        out
    };
    let a = run(&s);
    assert_eq!(a, run(&s));
    s.sim.seed = 9;
    assert_ne!(a, run(&s));
}
