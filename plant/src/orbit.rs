//! Orbit: Keplerian two-body propagation from classical elements, with optional J2 secular
//! drift of RAAN, argument of perigee and mean anomaly (no short-period J2 terms); or SGP4
//! from a NORAD two-line element set ([`TleOrbit`]).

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

/// An orbit from a NORAD two-line element set, propagated by SGP4 (the `sgp4` crate, a port
/// of Vallado's reference code, so the same model the element sets are fitted with).
///
/// SGP4's output frame is TEME, which the plant takes as its ECI frame: the rotation to ECEF
/// by GMST (IAU-82, [`crate::earth_rotation`]) is exactly TEME to pseudo-Earth-fixed, so the
/// field is evaluated where the element set puts the satellite (polar motion aside, < 15 m).
#[derive(Debug, Clone)]
pub struct TleOrbit {
    constants: sgp4::Constants,
    /// Minutes from the element set's epoch to the run's t = 0.
    offset_min: f64,
    tle_epoch_unix_s: f64,
    at_start: OrbitState,
}

impl TleOrbit {
    /// Parses the two lines (checksums checked) and prepares SGP4 for a run that starts at
    /// `epoch_unix_s` and lasts `duration_s`; propagates the whole span once (every minute) so
    /// that a decaying or otherwise unpropagatable set fails here, with a message, and never
    /// in the middle of a run.
    pub fn new(
        line1: &str,
        line2: &str,
        epoch_unix_s: f64,
        duration_s: f64,
    ) -> Result<TleOrbit, String> {
        let el = sgp4::Elements::from_tle(None, line1.trim().as_bytes(), line2.trim().as_bytes())
            .map_err(|e| format!("not a valid two-line element set: {e}"))?;
        // WGS72: the constants element sets are fitted with (and Vallado's verification
        // output uses); the crate's from_elements picks WGS84, ~20 m off at the epoch.
        let deg = std::f64::consts::PI / 180.0;
        let constants = sgp4::Orbit::from_kozai_elements(
            &sgp4::WGS72,
            el.inclination * deg,
            el.right_ascension * deg,
            el.eccentricity,
            el.argument_of_perigee * deg,
            el.mean_anomaly * deg,
            el.mean_motion * (std::f64::consts::PI / 720.0),
        )
        .map_err(|e| format!("SGP4 cannot start from these elements: {e}"))?;
        let constants = sgp4::Constants::new(
            sgp4::WGS72,
            sgp4::iau_epoch_to_sidereal_time,
            el.epoch(),
            el.drag_term,
            constants,
        )
        .map_err(|e| format!("SGP4 cannot start from these elements: {e}"))?;
        let dt = el.datetime.and_utc();
        let tle_epoch_unix_s = dt.timestamp() as f64 + dt.timestamp_subsec_nanos() as f64 * 1e-9;
        let offset_min = (epoch_unix_s - tle_epoch_unix_s) / 60.0;
        let mut o = TleOrbit {
            constants,
            offset_min,
            tle_epoch_unix_s,
            at_start: OrbitState {
                r_km: [0.0; 3],
                v_km_s: [0.0; 3],
                arg_latitude: 0.0,
            },
        };
        let minutes = (duration_s.max(0.0) / 60.0).ceil() as u64;
        for k in 0..=minutes {
            let t = (k as f64 * 60.0).min(duration_s.max(0.0));
            let st = o.try_state_at(t).map_err(|e| {
                format!("SGP4 fails {t:.0} s into the run ({:.1} min after the element set's epoch): {e}", offset_min + t / 60.0)
            })?;
            if k == 0 {
                o.at_start = st;
            }
        }
        Ok(o)
    }

    /// The element set's epoch, Unix seconds (UTC).
    pub fn tle_epoch_unix_s(&self) -> f64 {
        self.tle_epoch_unix_s
    }

    fn try_state_at(&self, t_s: f64) -> Result<OrbitState, sgp4::Error> {
        let p = self
            .constants
            .propagate(sgp4::MinutesSinceEpoch(self.offset_min + t_s / 60.0))?;
        Ok(OrbitState {
            r_km: p.position,
            v_km_s: p.velocity,
            arg_latitude: arg_latitude(p.position, p.velocity),
        })
    }

    /// State `t_s` seconds after the run's t = 0.
    pub fn state_at(&self, t_s: f64) -> OrbitState {
        // `new` propagated the run's span minute by minute; SGP4's failure conditions (decay,
        // eccentricity out of range) change slowly, so an error here is not expected. Should
        // it happen, hold the start state rather than stop the simulation with a panic.
        self.try_state_at(t_s).unwrap_or(self.at_start)
    }
}

/// Argument of latitude from position and velocity: the angle from the ascending node to r
/// in the direction of motion (from the x axis for an equatorial orbit).
fn arg_latitude(r: [f64; 3], v: [f64; 3]) -> f64 {
    let h = [
        r[1] * v[2] - r[2] * v[1],
        r[2] * v[0] - r[0] * v[2],
        r[0] * v[1] - r[1] * v[0],
    ];
    let hn = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
    let node = [-h[1], h[0], 0.0];
    let nn = (node[0] * node[0] + node[1] * node[1]).sqrt();
    if nn < 1e-12 * hn.max(1e-300) {
        return r[1].atan2(r[0]).rem_euclid(TAU);
    }
    // sin u along h: (node x r) . h / (|node| |h|), cos u: node . r / |node|.
    let nxr = [
        node[1] * r[2] - node[2] * r[1],
        node[2] * r[0] - node[0] * r[2],
        node[0] * r[1] - node[1] * r[0],
    ];
    let s = (nxr[0] * h[0] + nxr[1] * h[1] + nxr[2] * h[2]) / hn;
    let c = node[0] * r[0] + node[1] * r[1];
    s.atan2(c).rem_euclid(TAU)
}

/// Which propagator the plant follows.
#[derive(Debug, Clone)]
pub enum OrbitModel {
    /// Keplerian elements, optional J2 secular drift.
    Kepler(Orbit),
    /// A two-line element set through SGP4.
    Tle(Box<TleOrbit>),
}

impl OrbitModel {
    /// State `t_s` seconds after the run's t = 0.
    pub fn state_at(&self, t_s: f64) -> OrbitState {
        match self {
            OrbitModel::Kepler(o) => o.state_at(t_s),
            OrbitModel::Tle(o) => o.state_at(t_s),
        }
    }
}

impl From<Orbit> for OrbitModel {
    fn from(o: Orbit) -> Self {
        OrbitModel::Kepler(o)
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
