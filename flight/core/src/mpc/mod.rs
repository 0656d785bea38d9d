//! Nonlinear MPC by continuation/GMRES (C/GMRES), paper section III.C-E.
//!
//! # Problem
//! State `x = [w; B]` (rates, body field). Inputs per horizon step
//! `u = [m_x, v]` with the dummy input `v` and equality constraint
//! `C = m_x^2 + v^2 - m_max^2 = 0` (multiplier `rho`), so `|m_x| <= m_max`
//! is built into the optimality conditions. Cost (eq. 15):
//!
//! `J = 1/2 |w(t+T)|^2 + int_t^{t+T} 1/2 (Qx wx^2 + Qy wy^2 + Qz wz^2)
//!      + 1/2 R1 m_x^2 - R2 v  dtau`.
//!
//! **R1 choice.** Eq. 15/19 have unbalanced braces. We read eq. 19,
//! `1/2{Q1 wx^2 + Q2 wy^2 + Q3 wz^2) + R1 m_x^2}`, as the `1/2` covering the
//! whole quadratic form, i.e. `1/2 R1 m_x^2`, the usual LQ convention
//! (gradient `R1 m_x`). The linear `-R2 v` term keeps `v > 0` (eq. 16 text).
//!
//! Hamiltonian (eq. 19) `H = L + lambda^T f + rho C`; optimality residual
//! (eq. 18) `F_i = [dH/dm_x, dH/dv, C]` at step `i` with `lambda_{i+1}`, so
//! `U` has `3N` unknowns `[m_x_i, v_i, rho_i]`.
//!
//! Discretisation: `dtau = T(t)/N`, `T(t) = Tf (1 - exp(-alpha t))`,
//! forward Euler `x_{i+1} = x_i + f(x_i,u_i) dtau`, backward Euler costate
//! `lambda_N = [w_N; 0]`, `lambda_i = lambda_{i+1} + H_x(x_i,u_i,lambda_{i+1}) dtau`.
//! With this pairing `dtau * F_i` is the exact gradient of the discretised
//! augmented cost (see [`Mpc::cost`]) w.r.t. `(u_i, rho_i)`.
//!
//! [`FieldModel::Hold`] keeps `B` constant over the horizon (paper);
//! [`FieldModel::Predict`] propagates `B' = -w x B` (costate is 6-dim).
//! With `Hold` the residual runs on the paper's 3-state problem (the field is a
//! constant of the update); with `Predict` on the 6-dim state `[w; B]`.
//!
//! # One update ([`Controller::update`](crate::Controller::update))
//! 1. Screen the sample; `dt = t_k - t_{k-1}` must be positive.
//! 2. Weight switch on `|w_x|` (condition 1 -> 2 below the threshold,
//!    2 -> 1 only above threshold + hysteresis).
//! 3. Continuation: GMRES (`K` Arnoldi steps, warm-started with the last
//!    `U'`) on the forward-difference form of eq. 22-23 using the model
//!    `x' = f(x, u_0)` and `t + h` (or, with [`Jacobian::Analytic`], on eq. 22 itself with
//!    exact directional derivatives), then `U += U' dt`.
//!    `Output::f_norm` is `||F(U, x_k, t_k)||` before that step.
//! 4. Recovery trigger if `||F||` is non-finite or above `f_norm_bound`, or the new
//!    `U` has a non-finite entry, any `v_i <= 0`, or is out of bounds. With
//!    [`RecoveryMode::Resolve`] a re-solve of `F = 0` starts (projection sweeps, then
//!    Newton-GMRES) and runs over as many updates as the budget needs, each at its own
//!    sample; meanwhile the command is `m_x = 0` and `Output::recovered` is set.
//!    `Output::f_norm` of the trigger update is the `||F||` that fired it
//!    ([`Mpc::trigger_f_norm`]). With [`RecoveryMode::Off`] (the paper's algorithm) the
//!    trigger is only counted ([`Mpc::trigger_count`]).
//! 5. The command: `U[0]` after the update ([`ApplyInput::Updated`], as C/GMRES) or from
//!    before it ([`ApplyInput::Previous`], a one-period delay).
//!
//! # Budget
//! Every evaluation of `F` (one forward state and backward costate pass) is counted
//! ([`Output::residual_evals`](crate::Output::residual_evals)); a projection sweep counts [`SWEEP_EVALS`]. An update never
//! exceeds [`MpcSettings::max_residual_evals`]: the continuation uses
//! `min(K, budget - 3)` GMRES iterations, a recovery's sweeps and Newton iterations
//! (GMRES iterations cut to fit, line search resumed at the next update) are spread over
//! updates. `tests/mpc.rs` asserts the bound over whole closed loops;
//! `scripts/mcu-cycles` turns it into Cortex-M4F instructions.
//!
//! # Defaults and tuning
//! [`MpcSettings::default`] is the flight default, and [`DefaultMpcF32`] its size and
//! precision (f32, analytic Jacobians): what the flight software and the firmware run without
//! a `[flight.mpc]` table. Each value is set, with the reason for it, in that `Default` impl;
//! docs/MPC_TUNING.md has the seeded-ensemble sweep (`scripts/experiments/mpc-sweep`) they came from, the
//! former defaults and how they compare.
//!
//! # Layout
//! * this module: [`MpcSettings`] and the other settings types, shared by both precisions;
//! * `controller.rs`: [`Mpc`], its state and the public update
//!   ([`Controller::update`](crate::Controller::update));
//! * `problem.rs`: the discretised optimal control problem (dynamics, costate, `F(U)`, cost);
//! * `tangent.rs`: the exact directional derivative `F'(U, x, t) (dU, dx, dt)`
//!   ([`Jacobian::Analytic`]); `sweep4.rs`: its predicted-field sweeps in a four-lane vector
//!   form for x86_64 (the same values; the MCU keeps the scalar form);
//! * `continuation.rs`: one C/GMRES continuation step ([`Mpc::continuation_step`]);
//! * `recovery.rs`: the triggers ([`Mpc::check_u`]) and the re-solve of `F = 0`
//!   ([`Mpc::recover`]).
//!
//! The Krylov solver (GMRES) and the vector helpers are linear algebra and live in
//! `crate::linalg`.
//!
//! # Precision
//! All of it is written once over the scalar `R` ([`Real`](crate::Real)): [`Mpc`]`<N, K>`
//! computes in f64, [`single::Mpc`]`<N, K>` (= `Mpc<N, K, f32>`; [`PaperMpcF32`],
//! [`DefaultMpcF32`]: the flight default) in f32 for an MCU whose FPU is single precision. The
//! f32 one needs [`Jacobian::Analytic`] (forward differences with `h = 1e-6` are rounding noise
//! in f32; the flight config rejects the combination).

mod continuation;
mod controller;
mod problem;
mod recovery;
#[cfg(target_arch = "x86_64")]
mod sweep4;
mod tangent;

pub use controller::{Mpc, UVec};

/// The f32 MPC by name: [`Mpc`] and [`UVec`] with `R = f32`, for the Cortex-M4F's
/// single-precision FPU (f64 is software floating point there). Settings, measurements and
/// outputs stay f64 (converted once per update); times are kept in f64 and only the time since
/// start and the period enter f32.
pub mod single {
    /// The scalar of this precision.
    pub type R = f32;
    /// [`super::Mpc`] in f32.
    pub type Mpc<const N: usize, const K: usize> = super::Mpc<N, K, f32>;
    /// [`super::UVec`] in f32.
    pub type UVec<const N: usize> = super::UVec<N, f32>;
}

/// The former default size (`N = 10` horizon steps, `k_max = 10` GMRES iterations), used by
/// the tests; the flight default is [`DefaultMpcF32`].
///
/// `k_max = 5` (the usual C/GMRES choice) was tried first: for the
/// 3N = 30 unknowns here it stalls at `||F|| ~ 9` on a frozen problem started
/// from `m_x = 0` (ill-conditioned because `rho ~ 1e-6` multiplies `v ~ 10`),
/// while 10 iterations converge to `1e-9`; the cost is ~13 `F` evaluations
/// per update instead of ~8.
pub type PaperMpc = Mpc<10, 10>;

/// The size `MpcSettings::default()` asks for (`n`, `k_max`), in f64 (`flight.mpc.precision =
/// "f64"`); `scripts/mcu-cycles` measures it beside [`DefaultMpcF32`].
pub type DefaultMpc = Mpc<DEFAULT_N, DEFAULT_K>;
/// Horizon steps of [`DefaultMpc`].
pub const DEFAULT_N: usize = 20;
/// GMRES iterations of [`DefaultMpc`].
pub const DEFAULT_K: usize = 10;

/// [`PaperMpc`]'s size in f32 ([`single::Mpc`]).
pub type PaperMpcF32 = single::Mpc<10, 10>;
/// The flight default: [`DefaultMpc`]'s size in f32 ([`single::Mpc`]), what the flight
/// software and the firmware build without a `[flight.mpc]` table; use it with
/// [`Jacobian::Analytic`] (the default of [`MpcSettings`]).
pub type DefaultMpcF32 = single::Mpc<DEFAULT_N, DEFAULT_K>;

use crate::MeasurementLimits;

/// How the continuation and the recovery's Newton steps get the Jacobian-vector products
/// `F'(U) v` (and the `F_x x' + F_t` term of eq. 22).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Jacobian {
    /// Forward differences `(F(U + h v) - F(U)) / h` with [`MpcSettings::h`] (eq. 23, the
    /// paper's C/GMRES), at `(x + h x', t + h)`.
    #[default]
    Difference,
    /// Exact directional derivatives of `F` at `(U, x, t)`: the tangent-linear forward state
    /// and backward costate sweep (no `h`). Needed in f32 ([`single::Mpc`]).
    Analytic,
}

/// How the body field evolves inside the prediction horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum FieldModel {
    /// `B` held at the last measurement (as in the paper's Hamiltonian).
    #[default]
    Hold,
    /// `B` propagated with `B' = -w x B` (inertially fixed field).
    Predict,
}

/// Which `U[0]` is applied over `[t_k, t_k + dt)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum ApplyInput {
    /// `U[0]` after the update at `t_k` (as in C/GMRES: the update integrates `U` to `t_k`).
    #[default]
    Updated,
    /// `U[0]` from before the update at `t_k`, i.e. the one computed at `t_{k-1}` (a
    /// one-period command delay; the other common choice).
    Previous,
}

/// What an update does when a recovery trigger fires.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum RecoveryMode {
    /// Re-solve `F = 0` spread over as many updates as the budget
    /// ([`MpcSettings::max_residual_evals`]) needs; `m_x = 0` meanwhile.
    #[default]
    Resolve,
    /// The paper's algorithm as published: no recovery, the trigger is only counted
    /// ([`Mpc::trigger_count`]) and the continuation goes on.
    Off,
}

/// Why the latest recovery (re-solve of `F = 0`) was triggered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RecoveryReason {
    /// No recovery yet.
    #[default]
    None,
    /// `U` or `||F||` became NaN/inf.
    NonFinite,
    /// Some horizon step had `v <= 0` (the wrong branch of eq. 16).
    NegativeV,
    /// `|m_x|`, `v` or `|rho|` beyond the configured bounds.
    OutOfBounds,
    /// `||F||` above [`MpcSettings::f_norm_bound`].
    Residual,
    /// Sample gap above [`MpcSettings::max_gap_s`].
    Gap,
    /// Requested through [`Mpc::recover`].
    Commanded,
}

impl RecoveryReason {
    /// Code in [`Output::trigger`](crate::Output::trigger): 0 none, 1 non-finite, 2 v <= 0, 3 out of bounds,
    /// 4 residual, 5 gap, 6 commanded.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The reason of a code of [`Output::trigger`](crate::Output::trigger) (`None` for 0 or an unknown code).
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => Self::NonFinite,
            2 => Self::NegativeV,
            3 => Self::OutOfBounds,
            4 => Self::Residual,
            5 => Self::Gap,
            6 => Self::Commanded,
            _ => Self::None,
        }
    }

    /// Short name for logs and summaries (`non_finite`, `negative_v`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::NonFinite => "non_finite",
            Self::NegativeV => "negative_v",
            Self::OutOfBounds => "out_of_bounds",
            Self::Residual => "residual",
            Self::Gap => "gap",
            Self::Commanded => "commanded",
        }
    }
}

/// Tuning of [`Mpc`]. Paper values where given; the rest is documented.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct MpcSettings {
    /// Horizon steps; informational, overwritten with the const generic `N`.
    pub n: usize,
    /// GMRES iterations; informational, overwritten with the const generic `K`.
    pub k_max: usize,
    /// Final horizon length `Tf`, s.
    pub tf_s: f64,
    /// Horizon growth rate `alpha` in `T = Tf (1 - exp(-alpha t))`, 1/s.
    pub alpha: f64,
    /// Continuation stabilisation `zeta` in `F' = -zeta F`, 1/s.
    pub zeta: f64,
    /// Forward-difference step `h` of eq. 23, s (and U-direction scale); unused with
    /// [`Jacobian::Analytic`].
    pub h: f64,
    /// Nominal control period, s (used when no previous sample exists).
    pub dt_s: f64,
    /// Input weight `R1` (paper Table 3).
    pub r1: f64,
    /// Dummy input weight `R2` (paper Table 3).
    pub r2: f64,
    /// `[Qx, Qy, Qz]` for condition 1 (`|w_x|` above threshold).
    pub q1: [f64; 3],
    /// `[Qx, Qy, Qz]` for condition 2 (`|w_x|` below threshold).
    pub q2: [f64; 3],
    /// `|w_x|` threshold between the conditions, rad/s (paper: 0.1 deg/s).
    pub switch_threshold_rad_s: f64,
    /// Condition 2 -> 1 only once `|w_x| > threshold + hysteresis`, rad/s.
    pub hysteresis_rad_s: f64,
    /// Field model over the horizon.
    pub field_model: FieldModel,
    /// Dipole saturation, A m^2 (paper Table 5).
    pub m_max: f64,
    /// Principal inertia `[Jx, Jy, Jz]`, kg m^2 (paper Table 4).
    pub inertia: [f64; 3],
    /// `||F||` above this (before an update, except within [`SWITCH_GRACE`] updates of a
    /// weight switch) triggers a recovery. The default's ensemble stays below 0.83 away
    /// from switches (docs/MPC_TUNING.md).
    pub f_norm_bound: f64,
    /// `|m_x|, |v|` above `u_bound_factor * m_max` trigger a recovery.
    pub u_bound_factor: f64,
    /// `|rho|` above this triggers a recovery.
    pub rho_bound: f64,
    /// Per-step projection sweeps at the start of a recovery.
    pub recovery_sweeps: usize,
    /// Newton iterations of a recovery.
    pub recovery_newton_iters: usize,
    /// GMRES(K) restarts per Newton iteration.
    pub recovery_gmres_restarts: usize,
    /// Sample gaps longer than this re-solve instead of integrating, s.
    pub max_gap_s: f64,
    /// Which `U[0]` is applied ([`ApplyInput`]).
    pub apply: ApplyInput,
    /// Recovery on or off ([`RecoveryMode`]).
    pub recovery: RecoveryMode,
    /// Hard budget of one update, in evaluations of `F(U, x, t)` (one forward state and
    /// backward costate pass over the `N` steps; a projection sweep counts
    /// [`SWEEP_EVALS`]). The continuation step uses `min(K, budget - 3) + 3`; a recovery
    /// is spread over as many updates as it needs. Whatever the state, an update never
    /// evaluates `F` more often ([`Output::residual_evals`](crate::Output::residual_evals)).
    pub max_residual_evals: usize,
    /// Measurement screening limits.
    pub limits: MeasurementLimits,
    /// Jacobian-vector products by differences or analytic ([`Jacobian`]).
    pub jacobian: Jacobian,
}

/// 0.1 deg/s in rad/s (paper Table 1 threshold).
pub const DEG_0_1_RAD_S: f64 = 0.1 * core::f64::consts::PI / 180.0;

impl Default for MpcSettings {
    fn default() -> Self {
        let q_x = libm::pow(10.0, 3.5);
        Self {
            n: DEFAULT_N,
            k_max: DEFAULT_K,
            // The horizon, R2, the field model, the applied U[0] and the budget below were chosen
            // together, in f32 with analytic Jacobians, by the seeded-ensemble sweep of
            // docs/MPC_TUNING.md (scripts/experiments/mpc-sweep; the fastest setting with no v <= 0 and a
            // small ||F|| in every member; the former defaults and their figures are there).
            tf_s: 22.0,
            // Horizon reaches 99 % of Tf after ~9 s: fast, but slow enough
            // for the continuation to track the growing problem.
            alpha: 0.5,
            // zeta * dt = 1: one-step (dead-beat) decay of F with the Euler
            // update U += U' dt; larger would overshoot.
            zeta: 10.0,
            // Balances truncation (U ~ 10) and round-off (F ~ 1) errors.
            h: 1.0e-6,
            dt_s: 0.1,
            r1: 1.0e-2,
            // The paper's R2 = 1e-5 keeps v ~ 1e-5 when m_x saturates: the continuation then
            // crosses v = 0. 0.1 keeps v >= ~2 (docs/MPC_TUNING.md).
            r2: 0.1,
            q1: [q_x, 1.0e-2, 1.0e-2],
            q2: [q_x, 10.0, 10.0],
            switch_threshold_rad_s: DEG_0_1_RAD_S,
            // Rate noise/nutation of ~0.01 deg/s would otherwise toggle the
            // weights every sample near the threshold.
            hysteresis_rad_s: 0.01 * core::f64::consts::PI / 180.0,
            field_model: FieldModel::Predict,
            m_max: 10.0,
            inertia: [0.004_587_0, 0.031_420, 0.031_249],
            // The paper reports ||F|| < 1.5 in normal operation.
            f_norm_bound: 10.0,
            u_bound_factor: 1.5,
            rho_bound: 1.0e6,
            recovery_sweeps: 3,
            recovery_newton_iters: 6,
            // One GMRES(K) pass per Newton iteration so an iteration (K + 3 evaluations of F)
            // fits the per-update budget; a recovery then spreads over ~8 updates.
            recovery_gmres_restarts: 1,
            max_gap_s: 1.0,
            // As C/GMRES does; with Tf = 22 s the earlier U[0] (one period of delay) is slower
            // (docs/MPC_TUNING.md).
            apply: ApplyInput::Updated,
            recovery: RecoveryMode::Resolve,
            // 13: the continuation with all K = 10 GMRES iterations (or one Newton iteration of
            // a recovery), whatever the state. In f32 that is ~2 % of the period of a Cortex-M4F
            // at 80 MHz; in f64 (software floating point there) over 50 %, so an f64 build on
            // such an MCU wants 10 (`scripts/mcu-cycles`, figures in docs/BENCHMARKS.md).
            max_residual_evals: 13,
            limits: MeasurementLimits::default(),
            // Exact, and what f32 needs (forward differences with h = 1e-6 are rounding noise
            // in f32); "difference" is the paper's C/GMRES (f64 only).
            jacobian: Jacobian::Analytic,
        }
    }
}

/// Updates after a weight switch in which `||F|| > f_norm_bound` does not trigger a recovery
/// (the harness likewise leaves 10 steps out of "||F|| away from switches").
pub const SWITCH_GRACE: u32 = 10;

/// Cost charged for one projection sweep (start of a recovery) in `F` evaluations: `N`
/// bisections of 64 steps with one software-f64 `sqrt` each plus one forward/backward pass.
/// An estimate (not measured separately; `scripts/mcu-cycles` measures the continuation);
/// a sweep that does not fit the budget is skipped.
pub const SWEEP_EVALS: usize = 8;
