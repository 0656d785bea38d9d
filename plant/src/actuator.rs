//! The x-axis magnetorquer: saturation, optional first-order coil lag, zero-order hold of the
//! command, a command-timeout watchdog, and optionally a PWM drive from a fixed supply whose
//! coil current rises and decays with L/R between the PWM edges.

use crate::scenario::{ActuatorSettings, PwmSettings};

/// The PWM drive of the coil: duty and polarity from the held command, edge-aligned periods
/// counted from t = 0.
#[derive(Debug, Clone)]
struct Pwm {
    period_s: f64,
    duty_steps: u32,
    /// Dipole the coil tends to with the supply on (steady state), A m^2.
    full_am2: f64,
    dipole_per_amp: f64,
    /// On-time of the held command, in 1/duty_steps of a period.
    on_steps: u32,
    /// Polarity of the held command: +1, -1 (0 with no on-time).
    polarity: f64,
}

impl Pwm {
    fn new(p: &PwmSettings) -> Pwm {
        Pwm {
            period_s: p.period_s(),
            duty_steps: p.duty_steps,
            full_am2: p.full_dipole_am2(),
            dipole_per_amp: p.dipole_per_amp_am2_per_a,
            on_steps: 0,
            polarity: 0.0,
        }
    }

    /// Duty (rounded to the resolution, capped at 1) and polarity for a held dipole.
    fn set(&mut self, target_am2: f64) {
        let duty = (target_am2.abs() / self.full_am2).min(1.0);
        self.on_steps = (duty * self.duty_steps as f64).round() as u32;
        self.polarity = if self.on_steps == 0 {
            0.0
        } else {
            target_am2.signum()
        };
    }

    fn on_time_s(&self) -> f64 {
        self.period_s * self.on_steps as f64 / self.duty_steps as f64
    }

    /// The level the coil is driven towards over a segment with midpoint `t_mid_s`.
    fn level_at(&self, t_mid_s: f64) -> f64 {
        let phase = t_mid_s - (t_mid_s / self.period_s).floor() * self.period_s;
        if phase < self.on_time_s() {
            self.polarity * self.full_am2
        } else {
            0.0
        }
    }

    /// The PWM edges strictly inside (t0, t1), in order, appended to `edges`.
    fn edges_in(&self, t0: f64, t1: f64, edges: &mut Vec<f64>) {
        // Edges closer than this to a step boundary are taken as on it (round-off of t).
        let eps = 1e-6 * self.period_s;
        let on = self.on_time_s();
        let first = (t0 / self.period_s).floor() as i64;
        let last = (t1 / self.period_s).ceil() as i64;
        for k in first..=last {
            let start = k as f64 * self.period_s;
            for e in [start, start + on] {
                if e > t0 + eps && e < t1 - eps && edges.last().is_none_or(|&l| e > l + eps) {
                    edges.push(e);
                }
            }
        }
    }
}

/// Magnetorquer state.
#[derive(Debug, Clone)]
pub struct Actuator {
    m_max: f64,
    tau: f64,
    timeout: f64,
    /// Held (clipped) command the coil is driven towards, A m^2.
    target: f64,
    /// Dipole actually produced, A m^2.
    applied: f64,
    last_command_s: f64,
    timed_out: bool,
    /// Level the coil is driven towards in the current (sub-)step, A m^2: the held target, or
    /// with PWM the supply's dipole or 0.
    level: f64,
    pwm: Option<Pwm>,
}

impl Actuator {
    /// A de-energised torquer; the watchdog counts from t = 0 as if a zero command came then.
    pub fn new(s: &ActuatorSettings) -> Actuator {
        Actuator {
            m_max: s.m_max_am2,
            // With PWM the lag is the coil's own L/R (the scenario keeps time_constant_s 0).
            tau: s
                .pwm
                .as_ref()
                .map_or(s.time_constant_s, |p| p.time_constant_s()),
            timeout: s.command_timeout_s,
            target: 0.0,
            applied: 0.0,
            last_command_s: 0.0,
            timed_out: false,
            level: 0.0,
            pwm: s.pwm.as_ref().map(Pwm::new),
        }
    }

    /// Whether a PWM drive is modelled (then [`Actuator::segments`] splits each step at its
    /// edges).
    pub fn has_pwm(&self) -> bool {
        self.pwm.is_some()
    }

    /// PWM only: the sub-steps of the step [t0, t0 + h) between PWM edges, as (start offset,
    /// length) pairs written to `out` (cleared first). Every edge is a sub-step boundary, so
    /// the drive level is constant over each sub-step.
    pub fn segments(&self, t0: f64, h: f64, edges: &mut Vec<f64>, out: &mut Vec<(f64, f64)>) {
        out.clear();
        edges.clear();
        if let Some(p) = &self.pwm {
            p.edges_in(t0, t0 + h, edges);
        }
        let mut s = 0.0;
        for &e in edges.iter() {
            out.push((s, e - t0 - s));
            s = e - t0;
        }
        out.push((s, h - s));
    }

    /// PWM only: set the drive level for a sub-step centred at sim time `t_mid_s` (the held
    /// command's duty and polarity; 0 after a watchdog timeout).
    pub fn begin_segment(&mut self, t_mid_s: f64) {
        if let Some(p) = &self.pwm {
            self.level = p.level_at(t_mid_s);
        }
    }

    /// Coil current now, A: the dipole over the dipole per ampere (PWM); 0 without a PWM
    /// model (no coil current is modelled then).
    pub fn coil_current_a(&self) -> f64 {
        self.pwm
            .as_ref()
            .map_or(0.0, |p| self.applied / p.dipole_per_amp)
    }

    /// PWM only: the duty of the held command after rounding, 0..=1.
    pub fn duty(&self) -> f64 {
        self.pwm
            .as_ref()
            .map_or(0.0, |p| p.on_steps as f64 / p.duty_steps as f64)
    }

    /// Accept a command at sim time `t_s`: clipped to +-m_max and held until the next one.
    /// A non-finite command is refused (returns false) and does not feed the watchdog.
    pub fn command(&mut self, t_s: f64, m_x_am2: f64) -> bool {
        if !m_x_am2.is_finite() {
            return false;
        }
        self.target = m_x_am2.clamp(-self.m_max, self.m_max);
        self.last_command_s = t_s;
        self.timed_out = false;
        if let Some(p) = self.pwm.as_mut() {
            p.set(self.target);
        } else if self.tau == 0.0 {
            self.applied = self.target;
        }
        true
    }

    /// Watchdog check at the start of an integrator step: past the timeout the held command
    /// becomes 0 (so the switch-off lands on the first step boundary after the deadline).
    pub fn check_timeout(&mut self, t_s: f64) {
        if self.timeout > 0.0 && t_s - self.last_command_s > self.timeout * (1.0 + 1e-12) {
            self.timed_out = true;
            self.target = 0.0;
            if let Some(p) = self.pwm.as_mut() {
                p.set(0.0);
            } else if self.tau == 0.0 {
                self.applied = 0.0;
            }
        }
    }

    /// Dipole `s` seconds into the current step: exact solution of the lag ODE under a held
    /// target, m(s) = target + (m0 - target) exp(-s / tau). With PWM, `s` is into the
    /// current sub-step and the target is its drive level (the coil's L/R as tau).
    #[inline]
    pub fn dipole_at(&self, s: f64) -> f64 {
        if self.pwm.is_some() {
            return if s == 0.0 {
                self.applied
            } else {
                self.level + (self.applied - self.level) * (-s / self.tau).exp()
            };
        }
        if self.tau == 0.0 || s == 0.0 {
            self.applied
        } else {
            self.target + (self.applied - self.target) * (-s / self.tau).exp()
        }
    }

    /// Move the lag state to the end of a step of length `h`.
    pub fn finish_step(&mut self, h: f64) {
        self.applied = self.dipole_at(h);
    }

    /// Dipole being produced now, A m^2.
    pub fn applied_am2(&self) -> f64 {
        self.applied
    }

    /// Held command after clipping and watchdog, A m^2.
    pub fn target_am2(&self) -> f64 {
        self.target
    }

    /// Whether the watchdog has forced the dipole to zero since the last valid command.
    pub fn timed_out(&self) -> bool {
        self.timed_out
    }
}
