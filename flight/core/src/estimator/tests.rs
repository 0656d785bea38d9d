//! The estimator against a synthetic truth: a known attitude turning at known rates, the
//! model's own field rotated into body axes, a known gyro bias, seeded noise.

use super::mekf::{quat_mul, to_body};
use super::*;

/// xorshift64* and Box-Muller: seeded Gaussian noise without a crate.
struct Noise(u64);
impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        libm::sqrt(-2.0 * libm::log(u)) * libm::cos(core::f64::consts::TAU * v)
    }
}

const BIAS: [f64; 3] = [1.0e-3, -7.0e-4, 5.0e-4];

/// Runs `seconds` of a body turning at `w` (rad/s) and returns the largest bias error
/// (rad/s, any axis) over the last `tail_s` seconds, and the last estimate.
fn run<R: Real>(noisy: bool, w: [f64; 3], seconds: f64, tail_s: f64) -> (f64, Estimate) {
    let s = EstimatorSettings::default();
    let mut est = Estimator::<R>::new(s).unwrap();
    let truth_model = Estimator::<f64>::new(s).unwrap();
    let mut rng = Noise(0x9e37_79b9_7f4a_7c15);
    let mut q = [0.6_f64, 0.48, -0.48, 0.4];
    let n = libm::sqrt(q.iter().map(|x| x * x).sum::<f64>());
    q = q.map(|x| x / n);
    let dt = 0.1;
    let steps = (seconds / dt) as usize;
    let mut worst = 0.0_f64;
    let mut last = Estimate::default();
    for k in 0..steps {
        let t = k as f64 * dt;
        let sigma = |x: f64| if noisy { x } else { 0.0 };
        let gyro: [f64; 3] =
            core::array::from_fn(|i| w[i] + BIAS[i] + sigma(3.5e-4) * rng.normal());
        let mag = (k % 10 == 0).then(|| {
            let b_i = truth_model.model_direction(t).unwrap().map(|x| x * 3e-5);
            let b = to_body(q, b_i);
            core::array::from_fn(|i| b[i] + sigma(5e-8) * rng.normal())
        });
        last = est.step(t, Some(gyro), mag);
        if t >= seconds - tail_s {
            for i in 0..3 {
                worst = worst.max((last.bias_rad_s[i] - BIAS[i]).abs());
            }
        }
        // The truth turns at w over the next period.
        let th = w.map(|x| x * dt);
        let a = libm::sqrt(th[0] * th[0] + th[1] * th[1] + th[2] * th[2]);
        let s = libm::sin(0.5 * a) / a;
        q = quat_mul(q, [libm::cos(0.5 * a), th[0] * s, th[1] * s, th[2] * s]);
    }
    (worst, last)
}

const DEG: f64 = core::f64::consts::PI / 180.0;
/// The brief's goal: 0.005 deg/s per axis after an orbit.
const GOAL: f64 = 0.005 * DEG;

#[test]
fn bias_converges_within_an_orbit_with_noise_in_both_precisions() {
    let w = [0.05 * DEG, -0.03 * DEG, 0.08 * DEG];
    let (e64, last) = run::<f64>(true, w, 5400.0, 600.0);
    assert!(e64 < GOAL, "f64: worst bias error {} deg/s", e64 / DEG);
    assert!(last.running && last.updates > 5000 && last.restarts == 0);
    let (e32, _) = run::<f32>(true, w, 5400.0, 600.0);
    assert!(e32 < GOAL, "f32: worst bias error {} deg/s", e32 / DEG);
}

#[test]
fn bias_converges_while_tumbling_and_without_noise() {
    let w = [3.0 * DEG, -2.0 * DEG, 1.5 * DEG];
    let (e, last) = run::<f64>(false, w, 3000.0, 300.0);
    assert!(e < 0.2 * GOAL, "worst bias error {} deg/s", e / DEG);
    // The corrected rate is the true one.
    for i in 0..3 {
        assert!((last.omega_rad_s[i] - w[i]).abs() < 0.2 * GOAL, "{last:?}");
    }
    let (e, _) = run::<f32>(false, w, 3000.0, 300.0);
    assert!(e < 0.5 * GOAL, "f32: worst bias error {} deg/s", e / DEG);
}

#[test]
fn bad_samples_are_refused_and_counted_never_spread() {
    let mut est = Estimator::<f32>::new(EstimatorSettings::default()).unwrap();
    let good = [2e-5, -1e-5, 3e-5];
    // Nothing valid yet: no filter, the measured rate passes through.
    let e = est.step(0.0, Some([0.01, 0.0, 0.0]), Some([f64::NAN, 0.0, 0.0]));
    assert!(!e.running && e.refused == 1 && e.omega_rad_s == [0.01, 0.0, 0.0]);
    let e = est.step(0.1, Some([0.01, 0.0, 0.0]), Some([0.0; 3]));
    assert!(!e.running && e.refused == 2);
    let e = est.step(0.2, Some([0.01, 0.0, 0.0]), Some(good));
    assert!(e.running && e.updates == 0);
    // A NaN gyro is not propagated; infinite and zero fields are refused.
    for (k, (w, b)) in [
        ([f64::NAN, 0.0, 0.0], Some(good)),
        ([0.01, 0.0, 0.0], Some([f64::INFINITY, 0.0, 0.0])),
        ([0.01, 0.0, 0.0], Some([0.0; 3])),
        ([0.01, 0.0, 0.0], None),
    ]
    .into_iter()
    .enumerate()
    {
        let e = est.step(0.3 + 0.1 * k as f64, Some(w), b);
        assert!(e.running, "{e:?}");
        assert!(e
            .omega_rad_s
            .iter()
            .chain(&e.bias_rad_s)
            .all(|x| x.is_finite()));
        assert!(e.q_wxyz.iter().all(|x| x.is_finite()), "{e:?}");
    }
    let e = est.step(0.8, None, None);
    assert_eq!((e.refused, e.updates), (4, 1));
    // A gap beyond max_gap_s restarts the filter from the next valid sample.
    let e = est.step(100.0, Some([0.01, 0.0, 0.0]), None);
    assert!(!e.running && e.restarts == 1);
    // A degree the table has not is an error, not a panic.
    let s = EstimatorSettings {
        field_degree: 14,
        ..EstimatorSettings::default()
    };
    assert!(Estimator::<f64>::new(s).is_err());
}
