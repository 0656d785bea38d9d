//! Orbit propagation against two-body invariants and the sun-synchronous J2 rate.

use plant::orbit::{Elements, Orbit, J2};

const MU: f64 = 398_600.441_8;

fn paper_elements() -> Elements {
    Elements {
        a_km: 6691.6,
        e: 0.00046440,
        i: 96.700f64.to_radians(),
        raan: 100.90f64.to_radians(),
        argp: 119.70f64.to_radians(),
        m0: 240.49f64.to_radians(),
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[test]
fn radius_stays_between_perigee_and_apogee_and_invariants_hold() {
    let el = paper_elements();
    let o = Orbit::new(el, MU, None);
    let (rp, ra) = (el.a_km * (1.0 - el.e), el.a_km * (1.0 + el.e));
    let h_want = (MU * el.a_km * (1.0 - el.e * el.e)).sqrt();
    let (mut rmin, mut rmax) = (f64::MAX, 0.0f64);
    for k in 0..=30_000 {
        let s = o.state_at(k as f64 * 0.5);
        let r = norm(s.r_km);
        assert!(
            r >= rp * (1.0 - 1e-12) && r <= ra * (1.0 + 1e-12),
            "r = {r}"
        );
        rmin = rmin.min(r);
        rmax = rmax.max(r);
        // Vis-viva and specific angular momentum: independent two-body invariants.
        let v = norm(s.v_km_s);
        let energy = 0.5 * v * v - MU / r;
        assert!((energy + MU / (2.0 * el.a_km)).abs() < 1e-10 * MU / el.a_km);
        assert!((norm(cross(s.r_km, s.v_km_s)) - h_want).abs() < 1e-9 * h_want);
    }
    // Over 2.7 orbits both apsides are visited.
    assert!(
        (rmin - rp).abs() < 1e-3 && (rmax - ra).abs() < 1e-3,
        "{rmin} {rmax}"
    );
    // Initial position matches the elements: u = argp + true anomaly.
    let s0 = o.state_at(0.0);
    let z_over_r = s0.r_km[2] / norm(s0.r_km);
    assert!((z_over_r - el.i.sin() * s0.arg_latitude.sin()).abs() < 1e-12);
}

/// Times when the argument of latitude wraps through 0, found by bisection.
fn node_crossings(o: &Orbit, t_end: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let dt = 1.0;
    let mut t = 0.0;
    let mut u_prev = o.state_at(0.0).arg_latitude;
    while t < t_end {
        let u = o.state_at(t + dt).arg_latitude;
        if u < u_prev {
            let (mut lo, mut hi) = (t, t + dt);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if o.state_at(mid).arg_latitude > u_prev - 1e-9 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            out.push(0.5 * (lo + hi));
        }
        u_prev = u;
        t += dt;
    }
    out
}

#[test]
fn period_between_ascending_nodes_is_the_kepler_period() {
    let el = paper_elements();
    let o = Orbit::new(el, MU, None);
    let want = std::f64::consts::TAU * (el.a_km.powi(3) / MU).sqrt();
    let c = node_crossings(&o, 4.0 * want);
    assert!(c.len() >= 3);
    for w in c.windows(2) {
        let p = w[1] - w[0];
        assert!((p - want).abs() < 1e-6, "period {p} vs {want}");
    }
    println!(
        "ascending-node period {} s, 2 pi sqrt(a^3/mu) = {want} s",
        c[1] - c[0]
    );
}

#[test]
fn j2_secular_drift_makes_the_paper_orbit_sun_synchronous() {
    // The paper calls its orbit sun-synchronous: the node must regress eastward at
    // 360 deg per tropical year (1.991e-7 rad/s). Measured from the orbit normal r x v.
    let el = paper_elements();
    let o = Orbit::new(
        el,
        MU,
        Some(J2 {
            j2: 1.082_626_68e-3,
            radius_km: 6378.137,
        }),
    );
    let node = |t: f64| {
        let s = o.state_at(t);
        let h = cross(s.r_km, s.v_km_s);
        h[0].atan2(-h[1])
    };
    let day = 86_400.0;
    let rate = (node(10.0 * day) - node(0.0)) / (10.0 * day);
    let sso = std::f64::consts::TAU / (365.242_19 * day);
    assert!(
        (rate / sso - 1.0).abs() < 0.01,
        "RAAN rate {rate} vs SSO {sso}"
    );
    assert!((node(0.0) - el.raan).abs() < 1e-12);
}
