//! Exact directional derivatives of the optimality residual ([`Jacobian::Analytic`]):
//! `F'(U, x0, dtau) (dU, dx0, ddtau)`, the tangent-linear model of the forward Euler state
//! recursion, the backward Euler costate recursion and `[dH/dm_x, dH/dv, C]` (eq. 18), by
//! the product rule on each polynomial term of `f`, `H_x` and `H_u` (written by hand: they
//! are a few bilinear terms each, and an automatic-differentiation crate would not be
//! `no_std` with fixed arrays).
//!
//! The primal sweep at `(U, x0, dtau)` is run once ([`Problem::residual_keep`], one `F`
//! evaluation that also gives `F`) and kept in a [`Trajectory`]; each directional derivative
//! is then one linear forward and one linear backward sweep along it
//! ([`Problem::tangent`]), with no step `h` and so no truncation or cancellation error: in
//! f32 a forward difference with `h = 1e-6` would be rounding noise.
//!
//! Both field models run on the 6-state recursion here (with [`FieldModel::Hold`] the field
//! rows of `f` and `H_x` are zero, so it is the 3-state problem of `residual_held` with the
//! field carried along).
//!
//! On x86_64 the predicted field's sweeps run in the vector form of `sweep4.rs` (the same
//! operations per value, laid out for SSE; [`Problem::residual_keep`] also lays the
//! trajectory out for it).
//!
//! [`Jacobian::Analytic`]: super::Jacobian::Analytic
//! [`FieldModel::Hold`]: super::FieldModel::Hold

use super::problem::Problem;
#[cfg(target_arch = "x86_64")]
use super::sweep4::Lanes;
use super::UVec;
use crate::linalg::vector::cross;
use crate::real::{lit, Real};

/// The primal trajectory of one `F` evaluation: state `x_i` and costate `lambda_{i+1}` of
/// every horizon step, and the step `dtau` (what the tangent sweep linearises around).
#[derive(Clone, Copy, Debug)]
pub(super) struct Trajectory<const N: usize, R> {
    pub(super) xs: [[R; 6]; N],
    pub(super) ls: [[R; 6]; N],
    pub(super) dtau: R,
    /// The trajectory laid out for the vector form of the sweeps (predicted field, x86_64:
    /// `sweep4.rs`).
    #[cfg(target_arch = "x86_64")]
    pub(super) lanes: Lanes<N, R>,
}

impl<const N: usize, R: Real> Trajectory<N, R> {
    /// An empty trajectory (to be filled by [`Problem::residual_keep`]).
    pub(super) fn new() -> Self {
        Self {
            xs: [[R::ZERO; 6]; N],
            ls: [[R::ZERO; 6]; N],
            dtau: R::ZERO,
            #[cfg(target_arch = "x86_64")]
            lanes: Lanes::new(),
        }
    }
}

/// `a + b` for 3-vectors.
#[inline(always)]
fn add3<R: Real>(a: [R; 3], b: [R; 3]) -> [R; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl<R: Real> Problem<R> {
    /// `d(dtau)/dt` at `t`: `Tf alpha exp(-alpha t) / N` (0 before the start, where the
    /// horizon is clamped at 0).
    pub(super) fn dtau_rate<const N: usize>(&self, t: R) -> R {
        if t < R::ZERO {
            return R::ZERO;
        }
        self.tf * self.alpha * (-self.alpha * t).exp() / R::from_usize(N)
    }

    /// `F(U, x0, dtau)` into `out` (the same recursion as `residual_predicted`), keeping
    /// the trajectory for [`Problem::tangent`]. One `F` evaluation.
    pub(super) fn residual_keep<const N: usize>(
        &self,
        u: &UVec<N, R>,
        x0: &[R; 6],
        dtau: R,
        out: &mut UVec<N, R>,
        traj: &mut Trajectory<N, R>,
    ) {
        traj.dtau = dtau;
        // The predicted field's trajectory also in the vector form's layout (`sweep4.rs`).
        #[cfg(target_arch = "x86_64")]
        let xn = if self.predict {
            self.forward_keep(u, x0, dtau, traj)
        } else {
            self.forward(u, x0, dtau, &mut traj.xs)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let xn = self.forward(u, x0, dtau, &mut traj.xs);
        let mut l = Self::terminal_costate(&xn);
        for i in (0..N).rev() {
            traj.ls[i] = l;
            out[i] = self.hu_c(&traj.xs[i], &u[i], &l);
            let g = self.hx(&traj.xs[i], &u[i], &l);
            #[cfg(target_arch = "x86_64")]
            if self.predict {
                traj.lanes.set_costate(i, &l, &g);
            }
            for k in 0..6 {
                l[k] += g[k] * dtau;
            }
        }
    }

    /// Directional derivative of `f(x, u)` along `(dx, du)`.
    #[inline(always)]
    pub(super) fn f_dot(&self, x: &[R; 6], u: &[R; 3], dx: &[R; 6], du: &[R; 3]) -> [R; 6] {
        let (w, b, mx) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]], u[0]);
        let (dw, db, dmx) = ([dx[0], dx[1], dx[2]], [dx[3], dx[4], dx[5]], du[0]);
        let (a, j) = (&self.a, &self.j);
        let mut d = [
            a[0] * (dw[1] * w[2] + w[1] * dw[2]),
            a[1] * (dw[2] * w[0] + w[2] * dw[0]) - (db[2] * mx + b[2] * dmx) / j[1],
            a[2] * (dw[0] * w[1] + w[0] * dw[1]) + (db[1] * mx + b[1] * dmx) / j[2],
            R::ZERO,
            R::ZERO,
            R::ZERO,
        ];
        if self.predict {
            // d(B x w) = dB x w + B x dw
            d[3..].copy_from_slice(&add3(cross(&db, &w), cross(&b, &dw)));
        }
        d
    }

    /// Directional derivative of `H_x(x, u, l)` along `(dx, du, dl)`.
    #[inline(always)]
    pub(super) fn hx_dot(
        &self,
        x: &[R; 6],
        u: &[R; 3],
        l: &[R; 6],
        dx: &[R; 6],
        du: &[R; 3],
        dl: &[R; 6],
    ) -> [R; 6] {
        let (w, dw) = ([x[0], x[1], x[2]], [dx[0], dx[1], dx[2]]);
        let (a, q, j) = (&self.a, &self.q, &self.j);
        let mut g = [
            q[0] * dw[0]
                + a[1] * (dl[1] * w[2] + l[1] * dw[2])
                + a[2] * (dl[2] * w[1] + l[2] * dw[1]),
            q[1] * dw[1]
                + a[0] * (dl[0] * w[2] + l[0] * dw[2])
                + a[2] * (dl[2] * w[0] + l[2] * dw[0]),
            q[2] * dw[2]
                + a[0] * (dl[0] * w[1] + l[0] * dw[1])
                + a[1] * (dl[1] * w[0] + l[1] * dw[0]),
            R::ZERO,
            R::ZERO,
            R::ZERO,
        ];
        if self.predict {
            let (b, db) = ([x[3], x[4], x[5]], [dx[3], dx[4], dx[5]]);
            let (lb, dlb) = ([l[3], l[4], l[5]], [dl[3], dl[4], dl[5]]);
            let (mx, dmx) = (u[0], du[0]);
            // H_w += lb x B, H_B = w x lb (+ the torque terms): bilinear, product rule.
            let gw = add3(cross(&dlb, &b), cross(&lb, &db));
            let gb = add3(cross(&dw, &lb), cross(&w, &dlb));
            for k in 0..3 {
                g[k] += gw[k];
            }
            g[3..].copy_from_slice(&gb);
            g[4] += (dl[2] * mx + l[2] * dmx) / j[2];
            g[5] -= (dl[1] * mx + l[1] * dmx) / j[1];
        }
        g
    }

    /// Directional derivative of `[dH/dm_x, dH/dv, C]` along `(dx, du, dl)`.
    #[inline(always)]
    fn hu_c_dot(
        &self,
        x: &[R; 6],
        u: &[R; 3],
        l: &[R; 6],
        dx: &[R; 6],
        du: &[R; 3],
        dl: &[R; 6],
    ) -> [R; 3] {
        let (mx, v, rho) = (u[0], u[1], u[2]);
        let (dmx, dv, drho) = (du[0], du[1], du[2]);
        let j = &self.j;
        // gain = -l_y B_z / J_y + l_z B_y / J_z
        let dgain = -(dl[1] * x[5] + l[1] * dx[5]) / j[1] + (dl[2] * x[4] + l[2] * dx[4]) / j[2];
        [
            self.r1 * dmx + lit!(2.0) * (drho * mx + rho * dmx) + dgain,
            lit!(2.0) * (drho * v + rho * dv),
            lit!(2.0) * (mx * dmx + v * dv),
        ]
    }

    /// `F'(U, x0, dtau) (du, dx0, ddtau)` into `out`, linearised around `traj` (filled by
    /// [`Problem::residual_keep`] at the same `U`): the tangent of the state recursion
    /// forward, of the costate recursion backward. Exact up to rounding.
    pub(super) fn tangent<const N: usize>(
        &self,
        traj: &Trajectory<N, R>,
        u: &UVec<N, R>,
        du: &UVec<N, R>,
        dx0: &[R; 6],
        ddtau: R,
        out: &mut UVec<N, R>,
    ) {
        self.tangents::<N, 1>(traj, u, [du], [*dx0], [ddtau], [out]);
    }

    /// [`Problem::tangent`] along `L` directions at once (lanes), one forward and one backward
    /// sweep for all: the lanes are independent chains, so their latencies overlap. Every lane
    /// computes exactly what `L = 1` computes (the same operations in the same order).
    #[inline(always)]
    pub(super) fn tangents<const N: usize, const L: usize>(
        &self,
        traj: &Trajectory<N, R>,
        u: &UVec<N, R>,
        du: [&UVec<N, R>; L],
        dx0: [[R; 6]; L],
        ddtau: [R; L],
        out: [&mut UVec<N, R>; L],
    ) {
        // The predicted field in the vector form on x86_64 (`sweep4.rs`); the crate's unit
        // tests keep this scalar form, their reference for the vector one.
        #[cfg(all(target_arch = "x86_64", not(test)))]
        if self.predict {
            return self.sweep4::<N, L>(traj, u, du, dx0, ddtau, out);
        }
        let dtau = traj.dtau;
        let mut dxs = [[[R::ZERO; 6]; L]; N];
        let mut dx = dx0;
        // dx_{i+1} = dx_i + f'(x_i, u_i)(dx_i, du_i) dtau + f(x_i, u_i) ddtau
        for i in 0..N {
            dxs[i] = dx;
            let x = &traj.xs[i];
            for k in 0..L {
                let d = self.f_dot(x, &u[i], &dx[k], &du[k][i]);
                if ddtau[k] != R::ZERO {
                    let f = self.f(x, &u[i]);
                    for c in 0..6 {
                        dx[k][c] += d[c] * dtau + f[c] * ddtau[k];
                    }
                } else {
                    for c in 0..6 {
                        dx[k][c] += d[c] * dtau;
                    }
                }
            }
        }
        // dl_N = [dw_N; 0]; dl_i = dl_{i+1} + H_x'(..)(dx_i, du_i, dl_{i+1}) dtau + H_x ddtau
        let mut dl = dx.map(|d| Self::terminal_costate(&d));
        for i in (0..N).rev() {
            let (x, l) = (&traj.xs[i], &traj.ls[i]);
            for k in 0..L {
                let (dxi, dui) = (&dxs[i][k], &du[k][i]);
                out[k][i] = self.hu_c_dot(x, &u[i], l, dxi, dui, &dl[k]);
                let g = self.hx_dot(x, &u[i], l, dxi, dui, &dl[k]);
                if ddtau[k] != R::ZERO {
                    let h = self.hx(x, &u[i], l);
                    for c in 0..6 {
                        dl[k][c] += g[c] * dtau + h[c] * ddtau[k];
                    }
                } else {
                    for c in 0..6 {
                        dl[k][c] += g[c] * dtau;
                    }
                }
            }
        }
    }
}
