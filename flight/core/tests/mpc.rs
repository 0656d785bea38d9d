//! C/GMRES MPC tests.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use flight_core::mpc::{
    ApplyInput, FieldModel, Mpc, MpcSettings, PaperMpc, RecoveryMode, UVec, DEG_0_1_RAD_S,
};
use flight_core::{Controller, Measurement, Output};

const W: [f64; 3] = [0.05, -0.08, 0.1];
const B: [f64; 3] = [2.0e-5, -1.5e-5, 3.0e-5];
/// Horizon fully grown: exp(-0.5 * 100) ~ 0.
const T_FULL: f64 = 100.0;

/// The settings the solver tests below were written against (the f64 default until the
/// change: forward differences, Tf 30 s, the previous U[0], budget 10), with field model `fm`.
/// Their single closed-loop runs are chaotic; the new default is judged on ensembles
/// (tests/tests/ensemble.rs) and by `default_never_triggers_a_recovery`.
fn settings(fm: FieldModel) -> MpcSettings {
    MpcSettings {
        field_model: fm,
        tf_s: 30.0,
        apply: ApplyInput::Previous,
        max_residual_evals: 10,
        jacobian: flight_core::mpc::Jacobian::Difference,
        ..MpcSettings::default()
    }
}

fn test_u() -> UVec<10> {
    let mut u = [[0.0; 3]; 10];
    for (i, ui) in u.iter_mut().enumerate() {
        let x = i as f64;
        *ui = [6.0 * (0.7 * x).sin(), 3.0 + 0.5 * x, 0.01 + 0.002 * x];
    }
    u
}

/// dtau * F_i equals the gradient of the discretised augmented cost
/// (costate recursion incl. rho terms) w.r.t. (m_x_i, v_i, rho_i), checked by
/// central differences. Tolerance: 1e-6 relative to the largest component.
#[test]
fn costate_gradient_matches_finite_differences() {
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let c = PaperMpc::new(settings(fm));
        let u = test_u();
        let mut f = [[0.0; 3]; 10];
        c.residual(&u, &W, &B, T_FULL, &mut f);
        let dtau = c.horizon_s(T_FULL) / 10.0;
        let mut scale: f64 = 0.0;
        let mut grad = [[0.0; 3]; 10];
        for i in 0..10 {
            for k in 0..3 {
                let e = 1e-5 * (1.0 + u[i][k].abs());
                let (mut up, mut um) = (u, u);
                up[i][k] += e;
                um[i][k] -= e;
                grad[i][k] =
                    (c.cost(&up, &W, &B, T_FULL) - c.cost(&um, &W, &B, T_FULL)) / (2.0 * e);
                scale = scale.max(grad[i][k].abs());
            }
        }
        // Per unknown type (m_x, v, rho) so the large C terms do not hide
        // errors in the costate-dependent m_x gradient.
        for k in 0..3 {
            let col_scale = (0..10).map(|i| grad[i][k].abs()).fold(0.0, f64::max);
            let worst = (0..10)
                .map(|i| (grad[i][k] - dtau * f[i][k]).abs())
                .fold(0.0, f64::max);
            println!("{fm:?} comp {k}: max |fd - dtau F| = {worst:e}, scale {col_scale:e}");
            assert!(col_scale > 1e-3, "degenerate test point");
            assert!(
                worst <= 1e-6 * col_scale,
                "{fm:?} comp {k}: {worst} vs {col_scale}"
            );
        }
        assert!(scale > 0.0);
    }
}

/// Initial solve (eq. 21) is exact: T(0) = 0.
#[test]
fn initial_solution_has_zero_residual() {
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let mut c = PaperMpc::new(settings(fm));
        let o = c.update(&Measurement {
            t_s: 5.0,
            omega_rad_s: W,
            b_body_t: B,
        });
        assert!(o.f_norm < 1e-9, "{o:?}");
        assert!(o.v > 0.0 && o.m_x_am2.abs() <= 10.0);
        assert_eq!(o.phase, 1);
    }
}

/// Continuation on a frozen problem (fixed w, B, t with full horizon):
/// ||F|| falls by orders of magnitude from a poor initial guess.
#[test]
fn continuation_drives_residual_to_zero_on_frozen_problem() {
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        for (w, from_zero) in [
            ([0.01, 0.005, -0.004], true),
            ([0.03, -0.02, 0.025], true),
            // Start from the per-step projection (recovery without Newton);
            // from m_x = 0 the Predict case at the full initial tumble is
            // outside the continuation's basin (F grows), as is expected of
            // a method meant to track, not find, a solution.
            ([0.1, 0.1, 0.1], false),
            ([0.03, -0.02, 0.025], false),
        ] {
            let mut s = settings(fm);
            s.recovery_newton_iters = 0;
            let mut c = PaperMpc::new(s);
            if from_zero {
                c.set_u(&[[0.0, 10.0, 1e-5 / 20.0]; 10]);
            } else {
                c.recover(&w, &B, T_FULL);
            }
            let f0 = c.residual_norm(c.u(), &w, &B, T_FULL);
            for _ in 0..60 {
                c.continuation_step(&w, &B, T_FULL, 0.1, true, 10);
            }
            let f_end = c.residual_norm(c.u(), &w, &B, T_FULL);
            println!("{fm:?} w={w:?}: ||F|| {f0:e} -> {f_end:e}");
            assert!(f0 > 1e-4);
            assert!(f_end < 1e-4 * f0, "{fm:?} {w:?}: {f0} -> {f_end}");
            assert!(c.u().iter().all(|u| u[1] > 0.0));
        }
    }
}

/// Strongly saturated frozen problem: the bare continuation converges to
/// F = 0 but may land on the v < 0 branch at the first step (the failure the
/// paper warns about); through `update` the recovery keeps v > 0 throughout.
#[test]
fn saturated_problem_stays_on_positive_branch_via_recovery() {
    // Held field: with a constant measured B the problem is then truly frozen.
    let mut c = PaperMpc::new(settings(FieldModel::Hold));
    let mut f_last = f64::NAN;
    for k in 0..3000 {
        let o = c.update(&Measurement {
            t_s: 0.1 * k as f64,
            omega_rad_s: W,
            b_body_t: B,
        });
        assert!(o.v > 0.0 && o.m_x_am2.abs() <= 10.0, "{k}: {o:?}");
        f_last = o.f_norm;
    }
    println!(
        "final ||F|| {f_last:e}, recoveries {} ({:?})",
        c.recovery_count(),
        c.last_recovery_reason()
    );
    assert!(f_last < 1e-3, "{f_last}");
    assert!(c.u().iter().all(|u| u[1] > 0.0));
}

/// On a closed-loop run v stays > 0 and |m_x| <= m_max at every output.
#[test]
fn v_positive_and_dipole_bounded_in_closed_loop() {
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let mut c = PaperMpc::new(settings(fm));
        let mut n = 0;
        let mut min_v = f64::INFINITY;
        run_closed_loop(&mut c, 15.0, |o| {
            assert!(o.m_x_am2.is_finite() && o.m_x_am2.abs() <= 10.0, "{o:?}");
            assert!(o.v > 0.0 || o.recovered, "{o:?}");
            assert!(o.f_norm.is_finite());
            min_v = min_v.min(o.v);
            n += 1;
        });
        println!(
            "{fm:?}: {n} updates, min v {min_v:e}, recoveries {}",
            c.recovery_count()
        );
    }
}

/// Forcing U onto the v < 0 branch triggers a recovery that restores v > 0.
#[test]
fn recovery_restores_positive_branch() {
    // Budget 20: a Newton iteration with all K = 10 GMRES iterations and 8 line-search trials.
    let mut c = PaperMpc::new(MpcSettings {
        max_residual_evals: 20,
        ..MpcSettings::default()
    });
    let mut t = 0.0;
    for _ in 0..200 {
        c.update(&Measurement {
            t_s: t,
            omega_rad_s: W,
            b_body_t: B,
        });
        t += 0.1;
    }
    let before = c.recovery_count();
    let mut u = *c.u();
    for ui in u.iter_mut() {
        // Mirror image: still satisfies C = 0, dH/dv = 0 with rho < 0.
        ui[1] = -ui[1].abs();
        ui[2] = -ui[2].abs();
    }
    c.set_u(&u);
    let o = c.update(&Measurement {
        t_s: t,
        omega_rad_s: W,
        b_body_t: B,
    });
    assert!(o.recovered && o.m_x_am2 == 0.0, "{o:?}");
    assert_eq!(c.recovery_count(), before + 1);
    let o = finish_recovery(&mut c, &mut t);
    assert!(c.u().iter().all(|ui| ui[1] > 0.0), "{:?}", c.u());
    assert!(o.v > 0.0 && o.f_norm < 1e-3, "{o:?}");
    // The next ordinary update does not need another one.
    let o2 = c.update(&Measurement {
        t_s: t + 0.1,
        omega_rad_s: W,
        b_body_t: B,
    });
    assert!(!o2.recovered && o2.v > 0.0, "{o2:?}");
}

/// Updates (at a fixed sample) until the recovery in progress ends; each of them commands
/// m_x = 0, flags `recovered` and stays within the budget. Returns the last one's output.
fn finish_recovery(c: &mut PaperMpc, t: &mut f64) -> Output {
    let budget = c.settings().max_residual_evals;
    for _ in 0..50 {
        *t += 0.1;
        let o = c.update(&Measurement {
            t_s: *t,
            omega_rad_s: W,
            b_body_t: B,
        });
        assert!(usize::from(o.residual_evals) <= budget, "{o:?}");
        assert!(o.recovered, "{o:?}");
        if !c.recovering() {
            return o;
        }
        assert_eq!(o.m_x_am2, 0.0, "{o:?}");
    }
    panic!("recovery still running after 50 updates");
}

/// A non-finite U (e.g. corrupted memory) is also recovered.
#[test]
fn recovery_from_non_finite_u() {
    let mut c = PaperMpc::default();
    c.update(&Measurement {
        t_s: 0.0,
        omega_rad_s: W,
        b_body_t: B,
    });
    let mut u = *c.u();
    u[3] = [f64::NAN, f64::INFINITY, 0.0];
    c.set_u(&u);
    let o = c.update(&Measurement {
        t_s: 0.1,
        omega_rad_s: W,
        b_body_t: B,
    });
    assert!(o.recovered && o.m_x_am2 == 0.0, "{o:?}");
    let mut t = 0.1;
    let o = finish_recovery(&mut c, &mut t);
    assert!(o.m_x_am2.is_finite() && o.v > 0.0, "{o:?}");
    assert!(c.u().iter().flatten().all(|x| x.is_finite()));
}

#[test]
fn nan_and_absurd_measurements_give_zero_and_keep_state() {
    let mut a = PaperMpc::default();
    let mut b = PaperMpc::default();
    let bad = [
        Measurement {
            t_s: 0.0,
            omega_rad_s: [f64::NAN, 0.0, 0.0],
            b_body_t: B,
        },
        Measurement {
            t_s: 0.0,
            omega_rad_s: W,
            b_body_t: [0.0, f64::INFINITY, 0.0],
        },
        Measurement {
            t_s: f64::NAN,
            omega_rad_s: W,
            b_body_t: B,
        },
        Measurement {
            t_s: 0.0,
            omega_rad_s: [1e3, 0.0, 0.0],
            b_body_t: B,
        },
        Measurement {
            t_s: 0.0,
            omega_rad_s: W,
            b_body_t: [5.0, 0.0, 0.0],
        },
    ];
    for x in &bad {
        assert_eq!(a.update(x).m_x_am2, 0.0);
    }
    for k in 0..50 {
        let t = 0.1 * k as f64;
        for x in &bad {
            let o = a.update(&Measurement {
                t_s: x.t_s + t,
                ..*x
            });
            assert_eq!(o.m_x_am2, 0.0);
            assert!(!o.recovered);
        }
        let m = Measurement {
            t_s: t,
            omega_rad_s: W,
            b_body_t: B,
        };
        assert_eq!(a.update(&m), b.update(&m));
        // Repeated time stamp: zero command, no state change.
        assert_eq!(a.update(&m).m_x_am2, 0.0);
    }
    assert_eq!(a.u(), b.u());
}

#[test]
fn weight_switch_both_ways_with_hysteresis() {
    let mut c = PaperMpc::default();
    let thr = DEG_0_1_RAD_S;
    let hy = c.settings().hysteresis_rad_s;
    assert!(hy > 0.0);
    let seq: [(f64, u8, bool); 8] = [
        (5.0 * thr, 1, false),
        (1.05 * thr, 1, false),
        (-0.95 * thr, 2, true),     // |w_x| below threshold, sign irrelevant
        (thr + 0.5 * hy, 2, false), // inside the band: stay
        (-(thr + 0.5 * hy), 2, false),
        (-(thr + 1.5 * hy), 1, true), // above band (by |w_x|): back to 1
        (thr + 0.5 * hy, 1, false),   // above threshold: stay in 1
        (0.5 * thr, 2, true),
    ];
    for (k, (wx, phase, switched)) in seq.iter().enumerate() {
        let o = c.update(&Measurement {
            t_s: 0.1 * k as f64,
            omega_rad_s: [*wx, 0.01, -0.01],
            b_body_t: B,
        });
        assert_eq!(
            (o.phase, o.switched),
            (*phase, *switched),
            "step {k}: {o:?}"
        );
        let q = if *phase == 1 {
            c.settings().q1
        } else {
            c.settings().q2
        };
        assert_eq!(c.q(), q);
    }
    // Starting below threshold starts in condition 2.
    let mut c = PaperMpc::default();
    let o = c.update(&Measurement {
        t_s: 0.0,
        omega_rad_s: [0.5 * thr, 0.1, 0.1],
        b_body_t: B,
    });
    assert_eq!(o.phase, 2);
}

#[test]
fn reset_restarts_horizon_and_counters() {
    let mut c = PaperMpc::default();
    for k in 0..30 {
        c.update(&Measurement {
            t_s: 0.1 * k as f64,
            omega_rad_s: W,
            b_body_t: B,
        });
    }
    c.reset();
    assert_eq!(c.recovery_count(), 0);
    let o = c.update(&Measurement {
        t_s: 1000.0,
        omega_rad_s: W,
        b_body_t: B,
    });
    assert!(o.f_norm < 1e-9, "{o:?}");
}

/// Other const generics compile and run (e.g. a longer horizon).
#[test]
fn other_sizes_work() {
    let mut c = Mpc::<20, 8>::default();
    assert_eq!((c.settings().n, c.settings().k_max), (20, 8));
    for k in 0..50 {
        let o = c.update(&Measurement {
            t_s: 0.1 * k as f64,
            omega_rad_s: W,
            b_body_t: B,
        });
        assert!(o.m_x_am2.abs() <= 10.0 && o.v > 0.0);
        assert!(o.gmres_iterations <= 8);
    }
}

/// Full 250-minute closed loop, both field models (~3 s with the test profile's opt-level 2).
#[test]
fn closed_loop_250_min_detumbles() {
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let mut c = PaperMpc::new(settings(fm));
        let mut last_bad = 0.0;
        let mut t = 0.0;
        let p = run_closed_loop(&mut c, 250.0, |_| {});
        let _ = (&mut last_bad, &mut t);
        let thr = DEG_0_1_RAD_S;
        println!(
            "{fm:?}: final w = {:?}, recoveries {}",
            p.w,
            c.recovery_count()
        );
        assert!(p.w.iter().all(|w| w.abs() < thr), "{fm:?}: {:?}", p.w);
    }
}

/// The hard budget: over whole 250-min closed loops (both field models, both input
/// conventions, the recovery on, including a setting that recovers often) no update
/// evaluates F more often than `max_residual_evals`, and the continuation alone never more
/// than K + 3.
#[test]
fn residual_evaluations_per_update_never_exceed_the_budget() {
    let base = MpcSettings::default();
    let cases = [
        ("default", base),
        (
            "previous input",
            MpcSettings {
                apply: ApplyInput::Previous,
                ..base
            },
        ),
        (
            "predict, previous",
            MpcSettings {
                field_model: FieldModel::Predict,
                apply: ApplyInput::Previous,
                ..base
            },
        ),
        (
            // The old default regime: saturates, v crosses 0, tens of recoveries per run.
            "Tf 25 s, N 10, tight bound",
            MpcSettings {
                tf_s: 25.0,
                r2: 1e-5,
                field_model: FieldModel::Hold,
                apply: ApplyInput::Updated,
                f_norm_bound: 1.5,
                recovery_newton_iters: 6,
                max_residual_evals: 13,
                ..base
            },
        ),
    ];
    for (name, s) in cases {
        let mut c = Mpc::<10, 10>::new(s);
        let (mut worst, mut n, mut rec_updates) = (0, 0u64, 0u64);
        let mut hist = [0u64; 65];
        run_closed_loop(&mut c, 250.0, |o| {
            let e = usize::from(o.residual_evals);
            assert!(
                e <= s.max_residual_evals,
                "{name}: {e} > {}: {o:?}",
                s.max_residual_evals
            );
            if !o.recovered {
                assert!(e <= 13, "{name}: continuation {e}: {o:?}");
            } else {
                rec_updates += 1;
            }
            hist[e.min(64)] += 1;
            worst = worst.max(e);
            n += 1;
        });
        println!(
            "{name}: {n} updates, worst {worst} evaluations (budget {}), {} recoveries over {rec_updates} updates",
            s.max_residual_evals,
            c.recovery_count()
        );
        assert_eq!(n, 150_000);
    }
    // The flight default (f32, N = 20) over a whole run.
    let mut c = flight_core::mpc::DefaultMpcF32::default();
    let budget = c.settings().max_residual_evals;
    let mut worst = 0;
    run_closed_loop(&mut c, 250.0, |o| {
        assert!(usize::from(o.residual_evals) <= budget, "{o:?}");
        worst = worst.max(usize::from(o.residual_evals));
    });
    println!(
        "DefaultMpcF32: worst {worst} of {budget}, {} recoveries",
        c.recovery_count()
    );
}

/// With the recovery off (the paper's algorithm) a trigger is only counted.
#[test]
fn recovery_off_only_counts_triggers() {
    let mut c = PaperMpc::new(MpcSettings {
        recovery: RecoveryMode::Off,
        ..MpcSettings::default()
    });
    let mut t = 0.0;
    for _ in 0..200 {
        c.update(&Measurement {
            t_s: t,
            omega_rad_s: W,
            b_body_t: B,
        });
        t += 0.1;
    }
    let mut u = *c.u();
    for ui in u.iter_mut() {
        ui[1] = -ui[1].abs();
        ui[2] = -ui[2].abs();
    }
    c.set_u(&u);
    let o = c.update(&Measurement {
        t_s: t,
        omega_rad_s: W,
        b_body_t: B,
    });
    assert!(!o.recovered && !c.recovering(), "{o:?}");
    assert_eq!((c.recovery_count(), c.trigger_count()), (0, 1));
    assert!(usize::from(o.residual_evals) <= 13);
}

/// `apply = previous` commands the U[0] of the update before (a one-period delay).
#[test]
fn previous_input_is_the_one_before_the_update() {
    let mut a = PaperMpc::new(MpcSettings {
        apply: ApplyInput::Updated,
        ..MpcSettings::default()
    });
    let mut p = PaperMpc::new(MpcSettings {
        apply: ApplyInput::Previous,
        ..MpcSettings::default()
    });
    let mut last = f64::NAN;
    for k in 0..50 {
        let m = Measurement {
            t_s: 0.1 * k as f64,
            omega_rad_s: W,
            b_body_t: B,
        };
        let oa = a.update(&m);
        let op = p.update(&m);
        if k > 0 {
            assert_eq!(op.m_x_am2, last, "{k}");
        }
        last = oa.m_x_am2;
    }
}

/// The flight default (f32, `DefaultMpcF32`) never triggers a recovery over a whole 250-min
/// run of the test plant (counted with the recovery off, so the run is the paper's algorithm)
/// and detumbles.
#[test]
fn default_never_triggers_a_recovery() {
    let mut c = flight_core::mpc::DefaultMpcF32::new(MpcSettings {
        recovery: RecoveryMode::Off,
        ..MpcSettings::default()
    });
    let mut min_v = f64::INFINITY;
    let p = run_closed_loop(&mut c, 250.0, |o| min_v = min_v.min(o.v));
    println!("final w {:?}, min v {min_v}", p.w);
    assert_eq!(
        c.trigger_count(),
        0,
        "{:?} at ||F|| = {}",
        c.last_recovery_reason(),
        c.trigger_f_norm()
    );
    assert!(min_v > 0.0);
    assert!(p.w.iter().all(|w| w.abs() < DEG_0_1_RAD_S), "{:?}", p.w);
}
