//! Closed-loop sanity check: RK4 rigid body (the test plant of `tests/common`) + rotating
//! dipole-like field.
//!
//! `cargo run --release -p flight-core --example closed_loop -- <law> [min] [key=val ...]`
//! with `<law>` one of `bdot`, `bdot-sign`, `bdot-prop`, `hold`, `predict`;
//! keys: `tf`, `alpha`, `zeta`, `hyst_deg`, `fbound`, `n`/`k` (N, K pairs: 10/5, 10/10, 10/15, 10/20,
//! 20/10, 20/20, 20/30, 5/5, 5/10), `csv`,
//! `phase0` (orbit phase at t = 0, rad).

use flight_core::bdot::{Bdot, BdotLaw, BdotSettings};
use flight_core::mpc::{FieldModel, Mpc, MpcSettings};
use flight_core::{Controller, Measurement, Output};
use std::io::Write;

/// The shared test plant (RK4 rigid body with the paper's inertia, attitude quaternion), also
/// used by the integration tests and the MCU cycle bench; the field is the example's own below.
#[path = "../tests/common/mod.rs"]
mod common;

use common::Plant;

const B0_T: f64 = 2.0e-5; // dipole equatorial strength: |B| spans 20-40 uT
const THR: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// Inertial field on a circular polar orbit in the x-z plane, dipole along -z.
///
/// The orbit of `common::field_orbit` with the phase of key `phase0`, but not that function:
/// it multiplies in another order and uses `std`'s cos/sin rather than `libm`'s, so the
/// last bits differ and the example's (chaotic) closed-loop figures would change.
fn field_inertial(t: f64) -> [f64; 3] {
    let th = 2.0 * std::f64::consts::PI * t / common::ORBIT_S + phase0();
    let r = [th.cos(), 0.0, th.sin()];
    let m = [0.0, 0.0, -1.0];
    let mr = m[2] * r[2];
    [
        B0_T * (3.0 * mr * r[0] - m[0]),
        B0_T * (3.0 * mr * r[1] - m[1]),
        B0_T * (3.0 * mr * r[2] - m[2]),
    ]
}

static PHASE0: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Orbit phase at t = 0, rad (key `phase0`, default 0.3).
fn phase0() -> f64 {
    f64::from_bits(PHASE0.load(std::sync::atomic::Ordering::Relaxed))
}

#[derive(Default)]
struct Stats {
    last_violation_s: f64,
    first_wx_below_s: Option<f64>,
    peak_wy: f64,
    peak_wz: f64,
    min_v: f64,
    max_f: f64,
    max_f_all: f64,
    switches: u32,
    recoveries: u32,
    bad_recoveries: u32,
    sat_frac: f64,
    n: u64,
}

fn run<C: Controller>(
    ctrl: &mut C,
    minutes: f64,
    mpc: bool,
    csv: Option<&str>,
    mut probe: impl FnMut(&C, &Output),
) -> Stats {
    let dt = 0.1;
    let sub = 5;
    // w0 = 0.1 rad/s per axis, body axes aligned with the inertial ones.
    let mut plant = Plant::paper();
    let mut st = Stats {
        min_v: f64::INFINITY,
        ..Default::default()
    };
    let mut file = csv.map(|p| std::io::BufWriter::new(std::fs::File::create(p).unwrap()));
    let steps = (minutes * 60.0 / dt) as u64;
    let mut since_switch = u32::MAX;
    for k in 0..steps {
        let t = k as f64 * dt;
        let w = plant.w;
        let b = common::to_body(&plant.q, &field_inertial(t));
        let out: Output = ctrl.update(&Measurement {
            t_s: t,
            omega_rad_s: w,
            b_body_t: b,
        });
        probe(ctrl, &out);
        if w.iter().any(|x| x.abs() >= THR) {
            st.last_violation_s = t;
        }
        if st.first_wx_below_s.is_none() && w[0].abs() < THR {
            st.first_wx_below_s = Some(t);
        }
        st.peak_wy = st.peak_wy.max(w[1].abs());
        st.peak_wz = st.peak_wz.max(w[2].abs());
        if out.switched {
            st.switches += 1;
            since_switch = 0;
        } else {
            since_switch = since_switch.saturating_add(1);
        }
        if out.recovered {
            st.recoveries += 1;
            if out.f_norm > 1.5 {
                st.bad_recoveries += 1;
            }
        }
        if mpc && k > 0 {
            st.min_v = st.min_v.min(out.v);
            st.max_f_all = st.max_f_all.max(out.f_norm);
            // "Apart from switch instants": the switch sample and the next
            // two, while the dead-beat continuation absorbs the jump.
            if since_switch > 2 {
                st.max_f = st.max_f.max(out.f_norm);
            }
        }
        if out.m_x_am2.abs() > 9.99 {
            st.sat_frac += 1.0;
        }
        st.n += 1;
        if let Some(f) = file.as_mut() {
            if k % 10 == 0 {
                writeln!(
                    f,
                    "{t:.1},{:.6e},{:.6e},{:.6e},{:.4},{:.4e},{:.4e},{}",
                    w[0], w[1], w[2], out.m_x_am2, out.v, out.f_norm, out.phase
                )
                .unwrap();
            }
        }
        if k % (600 * 10 * 5) == 0 {
            let d = 180.0 / std::f64::consts::PI;
            eprintln!(
                "t={:6.1} min  w[deg/s]=[{:8.4} {:8.4} {:8.4}] mx={:7.3} v={:.2e} F={:.2e} ph={}",
                t / 60.0,
                w[0] * d,
                w[1] * d,
                w[2] * d,
                out.m_x_am2,
                out.v,
                out.f_norm,
                out.phase
            );
        }
        for j in 0..sub {
            let h = dt / sub as f64;
            // Sub-step j starts at t + j h (set, not accumulated in the plant's clock).
            plant.t = t + j as f64 * h;
            plant.step(h, &field_inertial, &|_, _| [out.m_x_am2, 0.0, 0.0]);
        }
    }
    st.sat_frac /= st.n as f64;
    let d = 180.0 / std::f64::consts::PI;
    eprintln!(
        "final w[deg/s]=[{:.4} {:.4} {:.4}]",
        plant.w[0] * d,
        plant.w[1] * d,
        plant.w[2] * d
    );
    st
}

fn run_mpc<const N: usize, const K: usize>(
    set: MpcSettings,
    minutes: f64,
    csv: Option<&str>,
) -> (Stats, u32) {
    let mut c = Mpc::<N, K>::new(set);
    let mut reasons = std::collections::BTreeMap::new();
    let st = run(&mut c, minutes, true, csv, |c, o| {
        if o.recovered {
            *reasons
                .entry(format!("{:?}", c.last_recovery_reason()))
                .or_insert(0u32) += 1;
        }
    });
    eprintln!("recovery reasons: {reasons:?}");

    let r = c.recovery_count();
    (st, r)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let law = args.first().map(String::as_str).unwrap_or("hold");
    let minutes: f64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(250.0);
    let mut set = MpcSettings::default();
    let mut n = 10;
    let mut k = 10;
    let mut csv: Option<String> = None;
    PHASE0.store(0.3f64.to_bits(), std::sync::atomic::Ordering::Relaxed);
    for kv in args.iter().skip(2) {
        let (key, v) = kv.split_once('=').expect("key=value");
        let x: f64 = v.parse().unwrap_or(0.0);
        match key {
            "tf" => set.tf_s = x,
            "alpha" => set.alpha = x,
            "zeta" => set.zeta = x,
            "h" => set.h = x,
            "hyst_deg" => set.hysteresis_rad_s = x.to_radians(),
            "fbound" => set.f_norm_bound = x,
            "n" => n = x as usize,
            "k" => k = x as usize,
            "csv" => csv = Some(v.to_string()),
            "phase0" => PHASE0.store(x.to_bits(), std::sync::atomic::Ordering::Relaxed),
            _ => panic!("unknown key {key}"),
        }
    }
    let d = 180.0 / std::f64::consts::PI;
    let t0 = std::time::Instant::now();
    let (st, rec) = match law {
        "bdot" | "bdot-sign" | "bdot-prop" => {
            let bs = BdotSettings {
                law: match law {
                    "bdot-sign" => BdotLaw::Sign,
                    "bdot-prop" => BdotLaw::Proportional,
                    _ => BdotLaw::Paper,
                },
                ..Default::default()
            };
            let mut c = Bdot::new(bs);
            (run(&mut c, minutes, false, csv.as_deref(), |_, _| {}), 0)
        }
        _ => {
            set.field_model = if law == "predict" {
                FieldModel::Predict
            } else {
                FieldModel::Hold
            };
            let c = csv.as_deref();
            match (n, k) {
                (10, 5) => run_mpc::<10, 5>(set, minutes, c),
                (10, 15) => run_mpc::<10, 15>(set, minutes, c),
                (10, 20) => run_mpc::<10, 20>(set, minutes, c),
                (20, 10) => run_mpc::<20, 10>(set, minutes, c),
                (20, 20) => run_mpc::<20, 20>(set, minutes, c),
                (20, 30) => run_mpc::<20, 30>(set, minutes, c),
                (5, 5) => run_mpc::<5, 5>(set, minutes, c),
                (5, 10) => run_mpc::<5, 10>(set, minutes, c),
                _ => run_mpc::<10, 10>(set, minutes, c),
            }
        }
    };
    println!(
        "law={law} minutes={minutes} n={n} k={k} tf={} zeta={} alpha={}",
        set.tf_s, set.zeta, set.alpha
    );
    println!(
        "detumbled(all |w|<0.1deg/s to the end): {}  last violation {:.1} min; first |wx|<0.1deg/s at {}",
        st.last_violation_s < minutes * 60.0 - 0.2,
        st.last_violation_s / 60.0,
        st.first_wx_below_s
            .map(|t| format!("{:.1} min", t / 60.0))
            .unwrap_or("never".into())
    );
    println!(
        "peak |wy|={:.3} deg/s |wz|={:.3} deg/s  min v={:.3e}  max||F|| excl switch={:.3}  (all {:.3})  switches={} recoveries={} ({rec}, {} left ||F||>1.5) sat_frac={:.3}  wall={:.1}s",
        st.peak_wy * d,
        st.peak_wz * d,
        st.min_v,
        st.max_f,
        st.max_f_all,
        st.switches,
        st.recoveries,
        st.bad_recoveries,
        st.sat_frac,
        t0.elapsed().as_secs_f64()
    );
}
