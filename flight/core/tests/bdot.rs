//! B-dot tests: estimator edge cases, laws, Lyapunov behaviour (eq. 12-14).
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use flight_core::bdot::{dipole_3axis, single_axis_dipole, Bdot, BdotLaw, BdotSettings};
use flight_core::{Controller, Measurement};

fn meas(t: f64, b: [f64; 3]) -> Measurement {
    Measurement {
        t_s: t,
        omega_rad_s: [0.1; 3],
        b_body_t: b,
    }
}

#[test]
fn first_sample_and_bad_dt_give_zero() {
    let mut c = Bdot::default();
    assert_eq!(c.update(&meas(0.0, [1e-5, 2e-5, 3e-5])).m_x_am2, 0.0);
    // Same time and going backwards: no difference possible.
    assert_eq!(c.update(&meas(0.0, [2e-5, 2e-5, 3e-5])).m_x_am2, 0.0);
    assert_eq!(c.update(&meas(-1.0, [2e-5, 2e-5, 3e-5])).m_x_am2, 0.0);
    // Next good sample differences against the last accepted one (t = 0).
    let o = c.update(&meas(0.1, [2e-5, 2e-5, 3e-5]));
    // B' = [1e-4, 0, 0] T/s -> paper law gives -m_max.
    assert!((o.m_x_am2 + 10.0).abs() < 1e-12, "{o:?}");
    assert_eq!(
        (o.v, o.f_norm, o.phase, o.gmres_iterations),
        (0.0, 0.0, 0, 0)
    );
}

#[test]
fn laws_match_definitions() {
    let bd = [3e-6, -4e-6, 0.0];
    let mut s = BdotSettings::default();
    assert!((single_axis_dipole(&bd, &s) + 10.0 * 0.6).abs() < 1e-12);
    s.law = BdotLaw::Sign;
    assert_eq!(single_axis_dipole(&bd, &s), -10.0);
    assert_eq!(single_axis_dipole(&[-1e-9, 1.0, 0.0], &s), 10.0);
    assert_eq!(single_axis_dipole(&[0.0, 1.0, 0.0], &s), 0.0);
    s.law = BdotLaw::Proportional;
    s.gain_am2_per_t_s = 1e6;
    assert!((single_axis_dipole(&bd, &s) + 3.0).abs() < 1e-12);
    assert_eq!(single_axis_dipole(&[-1e-3, 0.0, 0.0], &s), 10.0);
    assert_eq!(single_axis_dipole(&[0.0; 3], &BdotSettings::default()), 0.0);
    let m3 = dipole_3axis(&bd, 10.0);
    assert!((m3[0] + 6.0).abs() < 1e-12 && (m3[1] - 8.0).abs() < 1e-12 && m3[2] == 0.0);
}

#[test]
fn low_pass_filter_smooths_bdot() {
    let s = BdotSettings {
        filter_tau_s: 0.9,
        law: BdotLaw::Proportional,
        ..Default::default()
    };
    let mut c = Bdot::new(s);
    c.update(&meas(0.0, [0.0; 3]));
    c.update(&meas(0.1, [1e-7, 0.0, 0.0])); // B'_x = 1e-6 primes the filter
    c.update(&meas(0.2, [3e-7, 0.0, 0.0])); // raw 2e-6, alpha = 0.1
    let est = c.bdot_estimate().unwrap();
    assert!((est[0] - 1.1e-6).abs() < 1e-15, "{est:?}");
}

#[test]
fn nan_and_absurd_inputs_give_zero_without_corrupting_state() {
    let mut a = Bdot::default();
    let mut b = Bdot::default();
    let bad = [
        Measurement {
            t_s: f64::NAN,
            ..meas(0.05, [1e-5; 3])
        },
        meas(0.05, [f64::NAN, 0.0, 0.0]),
        meas(0.05, [f64::INFINITY, 0.0, 0.0]),
        meas(0.05, [1.0, 0.0, 0.0]), // 1 T: absurd
        Measurement {
            omega_rad_s: [f64::NAN; 3],
            ..meas(0.05, [1e-5; 3])
        },
    ];
    for k in 0..20 {
        let t = k as f64 * 0.1;
        let m = meas(t, [1e-5 * (t).cos(), 2e-5 * t.sin(), 3e-5]);
        for x in &bad {
            let o = a.update(&Measurement {
                t_s: x.t_s + t,
                ..*x
            });
            assert_eq!(o.m_x_am2, 0.0);
        }
        assert_eq!(a.update(&m), b.update(&m));
    }
}

/// 3-axis B-dot with B fixed inertially and exact B' = -w x B: V' <= 0
/// (eq. 12). Single axis: V' <= 0 too (eq. 13) but w_x stays essentially free.
#[test]
fn lyapunov_three_axis_vs_single_axis() {
    let b_i = |_t: f64| [2.0e-5, -1.0e-5, 2.5e-5];
    let mut p3 = Plant::paper();
    let mut p1 = Plant::paper();
    let law3 = |w: &[f64; 3], b: &[f64; 3]| {
        let bd = cross(b, w); // -w x B
        dipole_3axis(&bd, 10.0)
    };
    let s = BdotSettings::default();
    let law1 = move |w: &[f64; 3], b: &[f64; 3]| {
        let bd = cross(b, w);
        [single_axis_dipole(&bd, &s), 0.0, 0.0]
    };
    let (mut e3, mut e1) = (energy(&p3.w), energy(&p1.w));
    let e0 = e3;
    // RK4 with the direction law is only piecewise smooth (B' -> 0 when w
    // aligns with B), so allow integration error of 1e-8 E0 per step.
    let tol = 1e-8 * e0;
    let mut max_rise: f64 = 0.0;
    for _ in 0..(3600 * 20) {
        p3.step(0.05, &b_i, &law3);
        p1.step(0.05, &b_i, &law1);
        let (n3, n1) = (energy(&p3.w), energy(&p1.w));
        assert!(n3 <= e3 + tol, "3-axis energy rose: {e3} -> {n3}");
        assert!(n1 <= e1 + tol, "1-axis energy rose: {e1} -> {n1}");
        max_rise = max_rise.max(n3 - e3).max(n1 - e1);
        e3 = n3;
        e1 = n1;
    }
    println!("max per-step energy rise / E0 = {:e}", max_rise / e0);
    // 3-axis removes most of the energy (only H along B is unobservable).
    assert!(e3 < 0.5 * e0, "3-axis: {e3} vs {e0}");
    // Single axis: y/z reduced, x left free (Lasalle set N of eq. 14).
    // (With B inertially fixed, H along B is conserved, so y/z cannot
    // reach zero either; the rotating-field test below shows full damping.)
    let w = p1.w;
    assert!(w[0].abs() > 0.09, "w_x was damped: {w:?}");
    assert!(
        w[1].hypot(w[2]) < 0.5 * 0.1f64.hypot(0.1),
        "y/z not reduced: {w:?}"
    );
}

/// Sampled single-axis controller on the rotating field: w_x stays ~0.1 rad/s.
#[test]
fn sampled_single_axis_leaves_wx_free() {
    let mut p = Plant::paper();
    let mut c = Bdot::default();
    for _ in 0..(60 * 60 * 10) {
        let b = p.b_body(&field_orbit);
        let o = c.update(&Measurement {
            t_s: p.t,
            omega_rad_s: p.w,
            b_body_t: b,
        });
        assert!(o.m_x_am2.abs() <= 10.0);
        let m = o.m_x_am2;
        for _ in 0..2 {
            p.step(0.05, &field_orbit, &|_, _| [m, 0.0, 0.0]);
        }
    }
    assert!(p.w[0].abs() > 0.095, "{:?}", p.w);
    assert!(p.w[1].hypot(p.w[2]) < 0.05, "{:?}", p.w);
}

#[test]
fn non_finite_difference_does_not_latch_in_the_filter() {
    let s = BdotSettings {
        filter_tau_s: 0.9,
        law: BdotLaw::Proportional,
        ..Default::default()
    };
    let mut c = Bdot::new(s);
    c.update(&meas(-0.2, [0.0; 3]));
    c.update(&meas(-0.1, [1e-7, 0.0, 0.0])); // primes the filter
    c.update(&meas(0.0, [1e-7, 0.0, 0.0]));
    // dt = 5e-324 (the smallest subnormal): (B - B_prev) / dt overflows to infinity, and the
    // filter's gain dt / (tau + dt) underflows to 0: 0 * inf would latch NaN.
    let o = c.update(&meas(5e-324, [2e-5, 0.0, 0.0]));
    assert_eq!(o.m_x_am2, 0.0);
    // The next good samples give a finite estimate and a non-zero command again.
    c.update(&meas(0.1, [0.0; 3]));
    let o = c.update(&meas(0.2, [1e-7, 0.0, 0.0]));
    let est = c
        .bdot_estimate()
        .expect("an estimate after two good samples");
    assert!(est.iter().all(|x| x.is_finite()), "{est:?}");
    assert!(o.m_x_am2.is_finite() && o.m_x_am2 != 0.0, "{o:?}");
}
