//! The analytic directional derivative of `F` (`Jacobian::Analytic`, `mpc/real/tangent.rs`)
//! against difference quotients of `F` in f64 on random states, and the f32 instantiation's
//! against the f64 one; then closed loops of the analytic Jacobian in f64 and f32.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use flight_core::mpc::{
    DefaultMpc, DefaultMpcF32, FieldModel, Jacobian, MpcSettings, PaperMpc, PaperMpcF32, UVec,
    DEG_0_1_RAD_S,
};
use flight_core::Controller;

/// Small deterministic generator (xorshift64*), uniform in [-1, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (r >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A random point `(U, x, t)` near the operating regime (|m_x| < 10, v in [1, 10], rho in
/// [0.005, 0.5], rates up to 0.2 rad/s, field up to 50 uT, t in [0.5, 60] s) and a random
/// direction `(dU, dx, dt)` of comparable scale.
#[allow(clippy::type_complexity)]
fn random_point(r: &mut Rng) -> (UVec<10>, [f64; 6], f64, (UVec<10>, [f64; 6], f64)) {
    let mut u = [[0.0; 3]; 10];
    let mut du = [[0.0; 3]; 10];
    for i in 0..10 {
        u[i] = [
            9.0 * r.next(),
            5.5 + 4.5 * r.next(),
            0.25 + 0.245 * r.next(),
        ];
        du[i] = [r.next(), r.next(), 0.01 * r.next()];
    }
    let mut x = [0.0; 6];
    let mut dx = [0.0; 6];
    for k in 0..3 {
        x[k] = 0.2 * r.next();
        x[k + 3] = 5e-5 * r.next();
        dx[k] = 0.01 * r.next();
        dx[k + 3] = 1e-6 * r.next();
    }
    let t = 30.25 + 29.75 * r.next();
    (u, x, t, (du, dx, r.next()))
}

fn residual(c: &PaperMpc, u: &UVec<10>, x: &[f64; 6], t: f64) -> UVec<10> {
    let mut f = [[0.0; 3]; 10];
    c.residual(u, &[x[0], x[1], x[2]], &[x[3], x[4], x[5]], t, &mut f);
    f
}

/// `F(point + e dir)`.
fn residual_along(
    c: &PaperMpc,
    (u, x, t): (&UVec<10>, &[f64; 6], f64),
    (du, dx, dt): (&UVec<10>, &[f64; 6], f64),
    e: f64,
) -> UVec<10> {
    let mut up = *u;
    for i in 0..10 {
        for k in 0..3 {
            up[i][k] += e * du[i][k];
        }
    }
    let xp: [f64; 6] = core::array::from_fn(|k| x[k] + e * dx[k]);
    residual(c, &up, &xp, t + e * dt)
}

/// `||a - b|| / ||b||` over all entries.
fn rel_err(a: &UVec<10>, b: &UVec<10>) -> f64 {
    let (mut d, mut n) = (0.0, 0.0);
    for i in 0..10 {
        for k in 0..3 {
            d += (a[i][k] - b[i][k]).powi(2);
            n += b[i][k].powi(2);
        }
    }
    (d / n).sqrt()
}

fn settings(fm: FieldModel, phase2: bool) -> MpcSettings {
    let mut s = MpcSettings {
        field_model: fm,
        jacobian: Jacobian::Analytic,
        ..MpcSettings::default()
    };
    if phase2 {
        s.q1 = s.q2;
    }
    s
}

/// On 40 random points per field model and weight set, the analytic `F'(U, x, t)(dU, dx,
/// dt)` agrees with the central difference (step 1e-4; error O(e^2); measured 3e-11) to
/// 1e-8 relative, and with the forward difference of the difference Jacobian (step
/// `h = 1e-6`; error O(h); measured 1.4e-7) to 1e-5 relative. A wrong term anywhere (a
/// dropped product-rule term is of the order of the whole derivative) fails both.
#[test]
fn analytic_directional_derivative_matches_differences() {
    let mut r = Rng(0x9e37_79b9_7f4a_7c15);
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        for phase2 in [false, true] {
            let c = PaperMpc::new(settings(fm, phase2));
            let (mut worst_c, mut worst_f) = (0.0f64, 0.0f64);
            for _ in 0..40 {
                let (u, x, t, (du, dx, dt)) = random_point(&mut r);
                let mut an = [[0.0; 3]; 10];
                c.residual_tangent(&u, &x, t, (&du, &dx, dt), &mut an);
                let at = (&u, &x, t);
                let dir = (&du, &dx, dt);
                let e = 1e-4;
                let (fp, fm_) = (
                    residual_along(&c, at, dir, e),
                    residual_along(&c, at, dir, -e),
                );
                let f0 = residual_along(&c, at, dir, 0.0);
                let h = 1e-6;
                let fh = residual_along(&c, at, dir, h);
                let mut central = [[0.0; 3]; 10];
                let mut forward = [[0.0; 3]; 10];
                for i in 0..10 {
                    for k in 0..3 {
                        central[i][k] = (fp[i][k] - fm_[i][k]) / (2.0 * e);
                        forward[i][k] = (fh[i][k] - f0[i][k]) / h;
                    }
                }
                worst_c = worst_c.max(rel_err(&an, &central));
                worst_f = worst_f.max(rel_err(&an, &forward));
            }
            println!("{fm:?} phase2={phase2}: vs central {worst_c:e}, vs forward {worst_f:e}");
            assert!(
                worst_c < 1e-8,
                "{fm:?} phase2={phase2}: analytic vs central difference {worst_c:e}"
            );
            assert!(
                worst_f < 1e-5,
                "{fm:?} phase2={phase2}: analytic vs forward difference {worst_f:e}"
            );
        }
    }
}

/// The f32 instantiation's analytic derivative at the same (rounded) point agrees with the
/// f64 one to 1e-5 relative (measured 1e-7: f32 rounding, 6e-8, barely amplified along the
/// 10-step recursion).
#[test]
fn f32_analytic_derivative_matches_f64() {
    let mut r = Rng(42);
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let s = settings(fm, false);
        let (c64, c32) = (PaperMpc::new(s), PaperMpcF32::new(s));
        let mut worst = 0.0f64;
        for _ in 0..40 {
            let (u, x, t, (du, dx, dt)) = random_point(&mut r);
            let n = |v: &UVec<10>| v.map(|s| s.map(|e| e as f32));
            let x32 = x.map(|e| e as f32);
            let dx32 = dx.map(|e| e as f32);
            let mut a64 = [[0.0; 3]; 10];
            let mut a32 = [[0.0f32; 3]; 10];
            // The f64 reference at the f32-rounded point.
            let wid = |v: &[[f32; 3]; 10]| v.map(|s| s.map(f64::from));
            let (u_r, du_r) = (wid(&n(&u)), wid(&n(&du)));
            let (x_r, dx_r) = (x32.map(f64::from), dx32.map(f64::from));
            let (t_r, dt_r) = (f64::from(t as f32), f64::from(dt as f32));
            c64.residual_tangent(&u_r, &x_r, t_r, (&du_r, &dx_r, dt_r), &mut a64);
            c32.residual_tangent(
                &n(&u),
                &x32,
                t as f32,
                (&n(&du), &dx32, dt as f32),
                &mut a32,
            );
            worst = worst.max(rel_err(&wid(&a32), &a64));
        }
        println!("{fm:?}: f32 vs f64 {worst:e}");
        assert!(
            worst < 1e-5,
            "{fm:?}: f32 vs f64 analytic derivative {worst:e}"
        );
    }
}

/// A whole closed loop (250 min of the test plant, the paper's case) of the flight default
/// size (`N = 20`, `K = 10`, default settings) with analytic Jacobians: it ends detumbled
/// (every |w| below the 0.1 deg/s threshold), with `||F||` always finite and no recovery, as
/// `tests/tests/ensemble.rs` requires of the default (difference) MPC. (The harness ensemble
/// compares success counts and detumble times: `scripts/experiments/f32-ensemble`, docs/BENCHMARKS.md.)
fn detumbles_without_recovery(name: &str, c: &mut dyn Controller) {
    let mut worst_f: f64 = 0.0;
    let p = run_closed_loop(c, 250.0, |o| {
        assert!(
            o.m_x_am2.is_finite() && o.m_x_am2.abs() <= 10.0,
            "{name}: {o:?}"
        );
        assert!(o.f_norm.is_finite(), "{name}: {o:?}");
        assert!(!o.recovered && o.trigger == 0, "{name}: recovery {o:?}");
        worst_f = worst_f.max(o.f_norm);
    });
    println!("{name}: final w {:?}, max ||F|| {worst_f}", p.w);
    assert!(
        p.w.iter().all(|w| w.abs() < DEG_0_1_RAD_S),
        "{name}: {:?}",
        p.w
    );
}

fn analytic() -> MpcSettings {
    MpcSettings {
        jacobian: Jacobian::Analytic,
        ..MpcSettings::default()
    }
}

#[test]
fn analytic_jacobian_detumbles_in_f64() {
    detumbles_without_recovery("f64 analytic", &mut DefaultMpc::new(analytic()));
}

#[test]
fn analytic_jacobian_detumbles_in_f32() {
    detumbles_without_recovery("f32 analytic", &mut DefaultMpcF32::new(analytic()));
}

/// Forcing `U` onto the `v < 0` branch triggers a recovery whose Newton steps use the
/// analytic Jacobian (`recovery.rs`); it restores `v > 0` with `||F|| < 1e-3` within 50
/// updates of the budget, in f64 and in f32 (where differences would be noise).
macro_rules! analytic_recovery {
    ($name:ident, $ty:ty, $r:ty) => {
        #[test]
        fn $name() {
            use flight_core::Measurement;
            let (w, b) = ([0.05, -0.08, 0.1], [2.0e-5, -1.5e-5, 3.0e-5]);
            let s = MpcSettings {
                max_residual_evals: 20,
                ..analytic()
            };
            let mut c = <$ty>::new(s);
            let mut t = 0.0;
            let step = |c: &mut $ty, t: &mut f64| {
                *t += 0.1;
                c.update(&Measurement {
                    t_s: *t,
                    omega_rad_s: w,
                    b_body_t: b,
                })
            };
            for _ in 0..200 {
                step(&mut c, &mut t);
            }
            let mut u = *c.u();
            for ui in u.iter_mut() {
                ui[1] = -ui[1].abs();
                ui[2] = -ui[2].abs();
            }
            c.set_u(&u);
            let o = step(&mut c, &mut t);
            assert!(o.recovered && o.m_x_am2 == 0.0, "{o:?}");
            let mut n = 0;
            while c.recovering() && n < 50 {
                let o = step(&mut c, &mut t);
                assert!(usize::from(o.residual_evals) <= 20, "{o:?}");
                n += 1;
            }
            assert!(!c.recovering(), "recovery still running after 50 updates");
            let zero: $r = 0.0;
            assert!(c.u().iter().all(|ui| ui[1] > zero), "{:?}", c.u());
            let o = step(&mut c, &mut t);
            println!("{}: recovered in {n} updates, then {o:?}", stringify!($ty));
            assert!(!o.recovered && o.v > 0.0 && o.f_norm < 1e-3, "{o:?}");
        }
    };
}
analytic_recovery!(
    analytic_recovery_restores_positive_branch_f64,
    PaperMpc,
    f64
);
analytic_recovery!(
    analytic_recovery_restores_positive_branch_f32,
    PaperMpcF32,
    f32
);
