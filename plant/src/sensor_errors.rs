//! Misalignment, scale-factor and cross-axis errors of a 3-axis sensor: one matrix per run,
//! drawn from the scenario seed on a stream of its own.

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::scenario::SensorErrors;

/// ChaCha stream of the gyro's error matrix (the noise streams 1 and 2 stay as they were).
pub const GYRO_ERRORS_STREAM: u64 = 3;
/// ChaCha stream of the magnetometer's error matrix.
pub const MAG_ERRORS_STREAM: u64 = 4;

/// measured = M truth, M = (I + S + C) R(delta) (see [`SensorErrors`]).
pub fn error_matrix(e: &SensorErrors, seed: u64, stream: u64) -> Matrix3<f64> {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
    let delta = Vector3::new(n(), n(), n()) * e.misalignment_sigma_rad;
    let mut sc = Matrix3::<f64>::identity();
    for i in 0..3 {
        for j in 0..3 {
            sc[(i, j)] += if i == j {
                e.scale_factor_sigma * n()
            } else {
                e.cross_axis_sigma * n()
            };
        }
    }
    sc * Rotation3::new(delta).into_inner()
}
