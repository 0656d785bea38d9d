//! On-board attitude and gyro-bias estimation: an orbit from uploaded elements
//! ([`orbit`]), the IGRF field at a degree set for the MCU ([`igrf`]), and the 6-state
//! multiplicative EKF ([`mekf`]) updated with the magnetometer's direction.
//!
//! What it sees: the flight software's time (the Sync's simulated time plus the start epoch
//! of its settings), the gyro and the magnetometer samples that the step marks valid (with a
//! measure/actuate schedule, only those taken with the torquer off). Nothing of the plant.
//!
//! Initialisation, and why: the attitude is unknown at switch-on, and one field direction
//! fixes it only up to a rotation about that direction. The first valid sample sets the
//! shortest rotation that takes the measured direction onto the model's, with a covariance
//! small across the field ([`INITIAL_ACROSS_FIELD_RAD`]) and large about it
//! ([`INITIAL_ABOUT_FIELD_RAD`]): the filter starts where it is right, and learns the rest
//! as the field direction turns in inertial space along the orbit (TRIAD needs a second
//! reference vector, which a magnetometer-only spacecraft does not have).
//!
//! Bounded behaviour: a non-finite gyro or magnetometer sample, a field below
//! [`MIN_FIELD_T`] or a model that cannot be evaluated is refused and counted; a gap longer
//! than [`EstimatorSettings::max_gap_s`], or a state or covariance gone non-finite, starts the
//! filter again from the next valid sample (counted as a restart).

pub mod igrf;
pub mod mekf;
pub mod orbit;
pub mod time;

use crate::Real;
use igrf::{field_ecef, FieldCoefficients, ShcError, IGRF14_SHC};
use mekf::{align, Mekf, Noise};
use orbit::{Orbit, OrbitElements};

/// Smallest field magnitude used, T: the Earth's field in low orbit is 18-55 uT, so a
/// sample below 1 uT is a sensor fault, and its direction is noise.
pub const MIN_FIELD_T: f64 = 1e-6;
/// Initial one-sigma attitude error across the first measured field direction, rad: the
/// magnetometer's direction error (misalignment, model error) with a wide margin.
pub const INITIAL_ACROSS_FIELD_RAD: f64 = 0.1;
/// Initial one-sigma attitude error about the first measured field direction, rad: the
/// rotation about it is unknown, anywhere in +-pi.
pub const INITIAL_ABOUT_FIELD_RAD: f64 = 1.8;

/// The estimator's settings (`[flight.estimator]`), in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct EstimatorSettings {
    /// Degree of the on-board IGRF (1..=13).
    pub field_degree: usize,
    /// The on-board orbit's elements.
    pub elements: OrbitElements,
    /// UTC of the flight software's time 0 (the Sync's `time_s` = 0), Unix seconds.
    pub start_unix_s: f64,
    /// Gyro white noise, one sigma per sample, rad/s.
    pub gyro_noise_rad_s: f64,
    /// Gyro sample period, s (with the noise: the angle random walk).
    pub gyro_period_s: f64,
    /// Gyro bias random walk, rad/s/sqrt(s).
    pub gyro_bias_walk_rad_s_per_sqrt_s: f64,
    /// Magnetometer white noise, one sigma per component, T.
    pub mag_noise_t: f64,
    /// Error of the measured field's direction beyond the noise, T: the on-board model's
    /// (truncation, secular change), the sensor's misalignment, scale and bias.
    pub field_error_t: f64,
    /// Initial one-sigma bias uncertainty per axis, rad/s.
    pub initial_bias_sigma_rad_s: f64,
    /// Longest propagation without a step, s; a longer gap restarts the filter.
    pub max_gap_s: f64,
}

impl Default for EstimatorSettings {
    /// The plant's realistic sensor figures (`plant/src/scenario.rs`) and the paper's orbit.
    fn default() -> Self {
        Self {
            field_degree: 8,
            elements: OrbitElements::default(),
            start_unix_s: 1_735_689_600.0,
            gyro_noise_rad_s: 3.5e-4,
            gyro_period_s: 0.1,
            gyro_bias_walk_rad_s_per_sqrt_s: 1e-5,
            mag_noise_t: 5e-8,
            field_error_t: 5e-7,
            initial_bias_sigma_rad_s: 2e-3,
            max_gap_s: 5.0,
        }
    }
}

/// What the estimator says after a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// The rate for the controllers: the measured one less the bias estimate, rad/s.
    pub omega_rad_s: [f64; 3],
    /// Gyro bias estimate, rad/s.
    pub bias_rad_s: [f64; 3],
    /// One-sigma bias uncertainty per axis, rad/s.
    pub bias_sigma_rad_s: [f64; 3],
    /// Attitude estimate, body to inertial, `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
    /// One-sigma attitude uncertainty, rad: the square root of the trace of the covariance's
    /// attitude block (the RMS rotation error about all three axes together); 0 while the
    /// filter does not run.
    pub attitude_sigma_rad: f64,
    /// The last magnetometer update's innovation as an angle, rad: between the measured field
    /// direction and the one predicted from the attitude before that update
    /// (`2 asin(|nu| / 2)` of the innovation vector `nu` of unit directions, whose squared
    /// norm [`Mekf::update`] returns). 0 until the first update since the filter (re)started.
    pub innovation_rad: f64,
    /// The filter runs (started from a valid magnetometer sample).
    pub running: bool,
    /// Magnetometer updates so far.
    pub updates: u32,
    /// Samples refused (non-finite, field too small, no model).
    pub refused: u32,
    /// Restarts (gap too long, state gone non-finite).
    pub restarts: u32,
}

/// The estimator in scalar `R`.
#[derive(Debug, Clone)]
pub struct Estimator<R> {
    settings: EstimatorSettings,
    orbit: Orbit,
    coeffs: FieldCoefficients<R>,
    noise: Noise<R>,
    filter: Option<Mekf<R>>,
    last: Option<(f64, [f64; 3])>,
    /// The last update's innovation angle, rad (see [`Estimate::innovation_rad`]).
    innovation_rad: f64,
    updates: u32,
    refused: u32,
    restarts: u32,
}

impl<R: Real> Estimator<R> {
    /// An estimator for `s`: the IGRF-14 table interpolated to the start epoch (the secular
    /// change over a detumbling run is a few nT), truncated to `s.field_degree`.
    pub fn new(s: EstimatorSettings) -> Result<Self, ShcError> {
        let coeffs = FieldCoefficients::from_shc(IGRF14_SHC, s.start_unix_s, s.field_degree)?;
        let b2 = |x: f64| x * x;
        // The direction of a field of ~30 uT: its components' errors over its magnitude.
        let dir = libm::sqrt(b2(s.mag_noise_t) + b2(s.field_error_t)) / 3e-5;
        Ok(Self {
            settings: s,
            orbit: Orbit::new(s.elements),
            coeffs: coeffs.to_real(),
            noise: Noise {
                arw: R::from_f64(s.gyro_noise_rad_s * libm::sqrt(s.gyro_period_s)),
                rrw: R::from_f64(s.gyro_bias_walk_rad_s_per_sqrt_s),
                direction: R::from_f64(dir),
            },
            filter: None,
            last: None,
            innovation_rad: 0.0,
            updates: 0,
            refused: 0,
            restarts: 0,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &EstimatorSettings {
        &self.settings
    }

    /// Starts again (the plant restarted): no filter until the next valid sample.
    pub fn reset(&mut self) {
        self.filter = None;
        self.last = None;
    }

    /// The model field direction (unit, ECI) at flight time `t_s`, if it can be evaluated.
    pub fn model_direction(&self, t_s: f64) -> Option<[R; 3]> {
        let unix = self.settings.start_unix_s + t_s;
        let r: [R; 3] = self.orbit.position_km(unix);
        let g = time::gmst_rad(unix);
        let (s, c) = (R::from_f64(libm::sin(g)), R::from_f64(libm::cos(g)));
        let r_ecef = [c * r[0] + s * r[1], -s * r[0] + c * r[1], r[2]];
        let b = field_ecef(&self.coeffs, r_ecef)?;
        let b = [c * b[0] - s * b[1], s * b[0] + c * b[1], b[2]];
        unit(b)
    }

    /// One step at flight time `t_s`: propagate with the rate held since the last step, then
    /// update with `mag` (T, body axes) when the step marks it valid; `omega` is this step's
    /// measured rate (rad/s), `None` when there is none.
    pub fn step(&mut self, t_s: f64, omega: Option<[f64; 3]>, mag: Option<[f64; 3]>) -> Estimate {
        let omega = omega.filter(|w| w.iter().all(|x| x.is_finite()));
        if let (Some(f), Some((t0, w0))) = (self.filter.as_mut(), self.last) {
            let dt = t_s - t0;
            if dt > 0.0 && dt <= self.settings.max_gap_s {
                f.propagate(w0.map(R::from_f64), R::from_f64(dt), &self.noise);
            } else if dt != 0.0 {
                self.filter = None;
                self.restarts += 1;
            }
        }
        if let Some(b) = mag {
            self.take_mag(t_s, b);
        }
        if self.filter.is_some_and(|f| !f.healthy()) {
            self.filter = None;
            self.restarts += 1;
        }
        match omega {
            Some(w) => self.last = Some((t_s, w)),
            None => self.last = self.last.map(|(_, w)| (t_s, w)),
        }
        self.estimate(omega)
    }

    /// Starts the filter from, or updates it with, one magnetometer sample.
    fn take_mag(&mut self, t_s: f64, b: [f64; 3]) {
        let n2 = b[0] * b[0] + b[1] * b[1] + b[2] * b[2];
        let (meas, model) = match (
            (n2.is_finite() && n2 >= MIN_FIELD_T * MIN_FIELD_T)
                .then(|| unit(b.map(R::from_f64)))
                .flatten(),
            self.model_direction(t_s),
        ) {
            (Some(m), Some(b)) => (m, b),
            _ => {
                self.refused += 1;
                return;
            }
        };
        match self.filter.as_mut() {
            Some(f) => {
                let nu2 = f.update(meas, model, &self.noise).to_f64();
                // Of unit vectors: |nu| = 2 sin(angle / 2), at most 2 (clamped for rounding).
                // In f64 once per update, not per step, to spare the MCU's soft-float.
                self.innovation_rad = 2.0 * libm::asin((0.5 * libm::sqrt(nu2)).min(1.0));
                self.updates += 1;
            }
            None => {
                let mut p = [[R::ZERO; 6]; 6];
                let small = R::from_f64(INITIAL_ACROSS_FIELD_RAD * INITIAL_ACROSS_FIELD_RAD);
                let big = R::from_f64(INITIAL_ABOUT_FIELD_RAD * INITIAL_ABOUT_FIELD_RAD);
                for i in 0..3 {
                    for j in 0..3 {
                        let id = if i == j { small } else { R::ZERO };
                        p[i][j] = id + (big - small) * meas[i] * meas[j];
                    }
                    p[i + 3][i + 3] = R::from_f64(
                        self.settings.initial_bias_sigma_rad_s
                            * self.settings.initial_bias_sigma_rad_s,
                    );
                }
                self.filter = Some(Mekf::new(align(meas, model), p));
                self.innovation_rad = 0.0;
            }
        }
    }

    fn estimate(&self, omega: Option<[f64; 3]>) -> Estimate {
        let w = omega.or(self.last.map(|l| l.1)).unwrap_or([0.0; 3]);
        let mut e = Estimate {
            omega_rad_s: w,
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            updates: self.updates,
            refused: self.refused,
            restarts: self.restarts,
            ..Estimate::default()
        };
        if let Some(f) = &self.filter {
            e.running = true;
            e.bias_rad_s = f.bias.map(R::to_f64);
            e.bias_sigma_rad_s = core::array::from_fn(|i| libm::sqrt(f.p[i + 3][i + 3].to_f64()));
            e.q_wxyz = f.q.map(R::to_f64);
            let trace = f.p[0][0] + f.p[1][1] + f.p[2][2];
            e.attitude_sigma_rad = libm::sqrt(trace.to_f64());
            e.innovation_rad = self.innovation_rad;
            e.omega_rad_s = core::array::from_fn(|i| w[i] - e.bias_rad_s[i]);
        }
        e
    }
}

/// `v / |v|`, if `v` has a finite, non-zero length.
fn unit<R: Real>(v: [R; 3]) -> Option<[R; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n.is_finite() && n > R::ZERO).then(|| v.map(|x| x / n))
}

/// The estimator in the precision the settings chose (the MCU's f32, or f64 on the host).
/// No heap in this crate, so the f32 variant is stored at the f64 one's size (~1 KB more).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum AnyEstimator {
    /// Single precision (the Cortex-M4F's FPU).
    F32(Estimator<f32>),
    /// Double precision.
    F64(Estimator<f64>),
}

impl AnyEstimator {
    /// See [`Estimator::step`].
    pub fn step(&mut self, t_s: f64, omega: Option<[f64; 3]>, mag: Option<[f64; 3]>) -> Estimate {
        match self {
            Self::F32(e) => e.step(t_s, omega, mag),
            Self::F64(e) => e.step(t_s, omega, mag),
        }
    }

    /// See [`Estimator::reset`].
    pub fn reset(&mut self) {
        match self {
            Self::F32(e) => e.reset(),
            Self::F64(e) => e.reset(),
        }
    }
}

#[cfg(test)]
mod tests;
