//! Attitude dynamics against conservation laws and the torque law.

use std::time::Instant;

use nalgebra::Vector3;
use plant::attitude::{angular_momentum_eci, kinetic_energy};
use plant::{Scenario, Simulation};

/// Torque-free (no command, disturbances off) over the paper's 250 min at the default step:
/// energy, |H| and the inertial H vector are conserved. Reference values come from the
/// initial conditions alone (1/2 w0^T J w0 and J w0 with identity attitude).
#[test]
fn torque_free_run_conserves_energy_and_angular_momentum() {
    let s = Scenario::default();
    let j = Vector3::from(s.spacecraft.inertia_kg_m2);
    let w0 = Vector3::from(s.initial.omega0_rad_s);
    let e0 = 0.5 * (j.x * w0.x * w0.x + j.y * w0.y * w0.y + j.z * w0.z * w0.z);
    let h0 = Vector3::new(j.x * w0.x, j.y * w0.y, j.z * w0.z);
    let mut sim = Simulation::new(&s).unwrap();
    let start = Instant::now();
    let (mut de, mut dh, mut dhv) = (0.0f64, 0.0f64, 0.0f64);
    let cp = s.sim.control_period_s;
    let n = (s.sim.duration_s / cp).round() as u64;
    for k in 0..n {
        sim.command_dipole(0.0);
        sim.advance(cp).unwrap();
        if k % 100 == 99 {
            let a = sim.attitude();
            let e = kinetic_energy(&j, &a.w);
            let h = angular_momentum_eci(&j, &a);
            de = de.max((e - e0).abs() / e0);
            dh = dh.max((h.norm() - h0.norm()).abs() / h0.norm());
            dhv = dhv.max((h - h0).norm() / h0.norm());
        }
    }
    let wall = start.elapsed().as_secs_f64();
    assert!((sim.time_s() - s.sim.duration_s).abs() < 1e-6);
    println!(
        "250 min torque-free, h = {} s: max rel. energy drift {de:e}, |H| drift {dh:e}, \
         H_eci vector drift {dhv:e}; wall time {wall:.2} s",
        s.sim.integrator_step_s
    );
    assert!(de < 1e-9 && dh < 1e-9 && dhv < 1e-9);
}

/// The magnetic torque does work at the rate w . (m x B): checked from truth rows, with the
/// torque evaluated independently from the logged body field and dipole.
#[test]
fn magnetic_torque_changes_energy_at_the_rate_w_dot_m_cross_b() {
    let mut s = Scenario::default();
    s.sim.integrator_step_s = 0.01;
    let j = Vector3::from(s.spacecraft.inertia_kg_m2);
    let mut sim = Simulation::new(&s).unwrap();
    sim.advance(123.4).unwrap();
    sim.command_dipole(7.0);
    let energy = |w: [f64; 3]| kinetic_energy(&j, &Vector3::from(w));
    let dt = 0.01;
    let a = sim.truth();
    sim.advance(dt).unwrap();
    let b = sim.truth();
    let power = |r: &plant::TruthRow| {
        let m = Vector3::new(r.mx_am2, 0.0, 0.0);
        let bb = Vector3::from(r.b_body_nt) * 1e-9;
        Vector3::from(r.w_rad_s).dot(&m.cross(&bb))
    };
    let p_mid = 0.5 * (power(&a) + power(&b));
    let de = energy(b.w_rad_s) - energy(a.w_rad_s);
    assert_eq!(a.mx_am2, 7.0);
    assert!(power(&a).abs() > 1e-7, "test needs a non-trivial torque");
    assert!(
        (de / dt - p_mid).abs() < 1e-3 * p_mid.abs(),
        "{} vs {p_mid}",
        de / dt
    );
}

/// Axisymmetric body (Jy = Jz) torque-free: w_x is constant and (w_y, w_z) rotates at
/// lambda = (Jz - Jx) / Jz * w_x (closed-form solution of Euler's equations).
#[test]
fn axisymmetric_precession_matches_closed_form() {
    let mut s = Scenario::default();
    s.spacecraft.inertia_kg_m2 = [0.0045870, 0.031420, 0.031420];
    let j = s.spacecraft.inertia_kg_m2;
    let w0 = s.initial.omega0_rad_s;
    let mut sim = Simulation::new(&s).unwrap();
    let t = 600.0;
    sim.advance(t).unwrap();
    let lambda = (j[2] - j[0]) / j[2] * w0[0];
    let (sl, cl) = (lambda * t).sin_cos();
    let want = [w0[0], w0[1] * cl + w0[2] * sl, -w0[1] * sl + w0[2] * cl];
    let w = sim.omega_rad_s();
    for i in 0..3 {
        assert!((w[i] - want[i]).abs() < 1e-10, "{w:?} vs {want:?}");
    }
}

/// The paper's Fig. 1 qualitatively: single-axis B-dot (m_x = -m_max sign(dBx/dt) on the
/// measured field) removes energy and reduces the transverse rates but does not converge in
/// 250 min, and leaves the x rate, which m_x cannot torque, largely in place. (With 10 A m^2
/// the torque quickly drives w nearly parallel to B, the LaSalle set the paper mentions, where
/// dBx/dt ~ 0; further progress then rides on the slow orbital turning of B.)
#[test]
fn single_axis_bdot_damps_transverse_rates_over_250_min() {
    let s = Scenario::default();
    let j = Vector3::from(s.spacecraft.inertia_kg_m2);
    let mut sim = Simulation::new(&s).unwrap();
    let dt = s.sim.control_period_s;
    let w0 = sim.omega_rad_s();
    let e0 = kinetic_energy(&j, &Vector3::from(w0));
    let mut prev = sim.sample_mag().field_t[0];
    let n = (s.sim.duration_s / dt).round() as usize;
    for _ in 0..n {
        sim.advance(dt).unwrap();
        let bx = sim.sample_mag().field_t[0];
        let d = bx - prev;
        prev = bx;
        sim.command_dipole(if d > 0.0 {
            -10.0
        } else if d < 0.0 {
            10.0
        } else {
            0.0
        });
    }
    let w = sim.omega_rad_s();
    let e = kinetic_energy(&j, &Vector3::from(w));
    let wt0 = (w0[1] * w0[1] + w0[2] * w0[2]).sqrt();
    let wt = (w[1] * w[1] + w[2] * w[2]).sqrt();
    println!(
        "B-dot 250 min: energy {e0:e} -> {e:e} J, |w_yz| {wt0} -> {wt} rad/s, w_x {} -> {}",
        w0[0], w[0]
    );
    assert!(e < 0.95 * e0 && e > 0.2 * e0);
    assert!(wt < wt0);
    assert!((w[0] - w0[0]).abs() < 0.02);
}
