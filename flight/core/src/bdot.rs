//! B-dot detumbling for a single x-axis magnetorquer.
//!
//! `B'` is estimated by finite differences of successive magnetometer
//! samples (optionally low-pass filtered). With only `m_x` realisable, the
//! paper (eq. 13-14) shows `V' = -m_max/|B'| (w_y B_z - w_z B_y)^2 <= 0`,
//! independent of `w_x`: y/z rates are damped, `w_x` is left free.

use crate::linalg::norm3;
use crate::{sanitize_dipole, Controller, Measurement, MeasurementLimits, Output};

/// Which single-axis B-dot law to apply to the estimated `B'`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum BdotLaw {
    /// Paper eq. 8, x component only: `m_x = -m_max B'_x / |B'|`.
    #[default]
    Paper,
    /// Bang-bang: `m_x = -m_max sign(B'_x)` (`sign(0) = 0`).
    Sign,
    /// Saturated proportional: `m_x = clamp(-k B'_x, -m_max, m_max)`.
    Proportional,
}

/// Tuning of [`Bdot`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct BdotSettings {
    /// Control law.
    pub law: BdotLaw,
    /// Dipole saturation, A m^2 (paper Table 5: 10).
    pub m_max: f64,
    /// Gain `k` of [`BdotLaw::Proportional`], A m^2 per (T/s).
    pub gain_am2_per_t_s: f64,
    /// Time constant of the first-order low-pass on `B'`, s (0 = off).
    pub filter_tau_s: f64,
    /// Sample gaps longer than this restart the estimator (stale difference).
    pub max_gap_s: f64,
    /// Measurement screening limits.
    pub limits: MeasurementLimits,
}

impl Default for BdotSettings {
    fn default() -> Self {
        Self {
            law: BdotLaw::Paper,
            m_max: 10.0,
            // |B'| ~ |w||B| ~ 0.17 rad/s * 30 uT = 5e-6 T/s at the start of a
            // tumble; k = 1e6 saturates down to 1e-5 T/s and fades linearly
            // below it, which avoids chatter once the rates are small.
            gain_am2_per_t_s: 1.0e6,
            // Off by default: the paper differentiates the raw field.
            filter_tau_s: 0.0,
            max_gap_s: 5.0,
            limits: MeasurementLimits::default(),
        }
    }
}

/// Paper eq. 8 for a 3-axis torquer (all three components), `m = -m_max B'/|B'|`.
///
/// Only used for comparison and tests; the flight hardware realises `m_x`.
pub fn dipole_3axis(bdot: &[f64; 3], m_max: f64) -> [f64; 3] {
    let n = norm3(bdot);
    if !(n.is_finite() && n > 0.0) {
        return [0.0; 3];
    }
    [
        -m_max * bdot[0] / n,
        -m_max * bdot[1] / n,
        -m_max * bdot[2] / n,
    ]
}

/// Single-axis command from a `B'` estimate for the chosen law.
pub fn single_axis_dipole(bdot: &[f64; 3], s: &BdotSettings) -> f64 {
    let m = match s.law {
        BdotLaw::Paper => {
            let n = norm3(bdot);
            if n > 0.0 {
                -s.m_max * bdot[0] / n
            } else {
                0.0
            }
        }
        BdotLaw::Sign => {
            if bdot[0] > 0.0 {
                -s.m_max
            } else if bdot[0] < 0.0 {
                s.m_max
            } else {
                0.0
            }
        }
        BdotLaw::Proportional => -s.gain_am2_per_t_s * bdot[0],
    };
    sanitize_dipole(m, s.m_max)
}

/// B-dot controller with finite-difference `B'` estimation.
#[derive(Clone, Debug)]
pub struct Bdot {
    settings: BdotSettings,
    prev: Option<(f64, [f64; 3])>,
    bdot_filt: Option<[f64; 3]>,
}

impl Bdot {
    /// New controller; the first accepted sample only primes the estimator.
    pub fn new(settings: BdotSettings) -> Self {
        Self {
            settings,
            prev: None,
            bdot_filt: None,
        }
    }

    /// Current settings.
    pub fn settings(&self) -> &BdotSettings {
        &self.settings
    }

    /// Latest (filtered) `B'` estimate, T/s, if one exists.
    pub fn bdot_estimate(&self) -> Option<[f64; 3]> {
        self.bdot_filt
    }
}

impl Default for Bdot {
    fn default() -> Self {
        Self::new(BdotSettings::default())
    }
}

impl Controller for Bdot {
    fn update(&mut self, m: &Measurement) -> Output {
        if !self.settings.limits.accepts(m) {
            return Output::REJECTED;
        }
        let (t_prev, b_prev) = match self.prev {
            None => {
                self.prev = Some((m.t_s, m.b_body_t));
                return Output::ZERO;
            }
            Some(p) => p,
        };
        let dt = m.t_s - t_prev;
        if dt <= 0.0 {
            // Duplicate or reordered sample: no usable difference; keep the
            // older sample so the next good one differences against it.
            return Output::REJECTED;
        }
        self.prev = Some((m.t_s, m.b_body_t));
        if dt > self.settings.max_gap_s {
            // A difference over a long gap is meaningless while tumbling.
            self.bdot_filt = None;
            return Output::ZERO;
        }
        let raw = [
            (m.b_body_t[0] - b_prev[0]) / dt,
            (m.b_body_t[1] - b_prev[1]) / dt,
            (m.b_body_t[2] - b_prev[2]) / dt,
        ];
        if !raw.iter().all(|x| x.is_finite()) {
            // A non-finite difference (e.g. an overflow over a tiny dt) must not enter the
            // filter, where it would stay for good: restart the estimate from this sample.
            self.bdot_filt = None;
            return Output::ZERO;
        }
        let tau = self.settings.filter_tau_s;
        let est = match self.bdot_filt {
            Some(y) if tau > 0.0 => {
                // Backward-Euler discretisation: stable for any dt.
                let a = dt / (tau + dt);
                [
                    y[0] + a * (raw[0] - y[0]),
                    y[1] + a * (raw[1] - y[1]),
                    y[2] + a * (raw[2] - y[2]),
                ]
            }
            _ => raw,
        };
        self.bdot_filt = Some(est);
        Output {
            m_x_am2: single_axis_dipole(&est, &self.settings),
            ..Output::ZERO
        }
    }

    fn reset(&mut self) {
        self.prev = None;
        self.bdot_filt = None;
    }
}
