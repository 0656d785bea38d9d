//! IGRF-14 against the independent `ppigrf` reference (scripts/gen_igrf_reference.py).

use plant::earth_rotation::{ecef_to_eci, eci_to_ecef, gmst_rad};
use plant::field::EarthField;
use plant::igrf::{spherical_to_cartesian, Igrf};
use plant::scenario::FieldModel;
use plant::time::parse_utc;

const REFERENCE: &str = include_str!("data/igrf14_reference.csv");

#[test]
fn igrf14_matches_ppigrf_within_1_nt() {
    let model = Igrf::igrf14();
    let mut max_err: f64 = 0.0;
    let mut n = 0;
    let mut n_predictive = 0;
    for line in REFERENCE.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t = parse_utc(f[0]).unwrap();
        let v: Vec<f64> = f[1..].iter().map(|x| x.parse().unwrap()).collect();
        let c = model.coefficients_at(t).unwrap();
        let b = c.field_spherical_nt(v[0], v[1].to_radians(), v[2].to_radians());
        for i in 0..3 {
            let e = (b[i] - v[3 + i]).abs();
            assert!(
                e < 1.0,
                "{line}: component {i}: {} vs {} nT",
                b[i],
                v[3 + i]
            );
            max_err = max_err.max(e);
        }
        n += 1;
        if f[0] >= "2025" {
            n_predictive += 1;
        }
    }
    assert!(
        n >= 200 && n_predictive >= 50,
        "{n} points, {n_predictive} in 2025-2030"
    );
    println!("IGRF-14 vs ppigrf: {n} points, max |error| = {max_err:e} nT");
}

#[test]
fn spherical_components_map_to_ecef_axes() {
    // On the equator at phi = 0: r^ = x, theta^ (south) = -z, phi^ (east) = y.
    let b = spherical_to_cartesian(std::f64::consts::FRAC_PI_2, 0.0, 1.0, 2.0, 3.0);
    let want = [1.0, 3.0, -2.0];
    // At phi = 90 deg: r^ = y, theta^ = -z, phi^ = -x.
    let b2 = spherical_to_cartesian(
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_2,
        1.0,
        2.0,
        3.0,
    );
    let want2 = [-3.0, 1.0, -2.0];
    // At the north pole side (theta small, phi = 0): r^ ~ z, theta^ ~ x.
    let b3 = spherical_to_cartesian(0.0, 0.0, 1.0, 2.0, 3.0);
    let want3 = [2.0, 3.0, 1.0];
    for i in 0..3 {
        assert!((b[i] - want[i]).abs() < 1e-15);
        assert!((b2[i] - want2[i]).abs() < 1e-15);
        assert!((b3[i] - want3[i]).abs() < 1e-15);
    }
}

#[test]
fn eci_field_is_the_rotated_ecef_field() {
    let f = EarthField::new(FieldModel::Igrf14);
    let t = parse_utc("2025-06-01T03:00:00Z").unwrap();
    let c = Igrf::igrf14().coefficients_at(t).unwrap();
    let r_eci = [4000.0, -3000.0, 4500.0];
    let g = gmst_rad(t);
    let b_ecef = c.field_ecef_nt(eci_to_ecef(g, r_eci));
    let want = ecef_to_eci(g, b_ecef);
    let got = f.b_eci_t(t, r_eci);
    for i in 0..3 {
        assert!((got[i] * 1e9 - want[i]).abs() < 1e-9);
    }
    // And the ECI field really depends on Earth's rotation: 6 h later it is different.
    let later = f.b_eci_t(t + 6.0 * 3600.0, r_eci);
    assert!((later[0] - got[0]).abs() > 1e-6);
}

#[test]
fn centred_dipole_roughly_agrees_with_igrf_along_the_paper_orbit() {
    // Pointwise the centred dipole is far off over the South Atlantic anomaly (ppigrf with
    // max_degree=1 vs 13 gives 41 vs 23 uT at 320 km, 79 %), so the agreement is checked in
    // the mean over two orbits: orbit-mean |B| within 20 %, RMS vector error within 30 % of
    // RMS |B|, median direction error below 15 deg.
    let s = plant::Scenario::default();
    let mut sim_igrf = plant::Simulation::new(&s).unwrap();
    let mut s2 = s.clone();
    s2.field.model = FieldModel::Dipole;
    let mut sim_dip = plant::Simulation::new(&s2).unwrap();
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let (mut sum_a, mut sum_b, mut sum_a2, mut sum_d2) = (0.0, 0.0, 0.0, 0.0);
    let mut angles = Vec::new();
    for _ in 0..(2 * 5500 / 10) {
        sim_igrf.advance(10.0).unwrap();
        sim_dip.advance(10.0).unwrap();
        let a = sim_igrf.truth().b_eci_nt;
        let b = sim_dip.truth().b_eci_nt;
        let (na, nb) = (norm(a), norm(b));
        sum_a += na;
        sum_b += nb;
        sum_a2 += na * na;
        sum_d2 += norm([b[0] - a[0], b[1] - a[1], b[2] - a[2]]).powi(2);
        let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb);
        angles.push(cos.min(1.0).acos().to_degrees());
    }
    angles.sort_by(f64::total_cmp);
    let mean_ratio = sum_b / sum_a;
    let rms_rel = (sum_d2 / sum_a2).sqrt();
    let median = angles[angles.len() / 2];
    println!(
        "dipole vs IGRF over 2 orbits: mean |B| ratio {mean_ratio:.3}, rms vector error \
         {rms_rel:.3}, median angle {median:.1} deg, worst angle {:.1} deg",
        angles.last().unwrap()
    );
    assert!((mean_ratio - 1.0).abs() < 0.20 && rms_rel < 0.30 && median < 15.0);
}

#[test]
fn coarse_field_interpolation_error_is_far_below_the_bus_lsb() {
    // Default 1 s grid against a 0.02 s grid (effectively exact) over 600 s: the documented
    // interpolation error (measured < 0.05 nT) must stay far below the 2 nT field LSB.
    let s = plant::Scenario::default();
    let mut fine_s = s.clone();
    fine_s.field.eval_interval_s = 0.02;
    let mut coarse = plant::Simulation::new(&s).unwrap();
    let mut fine = plant::Simulation::new(&fine_s).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..6000 {
        coarse.advance(0.1).unwrap();
        fine.advance(0.1).unwrap();
        let (a, b) = (coarse.truth().b_eci_nt, fine.truth().b_eci_nt);
        for i in 0..3 {
            worst = worst.max((a[i] - b[i]).abs());
        }
    }
    println!("1 s field grid vs 0.02 s: max ECI component difference {worst:e} nT");
    assert!(worst < 0.2);
}
