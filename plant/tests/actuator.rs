//! Magnetorquer: clipping, coil lag, command watchdog, through the Simulation API.

use plant::{Scenario, Simulation};

#[test]
fn command_is_clipped_and_held() {
    let s = Scenario::default();
    let mut sim = Simulation::new(&s).unwrap();
    assert!(sim.command_dipole(25.0));
    assert_eq!(sim.applied_dipole_am2(), 10.0);
    sim.advance(0.5).unwrap();
    assert_eq!(sim.truth().mx_am2, 10.0);
    assert!(sim.command_dipole(-11.0));
    assert_eq!(sim.applied_dipole_am2(), -10.0);
    assert!(!sim.command_dipole(f64::NAN));
    assert_eq!(sim.applied_dipole_am2(), -10.0);
}

#[test]
fn coil_lag_follows_first_order_response() {
    let mut s = Scenario::default();
    s.actuator.time_constant_s = 0.3;
    let mut sim = Simulation::new(&s).unwrap();
    sim.command_dipole(8.0);
    for k in 1..=10 {
        sim.advance(0.1).unwrap();
        let t = 0.1 * k as f64;
        let want = 8.0 * (1.0 - (-t / 0.3f64).exp());
        assert!((sim.applied_dipole_am2() - want).abs() < 1e-12, "t={t}");
    }
}

#[test]
fn watchdog_zeroes_the_dipole_after_the_timeout_and_recovers() {
    let s = Scenario::default(); // timeout 1.0 s
    let mut sim = Simulation::new(&s).unwrap();
    sim.command_dipole(5.0);
    sim.advance(1.0).unwrap();
    assert!(!sim.actuator_timed_out());
    assert_eq!(sim.applied_dipole_am2(), 5.0);
    sim.advance(0.1).unwrap();
    assert!(sim.actuator_timed_out());
    assert_eq!(sim.applied_dipole_am2(), 0.0);
    assert_eq!(sim.truth().mx_am2, 0.0);
    // A non-finite command does not count as valid.
    sim.command_dipole(f64::INFINITY);
    assert!(sim.actuator_timed_out());
    sim.command_dipole(-2.0);
    assert!(!sim.actuator_timed_out());
    assert_eq!(sim.applied_dipole_am2(), -2.0);
    // Regular commands keep it alive indefinitely.
    for _ in 0..100 {
        sim.command_dipole(-2.0);
        sim.advance(0.1).unwrap();
        assert!(!sim.actuator_timed_out());
    }
}

#[test]
fn bad_intervals_are_rejected() {
    let mut sim = Simulation::new(&Scenario::default()).unwrap();
    assert!(sim.advance(-0.1).is_err());
    assert!(sim.advance(f64::NAN).is_err());
    sim.advance(0.0).unwrap();
    assert_eq!(sim.time_s(), 0.0);
    // A non-multiple interval ends exactly at the requested time.
    sim.advance(0.137).unwrap();
    assert!((sim.time_s() - 0.137).abs() < 1e-15);
}
