//! The tangent sweeps of [`Problem::tangents`] with the predicted field in a four-lane vector
//! form, for x86_64 (SSE, always there): the state and costate tangents as two vectors each
//! (`[dw; 0]`, `[dB; 0]`, `[dl_w; 0]`, `[dl_B; 0]`), every term of the product rule as one
//! lane-wise operation on them and on permutations of them (the cross products), so each
//! step of a recursion is a few vector instructions on its critical path instead of scalar
//! code that the compiler packs and unpacks.
//!
//! Each lane computes exactly the scalar expression of `tangent.rs` (the same operations on
//! the same operands in the same order). Two rewrites keep that true where the rows differ:
//! the torque rows' `x + n / J` is computed as `x - n / (-J)` (IEEE 754 defines `x - y` as
//! `x + (-y)`, and `n / (-J)` is exactly `-(n / J)`), and the rows without a torque term
//! subtract `+0` (a `+0` numerator over 1), which leaves every value as it is, `-0`
//! included; the fourth lane is `+0` throughout and never enters lanes 0-2. The tests below
//! compare the two forms bit by bit. The MCU has no vector unit and keeps the scalar form
//! (fewer operations there; `scripts/mcu-cycles` counts them).
//!
//! The permuted primal vectors depend only on the trajectory: [`Problem::residual_keep`]
//! lays them out once per update ([`Lanes::set_state`], [`Lanes::set_costate`]), shared by
//! all the GMRES products of the update.

use super::problem::Problem;
use super::tangent::Trajectory;
use super::UVec;
use crate::real::{lit, Real};
use core::hint::black_box;
use core::ops::{Add, Div, Mul, Sub};

/// Four lanes of `R` (aligned, so a vector of f32 is one SSE register and operand).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
pub(super) struct V4<R>([R; 4]);

impl<R: Real> V4<R> {
    const ZERO: Self = Self([R::ZERO; 4]);

    /// `[a, b, c, 0]`.
    #[inline(always)]
    fn v3(a: R, b: R, c: R) -> Self {
        Self([a, b, c, R::ZERO])
    }

    /// `x` in every lane.
    #[inline(always)]
    fn splat(x: R) -> Self {
        Self([x; 4])
    }

    /// Lanes `[A, B, C, D]` of `self`.
    #[inline(always)]
    fn perm<const A: usize, const B: usize, const C: usize, const D: usize>(self) -> Self {
        Self([self.0[A], self.0[B], self.0[C], self.0[D]])
    }

    /// `[y, z, x, 0]` (the rotation in a cross product).
    #[inline(always)]
    fn yzx(self) -> Self {
        self.perm::<1, 2, 0, 3>()
    }

    /// `[z, x, y, 0]`.
    #[inline(always)]
    fn zxy(self) -> Self {
        self.perm::<2, 0, 1, 3>()
    }
}

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<R: Real> $tr for V4<R> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                Self([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);
lanewise!(Div, div, /);

/// The trajectory's primal values per step in the vector form, permuted as the products
/// need them (names: the lanes' components).
#[derive(Clone, Copy, Debug)]
pub(super) struct Step<R> {
    /// `w` rotated: `[w1, w2, w0]`, `[w2, w0, w1]`.
    w_yzx: V4<R>,
    w_zxy: V4<R>,
    /// `B` rotated.
    b_yzx: V4<R>,
    b_zxy: V4<R>,
    /// `[0, B_z, B_y]` (the torque's `B dm_x` terms).
    b_t: V4<R>,
    /// `[w2, w2, w1]`, `[w1, w0, w0]` (the costate rates' `dl w` terms).
    w_a: V4<R>,
    w_b: V4<R>,
    /// `[l1, l0, l0]`, `[l2, l2, l1]` (their `l dw` terms).
    l_a: V4<R>,
    l_b: V4<R>,
    /// `lambda_B` rotated.
    lb_yzx: V4<R>,
    lb_zxy: V4<R>,
    /// `[0, l2, l1]` (the field costate's torque terms `l dm_x`).
    l_t: V4<R>,
    /// `[0, m_x, m_x]` (lane 0 is `+0 * +0 = +0` in the torque's numerator).
    mx: V4<R>,
    /// `f(x, u)` and `H_x` in the vector form (rates, field), for the `ddtau` terms.
    f_w: V4<R>,
    f_b: V4<R>,
    h_w: V4<R>,
    h_b: V4<R>,
}

/// [`Step`] of every horizon step.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lanes<const N: usize, R> {
    steps: [Step<R>; N],
    /// `B_y`, `B_z`, `l_y`, `l_z` by step (the outputs' pass vectorises over steps).
    out: [[R; N]; 4],
}

impl<const N: usize, R: Real> Lanes<N, R> {
    /// Nothing laid out yet.
    pub(super) fn new() -> Self {
        let z = V4::ZERO;
        let s = Step {
            w_yzx: z,
            w_zxy: z,
            b_yzx: z,
            b_zxy: z,
            b_t: z,
            w_a: z,
            w_b: z,
            l_a: z,
            l_b: z,
            lb_yzx: z,
            lb_zxy: z,
            l_t: z,
            mx: z,
            f_w: z,
            f_b: z,
            h_w: z,
            h_b: z,
        };
        Self {
            steps: [s; N],
            out: [[R::ZERO; N]; 4],
        }
    }

    /// Lays out step `i`'s state `x`, input `u` and `f(x, u)` (copies).
    #[inline(always)]
    pub(super) fn set_state(&mut self, i: usize, x: &[R; 6], u: &[R; 3], f: &[R; 6]) {
        let z = R::ZERO;
        let (w, b) = (V4::v3(x[0], x[1], x[2]), V4::v3(x[3], x[4], x[5]));
        let s = &mut self.steps[i];
        s.w_yzx = w.yzx();
        s.w_zxy = w.zxy();
        s.b_yzx = b.yzx();
        s.b_zxy = b.zxy();
        s.b_t = V4::v3(z, x[5], x[4]);
        s.w_a = V4::v3(x[2], x[2], x[1]);
        s.w_b = V4::v3(x[1], x[0], x[0]);
        s.mx = V4::v3(z, u[0], u[0]);
        s.f_w = V4::v3(f[0], f[1], f[2]);
        s.f_b = V4::v3(f[3], f[4], f[5]);
        (self.out[0][i], self.out[1][i]) = (x[4], x[5]);
    }

    /// Lays out step `i`'s costate `l = lambda_{i+1}` and `H_x` (copies).
    #[inline(always)]
    pub(super) fn set_costate(&mut self, i: usize, l: &[R; 6], h: &[R; 6]) {
        let lb = V4::v3(l[3], l[4], l[5]);
        let s = &mut self.steps[i];
        s.l_a = V4::v3(l[1], l[0], l[0]);
        s.l_b = V4::v3(l[2], l[2], l[1]);
        s.lb_yzx = lb.yzx();
        s.lb_zxy = lb.zxy();
        s.l_t = V4::v3(R::ZERO, l[2], l[1]);
        s.h_w = V4::v3(h[0], h[1], h[2]);
        s.h_b = V4::v3(h[3], h[4], h[5]);
        (self.out[2][i], self.out[3][i]) = (l[1], l[2]);
    }
}

/// The tangent of one lane (direction) at every step: `dx_i` (rates, field) and `dl_{i+1}`'s
/// rates.
struct Tan<const N: usize, R> {
    dw: [V4<R>; N],
    db: [V4<R>; N],
    dl: [V4<R>; N],
}

impl<R: Real> Problem<R> {
    /// [`Problem::forward`] into `t.xs`, each step also laid out in `t.lanes` (with the `f`
    /// it computed); returns `x_N`.
    pub(super) fn forward_keep<const N: usize>(
        &self,
        u: &UVec<N, R>,
        x0: &[R; 6],
        dtau: R,
        t: &mut Trajectory<N, R>,
    ) -> [R; 6] {
        let mut x = *x0;
        for i in 0..N {
            t.xs[i] = x;
            let d = self.f(&x, &u[i]);
            t.lanes.set_state(i, &x, &u[i], &d);
            for k in 0..6 {
                x[k] += d[k] * dtau;
            }
        }
        x
    }

    /// [`Problem::tangents`] with the predicted field in the vector form (module
    /// documentation); `t.lanes` laid out by [`Problem::residual_keep`].
    ///
    /// Not inlined: inlined into the continuation step with GMRES around it, it was 10 %
    /// slower (the registers the two share).
    #[inline(never)]
    pub(super) fn sweep4<const N: usize, const L: usize>(
        &self,
        t: &Trajectory<N, R>,
        u: &UVec<N, R>,
        du: [&UVec<N, R>; L],
        dx0: [[R; 6]; L],
        ddtau: [R; L],
        out: [&mut UVec<N, R>; L],
    ) {
        let z = [V4::ZERO; N];
        let mut tan: [Tan<N, R>; L] = core::array::from_fn(|_| Tan {
            dw: z,
            db: z,
            dl: z,
        });
        let dxn = self.forward4(t, &du, dx0, ddtau, &mut tan);
        self.backward4(t, &du, dxn, ddtau, &mut tan);
        for (k, o) in out.into_iter().enumerate() {
            self.outputs4(t, u, &tan[k], du[k], o);
        }
    }

    /// The tangent state recursion of [`Problem::tangents`] per lane; `dx_i` into `tan`,
    /// returns `dx_N` (rates, field).
    #[inline(always)]
    fn forward4<const N: usize, const L: usize>(
        &self,
        t: &Trajectory<N, R>,
        du: &[&UVec<N, R>; L],
        dx0: [[R; 6]; L],
        ddtau: [R; L],
        tan: &mut [Tan<N, R>; L],
    ) -> [(V4<R>, V4<R>); L] {
        let (a, j) = (V4::v3(self.a[0], self.a[1], self.a[2]), self.j);
        // d_z = .. + n_z / J_z as .. - n_z / (-J_z); lanes 0 and 3 subtract +0 (0 / 1).
        // Opaque to the optimiser: seeing the negation, it would fold it back into an
        // add/subtract pair per lane and a blend.
        let jt = black_box(V4([R::ONE, j[1], -j[2], R::ONE]));
        let dtau = V4::splat(t.dtau);
        let dd = ddtau.map(V4::splat);
        let mut x = dx0.map(|d| (V4::v3(d[0], d[1], d[2]), V4::v3(d[3], d[4], d[5])));
        for i in 0..N {
            let s = &t.lanes.steps[i];
            for k in 0..L {
                let (dw, db) = x[k];
                tan[k].dw[i] = dw;
                tan[k].db[i] = db;
                let dmx = V4::splat(du[k][i][0]);
                // a (dw_y w_z + w_y dw_z), ... and the torque [0, -(dB_z m_x + B_z dm_x) / J_y,
                // (dB_y m_x + B_y dm_x) / J_z].
                let rate = a * (dw.yzx() * s.w_zxy + s.w_yzx * dw.zxy());
                let torque = (db.perm::<3, 2, 1, 3>() * s.mx + s.b_t * dmx) / jt;
                let d_w = rate - torque;
                // dB x w + B x dw
                let d_b = (db.yzx() * s.w_zxy - db.zxy() * s.w_yzx)
                    + (s.b_yzx * dw.zxy() - s.b_zxy * dw.yzx());
                x[k] = if ddtau[k] != R::ZERO {
                    (
                        dw + (d_w * dtau + s.f_w * dd[k]),
                        db + (d_b * dtau + s.f_b * dd[k]),
                    )
                } else {
                    (dw + d_w * dtau, db + d_b * dtau)
                };
            }
        }
        x
    }

    /// The tangent costate recursion of [`Problem::tangents`] per lane, from
    /// `dl_N = [dw_N; 0]`; `dl_{i+1}`'s rates into `tan`.
    #[inline(always)]
    fn backward4<const N: usize, const L: usize>(
        &self,
        t: &Trajectory<N, R>,
        du: &[&UVec<N, R>; L],
        dxn: [(V4<R>, V4<R>); L],
        ddtau: [R; L],
        tan: &mut [Tan<N, R>; L],
    ) {
        let (a, q, j) = (&self.a, &self.q, self.j);
        let (a1, a2) = (V4::v3(a[1], a[0], a[0]), V4::v3(a[2], a[2], a[1]));
        let q = V4::v3(q[0], q[1], q[2]);
        // g_By += n / J_z as g_By - n / (-J_z); lanes 0 and 3 subtract +0 (0 / 1).
        let jb = black_box(V4([R::ONE, -j[2], j[1], R::ONE]));
        let dtau = V4::splat(t.dtau);
        let dd = ddtau.map(V4::splat);
        let mut y = dxn.map(|(dw, _)| (dw, V4::ZERO));
        for i in (0..N).rev() {
            let s = &t.lanes.steps[i];
            for k in 0..L {
                let (dl, dlb) = y[k];
                tan[k].dl[i] = dl;
                let (dw, db) = (tan[k].dw[i], tan[k].db[i]);
                let dmx = V4::splat(du[k][i][0]);
                // Off the chain: q dw, the l dw pairs, lb x dB, dw x lb, l dm_x.
                let pq = q * dw;
                let (pa, pb) = (
                    s.l_a * dw.perm::<2, 2, 1, 3>(),
                    s.l_b * dw.perm::<1, 0, 0, 3>(),
                );
                let c = s.lb_yzx * db.zxy() - s.lb_zxy * db.yzx();
                let e = dw.yzx() * s.lb_zxy - dw.zxy() * s.lb_yzx;
                let lt = s.l_t * dmx;
                let g = (pq + a1 * (dl.perm::<1, 0, 0, 3>() * s.w_a + pa))
                    + a2 * (dl.perm::<2, 2, 1, 3>() * s.w_b + pb);
                // H_w += lb x B, H_B = w x lb (+ the torque terms)
                let g_w = g + ((dlb.yzx() * s.b_zxy - dlb.zxy() * s.b_yzx) + c);
                let gb = e + (s.w_yzx * dlb.zxy() - s.w_zxy * dlb.yzx());
                let g_b = gb - (dl.perm::<3, 2, 1, 3>() * s.mx + lt) / jb;
                y[k] = if ddtau[k] != R::ZERO {
                    (
                        dl + (g_w * dtau + s.h_w * dd[k]),
                        dlb + (g_b * dtau + s.h_b * dd[k]),
                    )
                } else {
                    (dl + g_w * dtau, dlb + g_b * dtau)
                };
            }
        }
    }

    /// `F'_i` (`hu_c_dot` of `tangent.rs`) at every step from one lane's tangents.
    #[inline(always)]
    fn outputs4<const N: usize>(
        &self,
        t: &Trajectory<N, R>,
        u: &UVec<N, R>,
        tan: &Tan<N, R>,
        du: &UVec<N, R>,
        out: &mut UVec<N, R>,
    ) {
        let j = &self.j;
        for i in 0..N {
            let ([mx, v, rho], [dmx, dv, drho]) = (u[i], du[i]);
            let (dl1, dl2) = (tan.dl[i].0[1], tan.dl[i].0[2]);
            let o = &t.lanes.out;
            let (x4, x5, l1, l2) = (o[0][i], o[1][i], o[2][i], o[3][i]);
            let (dx4, dx5) = (tan.db[i].0[1], tan.db[i].0[2]);
            let dgain = -(dl1 * x5 + l1 * dx5) / j[1] + (dl2 * x4 + l2 * dx4) / j[2];
            out[i] = [
                self.r1 * dmx + lit!(2.0) * (drho * mx + rho * dmx) + dgain,
                lit!(2.0) * (drho * v + rho * dv),
                lit!(2.0) * (mx * dmx + v * dv),
            ];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{FieldModel, MpcSettings};
    use super::*;

    /// xorshift64*, uniform in [-1, 1).
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let r = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
            (r >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }

        /// `scale * next()`, or a signed zero one time in four (the vector form's lanes
        /// must keep the scalar form's zeros, signs included).
        fn val<R: Real>(&mut self, scale: f64) -> R {
            let x = self.next();
            match (x * 8.0) as i64 {
                0 => R::ZERO,
                -1 => -R::ZERO,
                _ => R::from_f64(scale * self.next()),
            }
        }

        /// A zero of random sign.
        fn zero<R: Real>(&mut self) -> R {
            if self.next() < 0.0 {
                -R::ZERO
            } else {
                R::ZERO
            }
        }
    }

    /// The vector form against the scalar one, bit for bit, at random points and directions
    /// (with signed zeros), one and two lanes, `ddtau` zero or not.
    fn compare<const N: usize, R: Real>(seed: u64) {
        let mut r = Rng(seed);
        let s = MpcSettings {
            field_model: FieldModel::Predict,
            ..MpcSettings::default()
        };
        for case in 0..300 {
            let q = [0; 3].map(|_| R::from_f64(1.0 + r.next().abs()));
            let p = Problem::<R>::new(&s, q);
            let u: UVec<N, R> = core::array::from_fn(|_| {
                [r.val(9.0), R::from_f64(5.5 + 4.5 * r.next()), r.val(0.5)]
            });
            let x0: [R; 6] = core::array::from_fn(|k| r.val(if k < 3 { 0.2 } else { 5e-5 }));
            let dtau = R::from_f64(1.1 * (1.0 + r.next()));
            let mut traj = Trajectory::<N, R>::new();
            let mut f = [[R::ZERO; 3]; N];
            p.residual_keep(&u, &x0, dtau, &mut f, &mut traj);
            // One case in three a direction of signed zeros: every sign of the result is then
            // the rounding rules' (the zero tangent of the right-hand side's first lane).
            let zeros = case % 3 == 2;
            let dir = |r: &mut Rng| -> (UVec<N, R>, [R; 6], R) {
                let mut v = |scale| if zeros { r.zero() } else { r.val(scale) };
                let du = core::array::from_fn(|_| [v(1.0), v(1.0), v(0.01)]);
                let dx = core::array::from_fn(|k| v(if k < 3 { 0.01 } else { 1e-6 }));
                (du, dx, if case % 2 == 0 { R::ZERO } else { v(0.1) })
            };
            let (a, b) = (dir(&mut r), dir(&mut r));
            let (mut v1, mut v2) = ([[R::ZERO; 3]; N], [[R::ZERO; 3]; N]);
            let (mut s1, mut s2) = ([[R::ZERO; 3]; N], [[R::ZERO; 3]; N]);
            p.sweep4::<N, 2>(
                &traj,
                &u,
                [&a.0, &b.0],
                [a.1, b.1],
                [a.2, b.2],
                [&mut v1, &mut v2],
            );
            p.tangents::<N, 1>(&traj, &u, [&a.0], [a.1], [a.2], [&mut s1]);
            p.tangents::<N, 1>(&traj, &u, [&b.0], [b.1], [b.2], [&mut s2]);
            let mut w = [[R::ZERO; 3]; N];
            p.sweep4::<N, 1>(&traj, &u, [&b.0], [b.1], [b.2], [&mut w]);
            for (got, want, what) in [
                (&v1, &s1, "lane 0 of 2"),
                (&v2, &s2, "lane 1 of 2"),
                (&w, &s2, "one lane"),
            ] {
                for (e, (g, w)) in got
                    .as_flattened()
                    .iter()
                    .zip(want.as_flattened())
                    .enumerate()
                {
                    let (g, w) = (g.to_f64().to_bits(), w.to_f64().to_bits());
                    assert_eq!(g, w, "case {case}, {what}, element {e}");
                }
            }
        }
    }

    #[test]
    fn vector_form_is_the_scalar_form_bit_for_bit() {
        compare::<20, f32>(1);
        compare::<7, f32>(2);
        compare::<20, f64>(3);
        compare::<5, f64>(4);
    }
}
