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
//! Internally the state is always 6-dim; with `Hold` the field rows of `f`
//! and `H_x` are zero, which is exactly the paper's 3-state problem.
//!
//! # One update ([`Controller::update`])
//! 1. Screen the sample; `dt = t_k - t_{k-1}` must be positive.
//! 2. Weight switch on `|w_x|` (condition 1 -> 2 below the threshold,
//!    2 -> 1 only above threshold + hysteresis).
//! 3. Continuation: GMRES (`K` Arnoldi steps, warm-started with the last
//!    `U'`) on the forward-difference form of eq. 22-23 using the model
//!    `x' = f(x, u_0)` and `t + h`, then `U += U' dt`.
//!    `Output::f_norm` is `||F(U, x_k, t_k)||` before that step.
//! 4. Recovery if `||F||` is non-finite or above `f_norm_bound`, or the new
//!    `U` has a non-finite entry, any `v_i <= 0`, or is out of bounds. It
//!    re-solves `F = 0` at the current sample (`Output::f_norm` is then the
//!    residual after the re-solve) and zeroes `U'`.
//!
//! # Closed-loop tuning (examples/closed_loop.rs, 6 orbit phases)
//! Defaults (Hold, Tf = 25 s, N = 10, K = 10, zeta = 10) detumbled all three
//! axes below 0.1 deg/s in 39-111 min; `Tf = 10 s` did not detumble in
//! 250 min; Predict detumbled in 64-86 min but needed 2-4x more recoveries
//! and spun the satellite up with `Tf = 30 s` (Euler steps of 3 s rotate the
//! predicted field by > 1 rad and inflate it), so Hold is the default.
//! Almost all recoveries are `v <= 0` crossings while `m_x` is saturated
//! (`v ~ 1e-5`), as the paper's formulation predicts.

//!
//! # Layout
//! * this module: [`Mpc`], [`MpcSettings`] and the public update ([`Controller::update`]);
//! * `problem`: the discretised optimal control problem (dynamics, costate, `F(U)`, cost);
//! * `continuation`: one C/GMRES continuation step ([`Mpc::continuation_step`]);
//! * `recovery`: the triggers ([`Mpc::check_u`]) and the re-solve of `F = 0` ([`Mpc::recover`]).
//!
//! The Krylov solver (GMRES) is linear algebra and lives in `crate::linalg`.

mod continuation;
mod problem;
mod recovery;

use crate::linalg::norm;
use crate::{sanitize_dipole, Controller, Measurement, MeasurementLimits, Output};
use problem::Problem;

/// Stored unknowns: one `[m_x, v, rho]` triple per horizon step.
pub type UVec<const N: usize> = [[f64; 3]; N];

/// Default configuration: `N = 10` horizon steps, `k_max = 10` GMRES
/// iterations.
///
/// `k_max = 5` (the usual C/GMRES choice) was tried first: for the
/// 3N = 30 unknowns here it stalls at `||F|| ~ 9` on a frozen problem started
/// from `m_x = 0` (ill-conditioned because `rho ~ 1e-6` multiplies `v ~ 10`),
/// while 10 iterations converge to `1e-9`; the cost is ~13 `F` evaluations
/// per update instead of ~8.
pub type PaperMpc = Mpc<10, 10>;

/// How the body field evolves inside the prediction horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FieldModel {
    /// `B` held at the last measurement (as in the paper's Hamiltonian).
    #[default]
    Hold,
    /// `B` propagated with `B' = -w x B` (inertially fixed field).
    Predict,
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

/// Tuning of [`Mpc`]. Paper values where given; the rest is documented.
#[derive(Clone, Copy, Debug, PartialEq)]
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
    /// Forward-difference step `h` of eq. 23, s (and U-direction scale).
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
    /// `||F||` above this (before an update) triggers a recovery. The
    /// continuation normally keeps `||F||` well below; 1.5 (the paper's
    /// reported maximum) also works and caps the reported residual there at
    /// the price of ~15 % more recoveries.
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
    /// Measurement screening limits.
    pub limits: MeasurementLimits,
}

/// 0.1 deg/s in rad/s (paper Table 1 threshold).
pub const DEG_0_1_RAD_S: f64 = 0.1 * core::f64::consts::PI / 180.0;

impl Default for MpcSettings {
    fn default() -> Self {
        let q_x = libm::pow(10.0, 3.5);
        Self {
            n: 10,
            k_max: 10,
            // Tuned in closed loop (examples/closed_loop.rs): Tf = 10 s
            // barely drains w_x (it leaks through the weak w_y w_z coupling,
            // a1 = (Jy-Jz)/Jx = 0.037, so the controller must see several
            // seconds of pumped y/z motion); Tf = 20-30 s detumbled in
            // ~40-170 min over 6 orbit phases, 25 s most consistently.
            // Longer horizons with N = 10 make the 2.5 s Euler steps too
            // coarse for rates of ~0.3 rad/s (and unstable with Predict).
            tf_s: 25.0,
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
            r2: 1.0e-5,
            q1: [q_x, 1.0e-2, 1.0e-2],
            q2: [q_x, 10.0, 10.0],
            switch_threshold_rad_s: DEG_0_1_RAD_S,
            // Rate noise/nutation of ~0.01 deg/s would otherwise toggle the
            // weights every sample near the threshold.
            hysteresis_rad_s: 0.01 * core::f64::consts::PI / 180.0,
            field_model: FieldModel::Hold,
            m_max: 10.0,
            inertia: [0.004_587_0, 0.031_420, 0.031_249],
            // The paper reports ||F|| < 1.5 in normal operation.
            f_norm_bound: 10.0,
            u_bound_factor: 1.5,
            rho_bound: 1.0e6,
            recovery_sweeps: 3,
            recovery_newton_iters: 6,
            recovery_gmres_restarts: 4,
            max_gap_s: 1.0,
            limits: MeasurementLimits::default(),
        }
    }
}

/// C/GMRES detumbling MPC with `N` horizon steps and `K` GMRES iterations.
#[derive(Clone, Debug)]
pub struct Mpc<const N: usize, const K: usize> {
    settings: MpcSettings,
    u: UVec<N>,
    udot: UVec<N>,
    basis: [UVec<N>; K],
    initialized: bool,
    t0: f64,
    t_last: f64,
    phase: u8,
    f_norm: f64,
    recoveries: u32,
    last_reason: RecoveryReason,
}

impl<const N: usize, const K: usize> Mpc<N, K> {
    /// New controller; `settings.n`/`k_max` are overwritten with `N`/`K`.
    pub fn new(mut settings: MpcSettings) -> Self {
        settings.n = N;
        settings.k_max = K;
        Self {
            settings,
            u: [[0.0, settings.m_max, 0.0]; N],
            udot: [[0.0; 3]; N],
            basis: [[[0.0; 3]; N]; K],
            initialized: false,
            t0: 0.0,
            t_last: 0.0,
            phase: 1,
            f_norm: 0.0,
            recoveries: 0,
            last_reason: RecoveryReason::None,
        }
    }

    /// Current settings.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// Current solution `U` (`[m_x, v, rho]` per step).
    pub fn u(&self) -> &UVec<N> {
        &self.u
    }

    /// Overwrite `U` (tests, warm starts). `U'` is zeroed.
    pub fn set_u(&mut self, u: &UVec<N>) {
        self.u = *u;
        self.udot = [[0.0; 3]; N];
    }

    /// `||F||` reported by the latest update.
    pub fn f_norm(&self) -> f64 {
        self.f_norm
    }

    /// Number of recoveries (re-solves of `F = 0`) since construction/reset.
    pub fn recovery_count(&self) -> u32 {
        self.recoveries
    }

    /// Current weight condition (1 or 2).
    pub fn phase(&self) -> u8 {
        self.phase
    }

    /// Force the weight condition (tests, ground commands).
    pub fn set_phase(&mut self, phase: u8) {
        self.phase = if phase == 2 { 2 } else { 1 };
    }

    /// Weights `[Qx, Qy, Qz]` of the current condition.
    pub fn q(&self) -> [f64; 3] {
        if self.phase == 2 {
            self.settings.q2
        } else {
            self.settings.q1
        }
    }

    /// Horizon length `T(t)` for `t` seconds since start.
    pub fn horizon_s(&self, t: f64) -> f64 {
        self.problem().horizon(t)
    }

    fn problem(&self) -> Problem {
        Problem::new(&self.settings, self.q())
    }

    fn state(w: &[f64; 3], b: &[f64; 3]) -> [f64; 6] {
        [w[0], w[1], w[2], b[0], b[1], b[2]]
    }

    /// Optimality residual `F(U, x, t)` (eq. 18) into `out`, current weights.
    pub fn residual(&self, u: &UVec<N>, w: &[f64; 3], b: &[f64; 3], t: f64, out: &mut UVec<N>) {
        self.problem().residual(u, &Self::state(w, b), t, out);
    }

    /// `||F(U, x, t)||` for the given `U`.
    pub fn residual_norm(&self, u: &UVec<N>, w: &[f64; 3], b: &[f64; 3], t: f64) -> f64 {
        let mut f = [[0.0; 3]; N];
        self.residual(u, w, b, t, &mut f);
        norm(f.as_flattened())
    }

    /// Discretised augmented cost; its gradient w.r.t. `U` is `dtau * F`.
    pub fn cost(&self, u: &UVec<N>, w: &[f64; 3], b: &[f64; 3], t: f64) -> f64 {
        self.problem().cost(u, &Self::state(w, b), t)
    }

    /// Apply the weight switch with hysteresis; returns true on a change.
    fn update_phase(&mut self, wx_abs: f64) -> bool {
        let s = &self.settings;
        let new = if self.phase == 1 {
            if wx_abs < s.switch_threshold_rad_s {
                2
            } else {
                1
            }
        } else if wx_abs > s.switch_threshold_rad_s + s.hysteresis_rad_s {
            1
        } else {
            2
        };
        let changed = new != self.phase;
        self.phase = new;
        changed
    }

    fn output(&self, switched: bool, recovered: bool, iters: usize) -> Output {
        Output {
            m_x_am2: sanitize_dipole(self.u[0][0], self.settings.m_max),
            v: if self.u[0][1].is_finite() {
                self.u[0][1]
            } else {
                0.0
            },
            f_norm: self.f_norm,
            phase: self.phase,
            switched,
            recovered,
            gmres_iterations: iters.min(u8::MAX as usize) as u8,
            rejected: false,
        }
    }

    fn rejected(&self) -> Output {
        Output {
            phase: if self.initialized { self.phase } else { 0 },
            f_norm: self.f_norm,
            ..Output::REJECTED
        }
    }
}

impl<const N: usize, const K: usize> Default for Mpc<N, K> {
    fn default() -> Self {
        Self::new(MpcSettings::default())
    }
}

impl<const N: usize, const K: usize> Controller for Mpc<N, K> {
    fn update(&mut self, m: &Measurement) -> Output {
        if !self.settings.limits.accepts(m) {
            return self.rejected();
        }
        let (w, b) = (&m.omega_rad_s, &m.b_body_t);
        if !self.initialized {
            self.t0 = m.t_s;
            self.t_last = m.t_s;
            self.phase = if w[0].abs() > self.settings.switch_threshold_rad_s {
                1
            } else {
                2
            };
            self.u = [[0.0, self.settings.m_max, 0.0]; N];
            // T(0) = 0: the projection sweep is the exact solution (eq. 21).
            self.f_norm = self.solve(w, b, 0.0);
            self.initialized = true;
            return self.output(false, false, 0);
        }
        let dt = m.t_s - self.t_last;
        if dt.is_nan() || dt <= 0.0 {
            return self.rejected();
        }
        self.t_last = m.t_s;
        let t = m.t_s - self.t0;
        let switched = self.update_phase(w[0].abs());
        if dt > self.settings.max_gap_s {
            self.f_norm = self.recover_because(w, b, t, RecoveryReason::Gap);
            return self.output(switched, true, 0);
        }
        let (fnorm, iters) = self.continuation_step(w, b, t, dt, false);
        self.f_norm = fnorm;
        let why = if !fnorm.is_finite() {
            Some(RecoveryReason::NonFinite)
        } else if fnorm > self.settings.f_norm_bound {
            Some(RecoveryReason::Residual)
        } else {
            self.check_u()
        };
        if let Some(why) = why {
            self.f_norm = self.recover_because(w, b, t, why);
            return self.output(switched, true, iters);
        }
        self.output(switched, false, iters)
    }

    fn reset(&mut self) {
        *self = Self::new(self.settings);
    }
}
