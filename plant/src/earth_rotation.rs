//! Earth rotation: ECI <-> ECEF by Greenwich Mean Sidereal Time (IAU 1982 model).
//!
//! Neglected, and why it is acceptable for a detumbling plant whose only Earth-fixed quantity
//! is the magnetic field (itself uncertain by tens of nT):
//! - precession and nutation: the "ECI" frame here is the mean equator and equinox *of date*
//!   (the orbit elements are taken in it); relative to J2000 it is ~0.35 deg off in 2025;
//! - the equation of the equinoxes (GMST vs GAST, <= 1.2 s of time ~ 0.005 deg);
//! - polar motion (<= 0.5 arcsec, ~15 m on the ground);
//! - UT1 - UTC (< 0.9 s, ~0.004 deg of rotation); UTC is used as UT1.

use crate::time::{J2000_UNIX_S, SECONDS_PER_DAY};

/// Greenwich Mean Sidereal Time in radians, in [0, 2 pi), at Unix time `unix_s` (UT1 = UTC).
///
/// IAU-82: GMST = 67310.54841 s + (876600 h + 8640184.812866 s) T + 0.093104 s T^2
/// - 6.2e-6 s T^3, T in Julian centuries of UT1 from J2000.
pub fn gmst_rad(unix_s: f64) -> f64 {
    let dt = unix_s - J2000_UNIX_S;
    let t = dt / SECONDS_PER_DAY / 36_525.0;
    // 876600 h * T is exactly 86400 s per elapsed day, so modulo one day it is just the
    // elapsed seconds modulo 86400: reduce it first to keep full precision.
    let secs =
        67_310.548_41 + dt.rem_euclid(SECONDS_PER_DAY) + 8_640_184.812_866 * t + 0.093_104 * t * t
            - 6.2e-6 * t * t * t;
    (secs.rem_euclid(SECONDS_PER_DAY) / SECONDS_PER_DAY) * std::f64::consts::TAU
}

/// Rotate an ECI vector into ECEF for Earth rotation angle `gmst` (rotation about z).
pub fn eci_to_ecef(gmst: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = gmst.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

/// Rotate an ECEF vector into ECI (inverse of [`eci_to_ecef`]).
pub fn ecef_to_eci(gmst: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = gmst.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vallado_example_3_5() {
        // Vallado, Fundamentals of Astrodynamics, Ex. 3-5: 1992-08-20 12:14:00 UT1
        // -> GMST = 152.578787886 deg.
        let t = crate::time::unix_from_utc(1992, 8, 20, 12, 14, 0.0);
        let g = gmst_rad(t).to_degrees();
        assert!((g - 152.578_787_886).abs() < 1e-6, "{g}");
    }

    #[test]
    fn j2000_value_and_inverse() {
        let g = gmst_rad(J2000_UNIX_S).to_degrees();
        assert!((g - 280.460_618_37).abs() < 1e-7, "{g}");
        let v = [1.0, 2.0, 3.0];
        let w = ecef_to_eci(1.3, eci_to_ecef(1.3, v));
        for i in 0..3 {
            assert!((v[i] - w[i]).abs() < 1e-15);
        }
    }
}
