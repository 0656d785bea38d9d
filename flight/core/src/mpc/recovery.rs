//! Recovery: when `U` is unusable (non-finite, `v <= 0`, out of bounds) re-solve `F = 0` at
//! the current sample, keeping `v > 0` (per-step projection sweeps, then Jacobian-free
//! Newton-GMRES with a line search). The same sweep gives the exact initial solution.
//!
//! Inside [`Controller::update`](crate::Controller::update) the re-solve is a state machine
//! ([`Resolve`]) that spends at most the update's budget of `F` evaluations
//! ([`MpcSettings::max_residual_evals`](super::MpcSettings::max_residual_evals)) and goes on
//! at the next update, each at its own sample; meanwhile the command is `m_x = 0` and
//! `Output::recovered` is set. [`Mpc::recover`] is the unbounded, synchronous re-solve
//! (ground command, tests, benches).

use super::problem::Problem;
use super::tangent::Trajectory;
use super::{Jacobian, Mpc, MpcSettings, RecoveryReason, UVec, SWEEP_EVALS};
use crate::linalg::gmres::gmres;
use crate::linalg::vector::{axpy, norm};
use crate::real::{lit, Real};

impl<R: Real> Problem<R> {
    /// Exact per-step solve of `F_i = 0` for a given gain `g`, `v > 0`.
    ///
    /// With `v = sqrt(m_max^2 - m_x^2)` the constraint holds identically, `rho = R2/(2v)`
    /// zeroes `dH/dv`, and `dH/dm_x` becomes `m_x (R1 + R2/v) + g`, strictly increasing on
    /// `(-m_max, m_max)`, so bisection on `m_x` (fixed 64 steps, one `sqrt` each: cheap in
    /// software R, unlike `sin`/`cos`) always converges.
    fn solve_step(&self, g: R) -> [R; 3] {
        let (mm, r1, r2) = (self.m_max, self.r1, self.r2);
        if !g.is_finite() {
            return [R::ZERO, mm, r2 / (lit!(2.0) * mm)];
        }
        let (mut lo, mut hi) = (-mm, mm);
        for _ in 0..64 {
            let mx = lit!(0.5) * (lo + hi);
            let v = (mm * mm - mx * mx).sqrt();
            if v <= R::ZERO {
                break;
            }
            if mx * (r1 + r2 / v) + g > R::ZERO {
                hi = mx;
            } else {
                lo = mx;
            }
        }
        let mx = lit!(0.5) * (lo + hi);
        let v = (mm * mm - mx * mx).sqrt().max(R::V_MIN);
        [mx, v, r2 / (lit!(2.0) * v)]
    }

    /// Gauss-Seidel sweep: solve each step exactly with the costate frozen.
    /// At `T = 0` (all steps share `lambda = w`) this is the exact solution.
    fn project_steps<const N: usize>(&self, u: &mut UVec<N, R>, x0: &[R; 6], t: R) {
        let dtau = self.horizon(t) / R::from_usize(N);
        let mut xs = [[R::ZERO; 6]; N];
        let xn = self.forward(u, x0, dtau, &mut xs);
        let mut l = Self::terminal_costate(&xn);
        for i in (0..N).rev() {
            u[i] = self.solve_step(self.gain(&xs[i], &l));
            let g = self.hx(&xs[i], &u[i], &l);
            for k in 0..6 {
                l[k] += g[k] * dtau;
            }
        }
    }
}

/// One line-search trial `U + step d`: `None` if it leaves `v > 0` (no `F` evaluated), else
/// the trial `U`, its `F` and `||F||` (one evaluation).
fn trial_step<R: Real, const N: usize>(
    p: &Problem<R>,
    x: &[R; 6],
    t: R,
    u: &UVec<N, R>,
    d: &UVec<N, R>,
    step: R,
) -> Option<(UVec<N, R>, UVec<N, R>, R)> {
    let mut ut = *u;
    axpy(ut.as_flattened_mut(), step, d.as_flattened());
    if !ut.iter().all(|ui| ui[1] > R::ZERO) {
        return None;
    }
    let mut ft = [[R::ZERO; 3]; N];
    p.residual(&ut, x, t, &mut ft);
    let n = norm(ft.as_flattened());
    Some((ut, ft, n))
}

/// Progress of a recovery spread over updates.
#[derive(Clone, Copy, Debug)]
pub(super) struct Resolve<R> {
    /// Projection sweeps still to do.
    sweeps_left: usize,
    /// Newton iterations still allowed.
    newton_left: usize,
    /// `U` sanitised already.
    started: bool,
    /// First line-search step of the next Newton iteration: a line search cut short by the
    /// budget goes on at the next update from where it stopped (halved `tried` times).
    step: R,
}

impl<R: Real> Resolve<R> {
    pub(super) fn new(s: &MpcSettings) -> Self {
        Self {
            // A sweep that does not fit the budget is skipped (Newton from the sanitised U).
            sweeps_left: if SWEEP_EVALS <= s.max_residual_evals {
                s.recovery_sweeps.max(1)
            } else {
                0
            },
            newton_left: s.recovery_newton_iters,
            started: false,
            step: R::ONE,
        }
    }
}

/// A recovery ends once `||F||` is this small (or the Newton iterations are used up).
#[inline(always)]
fn resolve_done<R: Real>() -> R {
    lit!(1e-6)
}
/// Line-search trials per Newton iteration and update (at most).
const LINE_SEARCH: usize = 12;
/// Smallest line-search step (12 halvings, as in [`Mpc::recover`]).
#[inline(always)]
fn min_step<R: Real>() -> R {
    R::lit(1.0 / 4096.0, 1.0 / 4096.0)
}

impl<const N: usize, const K: usize, R: Real> Mpc<N, K, R> {
    /// `||F(U, x, t)||` of the current `U`, counted in the update's budget.
    pub(super) fn residual_norm_counted(&mut self, w: &[R; 3], b: &[R; 3], t: R) -> R {
        self.evals += 1;
        let u = self.u;
        self.residual_norm(&u, w, b, t)
    }

    /// First update (`T = 0`): every step sees `x_0` and `lambda = [w; 0]`, so one scalar
    /// solve copied to all steps is the exact solution (what a projection sweep computes,
    /// at the cost of one step). Costs 2 `F` evaluations' worth (the solve, then `||F||`).
    pub(super) fn initial_solve(&mut self, w: &[R; 3], b: &[R; 3]) -> R {
        let p = self.problem();
        let x = Self::state(w, b);
        let u0 = p.solve_step(p.gain(&x, &Problem::terminal_costate(&x)));
        self.u = [u0; N];
        self.evals += 1;
        self.udot = [[R::ZERO; 3]; N];
        self.residual_norm_counted(w, b, R::ZERO)
    }

    /// Advance the recovery in progress by at most `budget` `F` evaluations in total for
    /// this update (those already spent included). Returns the latest `||F||` computed (or
    /// `self.f_norm` if none). Ends the recovery when done.
    // Long: one bounded step of the re-solve (projection sweeps, then Newton-GMRES with its
    // line search), whose budget accounting must stay in one place.
    pub(super) fn resolve_step(&mut self, w: &[R; 3], b: &[R; 3], t: R, budget: usize) -> R {
        let Some(mut r) = self.resolve else {
            return self.f_norm;
        };
        let p = self.problem();
        let s = self.settings;
        let x = Self::state(w, b);
        if !r.started {
            self.sanitise_u();
            r.started = true;
        }
        while r.sweeps_left > 0 && self.evals + SWEEP_EVALS <= budget {
            p.project_steps(&mut self.u, &x, t);
            self.evals += SWEEP_EVALS;
            r.sweeps_left -= 1;
        }
        let mut fnorm = self.f_norm;
        let restarts = s.recovery_gmres_restarts.max(1);
        // One Newton iteration needs F, restarts x (kr + 1) GMRES evaluations and >= 1 trial;
        // kr <= K GMRES iterations so that it fits the budget.
        // Analytic Jacobians re-run the primal sweep at U first (one evaluation more).
        let extra = self.newton_extra_evals();
        let kr = K
            .min((budget.saturating_sub(2 + extra) / restarts).saturating_sub(1))
            .max(1);
        let newton_cost = 1 + extra + restarts * (kr + 1) + 1;
        let mut done = false;
        if r.sweeps_left == 0 && self.evals + newton_cost <= budget {
            let mut f = [[R::ZERO; 3]; N];
            p.residual(&self.u, &x, t, &mut f);
            self.evals += 1;
            fnorm = norm(f.as_flattened());
            loop {
                if fnorm.is_nan() || fnorm <= resolve_done() || r.newton_left == 0 {
                    done = true;
                    break;
                }
                if self.evals + newton_cost - 1 > budget {
                    break;
                }
                let u = self.u;
                let (d, evals) = self.newton_direction(&p, &x, t, &f, restarts, kr);
                self.evals += evals;
                let mut step = r.step;
                let mut accepted = false;
                let trials = LINE_SEARCH.min(budget - self.evals);
                for _ in 0..trials {
                    if step < min_step() {
                        break;
                    }
                    if let Some((ut, ft, n)) = trial_step(&p, &x, t, &u, &d, step) {
                        self.evals += 1;
                        if n.is_finite() && n < fnorm {
                            (self.u, f, fnorm, accepted) = (ut, ft, n, true);
                            break;
                        }
                    }
                    step *= lit!(0.5);
                }
                if accepted {
                    r.newton_left -= 1;
                    r.step = R::ONE;
                } else if step < min_step() {
                    // The whole line search failed: F cannot decrease along this direction.
                    done = true;
                    break;
                } else {
                    // Cut short by the budget: the next update goes on from `step`.
                    r.step = step;
                    break;
                }
            }
        }
        if done && self.u.iter().all(|ui| ui[1] > R::ZERO) {
            self.resolve = None;
            self.udot = [[R::ZERO; 3]; N];
        } else if done {
            // Cannot happen (sweeps and line search keep v > 0); start over if it does.
            self.resolve = Some(Resolve::new(&s));
        } else {
            self.resolve = Some(r);
        }
        fnorm
    }

    /// Replace non-finite horizon steps by `[0, m_max, R2 / (2 m_max)]` and clip `m_x` into
    /// `[-m_max, m_max]`: the start of every re-solve.
    fn sanitise_u(&mut self) {
        let (m_max, r2) = (
            R::from_f64(self.settings.m_max),
            R::from_f64(self.settings.r2),
        );
        for ui in self.u.iter_mut() {
            if !ui.iter().all(|v| v.is_finite()) {
                *ui = [R::ZERO, m_max, r2 / (lit!(2.0) * m_max)];
            }
            ui[0] = ui[0].max(-m_max).min(m_max);
        }
    }

    /// `F` evaluations a Newton direction costs besides its GMRES products: 1 with
    /// [`Jacobian::Analytic`] (the trajectory at `U`), 0 with differences.
    fn newton_extra_evals(&self) -> usize {
        usize::from(self.settings.jacobian == Jacobian::Analytic)
    }

    /// Newton direction `d` with `J d = -F(U)` by `restarts` runs of `kr`-step matrix-free
    /// GMRES (forward differences of `F` with step `h` around the current `U`, whose residual
    /// is `f0`, or with [`Jacobian::Analytic`] exact products along the trajectory of `F(U)`).
    /// Returns `d` and the `F` evaluations spent.
    fn newton_direction(
        &mut self,
        p: &Problem<R>,
        x: &[R; 6],
        t: R,
        f0: &UVec<N, R>,
        restarts: usize,
        kr: usize,
    ) -> (UVec<N, R>, usize) {
        let (u, h) = (self.u, R::from_f64(self.settings.h));
        let mut rhs = *f0;
        for v in rhs.as_flattened_mut() {
            *v = -*v;
        }
        let mut d = [[R::ZERO; 3]; N];
        if self.settings.jacobian == Jacobian::Analytic {
            let mut traj = Trajectory::<N, R>::new();
            let mut f = [[R::ZERO; 3]; N];
            p.residual_keep(&u, x, p.dtau::<N>(t), &mut f, &mut traj);
            let mut evals = 1;
            let mut apply = |v: &UVec<N, R>, out: &mut UVec<N, R>| {
                evals += 1;
                p.tangent(&traj, &u, v, &[R::ZERO; 6], R::ZERO, out);
            };
            for _ in 0..restarts {
                gmres::<R, N, K>(&mut apply, &rhs, &mut d, &mut self.basis, kr);
            }
            return (d, evals);
        }
        let mut evals = 0;
        let mut apply = |v: &UVec<N, R>, out: &mut UVec<N, R>| {
            evals += 1;
            let mut up = u;
            axpy(up.as_flattened_mut(), h, v.as_flattened());
            p.residual(&up, x, t, out);
            for (o, &c) in out.as_flattened_mut().iter_mut().zip(f0.as_flattened()) {
                *o = (*o - c) / h;
            }
        };
        for _ in 0..restarts {
            gmres::<R, N, K>(&mut apply, &rhs, &mut d, &mut self.basis, kr);
        }
        (d, evals)
    }

    /// Classify `U`: `None` if usable, else why not (non-finite, `v <= 0`,
    /// out of bounds).
    pub fn check_u(&self) -> Option<RecoveryReason> {
        let s = &self.settings;
        let ub = R::from_f64(s.u_bound_factor * s.m_max);
        let rho_bound = R::from_f64(s.rho_bound);
        if !self.u.iter().flatten().all(|v| v.is_finite()) {
            return Some(RecoveryReason::NonFinite);
        }
        if self.u.iter().any(|ui| ui[1] <= R::ZERO) {
            return Some(RecoveryReason::NegativeV);
        }
        if self
            .u
            .iter()
            .any(|ui| ui[0].abs() > ub || ui[1] > ub || ui[2].abs() > rho_bound)
        {
            return Some(RecoveryReason::OutOfBounds);
        }
        None
    }

    /// Why the latest recovery happened.
    pub fn last_recovery_reason(&self) -> RecoveryReason {
        self.last_reason
    }

    /// Re-solve `F(U, x, t) = 0` from the current state, keeping `v > 0`:
    /// sanitise `U`, per-step projection sweeps, then Jacobian-free
    /// Newton-GMRES with backtracking, all at once: **not bounded** by
    /// [`MpcSettings::max_residual_evals`] (a ground command, tests and benches; `update`
    /// spreads its recoveries instead). Counts one recovery. Returns `||F||`.
    pub fn recover(&mut self, w: &[R; 3], b: &[R; 3], t: R) -> R {
        self.recover_because(w, b, t, RecoveryReason::Commanded)
    }

    pub(super) fn recover_because(
        &mut self,
        w: &[R; 3],
        b: &[R; 3],
        t: R,
        why: RecoveryReason,
    ) -> R {
        self.recoveries = self.recoveries.saturating_add(1);
        self.last_reason = why;
        self.resolve = None;
        self.solve(w, b, t)
    }

    pub(super) fn solve(&mut self, w: &[R; 3], b: &[R; 3], t: R) -> R {
        let p = self.problem();
        let s = self.settings;
        let x = Self::state(w, b);
        self.sanitise_u();
        for _ in 0..s.recovery_sweeps.max(1) {
            p.project_steps(&mut self.u, &x, t);
        }
        let mut f = [[R::ZERO; 3]; N];
        p.residual(&self.u, &x, t, &mut f);
        let mut fnorm = norm(f.as_flattened());
        for _ in 0..s.recovery_newton_iters {
            if fnorm.is_nan() || fnorm <= lit!(1e-10) {
                break;
            }
            let u = self.u;
            let restarts = s.recovery_gmres_restarts.max(1);
            let (d, _) = self.newton_direction(&p, &x, t, &f, restarts, K);
            let mut step = R::ONE;
            let mut accepted = false;
            for _ in 0..12 {
                if let Some((ut, ft, n)) = trial_step(&p, &x, t, &u, &d, step) {
                    if n.is_finite() && n < fnorm {
                        (self.u, f, fnorm, accepted) = (ut, ft, n, true);
                        break;
                    }
                }
                step *= lit!(0.5);
            }
            if !accepted {
                break;
            }
        }
        self.udot = [[R::ZERO; 3]; N];
        fnorm
    }
}
