//! The controller: [`Mpc`] (state, accessors, the update of [`Controller::update`]), in the
//! scalar `R` ([`Real`]: f64 or f32); settings, measurements, times and outputs stay f64 and
//! are converted at the edges.

use super::problem::Problem;
use super::tangent::Trajectory;
use super::{recovery, ApplyInput, MpcSettings, RecoveryMode, RecoveryReason, SWITCH_GRACE};
use crate::linalg::vector::norm;
use crate::Real;
use crate::{sanitize_dipole, Controller, Measurement, Output};

/// Stored unknowns: one `[m_x, v, rho]` triple per horizon step, in the scalar `R` (f64
/// unless given).
pub type UVec<const N: usize, R = f64> = [[R; 3]; N];

/// C/GMRES detumbling MPC with `N` horizon steps and `K` GMRES iterations, computing in `R`
/// (f64 unless given; [`super::single::Mpc`] is the f32 one).
#[derive(Clone, Debug)]
pub struct Mpc<const N: usize, const K: usize, R: Real = f64> {
    pub(super) settings: MpcSettings,
    pub(super) u: UVec<N, R>,
    pub(super) udot: UVec<N, R>,
    pub(super) basis: [UVec<N, R>; K],
    pub(super) initialized: bool,
    /// Times stay f64 in both precisions (an f32 of the time since boot loses the period).
    t0: f64,
    pub(super) t_last: f64,
    pub(super) phase: u8,
    pub(super) f_norm: R,
    pub(super) recoveries: u32,
    pub(super) triggers: u32,
    pub(super) last_reason: RecoveryReason,
    pub(super) trigger_f_norm: R,
    /// `F(U)` evaluations (sweeps weighted) of the update in progress / the latest one.
    pub(super) evals: usize,
    /// A recovery in progress (spread over updates), if any.
    pub(super) resolve: Option<recovery::Resolve<R>>,
    /// What triggered a recovery at the update in progress (reported once, in its output).
    pub(super) triggered_now: RecoveryReason,
    /// Updates since the latest weight switch.
    pub(super) since_switch: u32,
}

impl<const N: usize, const K: usize, R: Real> Mpc<N, K, R> {
    /// New controller; `settings.n`/`k_max` are overwritten with `N`/`K`.
    pub fn new(mut settings: MpcSettings) -> Self {
        settings.n = N;
        settings.k_max = K;
        Self {
            settings,
            u: [[R::ZERO, R::from_f64(settings.m_max), R::ZERO]; N],
            udot: [[R::ZERO; 3]; N],
            basis: [[[R::ZERO; 3]; N]; K],
            initialized: false,
            t0: 0.0,
            t_last: 0.0,
            phase: 1,
            f_norm: R::ZERO,
            recoveries: 0,
            triggers: 0,
            last_reason: RecoveryReason::None,
            trigger_f_norm: R::ZERO,
            evals: 0,
            resolve: None,
            triggered_now: RecoveryReason::None,
            since_switch: u32::MAX,
        }
    }

    /// Current settings.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// Current solution `U` (`[m_x, v, rho]` per step).
    pub fn u(&self) -> &UVec<N, R> {
        &self.u
    }

    /// Overwrite `U` (tests, warm starts). `U'` is zeroed.
    pub fn set_u(&mut self, u: &UVec<N, R>) {
        self.u = *u;
        self.udot = [[R::ZERO; 3]; N];
    }

    /// `||F||` reported by the latest update.
    pub fn f_norm(&self) -> R {
        self.f_norm
    }

    /// Number of recoveries (re-solves of `F = 0`) since construction/reset.
    pub fn recovery_count(&self) -> u32 {
        self.recoveries
    }

    /// Number of recovery triggers (with [`RecoveryMode::Off`] they re-solve nothing).
    pub fn trigger_count(&self) -> u32 {
        self.triggers
    }

    /// `||F||` that fired the latest trigger (before any re-solve).
    pub fn trigger_f_norm(&self) -> R {
        self.trigger_f_norm
    }

    /// `F` evaluations of the latest update (<= [`MpcSettings::max_residual_evals`]).
    pub fn residual_evals(&self) -> usize {
        self.evals
    }

    /// True while a recovery is spread over updates (the command is `m_x = 0`).
    pub fn recovering(&self) -> bool {
        self.resolve.is_some()
    }

    /// The per-update budget in `F` evaluations actually enforced: the setting, but at
    /// least 4 (one GMRES iteration).
    pub fn budget(&self) -> usize {
        self.settings.max_residual_evals.max(4)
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
    pub fn q(&self) -> [R; 3] {
        if self.phase == 2 {
            self.settings.q2.map(R::from_f64)
        } else {
            self.settings.q1.map(R::from_f64)
        }
    }

    /// Horizon length `T(t)` for `t` seconds since start.
    pub fn horizon_s(&self, t: R) -> R {
        self.problem().horizon(t)
    }

    pub(super) fn problem(&self) -> Problem<R> {
        Problem::new(&self.settings, self.q())
    }

    pub(super) fn state(w: &[R; 3], b: &[R; 3]) -> [R; 6] {
        [w[0], w[1], w[2], b[0], b[1], b[2]]
    }

    /// Optimality residual `F(U, x, t)` (eq. 18) into `out`, current weights.
    pub fn residual(&self, u: &UVec<N, R>, w: &[R; 3], b: &[R; 3], t: R, out: &mut UVec<N, R>) {
        self.problem().residual(u, &Self::state(w, b), t, out);
    }

    /// The exact directional derivative `F'(U, x, t) (dU, dx, dt)` into `out` (what
    /// [`Jacobian::Analytic`](super::Jacobian::Analytic) uses), `x = [w; B]`, `dir = (dU,
    /// dx, dt)`, by the tangent-linear state/costate sweep (`mpc/tangent.rs`).
    pub fn residual_tangent(
        &self,
        u: &UVec<N, R>,
        x: &[R; 6],
        t: R,
        dir: (&UVec<N, R>, &[R; 6], R),
        out: &mut UVec<N, R>,
    ) {
        let p = self.problem();
        let mut traj = Trajectory::<N, R>::new();
        let mut f = [[R::ZERO; 3]; N];
        p.residual_keep(u, x, p.dtau::<N>(t), &mut f, &mut traj);
        let ddtau = p.dtau_rate::<N>(t) * dir.2;
        p.tangent(&traj, u, dir.0, dir.1, ddtau, out);
    }

    /// `||F(U, x, t)||` for the given `U`.
    pub fn residual_norm(&self, u: &UVec<N, R>, w: &[R; 3], b: &[R; 3], t: R) -> R {
        let mut f = [[R::ZERO; 3]; N];
        self.residual(u, w, b, t, &mut f);
        norm(f.as_flattened())
    }

    /// Discretised augmented cost; its gradient w.r.t. `U` is `dtau * F`.
    pub fn cost(&self, u: &UVec<N, R>, w: &[R; 3], b: &[R; 3], t: R) -> R {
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

    /// Output applying `u0` (`m_x = 0` while a recovery is in progress).
    fn output(&self, u0: [R; 3], switched: bool, recovered: bool, iters: usize) -> Output {
        let m_x = if self.resolve.is_some() {
            R::ZERO
        } else {
            u0[0]
        };
        Output {
            m_x_am2: sanitize_dipole(m_x.to_f64(), self.settings.m_max),
            v: if u0[1].is_finite() {
                u0[1].to_f64()
            } else {
                0.0
            },
            f_norm: self.f_norm.to_f64(),
            phase: self.phase,
            switched,
            recovered,
            gmres_iterations: iters.min(u8::MAX as usize) as u8,
            residual_evals: self.evals.min(u16::MAX as usize) as u16,
            trigger: self.triggered_now.code(),
            rejected: false,
        }
    }

    /// Start a recovery (or, with [`RecoveryMode::Off`], only count the trigger).
    fn trigger(&mut self, why: RecoveryReason) {
        self.triggers = self.triggers.saturating_add(1);
        self.last_reason = why;
        self.triggered_now = why;
        self.trigger_f_norm = self.f_norm;
        if self.settings.recovery == RecoveryMode::Resolve {
            self.recoveries = self.recoveries.saturating_add(1);
            self.resolve = Some(recovery::Resolve::new(&self.settings));
        }
    }

    fn rejected(&self) -> Output {
        // No F evaluation: `evals` was reset at the start of the update.
        Output {
            phase: if self.initialized { self.phase } else { 0 },
            f_norm: self.f_norm.to_f64(),
            ..Output::REJECTED
        }
    }
}

impl<const N: usize, const K: usize, R: Real> Default for Mpc<N, K, R> {
    fn default() -> Self {
        Self::new(MpcSettings::default())
    }
}

impl<const N: usize, const K: usize, R: Real> Controller for Mpc<N, K, R> {
    // Long: the update's steps 1-5 of the module documentation in order, with the budget
    // accounted across them.
    fn update(&mut self, m: &Measurement) -> Output {
        self.evals = 0;
        self.triggered_now = RecoveryReason::None;
        if !self.settings.limits.accepts(m) {
            return self.rejected();
        }
        let (w, b) = (
            &m.omega_rad_s.map(R::from_f64),
            &m.b_body_t.map(R::from_f64),
        );
        let wx_abs = m.omega_rad_s[0].abs();
        let budget = self.budget();
        if !self.initialized {
            self.t0 = m.t_s;
            self.t_last = m.t_s;
            self.phase = if wx_abs > self.settings.switch_threshold_rad_s {
                1
            } else {
                2
            };
            self.u = [[R::ZERO, R::from_f64(self.settings.m_max), R::ZERO]; N];
            // T(0) = 0: one scalar solve is the exact solution (eq. 21).
            self.f_norm = self.initial_solve(w, b);
            self.initialized = true;
            return self.output(self.u[0], false, false, 0);
        }
        let dt = m.t_s - self.t_last;
        if dt.is_nan() || dt <= 0.0 {
            return self.rejected();
        }
        self.t_last = m.t_s;
        let t = R::from_f64(m.t_s - self.t0);
        let switched = self.update_phase(wx_abs);
        self.since_switch = if switched {
            0
        } else {
            self.since_switch.saturating_add(1)
        };
        if self.resolve.is_some() {
            // A recovery in progress: spend this update's budget on it.
            self.f_norm = self.resolve_step(w, b, t, budget);
            let u0 = self.u[0];
            return self.output(u0, switched, true, 0);
        }
        if dt > self.settings.max_gap_s {
            self.f_norm = self.residual_norm_counted(w, b, t);
            self.trigger(RecoveryReason::Gap);
            if self.resolve.is_some() {
                self.f_norm = self.resolve_step(w, b, t, budget);
            }
            return self.output(self.u[0], switched, self.resolve.is_some(), 0);
        }
        let before = self.u[0];
        let (fnorm, iters) = self.continuation_step(w, b, t, R::from_f64(dt), false, budget - 3);
        self.f_norm = fnorm;
        let why = if !fnorm.is_finite() {
            Some(RecoveryReason::NonFinite)
        } else if fnorm > R::from_f64(self.settings.f_norm_bound)
            && self.since_switch > SWITCH_GRACE
        {
            // Not within SWITCH_GRACE updates of a weight switch: the new weights make F jump
            // there by design (paper Fig. 4) and the continuation (zeta dt = 1) removes the
            // jump in a few steps.
            Some(RecoveryReason::Residual)
        } else {
            self.check_u()
        };
        let mut recovered = false;
        if let Some(why) = why {
            self.trigger(why);
            if self.resolve.is_some() {
                recovered = true;
                // Whatever is left of the budget goes to the re-solve; `f_norm` stays the
                // value that fired the trigger.
                self.resolve_step(w, b, t, budget);
            }
        }
        let u0 = match self.settings.apply {
            ApplyInput::Updated => self.u[0],
            ApplyInput::Previous => before,
        };
        self.output(u0, switched, recovered, iters)
    }

    fn reset(&mut self) {
        *self = Self::new(self.settings);
    }
}
