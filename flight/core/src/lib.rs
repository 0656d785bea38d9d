#![no_std]
#![deny(missing_docs)]
// Index loops over small fixed-size arrays mirror the paper's component-wise
// equations; rewriting them as iterator chains would obscure the maths.
#![allow(clippy::needless_range_loop)]
//! `no_std` control core for detumbling an under-actuated 3U CubeSat with a
//! single magnetorquer on the body x axis (Kondo et al., "Model Predictive
//! Approach for Detumbling an Underactuated Satellite").
//!
//! Two controllers implement [`Controller`]:
//! * [`bdot::Bdot`]: B-dot from successive magnetometer samples (paper eq. 8,
//!   plus sign and saturated-proportional variants).
//! * [`mpc::Mpc`]: nonlinear MPC solved by continuation/GMRES (C/GMRES, paper
//!   section III.C-E), with the paper's weight switch and a branch recovery, written once over
//!   the scalar [`Real`]: in f64 or, as [`mpc::single::Mpc`] (the flight default,
//!   [`mpc::DefaultMpcF32`]), in f32 for a single-precision FPU (with the analytic Jacobians
//!   of [`mpc::Jacobian::Analytic`]).
//!
//! # Units and sign conventions
//! * SI everywhere: seconds, rad/s, tesla, A m^2, kg m^2, N m.
//! * Body frame = principal axes; the magnetorquer is on body +x, so the
//!   dipole is `m = [m_x, 0, 0]` and the torque is `T = m x B =
//!   [0, -B_z m_x, B_y m_x]` (paper eq. 3), `B` being the field in body axes.
//! * `omega_rad_s` is the body rate w.r.t. inertial space, in body axes.
//! * `B'` (B-dot) is the time derivative of the body-frame field, which for a
//!   slowly varying inertial field is `B' ~= -w x B` (paper eq. 11).
//!
//! # Choices made where the paper is silent
//! * Stage cost uses `1/2 R1 m_x^2` (see [`mpc`] for why), `-R2 v` linear.
//! * Horizon `T(t) = Tf (1 - exp(-alpha t))`, `t` = time since the first
//!   accepted measurement; forward Euler state, backward Euler costate.
//! * The initial solution `F(U(0)) = 0` is exact: with `T(0) = 0` every
//!   horizon step sees the same costate `lambda = w`, so one scalar monotone
//!   equation per step is solved by bisection and copied to all steps.
//! * Weight switch on `|w_x|` with a hysteresis band above the threshold.
//! * Recovery from the `v < 0` branch by re-solving `F = 0` (per-step
//!   projection sweeps, then Jacobian-free Newton-GMRES with a line search
//!   that keeps `v > 0`).
//! * Invalid measurements (non-finite, |w| or |B| absurd, time not
//!   increasing) produce `m_x = 0` with [`Output::rejected`] set and leave
//!   the controller state untouched.
//!
//! * Settings the paper does not give (horizon, `R2`, the field model, the applied `U[0]`,
//!   the per-update budget, ...): [`mpc::MpcSettings::default`], each with its reason there,
//!   chosen on seeded ensembles (`docs/MPC_TUNING.md`, `scripts/experiments/mpc-sweep`).
//!
//! No heap, no panics on bad input, and all per-update work is bounded by
//! `MpcSettings::max_residual_evals` evaluations of the optimality residual.

pub mod bdot;
pub mod estimator;
pub mod mpc;

mod linalg;
mod real;

pub use real::Real;

/// One sensor sample handed to a controller.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Measurement {
    /// Sample time in seconds (monotonic clock; only differences are used).
    pub t_s: f64,
    /// Body rate in body axes, rad/s.
    pub omega_rad_s: [f64; 3],
    /// Magnetic field in body axes, tesla.
    pub b_body_t: [f64; 3],
}

/// Controller command plus diagnostics for telemetry.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Output {
    /// Commanded x dipole, A m^2; always finite and `|m_x| <= m_max`.
    pub m_x_am2: f64,
    /// MPC dummy input `v` of the first horizon step (0.0 for B-dot).
    pub v: f64,
    /// `||F||` optimality residual at this update (0.0 for B-dot).
    pub f_norm: f64,
    /// MPC weight condition: 1 = `|w_x|` above threshold, 2 = below; 0 for B-dot.
    pub phase: u8,
    /// The weights switched at this update (`||F||` may spike here).
    pub switched: bool,
    /// A recovery (re-solve of `F = 0`) happened at this update.
    pub recovered: bool,
    /// GMRES iterations used by the continuation step (0 for B-dot).
    pub gmres_iterations: u8,
    /// Evaluations of the MPC's optimality residual `F` in this update (a projection sweep
    /// counts `mpc::SWEEP_EVALS`); never above `MpcSettings::max_residual_evals` (0 for B-dot).
    pub residual_evals: u16,
    /// A recovery trigger fired at this update (with the recovery off too): its reason's
    /// [`mpc::RecoveryReason::code`], 0 for none. `f_norm` is then the value that fired it.
    pub trigger: u8,
    /// The controller refused this sample (screened out as non-finite or absurd, or its time
    /// did not advance past the previous one): `m_x_am2` is 0 because there is no command, not
    /// because the law says 0. False for the priming first sample (a fresh start or after
    /// [`Controller::reset`]), whose 0 is the law's. The bus glue reports a rejected sample as
    /// invalid sensor data (safe mode).
    pub rejected: bool,
}

impl Output {
    /// All-zero command, used for start-up (priming) and as the base of other outputs.
    pub const ZERO: Output = Output {
        m_x_am2: 0.0,
        v: 0.0,
        f_norm: 0.0,
        phase: 0,
        switched: false,
        recovered: false,
        gmres_iterations: 0,
        residual_evals: 0,
        trigger: 0,
        rejected: false,
    };

    /// All-zero command for a sample the controller refused ([`Output::rejected`] set).
    pub const REJECTED: Output = Output {
        rejected: true,
        ..Output::ZERO
    };
}

/// Common interface so the bus glue can swap control laws.
pub trait Controller {
    /// Process one measurement and return the dipole command.
    fn update(&mut self, m: &Measurement) -> Output;
    /// Forget all history; the next update behaves like the first one.
    fn reset(&mut self);
}

/// Sanity limits shared by both controllers when screening measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct MeasurementLimits {
    /// Largest credible body rate magnitude, rad/s (gyro range is ~ this).
    pub max_rate_rad_s: f64,
    /// Largest credible field magnitude, T (Earth's field is < 70 uT in LEO).
    pub max_field_t: f64,
}

impl Default for MeasurementLimits {
    fn default() -> Self {
        // Generous: reject only clearly broken data, never a real tumble.
        Self {
            max_rate_rad_s: 20.0,
            max_field_t: 1.0e-3,
        }
    }
}

impl MeasurementLimits {
    /// True if every field is finite and within the limits.
    pub fn accepts(&self, m: &Measurement) -> bool {
        if !m.t_s.is_finite() {
            return false;
        }
        let all_finite = m
            .omega_rad_s
            .iter()
            .chain(m.b_body_t.iter())
            .all(|x| x.is_finite());
        all_finite
            && linalg::norm3(&m.omega_rad_s) <= self.max_rate_rad_s
            && linalg::norm3(&m.b_body_t) <= self.max_field_t
    }
}

/// Clamp a command into `[-m_max, m_max]`, mapping non-finite values to 0.
pub fn sanitize_dipole(m_x: f64, m_max: f64) -> f64 {
    let lim = if m_max.is_finite() { m_max.abs() } else { 0.0 };
    if m_x.is_finite() {
        // max/min rather than clamp: clamp can panic, and its message drags ~23 KB of float
        // formatting into an MCU image.
        m_x.max(-lim).min(lim)
    } else {
        0.0
    }
}
