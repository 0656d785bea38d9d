//! The discretised optimal control problem: model `f`, costate recursion (`dH/dx`),
//! optimality residual `F(U, x, t)` (eq. 18) and the augmented cost it is the gradient of.

use super::{FieldModel, MpcSettings, UVec};
use crate::linalg::cross;

/// Snapshot of everything `F` depends on besides `U`, `x`, `t`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Problem {
    j: [f64; 3],
    a: [f64; 3],
    q: [f64; 3],
    pub(super) r1: f64,
    pub(super) r2: f64,
    pub(super) m_max: f64,
    predict: bool,
    tf: f64,
    alpha: f64,
}

impl Problem {
    pub(super) fn new(s: &MpcSettings, q: [f64; 3]) -> Self {
        let j = s.inertia;
        Self {
            j,
            a: [
                (j[1] - j[2]) / j[0],
                (j[2] - j[0]) / j[1],
                (j[0] - j[1]) / j[2],
            ],
            q,
            r1: s.r1,
            r2: s.r2,
            m_max: s.m_max,
            predict: s.field_model == FieldModel::Predict,
            tf: s.tf_s,
            alpha: s.alpha,
        }
    }

    pub(super) fn horizon(&self, t: f64) -> f64 {
        self.tf * (1.0 - libm::exp(-self.alpha * t.max(0.0)))
    }

    /// Model `x' = f(x, u)`: Euler eq. (4) plus the field model.
    pub(super) fn f(&self, x: &[f64; 6], u: &[f64; 3]) -> [f64; 6] {
        let (w, b, mx) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]], u[0]);
        let a = &self.a;
        let mut d = [
            a[0] * w[1] * w[2],
            a[1] * w[2] * w[0] - b[2] * mx / self.j[1],
            a[2] * w[0] * w[1] + b[1] * mx / self.j[2],
            0.0,
            0.0,
            0.0,
        ];
        if self.predict {
            let bd = cross(&b, &w); // -w x B
            d[3..].copy_from_slice(&bd);
        }
        d
    }

    /// `dH/dx` for the costate recursion.
    pub(super) fn hx(&self, x: &[f64; 6], u: &[f64; 3], l: &[f64; 6]) -> [f64; 6] {
        let (w, mx) = ([x[0], x[1], x[2]], u[0]);
        let (a, q) = (&self.a, &self.q);
        let mut g = [
            q[0] * w[0] + l[1] * a[1] * w[2] + l[2] * a[2] * w[1],
            q[1] * w[1] + l[0] * a[0] * w[2] + l[2] * a[2] * w[0],
            q[2] * w[2] + l[0] * a[0] * w[1] + l[1] * a[1] * w[0],
            0.0,
            0.0,
            0.0,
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
    pub(super) fn gain(&self, x: &[f64; 6], l: &[f64; 6]) -> f64 {
        -l[1] * x[5] / self.j[1] + l[2] * x[4] / self.j[2]
    }

    /// `[dH/dm_x, dH/dv, C]` at one step.
    fn hu_c(&self, x: &[f64; 6], u: &[f64; 3], l: &[f64; 6]) -> [f64; 3] {
        let (mx, v, rho) = (u[0], u[1], u[2]);
        [
            self.r1 * mx + 2.0 * rho * mx + self.gain(x, l),
            -self.r2 + 2.0 * rho * v,
            mx * mx + v * v - self.m_max * self.m_max,
        ]
    }

    /// Forward Euler state prediction; returns `x_N`.
    pub(super) fn forward<const N: usize>(
        &self,
        u: &UVec<N>,
        x0: &[f64; 6],
        dtau: f64,
        xs: &mut [[f64; 6]; N],
    ) -> [f64; 6] {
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

    pub(super) fn terminal_costate(x_n: &[f64; 6]) -> [f64; 6] {
        [x_n[0], x_n[1], x_n[2], 0.0, 0.0, 0.0]
    }

    /// Optimality residual F (eq. 18).
    pub(super) fn residual<const N: usize>(
        &self,
        u: &UVec<N>,
        x0: &[f64; 6],
        t: f64,
        out: &mut UVec<N>,
    ) {
        let dtau = self.horizon(t) / N as f64;
        let mut xs = [[0.0; 6]; N];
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
    pub(super) fn cost<const N: usize>(&self, u: &UVec<N>, x0: &[f64; 6], t: f64) -> f64 {
        let dtau = self.horizon(t) / N as f64;
        let mut xs = [[0.0; 6]; N];
        let xn = self.forward(u, x0, dtau, &mut xs);
        let mut j = 0.5 * (xn[0] * xn[0] + xn[1] * xn[1] + xn[2] * xn[2]);
        for i in 0..N {
            let (x, ui) = (&xs[i], &u[i]);
            let l = 0.5
                * (self.q[0] * x[0] * x[0] + self.q[1] * x[1] * x[1] + self.q[2] * x[2] * x[2])
                + 0.5 * self.r1 * ui[0] * ui[0]
                - self.r2 * ui[1]
                + ui[2] * (ui[0] * ui[0] + ui[1] * ui[1] - self.m_max * self.m_max);
            j += l * dtau;
        }
        j
    }
}
