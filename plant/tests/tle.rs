//! TLE orbits through SGP4, against Vallado's published verification output, and the
//! scenario's handling of element sets (timing, age limit, bad lines).
//!
//! Reference: D. Vallado et al., "Revisiting Spacetrack Report #3" (AIAA 2006-6753), test
//! case 00005 of its verification output (tcppver.out); the same figures come out of the
//! PyPI `sgp4` package (Rhodes' independent port of the same C++ code) to the last digit.
//! Tolerance 1 m / 1 mm/s: the published values have 1e-8 km; the slack is for the time
//! offset, which in the scenario path goes through a UTC string and Unix seconds.

use plant::orbit::TleOrbit;
use plant::simulation::Simulation;
use plant::time::parse_utc;
use plant::{Error, Scenario};

const L1: &str = "1 00005U 58002B   00179.78495062  .00000023  00000-0  28098-4 0  4753";
const L2: &str = "2 00005  34.2682 348.7242 1859667 331.7664  19.3264 10.82419157413667";
/// The set's epoch, 2000 day 179.78495062.
const EPOCH: &str = "2000-06-27T18:50:19.733568Z";

/// (minutes since the set's epoch, r km, v km/s) from tcppver.out.
const VALLADO: [(f64, [f64; 3], [f64; 3]); 3] = [
    (
        0.0,
        [7022.46529266, -1400.08296755, 0.03995155],
        [1.893841015, 6.405893759, 4.534807250],
    ),
    (
        360.0,
        [-7154.03120202, -3783.17682504, -3536.19412294],
        [4.741887409, -4.151817765, -2.093935425],
    ),
    (
        720.0,
        [-7134.59340119, 6531.68641334, 3260.27186483],
        [-4.113793027, -2.911922039, -2.557327851],
    ),
];

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn sgp4_matches_vallados_verification_case() {
    let t0 = parse_utc(EPOCH).unwrap();
    let o = TleOrbit::new(L1, L2, t0, 720.0 * 60.0).unwrap();
    assert!((o.tle_epoch_unix_s() - t0).abs() < 1e-3);
    for (min, r, v) in VALLADO {
        let s = o.state_at(min * 60.0);
        assert!(
            dist(s.r_km, r) < 1e-3,
            "t={min} min: r {:?} vs {r:?}",
            s.r_km
        );
        assert!(
            dist(s.v_km_s, v) < 1e-6,
            "t={min} min: v {:?} vs {v:?}",
            s.v_km_s
        );
        // Argument of latitude: z / r = sin(i) sin(u) at the set's inclination (34.27 deg;
        // SGP4's i drifts by ~1e-4 rad over these hours, hence 1e-3).
        let rn = s.r_km.iter().map(|x| x * x).sum::<f64>().sqrt();
        let want = 34.2682f64.to_radians().sin() * s.arg_latitude.sin();
        assert!(
            (s.r_km[2] / rn - want).abs() < 1e-3,
            "u = {}",
            s.arg_latitude
        );
    }
}

fn tle_scenario(epoch: &str, minutes: f64) -> Scenario {
    let mut s = Scenario::default();
    s.orbit.tle = Some(vec![L1.into(), L2.into()]);
    s.orbit.epoch = epoch.into();
    s.sim.duration_s = minutes * 60.0;
    s
}

#[test]
fn scenario_t0_is_its_epoch_not_the_sets() {
    // A run that starts 360 min after the set's epoch is at Vallado's 360-min state at t = 0
    // and at the 720-min state 360 min later.
    let t0 = parse_utc(EPOCH).unwrap() + 360.0 * 60.0;
    let epoch = plant::time::format_utc(t0);
    let sc = tle_scenario(&epoch, 360.0);
    let sim = Simulation::new(&sc).unwrap();
    let r0 = sim.truth().r_eci_km;
    // format_utc keeps microseconds: 0.5 us x 7.5 km/s < 4 mm of extra slack.
    assert!(dist(r0, VALLADO[1].1) < 1e-3, "{r0:?}");
    let tle = sc.tle_orbit().unwrap().unwrap();
    assert!(dist(tle.state_at(360.0 * 60.0).r_km, VALLADO[2].1) < 1e-3);
}

#[test]
fn a_tle_run_simulates_and_the_text_round_trips() {
    let sc = tle_scenario(EPOCH, 2.0);
    let text = sc.to_toml_string();
    assert!(text.contains("tle = ["), "{text}");
    assert_eq!(Scenario::from_toml_str(&text).unwrap(), sc);
    let mut sim = Simulation::new(&sc).unwrap();
    for _ in 0..1200 {
        sim.advance(0.1).unwrap();
    }
    let w = sim.omega_rad_s();
    assert!(w.iter().all(|x| x.is_finite()));
    // The field along this orbit (perigee ~6500 km radius, apogee ~10 500 km) is 5-60 uT.
    let b = sim.truth().b_eci_nt;
    let bn = b.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!(bn > 5e3 && bn < 6e4, "|B| = {bn} nT");
}

fn invalid(sc: &Scenario) -> (String, String) {
    match sc.validate() {
        Err(Error::Invalid { key, message }) => (key, message),
        other => panic!("expected an invalid-scenario error, got {other:?}"),
    }
}

#[test]
fn bad_element_sets_are_refused_naming_the_key() {
    // A changed digit breaks the line checksum.
    let mut sc = tle_scenario(EPOCH, 10.0);
    sc.orbit.tle = Some(vec![L1.into(), L2.replace("34.2682", "34.2683")]);
    let (k, m) = invalid(&sc);
    assert_eq!(k, "orbit.tle");
    assert!(m.contains("checksum"), "{m}");
    // One line only.
    sc.orbit.tle = Some(vec![L1.into()]);
    let (k, m) = invalid(&sc);
    assert_eq!(k, "orbit.tle");
    assert!(m.contains("two lines"), "{m}");
    // Lines swapped.
    sc.orbit.tle = Some(vec![L2.into(), L1.into()]);
    assert_eq!(invalid(&sc).0, "orbit.tle");
}

#[test]
fn an_epoch_far_from_the_sets_is_refused() {
    // The default epoch (2025) with a set from 2000.
    let mut sc = tle_scenario(EPOCH, 10.0);
    sc.orbit.epoch = plant::scenario::DEFAULT_EPOCH.into();
    let (k, m) = invalid(&sc);
    assert_eq!(k, "orbit.epoch");
    assert!(
        m.contains("tle_max_age_days") && m.contains("2000-06-27T18:50:19.733568Z"),
        "{m}"
    );
    // 20 days after is within the default 30; 40 is not, unless the limit is raised.
    let t0 = parse_utc(EPOCH).unwrap();
    sc.orbit.epoch = plant::time::format_utc(t0 + 20.0 * 86_400.0);
    sc.validate().unwrap();
    sc.orbit.epoch = plant::time::format_utc(t0 + 40.0 * 86_400.0);
    assert_eq!(invalid(&sc).0, "orbit.epoch");
    sc.orbit.tle_max_age_days = 45.0;
    sc.validate().unwrap();
    // A negative limit is a bad value, not "always too old".
    sc.orbit.tle_max_age_days = -1.0;
    assert_eq!(invalid(&sc).0, "orbit.tle_max_age_days");
}

#[test]
fn the_shipped_tle_example_loads_and_starts_where_sgp4_puts_the_iss() {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/tle_example.toml");
    let sc = Scenario::from_path(p).unwrap();
    let sim = Simulation::new(&sc).unwrap();
    // PyPI sgp4 (WGS72) for this set at 0 min: r = (4083.90246352, -993.63199961, 5243.60366537) km.
    let r = sim.truth().r_eci_km;
    assert!(
        dist(r, [4083.90246352, -993.63199961, 5243.60366537]) < 1e-3,
        "{r:?}"
    );
}
