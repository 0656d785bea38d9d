//! Magnetometer: ideal (body-axis truth + protocol quantisation) or realistic (white noise,
//! constant bias and the torquer's own field), sampled at its own rate and held. In either
//! mode, optional misalignment/scale/cross-axis errors and the coil's field from its current.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::quantise::quantise3;
use crate::sample_clock::SampleClock;
use crate::scenario::{MagnetometerSettings, SensorMode};

/// ChaCha stream of the magnetometer (see [`crate::gyro::GYRO_STREAM`]).
pub const MAG_STREAM: u64 = 2;

/// One held magnetometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    /// Measured field in body axes, T, as decoded from the bus (multiple of `FIELD_LSB_T`).
    pub field_t: [f64; 3],
    /// Per-axis saturation (sensor range or bus range exceeded).
    pub saturated: [bool; 3],
    /// True if this sample was not yet returned by a previous read.
    pub fresh: bool,
    /// Sim time the sample was taken, s.
    pub t_s: f64,
}

/// Magnetometer model state.
#[derive(Debug, Clone)]
pub struct Magnetometer {
    cfg: MagnetometerSettings,
    rng: ChaCha20Rng,
    clock: SampleClock,
    held: MagSample,
    /// Misalignment/scale/cross-axis matrix (`[magnetometer.errors]`).
    errors: Option<Matrix3<f64>>,
    /// Coil field per ampere at the sensor (`[magnetometer.coil_coupling]`), T/A.
    coil_t_per_a: Option<Vector3<f64>>,
}

impl Magnetometer {
    /// Magnetometer seeded from the scenario `seed`, checked at integrator steps of `step_s`.
    pub fn new(cfg: &MagnetometerSettings, seed: u64, step_s: f64) -> Magnetometer {
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        rng.set_stream(MAG_STREAM);
        Magnetometer {
            cfg: cfg.clone(),
            rng,
            clock: SampleClock::new(cfg.sample_period_s, step_s),
            held: MagSample {
                field_t: [0.0; 3],
                saturated: [false; 3],
                fresh: false,
                t_s: 0.0,
            },
            errors: cfg.errors.as_ref().map(|e| {
                crate::sensor_errors::error_matrix(e, seed, crate::sensor_errors::MAG_ERRORS_STREAM)
            }),
            coil_t_per_a: cfg.coil_coupling.as_ref().map(|c| Vector3::from(c.t_per_a)),
        }
    }

    /// Whether a sample is due at `t_s` (consumes it: call [`Magnetometer::take`] next).
    pub fn due(&mut self, t_s: f64) -> bool {
        self.clock.due(t_s)
    }

    /// Take a sample of body field `b_body_t` with the torquer producing `m_x_am2` from a coil
    /// current `coil_a` (A).
    pub fn take(&mut self, t_s: f64, b_body_t: &Vector3<f64>, m_x_am2: f64, coil_a: f64) {
        let mut m = *b_body_t;
        // The sensor's axes and gains see the total field at it, the coil's included.
        if let Some(c) = self.coil_t_per_a {
            m += c * coil_a;
        }
        if let Some(e) = self.errors {
            m = e * m;
        }
        if self.cfg.mode == SensorMode::Realistic {
            m.x += self.cfg.torquer_coupling_t_per_am2 * m_x_am2;
            for i in 0..3 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                m[i] += self.cfg.bias_t[i] + self.cfg.noise_sigma_t * n;
            }
        }
        let (field, sat) = quantise3(m.into(), self.cfg.range_t, protocol::scale::FIELD_LSB_T);
        self.held = MagSample {
            field_t: field,
            saturated: sat,
            fresh: true,
            t_s,
        };
    }

    /// The latest sample; `fresh` is true only on the first read of each sample.
    pub fn read(&mut self) -> MagSample {
        let s = self.held;
        self.held.fresh = false;
        s
    }
}
