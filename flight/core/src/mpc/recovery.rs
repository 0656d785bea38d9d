//! Recovery: when `U` is unusable (non-finite, `v <= 0`, out of bounds) re-solve `F = 0` at
//! the current sample, keeping `v > 0` (per-step projection sweeps, then Jacobian-free
//! Newton-GMRES with a line search). The same sweep gives the exact initial solution.

use super::problem::Problem;
use super::{Mpc, RecoveryReason, UVec};
use crate::linalg::{axpy, gmres, norm};

impl Problem {
    /// Exact per-step solve of `F_i = 0` for a given gain `g`, `v > 0`.
    ///
    /// With `m_x = m_max sin(th)`, `v = m_max cos(th)` the constraint holds
    /// identically, `rho = R2/(2v)` zeroes `dH/dv`, and `dH/dm_x` becomes
    /// `m_max sin(th)(R1 + R2/v) + g`, strictly increasing on
    /// `(-pi/2, pi/2)`, so bisection (fixed 64 steps) always converges.
    fn solve_step(&self, g: f64) -> [f64; 3] {
        let (mm, r1, r2) = (self.m_max, self.r1, self.r2);
        if !g.is_finite() {
            return [0.0, mm, r2 / (2.0 * mm)];
        }
        let half_pi = core::f64::consts::FRAC_PI_2;
        let (mut lo, mut hi) = (-half_pi, half_pi);
        for _ in 0..64 {
            let th = 0.5 * (lo + hi);
            let v = mm * libm::cos(th);
            if v <= 0.0 {
                break;
            }
            let phi = mm * libm::sin(th) * (r1 + r2 / v) + g;
            if phi > 0.0 {
                hi = th;
            } else {
                lo = th;
            }
        }
        let th = 0.5 * (lo + hi);
        let v = (mm * libm::cos(th)).max(f64::MIN_POSITIVE);
        [mm * libm::sin(th), v, r2 / (2.0 * v)]
    }

    /// Gauss-Seidel sweep: solve each step exactly with the costate frozen.
    /// At `T = 0` (all steps share `lambda = w`) this is the exact solution.
    fn project_steps<const N: usize>(&self, u: &mut UVec<N>, x0: &[f64; 6], t: f64) {
        let dtau = self.horizon(t) / N as f64;
        let mut xs = [[0.0; 6]; N];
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

impl<const N: usize, const K: usize> Mpc<N, K> {
    /// Classify `U`: `None` if usable, else why not (non-finite, `v <= 0`,
    /// out of bounds).
    pub fn check_u(&self) -> Option<RecoveryReason> {
        let s = &self.settings;
        let ub = s.u_bound_factor * s.m_max;
        if !self.u.iter().flatten().all(|v| v.is_finite()) {
            return Some(RecoveryReason::NonFinite);
        }
        if self.u.iter().any(|ui| ui[1] <= 0.0) {
            return Some(RecoveryReason::NegativeV);
        }
        if self
            .u
            .iter()
            .any(|ui| ui[0].abs() > ub || ui[1] > ub || ui[2].abs() > s.rho_bound)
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
    /// Newton-GMRES with backtracking. Counts one recovery. Returns `||F||`.
    pub fn recover(&mut self, w: &[f64; 3], b: &[f64; 3], t: f64) -> f64 {
        self.recover_because(w, b, t, RecoveryReason::Commanded)
    }

    pub(super) fn recover_because(
        &mut self,
        w: &[f64; 3],
        b: &[f64; 3],
        t: f64,
        why: RecoveryReason,
    ) -> f64 {
        self.recoveries = self.recoveries.saturating_add(1);
        self.last_reason = why;
        self.solve(w, b, t)
    }

    pub(super) fn solve(&mut self, w: &[f64; 3], b: &[f64; 3], t: f64) -> f64 {
        let p = self.problem();
        let s = self.settings;
        let x = Self::state(w, b);
        for ui in self.u.iter_mut() {
            if !ui.iter().all(|v| v.is_finite()) {
                *ui = [0.0, s.m_max, s.r2 / (2.0 * s.m_max)];
            }
            ui[0] = ui[0].max(-s.m_max).min(s.m_max);
        }
        for _ in 0..s.recovery_sweeps.max(1) {
            p.project_steps(&mut self.u, &x, t);
        }
        let mut f = [[0.0; 3]; N];
        p.residual(&self.u, &x, t, &mut f);
        let mut fnorm = norm(f.as_flattened());
        let h = s.h;
        for _ in 0..s.recovery_newton_iters {
            if fnorm.is_nan() || fnorm <= 1e-10 {
                break;
            }
            let u = self.u;
            let f0 = f;
            let apply = |v: &UVec<N>, out: &mut UVec<N>| {
                let mut up = u;
                axpy(up.as_flattened_mut(), h, v.as_flattened());
                p.residual(&up, &x, t, out);
                for (o, c) in out.as_flattened_mut().iter_mut().zip(f0.as_flattened()) {
                    *o = (*o - c) / h;
                }
            };
            let mut rhs = f0;
            for r in rhs.as_flattened_mut() {
                *r = -*r;
            }
            let mut d = [[0.0; 3]; N];
            for _ in 0..s.recovery_gmres_restarts.max(1) {
                gmres::<N, K>(apply, &rhs, &mut d, &mut self.basis, K);
            }
            let mut step = 1.0;
            let mut accepted = false;
            for _ in 0..12 {
                let mut ut = u;
                axpy(ut.as_flattened_mut(), step, d.as_flattened());
                if ut.iter().all(|ui| ui[1] > 0.0) {
                    let mut ft = [[0.0; 3]; N];
                    p.residual(&ut, &x, t, &mut ft);
                    let n = norm(ft.as_flattened());
                    if n.is_finite() && n < fnorm {
                        self.u = ut;
                        f = ft;
                        fnorm = n;
                        accepted = true;
                        break;
                    }
                }
                step *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        self.udot = [[0.0; 3]; N];
        fnorm
    }
}
