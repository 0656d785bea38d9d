//! The on-board estimator in the MCU cycle bench (the image and the host's replay): its
//! settings for the test plant, which steps give it the magnetometer, and its output line.
//!
//! The flight software runs the estimator in f32 by default (`[flight.estimator] precision =
//! "f32"`, `flight/src/estimator_settings.rs`) as an [`AnyEstimator`], once per control step
//! before the law, with the held gyro sample and, on the steps that took a clean one, the
//! magnetometer's (`flight/step/src/finish.rs`). The bench does the same at the loop's
//! simulated time on the loop's quantised samples; the estimate is reported, not fed to the
//! controllers, so the loop and every existing output stay what they were.
//!
//! The test plant's field is a dipole fixed in inertial space, not the IGRF the estimator
//! models, so its estimate is not a meaningful attitude: what counts here is that every path
//! of a step (first-sample initialisation, propagation, magnetometer update with the IGRF at
//! degree 8 and the orbit) runs on the MCU as on the host.

use super::common;
use super::line::Line;
use flight_core::estimator::orbit::OrbitElements;
use flight_core::estimator::{AnyEstimator, Estimate, Estimator, EstimatorSettings};

/// Control periods per measure/actuate cycle in `scenarios/realistic_pwm.toml`, the scenario
/// the estimator is run with (`scripts/experiments/estimator-ensemble`).
const CYCLE_PERIODS: usize = 10;
/// Measure periods (torquer off) at the start of each cycle there.
const BLANK_PERIODS: usize = 2;
/// The phase of `common::field_orbit`'s position at t = 0, rad.
const FIELD_PHASE_RAD: f64 = 0.3;

/// `[flight.estimator]`'s defaults with the orbit of the test plant: its field turns with a
/// position `[cos th, 0, sin th]`, th = 2 pi t / `ORBIT_S` + 0.3, i.e. a circular polar orbit
/// (inclination 90 deg, node on the x axis, argument of latitude th at epoch 0.3 rad) of period
/// `ORBIT_S`, its elements at the flight software's time 0.
pub fn settings() -> EstimatorSettings {
    let d = EstimatorSettings::default();
    let n = core::f64::consts::TAU / common::ORBIT_S;
    EstimatorSettings {
        elements: OrbitElements {
            epoch_unix_s: d.start_unix_s,
            a_km: libm::cbrt(d.elements.mu_km3_s2 / (n * n)),
            e: 0.0,
            i_rad: 90.0_f64.to_radians(),
            raan_rad: 0.0,
            argp_rad: 0.0,
            m0_rad: FIELD_PHASE_RAD,
            ..d.elements
        },
        ..d
    }
}

/// The estimator the flight software builds for [`settings`] (f32, as by default). Parses the
/// shipped IGRF-14 table, as the flight software does at start-up.
pub fn new() -> AnyEstimator {
    AnyEstimator::F32(Estimator::new(settings()).expect("the test plant's settings build"))
}

/// Whether step `k` gives the estimator the magnetometer: with `realistic_pwm.toml`'s schedule
/// the flight software takes a sample only after a whole period with the torquer off (the
/// first step, with nothing commanded yet, included). The other steps propagate only.
pub fn mag_taken(k: usize) -> bool {
    k == 0 || (k - 1) % CYCLE_PERIODS < BLANK_PERIODS
}

/// The line of estimator step `k` (`S`, see the bench's docs): the ticks, whether the
/// magnetometer was given, the counters, then every `f64` of the estimate as bits.
pub fn step_line(line: &mut Line, k: usize, ticks: u64, mag: bool, e: &Estimate) {
    line.dec(k as u64)
        .dec(ticks)
        .dec(mag as u64)
        .dec(e.running as u64)
        .dec(e.updates.into())
        .dec(e.refused.into())
        .dec(e.restarts.into());
    let fields = [e.omega_rad_s, e.bias_rad_s, e.bias_sigma_rad_s];
    let tail = [e.attitude_sigma_rad, e.innovation_rad];
    for x in fields.iter().flatten().chain(&e.q_wxyz).chain(&tail) {
        line.hex(x.to_bits());
    }
}
