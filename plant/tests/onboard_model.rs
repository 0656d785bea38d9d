//! The flight software's on-board orbit and field (`flight_core::estimator`) against the
//! plant's: the same elements give the same orbit (J2 drift on and off), the same degree
//! gives the same field direction to 1e-6 rad (0.03 nT at 30 uT), and degree 8 (the flight default) is within the
//! estimator's `field_error_t` allowance (500 nT) of the plant's degree 13.
use flight_core::estimator::orbit::{Orbit as OnboardOrbit, OrbitElements};
use flight_core::estimator::{Estimator, EstimatorSettings};
use plant::field::EarthField;
use plant::orbit::{Elements, Orbit, J2};
use plant::scenario::FieldModel;

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn onboard_orbit_and_field_agree_with_the_plant() {
    for j2_secular in [false, true] {
        let e = OrbitElements {
            j2_secular,
            ..OrbitElements::default()
        };
        let onboard = OnboardOrbit::new(e);
        let el = Elements {
            a_km: e.a_km,
            e: e.e,
            i: e.i_rad,
            raan: e.raan_rad,
            argp: e.argp_rad,
            m0: e.m0_rad,
        };
        let j2 = j2_secular.then_some(J2 {
            j2: e.j2,
            radius_km: e.j2_radius_km,
        });
        let plant = Orbit::new(el, e.mu_km3_s2, j2);
        let field = EarthField::new(FieldModel::Igrf14);
        for t in [0.0, 1234.5, 5447.0, 15_000.0] {
            let r_plant = plant.state_at(t).r_km;
            let r: [f64; 3] = onboard.position_km(e.epoch_unix_s + t);
            let dr = norm([0, 1, 2].map(|i| r[i] - r_plant[i]));
            assert!(dr < 1e-6, "j2 {j2_secular}, t {t}: {dr} km apart");
            // The field direction at the same place and time, degree 13 and 8.
            let b = field.b_eci_t(e.epoch_unix_s + t, r_plant);
            let u = b.map(|x| x / norm(b));
            // Degree 13: the on-board table is fixed at the start epoch, the plant's follows the
            // secular change (~1e-8 rad over these hours).
            for (degree, tol_rad) in [(13, 1e-6), (8, 500e-9 / 18e-6)] {
                let s = EstimatorSettings {
                    field_degree: degree,
                    elements: e,
                    ..EstimatorSettings::default()
                };
                let est = Estimator::<f64>::new(s).unwrap();
                let m = est.model_direction(t).unwrap();
                let d = norm([0, 1, 2].map(|i| m[i] - u[i]));
                assert!(
                    d < tol_rad,
                    "degree {degree}, t {t}: directions {d} rad apart"
                );
            }
        }
    }
}
