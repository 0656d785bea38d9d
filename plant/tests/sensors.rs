//! Sensor models: exact protocol quantisation in ideal mode, noise statistics in realistic
//! mode, sampling/hold/fresh semantics.

// Per-axis index loops read closer to the maths here.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;
use plant::gyro::Gyro;
use plant::magnetometer::Magnetometer;
use plant::scenario::{GyroSettings, MagnetometerSettings, SensorMode};
use plant::{Scenario, Simulation};
use protocol::scale::{roundtrip_i16, FIELD_LSB_T, RATE_LSB_RAD_S, RATE_MAX_RAD_S};

const N: usize = 40_000;

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

/// Tolerances: the sample mean is within 5 standard errors (sigma / sqrt(N)) plus half an LSB
/// of quantisation bias; the sample std within 5 of its standard errors (sigma / sqrt(2N),
/// 1.8 % at N = 40 000) plus the quantisation's LSB^2/12 variance.
fn check_stats(name: &str, x: &[f64], mean: f64, sigma: f64, lsb: f64) {
    let (m, s) = mean_std(x);
    let n = x.len() as f64;
    let tol_m = 5.0 * sigma / n.sqrt() + 0.5 * lsb;
    let s_want = (sigma * sigma + lsb * lsb / 12.0).sqrt();
    let tol_s = 5.0 * s_want / (2.0 * n).sqrt();
    println!(
        "{name}: mean {m:e} (want {mean:e} +- {tol_m:e}), std {s:e} (want {s_want:e} +- {tol_s:e})"
    );
    assert!((m - mean).abs() < tol_m, "{name} mean");
    assert!((s - s_want).abs() < tol_s, "{name} std");
}

#[test]
fn gyro_noise_and_bias_statistics_match_settings() {
    let cfg = GyroSettings {
        mode: SensorMode::Realistic,
        sample_period_s: 0.1,
        noise_sigma_rad_s: 3.5e-4,
        bias_rad_s: [1e-3, -7e-4, 5e-4],
        bias_walk_rad_s_per_sqrt_s: 0.0,
        ..GyroSettings::default()
    };
    let mut g = Gyro::new(&cfg, 42, 0.02);
    let w = Vector3::new(0.05, -0.02, 0.1);
    let mut xs = vec![Vec::new(); 3];
    for k in 0..N {
        let t = k as f64 * 0.1;
        assert!(g.due(t));
        g.take(t, &w);
        let s = g.read();
        for i in 0..3 {
            xs[i].push(s.rate_rad_s[i]);
        }
    }
    for i in 0..3 {
        check_stats(
            &format!("gyro axis {i}"),
            &xs[i],
            w[i] + cfg.bias_rad_s[i],
            cfg.noise_sigma_rad_s,
            RATE_LSB_RAD_S,
        );
    }
}

#[test]
fn gyro_bias_random_walk_increments_match_settings() {
    // With no white noise, successive differences are the walk increments N(0, s^2 dt).
    let cfg = GyroSettings {
        mode: SensorMode::Realistic,
        noise_sigma_rad_s: 0.0,
        bias_rad_s: [0.0; 3],
        bias_walk_rad_s_per_sqrt_s: 1e-2,
        sample_period_s: 0.1,
        range_rad_s: 1e9,
        errors: None,
    };
    let mut g = Gyro::new(&cfg, 7, 0.02);
    let mut d = Vec::new();
    for k in 0..N {
        let t = k as f64 * 0.1;
        assert!(g.due(t));
        // True rate = minus the walk so far: the output is then exactly this sample's walk
        // increment (and stays inside the bus range however far the walk wanders).
        let before = g.bias_walk_rad_s()[0];
        g.take(t, &Vector3::new(-before, 0.0, 0.0));
        let x = g.read().rate_rad_s[0];
        if k == 0 {
            assert_eq!(x, 0.0, "no walk step before the first sample");
        } else {
            d.push(x);
        }
    }
    check_stats(
        "gyro bias walk increments",
        &d,
        0.0,
        1e-2 * 0.1f64.sqrt(),
        RATE_LSB_RAD_S,
    );
}

#[test]
fn magnetometer_noise_bias_and_torquer_coupling_statistics() {
    let cfg = MagnetometerSettings {
        mode: SensorMode::Realistic,
        noise_sigma_t: 5e-8,
        bias_t: [3e-7, -2e-7, 1.5e-7],
        torquer_coupling_t_per_am2: 1e-6,
        ..MagnetometerSettings::default()
    };
    let mut m = Magnetometer::new(&cfg, 42, 0.02);
    let b = Vector3::new(2.1e-5, -3.3e-5, 1.2e-5);
    let mx = 5.0;
    let mut xs = vec![Vec::new(); 3];
    for k in 0..N {
        let t = k as f64 * 0.1;
        assert!(m.due(t));
        m.take(t, &b, mx, 0.0);
        let s = m.read();
        for i in 0..3 {
            xs[i].push(s.field_t[i]);
        }
    }
    let extra = [1e-6 * mx, 0.0, 0.0];
    for i in 0..3 {
        check_stats(
            &format!("mag axis {i}"),
            &xs[i],
            b[i] + cfg.bias_t[i] + extra[i],
            cfg.noise_sigma_t,
            FIELD_LSB_T,
        );
    }
}

#[test]
fn ideal_sensors_report_exactly_the_bus_roundtrip_of_truth() {
    let s = Scenario::default();
    let mut sim = Simulation::new(&s).unwrap();
    for k in 0..50 {
        sim.command_dipole(if k % 2 == 0 { 10.0 } else { -3.0 });
        sim.advance(0.1).unwrap();
        let tr = sim.truth();
        let g = sim.sample_gyro();
        let m = sim.sample_mag();
        assert!(g.fresh && m.fresh);
        assert_eq!(g.t_s, tr.t_s);
        for i in 0..3 {
            assert_eq!(
                g.rate_rad_s[i],
                roundtrip_i16(tr.w_rad_s[i], RATE_LSB_RAD_S)
            );
            assert_eq!(
                m.field_t[i],
                roundtrip_i16(tr.b_body_nt[i] * 1e-9, FIELD_LSB_T)
            );
            assert!(!g.saturated[i] && !m.saturated[i]);
        }
        // Second read of the same sample is not fresh but identical otherwise.
        let g2 = sim.sample_gyro();
        assert!(!g2.fresh && g2.rate_rad_s == g.rate_rad_s);
    }
}

#[test]
fn saturation_is_flagged_and_clipped() {
    let cfg = GyroSettings {
        range_rad_s: 0.5,
        ..GyroSettings::default()
    };
    let mut g = Gyro::new(&cfg, 1, 0.02);
    g.due(0.0);
    g.take(0.0, &Vector3::new(0.7, -0.2, -3.0));
    let s = g.read();
    assert_eq!(s.saturated, [true, false, true]);
    assert_eq!(s.rate_rad_s[0], roundtrip_i16(0.5, RATE_LSB_RAD_S));
    assert_eq!(s.rate_rad_s[2], roundtrip_i16(-0.5, RATE_LSB_RAD_S));
    // Past the bus range the protocol's own clamp and flag apply.
    let cfg = GyroSettings::default();
    let mut g = Gyro::new(&cfg, 1, 0.02);
    g.due(0.0);
    g.take(0.0, &Vector3::new(2.0, 0.0, 0.0));
    let s = g.read();
    assert!(s.saturated[0]);
    assert!((s.rate_rad_s[0] - RATE_MAX_RAD_S).abs() < 1e-12);
}

#[test]
fn sensors_sample_at_their_own_rate_and_hold() {
    let mut s = Scenario::default();
    s.gyro.sample_period_s = 0.2;
    s.magnetometer.sample_period_s = 0.5;
    let mut sim = Simulation::new(&s).unwrap();
    let (mut ng, mut nm) = (0, 0);
    let _ = (sim.sample_gyro(), sim.sample_mag()); // the t = 0 samples
    let mut last = sim.sample_gyro();
    for k in 1..=20 {
        sim.advance(0.1).unwrap();
        let g = sim.sample_gyro();
        let m = sim.sample_mag();
        ng += g.fresh as u32;
        nm += m.fresh as u32;
        assert_eq!(g.fresh, k % 2 == 0, "step {k}");
        assert_eq!(m.fresh, k % 5 == 0, "step {k}");
        if !g.fresh {
            assert_eq!(g.rate_rad_s, last.rate_rad_s);
        }
        last = g;
    }
    assert_eq!((ng, nm), (10, 4));
}
