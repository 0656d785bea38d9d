//! Orbit: Keplerian two-body propagation from classical elements, with optional J2 secular
//! drift of RAAN, argument of perigee and mean anomaly (no short-period J2 terms).

use std::f64::consts::TAU;

/// Classical orbital elements at the epoch; angles in radians, in the ECI frame of
/// [`crate::earth_rotation`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Elements {
    /// Semi-major axis, km.
    pub a_km: f64,
    /// Eccentricity, 0 <= e < 1.
    pub e: f64,
    /// Inclination.
    pub i: f64,
    /// Right ascension of the ascending node.
    pub raan: f64,
    /// Argument of perigee.
    pub argp: f64,
    /// Mean anomaly at the epoch.
    pub m0: f64,
}

/// Parameters of the J2 secular drift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct J2 {
    /// Dimensionless J2 coefficient.
    pub j2: f64,
    /// Equatorial radius the J2 value refers to, km.
    pub radius_km: f64,
}

/// Position and velocity at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitState {
    /// ECI position, km.
    pub r_km: [f64; 3],
    /// ECI velocity, km/s.
    pub v_km_s: [f64; 3],
    /// Argument of latitude (argp + true anomaly), radians in [0, 2 pi).
    pub arg_latitude: f64,
}

/// A propagator for one set of elements.
#[derive(Debug, Clone, Copy)]
pub struct Orbit {
    el: Elements,
    mu: f64,
    /// Mean motion including the J2 secular correction, rad/s.
    m_dot: f64,
    raan_dot: f64,
    argp_dot: f64,
}

/// Solve Kepler's equation M = E - e sin E for the eccentric anomaly E (elliptic, e < 1).
///
/// Newton's method from a start that converges for every e < 1 (E0 = pi for e > 0.8), with a
/// bisection fallback should Newton ever fail to contract, so it always terminates.
pub fn solve_kepler(mean_anomaly: f64, e: f64) -> f64 {
    let m = mean_anomaly.rem_euclid(TAU);
    // Solve on [-pi, pi) where E and M share sign; f(E) = E - e sin E - M is increasing.
    let m = if m >= std::f64::consts::PI {
        m - TAU
    } else {
        m
    };
    let mut x = if e < 0.8 {
        m + e * m.sin()
    } else {
        std::f64::consts::PI.copysign(m)
    };
    for _ in 0..50 {
        let f = x - e * x.sin() - m;
        let dx = f / (1.0 - e * x.cos());
        x -= dx;
        if dx.abs() <= 1e-15 * (1.0 + x.abs()) {
            return x;
        }
    }
    let (mut lo, mut hi) = (-std::f64::consts::PI, std::f64::consts::PI);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid - e * mid.sin() - m > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

impl Orbit {
    /// Propagator for `el` around a body of gravitational parameter `mu_km3_s2`, with
    /// optional J2 secular rates.
    pub fn new(el: Elements, mu_km3_s2: f64, j2: Option<J2>) -> Orbit {
        let n = (mu_km3_s2 / el.a_km.powi(3)).sqrt();
        let (mut m_dot, mut raan_dot, mut argp_dot) = (n, 0.0, 0.0);
        if let Some(j) = j2 {
            // Standard first-order secular rates (e.g. Vallado eq. 9-41).
            let p = el.a_km * (1.0 - el.e * el.e);
            let k = 1.5 * n * j.j2 * (j.radius_km / p).powi(2);
            let ci = el.i.cos();
            raan_dot = -k * ci;
            argp_dot = 0.5 * k * (5.0 * ci * ci - 1.0);
            m_dot = n + 0.5 * k * (1.0 - el.e * el.e).sqrt() * (3.0 * ci * ci - 1.0);
        }
        Orbit {
            el,
            mu: mu_km3_s2,
            m_dot,
            raan_dot,
            argp_dot,
        }
    }

    /// The elements at the epoch.
    pub fn elements(&self) -> Elements {
        self.el
    }

    /// Unperturbed two-body period 2 pi sqrt(a^3 / mu), s.
    pub fn kepler_period_s(&self) -> f64 {
        TAU * (self.el.a_km.powi(3) / self.mu).sqrt()
    }

    /// State `t_s` seconds after the epoch.
    pub fn state_at(&self, t_s: f64) -> OrbitState {
        let el = &self.el;
        let m = el.m0 + self.m_dot * t_s;
        let raan = el.raan + self.raan_dot * t_s;
        let argp = el.argp + self.argp_dot * t_s;
        let e = el.e;
        let ea = solve_kepler(m, e);
        let (se, ce) = ea.sin_cos();
        let b = (1.0 - e * e).sqrt();
        // Perifocal position and velocity.
        let xp = el.a_km * (ce - e);
        let yp = el.a_km * b * se;
        let edot = (self.mu / el.a_km.powi(3)).sqrt() / (1.0 - e * ce);
        let vxp = -el.a_km * se * edot;
        let vyp = el.a_km * b * ce * edot;
        let nu = yp.atan2(xp);
        let (so, co) = raan.sin_cos();
        let (sw, cw) = argp.sin_cos();
        let (si, ci) = el.i.sin_cos();
        // Columns of R3(-raan) R1(-i) R3(-argp): perifocal P and Q axes in ECI.
        let p = [co * cw - so * sw * ci, so * cw + co * sw * ci, sw * si];
        let q = [-co * sw - so * cw * ci, -so * sw + co * cw * ci, cw * si];
        OrbitState {
            r_km: [0, 1, 2].map(|k| xp * p[k] + yp * q[k]),
            v_km_s: [0, 1, 2].map(|k| vxp * p[k] + vyp * q[k]),
            arg_latitude: (argp + nu).rem_euclid(TAU),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kepler_equation_residual_is_tiny_for_all_eccentricities() {
        for &e in &[0.0, 1e-4, 0.1, 0.5, 0.9, 0.99, 0.999_999] {
            for k in 0..=720 {
                let m = -10.0 + k as f64 * 0.0377;
                let ea = solve_kepler(m, e);
                let resid = (ea - e * ea.sin() - m).rem_euclid(TAU);
                let resid = resid.min(TAU - resid);
                assert!(resid < 1e-12, "e={e} M={m} E={ea} resid={resid}");
            }
        }
    }
}
