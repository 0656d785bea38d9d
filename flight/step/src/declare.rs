//! The flight software's own detumble decision (FlightStatus `detumbled`): the rates the law
//! uses, smoothed, below a threshold on every axis for a dwell time.
//!
//! Why smoothed and dwelled: one gyro sample carries noise of the order of the margin
//! (a MEMS gyro's 0.005-0.01 deg/s against a 0.1 deg/s threshold), so a raw sample would
//! clear and set the flag many times near the threshold. A first-order low-pass of
//! `smoothing_s` on each axis's signed rate takes the noise down by sqrt(2 tau / dt) (35x for
//! 60 s at 10 Hz) and lags the slowly falling rates of a detumbling spacecraft by about tau;
//! the dwell then asks for a whole stretch below the threshold, as the truth's own "fell and
//! stayed below" does. Smoothing the signed rate, not its magnitude, keeps the noise from
//! biasing it upwards. Once made, the declaration holds until a smoothed rate reaches
//! `withdraw_rad_s` (a hysteresis band, none by default).
//!
//! The defaults come from a sweep of 24-member ensembles on the realistic hardware with the
//! estimator and on ideal sensors (docs/ESTIMATOR.md, "The detumble declaration"): the true
//! rates hover near 0.1 deg/s for tens of minutes (the MPC's weight switch sits there), so a
//! hysteresis band declares too early, and a short smoothing lets the noise and the bias
//! estimate's error hold the declaration back. All of it costs a few f64 operations per step,
//! no allocation.

/// `[flight.declare]`: when the flight software says it has detumbled.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct DeclareSettings {
    /// Every smoothed |w_i| must be below this, rad/s (default 0.1 deg/s, the paper's
    /// detumble threshold).
    pub threshold_rad_s: f64,
    /// Time constant of the first-order smoothing of each rate, s (0: none).
    pub smoothing_s: f64,
    /// How long the smoothed rates must stay below the threshold, s.
    pub dwell_s: f64,
    /// Once declared, the declaration is withdrawn only when a smoothed |w_i| reaches this,
    /// rad/s (>= `threshold_rad_s`; default equal to it: no hysteresis).
    pub withdraw_rad_s: f64,
}

impl Default for DeclareSettings {
    fn default() -> Self {
        Self {
            threshold_rad_s: 0.1f64.to_radians(),
            smoothing_s: 60.0,
            dwell_s: 60.0,
            withdraw_rad_s: 0.1f64.to_radians(),
        }
    }
}

/// The state of the decision over a run (its settings are the caller's, read each step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DetumbleWatch {
    /// (time, smoothed rates) of the last step with valid rates.
    smoothed: Option<(f64, [f64; 3])>,
    /// Start of the current stretch with every smoothed rate below the threshold, s.
    below_since_s: Option<f64>,
    /// The declaration is made (and not withdrawn since).
    declared: bool,
}

impl DetumbleWatch {
    /// Takes the rates the law used at `t_s` (`None`: no valid rates this step, which ends
    /// the stretch: the decision is made only on what was seen) and returns whether the
    /// spacecraft counts as detumbled now by `settings`.
    pub fn step(
        &mut self,
        settings: &DeclareSettings,
        t_s: f64,
        rates_rad_s: Option<[f64; 3]>,
    ) -> bool {
        let Some(w) = rates_rad_s.filter(|w| w.iter().all(|x| x.is_finite())) else {
            self.forget();
            return false;
        };
        let tau = settings.smoothing_s;
        let s = match self.smoothed {
            // A step forwards in time: the low-pass over it (exact for a held input).
            Some((t0, s)) if t_s > t0 && tau > 0.0 => {
                let dt = t_s - t0;
                let a = dt / (tau + dt);
                core::array::from_fn(|i| s[i] + a * (w[i] - s[i]))
            }
            // The first sample, no smoothing, or time not going forwards: start afresh.
            _ => w,
        };
        self.smoothed = Some((t_s, s));
        if self.declared {
            if s.iter().any(|x| x.abs() >= settings.withdraw_rad_s) {
                self.forget();
            }
            return self.declared;
        }
        if s.iter().all(|x| x.abs() < settings.threshold_rad_s) {
            let since = *self.below_since_s.get_or_insert(t_s);
            self.declared = t_s - since + 1e-9 >= settings.dwell_s;
        } else {
            self.below_since_s = None;
        }
        self.declared
    }

    /// Forgets what was seen (no valid rates, the plant restarted).
    pub fn forget(&mut self) {
        self.smoothed = None;
        self.below_since_s = None;
        self.declared = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = core::f64::consts::PI / 180.0;

    /// A watch with the default settings, stepped as the core steps it.
    struct Watch(DetumbleWatch, DeclareSettings);
    impl Watch {
        fn step(&mut self, t: f64, w: Option<[f64; 3]>) -> bool {
            self.0.step(&self.1, t, w)
        }
    }

    /// A short smoothing and a hysteresis band, so that the cases below take a few steps.
    fn watch() -> Watch {
        let s = DeclareSettings {
            smoothing_s: 2.0,
            withdraw_rad_s: 0.105 * DEG,
            ..DeclareSettings::default()
        };
        Watch(DetumbleWatch::default(), s)
    }

    #[test]
    fn by_default_a_smoothed_rate_at_the_threshold_withdraws_it() {
        let mut d = Watch(DetumbleWatch::default(), DeclareSettings::default());
        for k in 0..700 {
            d.step(k as f64 * 0.1, Some([0.05 * DEG; 3]));
        }
        assert!(d.step(70.0, Some([0.05 * DEG; 3])));
        // 0.2 deg/s from 70 s: the 60-s smoothing reaches 0.1 after 60 ln(1.5) = 24.3 s.
        let first_false = (1..1000)
            .map(|k| 70.0 + k as f64 * 0.1)
            .find(|&t| !d.step(t, Some([0.2 * DEG, 0.0, 0.0])));
        assert!(
            first_false.is_some_and(|t| (t - 94.4).abs() < 0.5),
            "{first_false:?}"
        );
    }

    #[test]
    fn declares_after_the_dwell_below_the_threshold() {
        let mut d = watch();
        let w = Some([0.05 * DEG, -0.05 * DEG, 0.02 * DEG]);
        let first_true = (0..2000)
            .find(|&k| d.step(k as f64 * 0.1, w))
            .map(|k| k as f64 * 0.1);
        assert!((first_true.unwrap() - 60.0).abs() < 0.05, "{first_true:?}");
    }

    #[test]
    fn one_rate_above_or_a_missing_sample_starts_the_dwell_again() {
        let mut d = watch();
        let low = Some([0.05 * DEG; 3]);
        for k in 0..700 {
            d.step(k as f64 * 0.1, low);
        }
        assert!(d.step(70.0, low));
        // A gap clears it at once, and the dwell starts again.
        assert!(!d.step(70.1, None));
        assert!(!d.step(70.2, low));
        assert!(!d.step(129.0, low));
        assert!(d.step(130.2, low));
        // One axis above for long enough to move the smoothed rate past the threshold.
        let high = Some([0.05 * DEG, 0.5 * DEG, 0.05 * DEG]);
        let mut t = 130.2;
        let mut cleared = false;
        for _ in 0..20 {
            t += 0.1;
            cleared |= !d.step(t, high);
        }
        assert!(cleared);
        assert!(!d.step(t + 0.1, low));
    }

    #[test]
    fn a_rate_between_the_thresholds_does_not_withdraw_it() {
        let mut d = watch();
        for k in 0..700 {
            d.step(k as f64 * 0.1, Some([0.05 * DEG; 3]));
        }
        // 0.103 deg/s: above the threshold, below the withdrawal's 0.105.
        for k in 700..3000 {
            assert!(
                d.step(k as f64 * 0.1, Some([0.103 * DEG, 0.0, 0.0])),
                "step {k}"
            );
        }
        let mut t = 300.0;
        while d.step(t, Some([0.11 * DEG, 0.0, 0.0])) {
            t += 0.1;
            assert!(t < 320.0, "not withdrawn at 0.11 deg/s");
        }
        // Below 0.1 again: a whole new dwell.
        assert!(!d.step(t + 0.1, Some([0.05 * DEG; 3])));
    }

    #[test]
    fn noise_around_a_low_rate_does_not_clear_it() {
        // A sawtooth of +-0.03 deg/s (worse than a MEMS gyro's one-sigma noise) about
        // 0.08 deg/s: single samples reach 0.11, the smoothed rate stays below 0.1.
        let mut d = watch();
        let mut declared_at = None;
        for k in 0..3000 {
            let noise = [0.03, -0.03, 0.0][k % 3] * DEG;
            let w = Some([0.08 * DEG + noise, 0.0, 0.0]);
            let t = k as f64 * 0.1;
            match (d.step(t, w), declared_at) {
                (true, None) => declared_at = Some(t),
                (false, Some(_)) => panic!("cleared at {t}"),
                _ => {}
            }
        }
        assert!(declared_at.is_some_and(|t| t < 61.0), "{declared_at:?}");
    }

    #[test]
    fn non_finite_rates_and_time_going_back_are_not_believed() {
        let mut d = watch();
        for k in 0..700 {
            d.step(k as f64 * 0.1, Some([0.0; 3]));
        }
        assert!(!d.step(70.0, Some([f64::NAN, 0.0, 0.0])));
        assert!(!d.step(70.1, Some([0.0; 3])));
        // Time going backwards (a restarted plant) restarts the smoothing, not the dwell's
        // arithmetic with a negative step.
        assert!(!d.step(1.0, Some([0.0; 3])));
    }
}
