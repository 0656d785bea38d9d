//! The on-board orbit: Keplerian elements with their own epoch (uploaded from the ground,
//! never the plant's state), two-body motion with optional J2 secular drift of RAAN, argument
//! of perigee and mean anomaly (the plant's `plant/src/orbit.rs` model and ECI frame). The
//! angles grow with time, so they are formed and reduced in f64; the rest is in `R`.

use super::time::wrap_tau;
use crate::Real;

/// Classical elements at their epoch (angles in radians) and the constants of the drift.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct OrbitElements {
    /// Epoch of the elements, Unix seconds (UTC).
    pub epoch_unix_s: f64,
    /// Semi-major axis, km.
    pub a_km: f64,
    /// Eccentricity, 0 <= e < 1.
    pub e: f64,
    /// Inclination, rad.
    pub i_rad: f64,
    /// Right ascension of the ascending node, rad.
    pub raan_rad: f64,
    /// Argument of perigee, rad.
    pub argp_rad: f64,
    /// Mean anomaly at the epoch, rad.
    pub m0_rad: f64,
    /// Apply the J2 secular rates.
    pub j2_secular: bool,
    /// Gravitational parameter, km^3/s^2.
    pub mu_km3_s2: f64,
    /// J2 coefficient.
    pub j2: f64,
    /// Radius the J2 value refers to, km.
    pub j2_radius_km: f64,
}

impl Default for OrbitElements {
    /// The paper's orbit (Table 7) at 2025-01-01T00:00:00Z, the plant's default scenario.
    fn default() -> Self {
        Self {
            epoch_unix_s: 1_735_689_600.0,
            a_km: 6691.6,
            e: 0.000_464_4,
            i_rad: 96.7_f64.to_radians(),
            raan_rad: 100.9_f64.to_radians(),
            argp_rad: 119.7_f64.to_radians(),
            m0_rad: 240.49_f64.to_radians(),
            j2_secular: false,
            mu_km3_s2: 398_600.441_8,
            j2: 1.082_626_68e-3,
            j2_radius_km: 6378.137,
        }
    }
}

/// A propagator of one set of elements.
#[derive(Debug, Clone, Copy)]
pub struct Orbit {
    el: OrbitElements,
    m_dot: f64,
    raan_dot: f64,
    argp_dot: f64,
}

impl Orbit {
    /// The propagator of `el`.
    pub fn new(el: OrbitElements) -> Self {
        let n = libm::sqrt(el.mu_km3_s2 / (el.a_km * el.a_km * el.a_km));
        let (mut m_dot, mut raan_dot, mut argp_dot) = (n, 0.0, 0.0);
        if el.j2_secular {
            // First-order secular rates (Vallado eq. 9-41), as the plant.
            let p = el.a_km * (1.0 - el.e * el.e);
            let q = el.j2_radius_km / p;
            let k = 1.5 * n * el.j2 * q * q;
            let ci = libm::cos(el.i_rad);
            raan_dot = -k * ci;
            argp_dot = 0.5 * k * (5.0 * ci * ci - 1.0);
            m_dot = n + 0.5 * k * libm::sqrt(1.0 - el.e * el.e) * (3.0 * ci * ci - 1.0);
        }
        Self {
            el,
            m_dot,
            raan_dot,
            argp_dot,
        }
    }

    /// ECI position, km, at Unix time `unix_s`.
    pub fn position_km<R: Real>(&self, unix_s: f64) -> [R; 3] {
        let el = &self.el;
        let t = unix_s - el.epoch_unix_s;
        let angle = |x0: f64, rate: f64| {
            let a = wrap_tau(x0 + rate * t);
            (R::from_f64(a).sin(), R::from_f64(a).cos())
        };
        let m = wrap_tau(el.m0_rad + self.m_dot * t);
        let (so, co) = angle(el.raan_rad, self.raan_dot);
        let (sw, cw) = angle(el.argp_rad, self.argp_dot);
        let (si, ci) = angle(el.i_rad, 0.0);
        let e = R::from_f64(el.e);
        let a = R::from_f64(el.a_km);
        let ea = solve_kepler(
            R::from_f64(if m > core::f64::consts::PI {
                m - core::f64::consts::TAU
            } else {
                m
            }),
            e,
        );
        let (se, ce) = (ea.sin(), ea.cos());
        let xp = a * (ce - e);
        let yp = a * (R::ONE - e * e).sqrt() * se;
        // Columns of R3(-raan) R1(-i) R3(-argp): the perifocal P and Q axes in ECI.
        let p = [co * cw - so * sw * ci, so * cw + co * sw * ci, sw * si];
        let q = [-co * sw - so * cw * ci, -so * sw + co * cw * ci, cw * si];
        core::array::from_fn(|k| xp * p[k] + yp * q[k])
    }
}

/// Kepler's equation M = E - e sin E for E, M in [-pi, pi): at most 20 Newton steps (the
/// on-board orbit is near-circular, where three suffice).
fn solve_kepler<R: Real>(m: R, e: R) -> R {
    let mut x = m + e * m.sin();
    for _ in 0..20 {
        let dx = (x - e * x.sin() - m) / (R::ONE - e * x.cos());
        x -= dx;
        if dx.abs() <= R::lit(1e-15, 1e-7) * (R::ONE + x.abs()) {
            break;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_orbit_keeps_its_radius_and_period() {
        let el = OrbitElements {
            e: 0.0,
            ..OrbitElements::default()
        };
        let o = Orbit::new(el);
        let period = core::f64::consts::TAU * libm::sqrt(el.a_km.powi(3) / el.mu_km3_s2);
        let r0: [f64; 3] = o.position_km(el.epoch_unix_s);
        let r1: [f64; 3] = o.position_km(el.epoch_unix_s + period);
        let r2: [f32; 3] = o.position_km(el.epoch_unix_s + 0.25 * period);
        let n = |r: [f64; 3]| libm::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
        assert!((n(r0) - el.a_km).abs() < 1e-6);
        for i in 0..3 {
            assert!((r0[i] - r1[i]).abs() < 1e-6, "{r0:?} {r1:?}");
        }
        let r2 = r2.map(f64::from);
        assert!((n(r2) - el.a_km).abs() < 0.01);
        // A quarter period later the position is perpendicular to the first.
        let dot = r0[0] * r2[0] + r0[1] * r2[1] + r0[2] * r2[2];
        assert!(dot.abs() / (el.a_km * el.a_km) < 1e-5, "{dot}");
    }
}
