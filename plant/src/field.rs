//! Earth's field along the orbit, in ECI and tesla: exact model evaluations on a coarse time
//! grid, linear interpolation in between.
//!
//! Evaluating degree-13 IGRF at every RK4 stage would dominate the run time for no accuracy
//! gain, so the field (and the position used by gravity gradient) is evaluated at
//! t_k = k * interval and interpolated linearly in ECI; the dynamics rotate the interpolated
//! ECI vector into body axes at each stage. The grid is fixed in time, so results do not
//! depend on how the caller chunks `advance`.

use nalgebra::Vector3;

use crate::earth_rotation::{ecef_to_eci, eci_to_ecef, gmst_rad};
use crate::igrf::Igrf;
use crate::orbit::OrbitModel;
use crate::scenario::FieldModel;

/// A geomagnetic model evaluated in ECI.
#[derive(Debug, Clone)]
pub struct EarthField {
    igrf: Igrf,
    model: FieldModel,
}

impl EarthField {
    /// Model `model` from the shipped IGRF-14 coefficients.
    pub fn new(model: FieldModel) -> EarthField {
        EarthField {
            igrf: Igrf::igrf14(),
            model,
        }
    }

    /// Field in ECI, tesla, at ECI position `r_eci_km` and Unix time `unix_s`.
    ///
    /// Outside the coefficients' span (which scenario validation prevents for the nominal run)
    /// the time is clamped to it, so a run continued past the end freezes the secular change
    /// instead of failing mid-integration.
    pub fn b_eci_t(&self, unix_s: f64, r_eci_km: [f64; 3]) -> [f64; 3] {
        let (lo, hi) = self.igrf.validity_unix_s();
        let c = self
            .igrf
            .coefficients_at(unix_s.clamp(lo, hi))
            .expect("clamped time is in range");
        let g = gmst_rad(unix_s);
        let r_ecef = eci_to_ecef(g, r_eci_km);
        let b = match self.model {
            FieldModel::Igrf14 => c.field_ecef_nt(r_ecef),
            FieldModel::Dipole => c.dipole_ecef_nt(r_ecef),
        };
        ecef_to_eci(g, b).map(|x| x * 1e-9)
    }
}

/// One grid point.
#[derive(Debug, Clone, Copy)]
struct Node {
    b: Vector3<f64>,
    r: Vector3<f64>,
}

/// Interpolated field and position along the orbit; sim time `t` is seconds since the epoch.
#[derive(Debug, Clone)]
pub struct FieldTrack {
    field: EarthField,
    orbit: OrbitModel,
    epoch_unix_s: f64,
    interval_s: f64,
    /// Index k of the cached segment [t_k, t_k+1].
    k: i64,
    n0: Node,
    n1: Node,
}

impl FieldTrack {
    /// Track for `orbit` starting at `epoch_unix_s`, evaluating every `interval_s`.
    pub fn new(
        field: EarthField,
        orbit: impl Into<OrbitModel>,
        epoch_unix_s: f64,
        interval_s: f64,
    ) -> Self {
        let mut f = FieldTrack {
            field,
            orbit: orbit.into(),
            epoch_unix_s,
            interval_s,
            k: 0,
            n0: Node {
                b: Vector3::zeros(),
                r: Vector3::zeros(),
            },
            n1: Node {
                b: Vector3::zeros(),
                r: Vector3::zeros(),
            },
        };
        f.n0 = f.node(0);
        f.n1 = f.node(1);
        f
    }

    fn node(&self, k: i64) -> Node {
        let t = k as f64 * self.interval_s;
        let r = self.orbit.state_at(t).r_km;
        let b = self.field.b_eci_t(self.epoch_unix_s + t, r);
        Node {
            b: Vector3::from(b),
            r: Vector3::from(r),
        }
    }

    fn lerp(&self, k: i64, n0: &Node, n1: &Node, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let s = (t - k as f64 * self.interval_s) / self.interval_s;
        if s == 0.0 {
            return (n0.b, n0.r);
        }
        (n0.b + (n1.b - n0.b) * s, n0.r + (n1.r - n0.r) * s)
    }

    /// (B_eci in T, r_eci in km) at sim time `t_s`, moving the cached segment as needed.
    #[inline]
    pub fn at(&mut self, t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let k = (t_s / self.interval_s).floor() as i64;
        if k != self.k {
            if k == self.k + 1 {
                self.n0 = self.n1;
            } else {
                self.n0 = self.node(k);
            }
            self.n1 = self.node(k + 1);
            self.k = k;
        }
        let (n0, n1) = (self.n0, self.n1);
        self.lerp(k, &n0, &n1, t_s)
    }

    /// Same value as [`FieldTrack::at`] without touching the cache.
    pub fn peek(&self, t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let k = (t_s / self.interval_s).floor() as i64;
        if k == self.k {
            self.lerp(k, &self.n0, &self.n1, t_s)
        } else {
            let (n0, n1) = (self.node(k), self.node(k + 1));
            self.lerp(k, &n0, &n1, t_s)
        }
    }

    /// The orbit being followed.
    pub fn orbit(&self) -> &OrbitModel {
        &self.orbit
    }
}
