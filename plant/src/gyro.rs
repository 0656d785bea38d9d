//! Rate gyro: ideal (truth + protocol quantisation) or realistic (white noise, constant
//! bias, bias random walk, range saturation), sampled at its own rate and held. In either
//! mode, optional misalignment/scale/cross-axis errors.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::quantise::quantise3;
use crate::sample_clock::SampleClock;
use crate::scenario::{GyroSettings, SensorMode};

/// ChaCha stream of the gyro; each sensor has its own so adding one shifts no other.
pub const GYRO_STREAM: u64 = 1;

/// One held gyro sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// Measured body rate, rad/s, as decoded from the bus (multiple of `RATE_LSB_RAD_S`).
    pub rate_rad_s: [f64; 3],
    /// Per-axis saturation (sensor range or bus range exceeded).
    pub saturated: [bool; 3],
    /// True if this sample was not yet returned by a previous read.
    pub fresh: bool,
    /// Sim time the sample was taken, s.
    pub t_s: f64,
}

/// Gyro model state.
#[derive(Debug, Clone)]
pub struct Gyro {
    cfg: GyroSettings,
    rng: ChaCha20Rng,
    clock: SampleClock,
    walk: Vector3<f64>,
    /// The bias walk steps between samples, so not before the first.
    samples_taken: u64,
    held: GyroSample,
    /// Misalignment/scale/cross-axis matrix (`[gyro.errors]`).
    errors: Option<Matrix3<f64>>,
}

impl Gyro {
    /// Gyro seeded from the scenario `seed`, checked at integrator steps of `step_s`.
    pub fn new(cfg: &GyroSettings, seed: u64, step_s: f64) -> Gyro {
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        rng.set_stream(GYRO_STREAM);
        Gyro {
            cfg: cfg.clone(),
            rng,
            clock: SampleClock::new(cfg.sample_period_s, step_s),
            walk: Vector3::zeros(),
            samples_taken: 0,
            held: GyroSample {
                rate_rad_s: [0.0; 3],
                saturated: [false; 3],
                fresh: false,
                t_s: 0.0,
            },
            errors: cfg.errors.as_ref().map(|e| {
                crate::sensor_errors::error_matrix(
                    e,
                    seed,
                    crate::sensor_errors::GYRO_ERRORS_STREAM,
                )
            }),
        }
    }

    /// Whether a sample is due at `t_s` (consumes it: call [`Gyro::take`] next).
    pub fn due(&mut self, t_s: f64) -> bool {
        self.clock.due(t_s)
    }

    /// Take a sample of the true body rate `w_true` at `t_s`.
    pub fn take(&mut self, t_s: f64, w_true: &Vector3<f64>) {
        let mut m = match self.errors {
            Some(e) => e * w_true,
            None => *w_true,
        };
        if self.cfg.mode == SensorMode::Realistic {
            if self.samples_taken > 0 {
                let s = self.cfg.bias_walk_rad_s_per_sqrt_s * self.clock.period_s().sqrt();
                for i in 0..3 {
                    let n: f64 = StandardNormal.sample(&mut self.rng);
                    self.walk[i] += s * n;
                }
            }
            for i in 0..3 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                m[i] += self.cfg.bias_rad_s[i] + self.walk[i] + self.cfg.noise_sigma_rad_s * n;
            }
        }
        self.samples_taken += 1;
        let (rate, sat) = quantise3(
            m.into(),
            self.cfg.range_rad_s,
            protocol::scale::RATE_LSB_RAD_S,
        );
        self.held = GyroSample {
            rate_rad_s: rate,
            saturated: sat,
            fresh: true,
            t_s,
        };
    }

    /// The latest sample; `fresh` is true only on the first read of each sample.
    pub fn read(&mut self) -> GyroSample {
        let s = self.held;
        self.held.fresh = false;
        s
    }

    /// The true bias now: the constant part and the random walk (realistic mode; 0 in
    /// ideal mode), rad/s.
    pub fn bias_rad_s(&self) -> [f64; 3] {
        if self.cfg.mode == SensorMode::Realistic {
            core::array::from_fn(|i| self.cfg.bias_rad_s[i] + self.walk[i])
        } else {
            [0.0; 3]
        }
    }

    /// Current random-walk part of the bias (realistic mode), rad/s.
    pub fn bias_walk_rad_s(&self) -> [f64; 3] {
        self.walk.into()
    }
}
