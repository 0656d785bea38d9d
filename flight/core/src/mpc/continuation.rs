//! The C/GMRES continuation step: `U' = -F_U^{-1} (zeta F + F_x x' + F_t)` by forward
//! differences and GMRES, then `U += U' dt` (paper eq. 20-23).

use super::{Mpc, UVec};
use crate::linalg::{axpy, gmres, norm};

impl<const N: usize, const K: usize> Mpc<N, K> {
    /// One continuation step (eq. 20-23) at state `(w, b)` and horizon time
    /// `t`, then `U += U' dt`. With `frozen` the state and time are treated
    /// as constant (drops the `F_x x'` and `F_t` terms), for analysis.
    /// At most `max_iters` (and `K`) GMRES iterations: the step evaluates `F` at most
    /// `min(K, max_iters) + 3` times (added to [`Mpc::residual_evals`]).
    /// Returns `(||F|| before the step, GMRES iterations)`.
    pub fn continuation_step(
        &mut self,
        w: &[f64; 3],
        b: &[f64; 3],
        t: f64,
        dt: f64,
        frozen: bool,
        max_iters: usize,
    ) -> (f64, usize) {
        let p = self.problem();
        let s = &self.settings;
        let (h, zeta) = (s.h, s.zeta);
        let x = Self::state(w, b);
        let mut f0 = [[0.0; 3]; N];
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
            let mut fxt = [[0.0; 3]; N];
            p.residual(&self.u, &x1, t + h, &mut fxt);
            evals += 1;
            (x1, t + h, fxt)
        };
        // b = -zeta F - (F(U, x+h x', t+h) - F(U, x, t)) / h
        let mut rhs = [[0.0; 3]; N];
        for ((r, a), c) in rhs
            .as_flattened_mut()
            .iter_mut()
            .zip(f0.as_flattened())
            .zip(fxt.as_flattened())
        {
            *r = -zeta * a - (c - a) / h;
        }
        let u = self.u;
        let apply = |v: &UVec<N>, out: &mut UVec<N>| {
            evals += 1;
            let mut up = u;
            axpy(up.as_flattened_mut(), h, v.as_flattened());
            p.residual(&up, &x1, t1, out);
            for (o, c) in out.as_flattened_mut().iter_mut().zip(fxt.as_flattened()) {
                *o = (*o - c) / h;
            }
        };
        let mut udot = self.udot;
        let (it, _) = gmres::<N, K>(apply, &rhs, &mut udot, &mut self.basis, max_iters);
        self.evals += evals;
        if udot.as_flattened().iter().all(|v| v.is_finite()) {
            self.udot = udot;
            axpy(self.u.as_flattened_mut(), dt, self.udot.as_flattened());
        } else {
            self.udot = [[0.0; 3]; N];
        }
        (fnorm, it)
    }
}
