//! When a sensor with its own sampling period takes its next sample.

/// Samples fall at t_k = k * period; checked at integrator step ends.
#[derive(Debug, Clone)]
pub struct SampleClock {
    period_s: f64,
    next_k: u64,
    /// Tolerance on "t has reached t_k", absorbing floating-point drift of the step sum.
    tol_s: f64,
}

impl SampleClock {
    /// Clock of `period_s`, checked at steps of `step_s`; sample 0 is at t = 0.
    pub fn new(period_s: f64, step_s: f64) -> SampleClock {
        SampleClock {
            period_s,
            next_k: 0,
            tol_s: 1e-6 * step_s,
        }
    }

    /// If a sample is due at sim time `t_s`, consume it and return true.
    pub fn due(&mut self, t_s: f64) -> bool {
        if t_s + self.tol_s >= self.next_k as f64 * self.period_s {
            // Skip any sample times already passed (only after a long partial step).
            self.next_k = ((t_s + self.tol_s) / self.period_s).floor() as u64 + 1;
            true
        } else {
            false
        }
    }

    /// Sampling period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }
}
