//! The x-axis magnetorquer: saturation, optional first-order coil lag, zero-order hold of the
//! command, and a command-timeout watchdog.

use crate::scenario::ActuatorSettings;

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
}

impl Actuator {
    /// A de-energised torquer; the watchdog counts from t = 0 as if a zero command came then.
    pub fn new(s: &ActuatorSettings) -> Actuator {
        Actuator {
            m_max: s.m_max_am2,
            tau: s.time_constant_s,
            timeout: s.command_timeout_s,
            target: 0.0,
            applied: 0.0,
            last_command_s: 0.0,
            timed_out: false,
        }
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
        if self.tau == 0.0 {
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
            if self.tau == 0.0 {
                self.applied = 0.0;
            }
        }
    }

    /// Dipole `s` seconds into the current step: exact solution of the lag ODE under a held
    /// target, m(s) = target + (m0 - target) exp(-s / tau).
    #[inline]
    pub fn dipole_at(&self, s: f64) -> f64 {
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
