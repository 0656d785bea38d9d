//! The discretised optimal control problem: model `f`, costate recursion (`dH/dx`),
//! optimality residual `F(U, x, t)` (eq. 18) and the augmented cost it is the gradient of.

use super::{FieldModel, MpcSettings, UVec};
use crate::linalg::vector::cross;
use crate::real::{lit, Real};

/// Snapshot of everything `F` depends on besides `U`, `x`, `t`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Problem<R> {
    pub(super) j: [R; 3],
    pub(super) a: [R; 3],
    pub(super) q: [R; 3],
    pub(super) r1: R,
    pub(super) r2: R,
    pub(super) m_max: R,
    pub(super) predict: bool,
    pub(super) tf: R,
    pub(super) alpha: R,
}

impl<R: Real> Problem<R> {
    pub(super) fn new(s: &MpcSettings, q: [R; 3]) -> Self {
        let j = s.inertia.map(R::from_f64);
        Self {
            j,
            a: [
                (j[1] - j[2]) / j[0],
                (j[2] - j[0]) / j[1],
                (j[0] - j[1]) / j[2],
            ],
            q,
            r1: R::from_f64(s.r1),
            r2: R::from_f64(s.r2),
            m_max: R::from_f64(s.m_max),
            predict: s.field_model == FieldModel::Predict,
            tf: R::from_f64(s.tf_s),
            alpha: R::from_f64(s.alpha),
        }
    }

    /// True with [`FieldModel::Hold`]: `F` takes the 3-state path ([`Problem::residual_held`]).
    pub(super) fn held(&self) -> bool {
        !self.predict
    }

    pub(super) fn horizon(&self, t: R) -> R {
        self.tf * (R::ONE - (-self.alpha * t.max(R::ZERO)).exp())
    }

    /// Horizon step `dtau = T(t) / N`.
    pub(super) fn dtau<const N: usize>(&self, t: R) -> R {
        self.horizon(t) / R::from_usize(N)
    }

    /// `(dtau(t), dtau(t + h))` with one `exp`: `exp(-alpha (t + h)) = exp(-alpha t)
    /// exp(-alpha h)`, the second factor from its Taylor series when `alpha h < 1e-4`
    /// (truncation below 5e-18, under the rounding of the product).
    pub(super) fn dtau_pair<const N: usize>(&self, t: R, h: R) -> (R, R) {
        let x = self.alpha * h;
        if !(t >= R::ZERO && (R::ZERO..lit!(1e-4)).contains(&x)) {
            return (self.dtau::<N>(t), self.dtau::<N>(t + h));
        }
        let e = (-self.alpha * t).exp();
        let eh = R::ONE - x * (R::ONE - x * (lit!(0.5) - x / lit!(6.0)));
        let n = R::from_usize(N);
        (self.tf * (R::ONE - e) / n, self.tf * (R::ONE - e * eh) / n)
    }

    /// The held field's input gains `[B_z / J_y, B_y / J_z]` (constant over the horizon).
    pub(super) fn held_gains(&self, b: &[R; 3]) -> [R; 2] {
        [b[2] / self.j[1], b[1] / self.j[2]]
    }

    /// Model `w' = f(w, m_x)` of the held field (3 states) with `c` = [`Problem::held_gains`].
    #[inline(always)]
    pub(super) fn f_held(&self, w: &[R; 3], mx: R, c: &[R; 2]) -> [R; 3] {
        let a = &self.a;
        [
            a[0] * w[1] * w[2],
            a[1] * w[2] * w[0] - c[0] * mx,
            a[2] * w[0] * w[1] + c[1] * mx,
        ]
    }

    /// `F` for the held field ([`FieldModel::Hold`]): `L` independent evaluations (lanes)
    /// interleaved in one forward and one backward sweep, each `(U, w, dtau)` of its own with
    /// the common input gains `c` ([`Problem::held_gains`]). The state and costate are the
    /// rates only (the field rows of `f` and `H_x` are zero); lanes are independent chains,
    /// so their latencies overlap. Every lane computes exactly what `L = 1` computes.
    #[inline(always)]
    pub(super) fn residual_held<const N: usize, const L: usize>(
        &self,
        u: [&UVec<N, R>; L],
        w0: [[R; 3]; L],
        dtau: [R; L],
        c: &[R; 2],
        out: [&mut UVec<N, R>; L],
    ) {
        let (a, q) = (&self.a, &self.q);
        let (r1, r2, mm) = (self.r1, self.r2, self.m_max * self.m_max);
        // Lanes innermost (`x[component][lane]`): the same operation on adjacent lanes maps
        // to SIMD. Per lane: a dtau, q dtau, c dtau (the products by dtau taken out of the
        // chains).
        let mut ad = [[R::ZERO; L]; 3];
        let mut qd = [[R::ZERO; L]; 3];
        let mut cd = [[R::ZERO; L]; 2];
        let mut x = [[R::ZERO; L]; 3];
        for k in 0..L {
            for j in 0..3 {
                ad[j][k] = a[j] * dtau[k];
                qd[j][k] = q[j] * dtau[k];
                x[j][k] = w0[k][j];
            }
            for j in 0..2 {
                cd[j][k] = c[j] * dtau[k];
            }
        }
        // Forward Euler w_{i+1} = w_i + f(w_i, m_x,i) dtau, arranged so that each component's
        // dependency on w_i is one multiply and one add deep:
        // w0 += (a0 dt) w1 w2, w1 = (w1 - (c0 dt) m_x) + (a1 dt) w2 w0, w2 likewise.
        let mut xs = [[[R::ZERO; L]; 3]; N];
        for i in 0..N {
            xs[i] = x;
            let mx: [R; L] = core::array::from_fn(|k| u[k][i][0]);
            for k in 0..L {
                let (p12, p20, p01) = (x[1][k] * x[2][k], x[2][k] * x[0][k], x[0][k] * x[1][k]);
                x[0][k] += ad[0][k] * p12;
                x[1][k] = (x[1][k] - cd[0][k] * mx[k]) + ad[1][k] * p20;
                x[2][k] = (x[2][k] + cd[1][k] * mx[k]) + ad[2][k] * p01;
            }
        }
        // l_N = w_N; l_i = l_{i+1} + H_w(w_i, l_{i+1}) dtau, as
        // l0 = (l0 + (q0 dt) w0) + (l1 ((a1 dt) w2) + l2 ((a2 dt) w1)), ...: the products of
        // w_i (known from the forward pass) are off the costate chain.
        let mut l = x;
        for i in (0..N).rev() {
            let x = &xs[i];
            for k in 0..L {
                let ui = u[k][i];
                let (mx, v, rho) = (ui[0], ui[1], ui[2]);
                out[k][i] = [
                    (r1 * mx + lit!(2.0) * rho * mx) + (l[2][k] * c[1] - l[1][k] * c[0]),
                    -r2 + lit!(2.0) * rho * v,
                    mx * mx + v * v - mm,
                ];
            }
            for k in 0..L {
                let (d, e) = (&ad, &qd);
                let l0 = (l[0][k] + e[0][k] * x[0][k])
                    + (l[1][k] * (d[1][k] * x[2][k]) + l[2][k] * (d[2][k] * x[1][k]));
                let l1 = (l[1][k] + e[1][k] * x[1][k])
                    + (l[0][k] * (d[0][k] * x[2][k]) + l[2][k] * (d[2][k] * x[0][k]));
                let l2 = (l[2][k] + e[2][k] * x[2][k])
                    + (l[0][k] * (d[0][k] * x[1][k]) + l[1][k] * (d[1][k] * x[0][k]));
                l[0][k] = l0;
                l[1][k] = l1;
                l[2][k] = l2;
            }
        }
    }

    /// Model `x' = f(x, u)`: Euler eq. (4) plus the field model.
    #[inline(always)]
    pub(super) fn f(&self, x: &[R; 6], u: &[R; 3]) -> [R; 6] {
        let (w, b, mx) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]], u[0]);
        let a = &self.a;
        let mut d = [
            a[0] * w[1] * w[2],
            a[1] * w[2] * w[0] - b[2] * mx / self.j[1],
            a[2] * w[0] * w[1] + b[1] * mx / self.j[2],
            R::ZERO,
            R::ZERO,
            R::ZERO,
        ];
        if self.predict {
            let bd = cross(&b, &w); // -w x B
            d[3..].copy_from_slice(&bd);
        }
        d
    }

    /// `dH/dx` for the costate recursion.
    #[inline(always)]
    pub(super) fn hx(&self, x: &[R; 6], u: &[R; 3], l: &[R; 6]) -> [R; 6] {
        let (w, mx) = ([x[0], x[1], x[2]], u[0]);
        let (a, q) = (&self.a, &self.q);
        let mut g = [
            q[0] * w[0] + l[1] * a[1] * w[2] + l[2] * a[2] * w[1],
            q[1] * w[1] + l[0] * a[0] * w[2] + l[2] * a[2] * w[0],
            q[2] * w[2] + l[0] * a[0] * w[1] + l[1] * a[1] * w[0],
            R::ZERO,
            R::ZERO,
            R::ZERO,
        ];
        if self.predict {
            let b = [x[3], x[4], x[5]];
            let lb = [l[3], l[4], l[5]];
            // d/dw of lb.(B x w) = lb x B ; d/dB = w x lb.
            let gw = cross(&lb, &b);
            let gb = cross(&w, &lb);
            for k in 0..3 {
                g[k] += gw[k];
            }
            g[3..].copy_from_slice(&gb);
            g[4] += l[2] * mx / self.j[2];
            g[5] -= l[1] * mx / self.j[1];
        }
        g
    }

    /// The `m_x`-independent part of `dH/dm_x`: `-l_y B_z/Jy + l_z B_y/Jz`.
    pub(super) fn gain(&self, x: &[R; 6], l: &[R; 6]) -> R {
        -l[1] * x[5] / self.j[1] + l[2] * x[4] / self.j[2]
    }

    /// `[dH/dm_x, dH/dv, C]` at one step.
    #[inline(always)]
    pub(super) fn hu_c(&self, x: &[R; 6], u: &[R; 3], l: &[R; 6]) -> [R; 3] {
        let (mx, v, rho) = (u[0], u[1], u[2]);
        [
            self.r1 * mx + lit!(2.0) * rho * mx + self.gain(x, l),
            -self.r2 + lit!(2.0) * rho * v,
            mx * mx + v * v - self.m_max * self.m_max,
        ]
    }

    /// Forward Euler state prediction; returns `x_N`.
    pub(super) fn forward<const N: usize>(
        &self,
        u: &UVec<N, R>,
        x0: &[R; 6],
        dtau: R,
        xs: &mut [[R; 6]; N],
    ) -> [R; 6] {
        let mut x = *x0;
        for i in 0..N {
            xs[i] = x;
            let d = self.f(&x, &u[i]);
            for k in 0..6 {
                x[k] += d[k] * dtau;
            }
        }
        x
    }

    pub(super) fn terminal_costate(x_n: &[R; 6]) -> [R; 6] {
        [x_n[0], x_n[1], x_n[2], R::ZERO, R::ZERO, R::ZERO]
    }

    /// Optimality residual F (eq. 18).
    pub(super) fn residual<const N: usize>(
        &self,
        u: &UVec<N, R>,
        x0: &[R; 6],
        t: R,
        out: &mut UVec<N, R>,
    ) {
        let dtau = self.dtau::<N>(t);
        if self.held() {
            let c = self.held_gains(&[x0[3], x0[4], x0[5]]);
            return self.residual_held::<N, 1>([u], [[x0[0], x0[1], x0[2]]], [dtau], &c, [out]);
        }
        self.residual_predicted(u, x0, dtau, out);
    }

    /// `F` with the predicted field (6 states) at horizon step `dtau`.
    #[inline]
    pub(super) fn residual_predicted<const N: usize>(
        &self,
        u: &UVec<N, R>,
        x0: &[R; 6],
        dtau: R,
        out: &mut UVec<N, R>,
    ) {
        let mut xs = [[R::ZERO; 6]; N];
        let xn = self.forward(u, x0, dtau, &mut xs);
        let mut l = Self::terminal_costate(&xn);
        for i in (0..N).rev() {
            out[i] = self.hu_c(&xs[i], &u[i], &l);
            let g = self.hx(&xs[i], &u[i], &l);
            for k in 0..6 {
                l[k] += g[k] * dtau;
            }
        }
    }

    /// Discretised augmented cost `phi(x_N) + sum (L_i + rho_i C_i) dtau`.
    pub(super) fn cost<const N: usize>(&self, u: &UVec<N, R>, x0: &[R; 6], t: R) -> R {
        let dtau = self.horizon(t) / R::from_usize(N);
        let mut xs = [[R::ZERO; 6]; N];
        let xn = self.forward(u, x0, dtau, &mut xs);
        let mut j = lit!(0.5) * (xn[0] * xn[0] + xn[1] * xn[1] + xn[2] * xn[2]);
        for i in 0..N {
            let (x, ui) = (&xs[i], &u[i]);
            let l = lit!(0.5)
                * (self.q[0] * x[0] * x[0] + self.q[1] * x[1] * x[1] + self.q[2] * x[2] * x[2])
                + lit!(0.5) * self.r1 * ui[0] * ui[0]
                - self.r2 * ui[1]
                + ui[2] * (ui[0] * ui[0] + ui[1] * ui[1] - self.m_max * self.m_max);
            j += l * dtau;
        }
        j
    }
}
