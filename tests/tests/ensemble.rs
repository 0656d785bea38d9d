//! Seeded ensembles on the paper's case, 250 simulated minutes each (the loop is chaotic:
//! a 1e-9 rad/s change grows to 0.1 deg/s within ~40 min, so one run proves little).
use flight::ControllerChoice;
use hil::ensemble::{run_members, stats, Perturbation};
use hil::run::RunOptions;

fn jobs() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Paper Fig. 2: MPC detumbles all three axes within 250 min. Required of the default MPC
/// (f32, Tf 22 s, updated U[0], budget 13), as the README says: all 8
/// perturbed members (sigma 1e-3 rad/s per axis), median within 60 min, v > 0 throughout, no
/// recovery or trigger, and ||F|| < 1.5 away from weight switches from the first update on.
#[test]
fn mpc_ensemble_detumbles_8_of_8_with_median_within_60_min() {
    let base = RunOptions::paper(ControllerChoice::Mpc);
    let p = Perturbation {
        omega_sigma_rad_s: 1e-3,
        vary_seed: false,
    };
    let idx: Vec<usize> = (0..8).collect();
    let r = run_members(&base, &p, &idx, jobs(), |_| {}).unwrap();
    let s = stats(&r);
    eprintln!("MPC ensemble: {s:?}");
    assert_eq!(base.flight.mpc_precision, flight::config::MpcPrecision::F32);
    assert_eq!(s.detumbled, 8, "{s:?}");
    let median = s.median_s.expect("a median");
    assert!(median <= 3600.0, "median {median} s: above 60 min");
    assert!(
        r.iter()
            .all(|m| m.recoveries == 0 && m.recovery_triggers.values().all(|n| *n == 0)),
        "no member may recover or trigger: {r:?}"
    );
    assert!(r.iter().all(|m| m.min_v_am2 > 0.0), "v must stay > 0");
    // Paper Fig. 4: ||F|| < 1.5 apart from switch instants (the harness leaves out the 10
    // steps after a switch): in every member, from the first update on.
    for m in &r {
        assert!(
            m.last_f_norm_over_1_5_s.is_none(),
            "member {}: ||F|| > 1.5 at {:?} s",
            m.index,
            m.last_f_norm_over_1_5_s
        );
    }
    assert!(r.iter().all(|m| m.frames_rejected == 0));
    // Members differ: the perturbation is real.
    assert!(r.windows(2).all(|w| w[0].omega0_rad_s != w[1].omega0_rad_s));
}

/// Paper Fig. 1: B-dot never detumbles w_x in 250 min (no member of 4).
#[test]
fn bdot_ensemble_never_detumbles_x() {
    let base = RunOptions::paper(ControllerChoice::Bdot);
    let p = Perturbation {
        omega_sigma_rad_s: 1e-3,
        vary_seed: false,
    };
    let r = run_members(&base, &p, &[0, 1, 2, 3], jobs(), |_| {}).unwrap();
    let s = stats(&r);
    assert_eq!((s.detumbled, s.x_detumbled), (0, 0), "{s:?}");
    assert!(
        r.iter().all(|m| m.final_rates_deg_s[0].abs() > 4.0),
        "{r:?}"
    );
}
