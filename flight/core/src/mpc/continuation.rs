//! The C/GMRES continuation step: `U' = -F_U^{-1} (zeta F + F_x x' + F_t)` by forward
//! differences and GMRES, then `U += U' dt` (paper eq. 20-23).

use super::problem::Problem;
use super::tangent::Trajectory;
use super::{Jacobian, Mpc, UVec};
use crate::linalg::gmres::{gmres, gmres_from};
use crate::linalg::vector::{axpy, norm};
use crate::Real;

impl<const N: usize, const K: usize, R: Real> Mpc<N, K, R> {
    /// One continuation step (eq. 20-23) at state `(w, b)` and horizon time
    /// `t`, then `U += U' dt`. With `frozen` the state and time are treated
    /// as constant (drops the `F_x x'` and `F_t` terms), for analysis.
    /// At most `max_iters` (and `K`) GMRES iterations: the step evaluates `F` at most
    /// `min(K, max_iters) + 3` times (added to [`Mpc::residual_evals`]).
    /// Returns `(||F|| before the step, GMRES iterations)`.
    pub fn continuation_step(
        &mut self,
        w: &[R; 3],
        b: &[R; 3],
        t: R,
        dt: R,
        frozen: bool,
        max_iters: usize,
    ) -> (R, usize) {
        let p = self.problem();
        if self.settings.jacobian == Jacobian::Analytic {
            return self.continuation_step_analytic(&p, w, b, t, dt, frozen, max_iters);
        }
        if p.held() && !frozen {
            return self.continuation_step_held(&p, w, b, t, dt, max_iters);
        }
        let s = &self.settings;
        let (h, zeta) = (R::from_f64(s.h), R::from_f64(s.zeta));
        let x = Self::state(w, b);
        let mut f0 = [[R::ZERO; 3]; N];
        p.residual(&self.u, &x, t, &mut f0);
        let mut evals = 1;
        let fnorm = norm(f0.as_flattened());
        let (x1, t1, fxt) = if frozen {
            (x, t, f0)
        } else {
            let xd = p.f(&x, &self.u[0]);
            let mut x1 = x;
            for k in 0..6 {
                x1[k] += h * xd[k];
            }
            let mut fxt = [[R::ZERO; 3]; N];
            p.residual(&self.u, &x1, t + h, &mut fxt);
            evals += 1;
            (x1, t + h, fxt)
        };
        // b = -zeta F - (F(U, x+h x', t+h) - F(U, x, t)) / h
        let mut rhs = [[R::ZERO; 3]; N];
        for ((r, &a), &c) in rhs
            .as_flattened_mut()
            .iter_mut()
            .zip(f0.as_flattened())
            .zip(fxt.as_flattened())
        {
            *r = -zeta * a - (c - a) / h;
        }
        let u = self.u;
        let apply = |v: &UVec<N, R>, out: &mut UVec<N, R>| {
            evals += 1;
            let mut up = u;
            axpy(up.as_flattened_mut(), h, v.as_flattened());
            p.residual(&up, &x1, t1, out);
            for (o, &c) in out.as_flattened_mut().iter_mut().zip(fxt.as_flattened()) {
                *o = (*o - c) / h;
            }
        };
        let mut udot = self.udot;
        let (it, _) = gmres::<R, N, K>(apply, &rhs, &mut udot, &mut self.basis, max_iters);
        self.evals += evals;
        self.advance(udot, dt);
        (fnorm, it)
    }

    /// [`Mpc::continuation_step`] for the held field (3-state `F`, [`Problem::residual_held`]),
    /// the same algorithm with the per-update constants computed once (`dtau` at `t` and
    /// `t + h`, the input gains `B/J`) and the three evaluations that do not depend on GMRES
    /// (`F(U, x, t)`, `F(U, x + h x', t + h)`, `F(U + h U', x + h x', t + h)`, the last
    /// GMRES's first product) run as lanes of one sweep.
    fn continuation_step_held(
        &mut self,
        p: &Problem<R>,
        w: &[R; 3],
        b: &[R; 3],
        t: R,
        dt: R,
        max_iters: usize,
    ) -> (R, usize) {
        let s = &self.settings;
        let (h, zeta) = (R::from_f64(s.h), R::from_f64(s.zeta));
        let c = p.held_gains(b);
        let (dt0, dt1) = p.dtau_pair::<N>(t, h);
        let xd = p.f_held(w, self.u[0][0], &c);
        let w1 = [w[0] + h * xd[0], w[1] + h * xd[1], w[2] + h * xd[2]];
        let u = self.u;
        let mut udot = self.udot;
        let mut up = u;
        axpy(up.as_flattened_mut(), h, udot.as_flattened());
        let (mut f0, mut fxt, mut ax) = ([[R::ZERO; 3]; N], [[R::ZERO; 3]; N], [[R::ZERO; 3]; N]);
        p.residual_held::<N, 3>(
            [&u, &u, &up],
            [*w, w1, w1],
            [dt0, dt1, dt1],
            &c,
            [&mut f0, &mut fxt, &mut ax],
        );
        let mut evals = 3;
        let fnorm = norm(f0.as_flattened());
        // The system of the generic step, both sides times h (same solution, no divisions):
        // h b = -zeta h F - (F(U, x+h x', t+h) - F(U, x, t)); h A v = F(U + h v, x+h x', t+h)
        // - F(U, x+h x', t+h).
        let mzh = -zeta * h;
        let mut rhs = [[R::ZERO; 3]; N];
        for (((r, &a), &c1), d) in rhs
            .as_flattened_mut()
            .iter_mut()
            .zip(f0.as_flattened())
            .zip(fxt.as_flattened())
            .zip(ax.as_flattened_mut())
        {
            *r = mzh * a - (c1 - a);
            *d -= c1;
        }
        let apply = |v: &UVec<N, R>, out: &mut UVec<N, R>| {
            evals += 1;
            let mut up = u;
            axpy(up.as_flattened_mut(), h, v.as_flattened());
            p.residual_held::<N, 1>([&up], [w1], [dt1], &c, [out]);
            for (o, &c) in out.as_flattened_mut().iter_mut().zip(fxt.as_flattened()) {
                *o -= c;
            }
        };
        let (it, _) =
            gmres_from::<R, N, K>(apply, &rhs, &ax, &mut udot, &mut self.basis, max_iters);
        self.evals += evals;
        self.advance(udot, dt);
        (fnorm, it)
    }

    /// [`Mpc::continuation_step`] with [`Jacobian::Analytic`]: the exact system of eq. 22,
    /// `F_U U' = -zeta F - F_x x' - F_t`, all at `(U, x, t)`, its products by
    /// [`Problem::tangent`] along the trajectory of `F(U, x, t)`. The same evaluation count
    /// as the difference form (`F`, the right-hand side, GMRES's first product, one per
    /// iteration; each tangent sweep counted as one evaluation).
    #[allow(clippy::too_many_arguments)]
    fn continuation_step_analytic(
        &mut self,
        p: &Problem<R>,
        w: &[R; 3],
        b: &[R; 3],
        t: R,
        dt: R,
        frozen: bool,
        max_iters: usize,
    ) -> (R, usize) {
        let zeta = R::from_f64(self.settings.zeta);
        let x = Self::state(w, b);
        let mut traj = Trajectory::<N, R>::new();
        let mut f0 = [[R::ZERO; 3]; N];
        p.residual_keep(&self.u, &x, p.dtau::<N>(t), &mut f0, &mut traj);
        let mut evals = 1;
        let fnorm = norm(f0.as_flattened());
        let u = self.u;
        let mut udot = self.udot;
        let mut rhs = [[R::ZERO; 3]; N];
        // GMRES's first product A U' (warm start) is independent of the right-hand side's
        // F_x x' + F_t: both run as lanes of one tangent sweep (the same values as two sweeps).
        let mut ax = [[R::ZERO; 3]; N];
        if frozen {
            p.tangent(&traj, &u, &udot, &[R::ZERO; 6], R::ZERO, &mut ax);
            for (r, &a) in rhs.as_flattened_mut().iter_mut().zip(f0.as_flattened()) {
                *r = -zeta * a;
            }
        } else {
            // F_x x' + F_t: the direction (dU, dx, ddtau) = (0, f(x, u_0), dtau'(t)).
            let xd = p.f(&x, &u[0]);
            let zero = [[R::ZERO; 3]; N];
            let mut fxt = [[R::ZERO; 3]; N];
            p.tangents::<N, 2>(
                &traj,
                &u,
                [&zero, &udot],
                [xd, [R::ZERO; 6]],
                [p.dtau_rate::<N>(t), R::ZERO],
                [&mut fxt, &mut ax],
            );
            evals += 1;
            for ((r, &a), &c) in rhs
                .as_flattened_mut()
                .iter_mut()
                .zip(f0.as_flattened())
                .zip(fxt.as_flattened())
            {
                *r = -zeta * a - c;
            }
        }
        evals += 1;
        let apply = |v: &UVec<N, R>, out: &mut UVec<N, R>| {
            evals += 1;
            p.tangent(&traj, &u, v, &[R::ZERO; 6], R::ZERO, out);
        };
        let (it, _) =
            gmres_from::<R, N, K>(apply, &rhs, &ax, &mut udot, &mut self.basis, max_iters);
        self.evals += evals;
        self.advance(udot, dt);
        (fnorm, it)
    }

    /// `U += dt U'` with the new `U'`, or `U'` reset to 0 (and `U` kept) if it is not finite.
    #[inline]
    fn advance(&mut self, udot: UVec<N, R>, dt: R) {
        if udot.as_flattened().iter().all(|v| v.is_finite()) {
            self.udot = udot;
            axpy(self.u.as_flattened_mut(), dt, self.udot.as_flattened());
        } else {
            self.udot = [[R::ZERO; 3]; N];
        }
    }
}
