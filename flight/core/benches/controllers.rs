//! Per-update cost of the flight-core controllers, with a zero-allocation proof.
//!
//! `cargo bench -p flight-core --bench controllers` (quick); `BENCH_MODE=full` for more samples.
//! Without `--bench` (as `cargo test --benches` runs it) it only smoke-runs a few updates.
//!
//! * C/GMRES MPC `Mpc<N, K>` with `MpcSettings::default()` for N = 10, 20, 50 and K = 5, 10,
//!   fed the same recorded trajectory: a closed loop of the default controller (`Mpc<10, 10>`)
//!   on an RK4 rigid body (paper inertia, w0 = 0.1 rad/s per axis) in a dipole field on a polar
//!   orbit (20-40 uT), sensors quantised to the protocol's LSBs. Every update is timed on its
//!   own; continuation updates and recoveries (re-solves) are reported separately, plus the cost
//!   of a commanded recovery (`Mpc::recover`) at 200 points of the trajectory.
//! * The flight default (`DefaultMpcF32`: f32, analytic Jacobians) beside the same size and
//!   settings in f64 with forward differences (`jacobian = "difference"`, the paper's C/GMRES),
//!   on the same trajectory (labels `default.f32` and `n20.k10.f64diff`).
//! * B-dot (`Bdot::default()`), timed in batches (one step is too short for the clock).
//!
//! A counting global allocator wraps the system one: the allocations made by all timed updates
//! must be 0 (asserted, and printed). Machine-readable results are printed as
//! `BENCH <key> <value>` lines for `scripts/bench`.
#![allow(clippy::needless_range_loop)]

use flight_core::bdot::Bdot;
use flight_core::mpc::{Jacobian, Mpc, MpcSettings};
use flight_core::{Controller, Measurement, Real};
use std::hint::black_box;
use std::time::Instant;

// ---------------------------------------------------------------- counting allocator

#[path = "../tests/counting_alloc/mod.rs"]
mod counting_alloc;
use counting_alloc::allocs;

// ---------------------------------------------------------------- trajectory

// The test plant of flight/core/tests (RK4 rigid body, dipole-like field on a polar orbit).
#[path = "../tests/common/mod.rs"]
mod common;
use common::{field_orbit, Plant};

const DT: f64 = 0.1;
/// Protocol LSBs (protocol::scale): 0.002 deg/s and 2 nT.
const RATE_LSB: f64 = 0.002 * std::f64::consts::PI / 180.0;
const FIELD_LSB: f64 = 2.0e-9;

fn quantise(x: f64, lsb: f64) -> f64 {
    (x / lsb).round() * lsb
}

/// `steps` measurements of a closed loop driven by `ctrl`, 0.1 s apart.
fn record<C: Controller>(ctrl: &mut C, steps: usize) -> Vec<Measurement> {
    let mut p = Plant::paper();
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = k as f64 * DT;
        let b = p.b_body(&field_orbit);
        let m = Measurement {
            t_s: t,
            omega_rad_s: p.w.map(|x| quantise(x, RATE_LSB)),
            b_body_t: b.map(|x| quantise(x, FIELD_LSB)),
        };
        let mx = ctrl.update(&m).m_x_am2;
        out.push(m);
        for _ in 0..5 {
            p.step(0.02, &field_orbit, &|_, _| [mx, 0.0, 0.0]);
        }
    }
    out
}

// ---------------------------------------------------------------- statistics

fn pct(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

struct MpcResult {
    label: String,
    /// Timed updates per replay (the first, initial solve, is not among them).
    steps: usize,
    reps: usize,
    /// Continuation updates, every replay pooled (includes preemption by other processes).
    cont_raw: Vec<f64>,
    /// Continuation updates, per update the fastest of the replays (filters preemption:
    /// every replay takes the same path, so update i does the same work each time).
    cont: Vec<f64>,
    /// Recoveries inside updates, per update the fastest of the replays.
    rec: Vec<f64>,
    recoveries: usize,
    /// Commanded recoveries (`Mpc::recover`), per point the fastest of the replays.
    commanded: Vec<f64>,
    /// Median continuation update of each replay (the spread shows the noise).
    rep_medians: Vec<f64>,
    allocs: u64,
}

fn us(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn bench_mpc<const N: usize, const K: usize>(traj: &[Measurement], reps: usize) -> MpcResult {
    bench_mpc_in::<N, K, f64>(traj, reps, MpcSettings::default(), format!("n{N}.k{K}"))
}

/// [`bench_mpc`] in the scalar `R` with `settings`, reported as `label`.
// Long: one MPC configuration's timing loop and its printed row; the rows must be measured the
// same way.
fn bench_mpc_in<const N: usize, const K: usize, R: Real>(
    traj: &[Measurement],
    reps: usize,
    settings: MpcSettings,
    label: String,
) -> MpcResult {
    let n = traj.len() - 1;
    let points = 200.min(n);
    let stride = n / points;
    let mut best = vec![f64::INFINITY; n];
    let mut best_cmd = vec![f64::INFINITY; points];
    let mut times = vec![0.0; n];
    let mut cmd = vec![0.0; points];
    let mut recovered = vec![false; n];
    let mut cont_raw = Vec::with_capacity(n * reps);
    let mut rep_medians = Vec::with_capacity(reps);
    let mut alloc_total = 0;
    let mut ctrl: Box<Mpc<N, K, R>> = Box::new(Mpc::new(settings));
    for rep in 0..reps {
        // Replay: time every update on its own.
        ctrl.reset();
        let a0 = allocs();
        // The first update is the initial solve (T = 0): not timed with the others.
        black_box(ctrl.update(black_box(&traj[0])));
        for (i, m) in traj[1..].iter().enumerate() {
            let t0 = Instant::now();
            let o = ctrl.update(black_box(m));
            times[i] = us(t0.elapsed());
            black_box(o);
            // Deterministic: every replay must take the same path.
            if rep == 0 {
                recovered[i] = o.recovered;
            } else {
                assert_eq!(recovered[i], o.recovered, "replays diverged at update {i}");
            }
        }
        // Commanded recoveries at `points` points spread over the trajectory.
        ctrl.reset();
        black_box(ctrl.update(&traj[0]));
        for (i, m) in traj[1..].iter().enumerate() {
            black_box(ctrl.update(black_box(m)));
            if i % stride == 0 && i / stride < points {
                let t = R::from_f64(m.t_s - traj[0].t_s);
                let (w, b) = (m.omega_rad_s.map(R::from_f64), m.b_body_t.map(R::from_f64));
                let t0 = Instant::now();
                black_box(ctrl.recover(&w, &b, t));
                cmd[i / stride] = us(t0.elapsed());
            }
        }
        alloc_total += allocs() - a0;
        for (b, t) in best.iter_mut().zip(&times) {
            *b = b.min(*t);
        }
        for (b, t) in best_cmd.iter_mut().zip(&cmd) {
            *b = b.min(*t);
        }
        let c: Vec<f64> = times
            .iter()
            .zip(&recovered)
            .filter(|(_, r)| !**r)
            .map(|(t, _)| *t)
            .collect();
        rep_medians.push(pct(&sorted(c.clone()), 0.5));
        cont_raw.extend(c);
    }
    let split = |want: bool| -> Vec<f64> {
        sorted(
            best.iter()
                .zip(&recovered)
                .filter(|(_, r)| **r == want)
                .map(|(t, _)| *t)
                .collect(),
        )
    };
    MpcResult {
        label,
        steps: n,
        reps,
        cont_raw: sorted(cont_raw),
        cont: split(false),
        rec: split(true),
        recoveries: recovered.iter().filter(|r| **r).count(),
        commanded: sorted(best_cmd),
        rep_medians,
        allocs: alloc_total,
    }
}

fn bench_bdot(traj: &[Measurement], reps: usize) -> (f64, u64) {
    let mut c = Bdot::default();
    let mut batch_ns = Vec::with_capacity(reps);
    let a0 = allocs();
    for _ in 0..reps {
        c.reset();
        let t0 = Instant::now();
        for m in traj {
            black_box(c.update(black_box(m)));
        }
        batch_ns.push(t0.elapsed().as_secs_f64() * 1e9 / traj.len() as f64);
    }
    let a = allocs() - a0;
    (pct(&sorted(batch_ns), 0.5), a)
}

// Long: the bench's list of cases in print order, each one call; a table, not logic.
fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    let full = std::env::var("BENCH_MODE").is_ok_and(|m| m == "full");
    let (steps, reps, bdot_reps) = match (bench, full) {
        (false, _) => (60, 1, 2),
        (true, false) => (3000, 3, 200),
        (true, true) => (18000, 7, 1000),
    };
    let mut rec = Mpc::<10, 10>::new(MpcSettings::default());
    let traj = record(&mut rec, steps);
    let w_end = traj[steps - 1].omega_rad_s.map(f64::to_degrees);
    println!(
        "trajectory: {steps} samples at 10 Hz ({:.1} min) recorded in closed loop with Mpc<10, 10> \
         ({} recoveries); w at end = [{:+.3} {:+.3} {:+.3}] deg/s; {reps} replays per config",
        steps as f64 * DT / 60.0,
        rec.recovery_count(),
        w_end[0],
        w_end[1],
        w_end[2]
    );
    let results = [
        bench_mpc::<10, 5>(&traj, reps),
        bench_mpc::<10, 10>(&traj, reps),
        bench_mpc::<20, 5>(&traj, reps),
        bench_mpc::<20, 10>(&traj, reps),
        bench_mpc::<50, 5>(&traj, reps),
        bench_mpc::<50, 10>(&traj, reps),
        bench_mpc_in::<20, 10, f32>(&traj, reps, MpcSettings::default(), "default.f32".into()),
        bench_mpc_in::<20, 10, f64>(
            &traj,
            reps,
            MpcSettings {
                jacobian: Jacobian::Difference,
                ..MpcSettings::default()
            },
            "n20.k10.f64diff".into(),
        ),
    ];
    println!(
        "\nper update, us; continuation = no recovery, 'best' = fastest of the {reps} replays per \
         update, 'raw' = all replays pooled"
    );
    println!(
        "{:<16} {:>6} {:>8} {:>8} {:>9} {:>9} {:>9} {:>13} {:>6} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "MPC",
        "steps",
        "median",
        "p99",
        "max",
        "raw p99",
        "raw max",
        "rep medians",
        "recov",
        "rec p50",
        "rec p99",
        "rec max",
        "cmd p50",
        "allocs"
    );
    for r in &results {
        let spread = format!(
            "{:.2}-{:.2}",
            r.rep_medians.iter().cloned().fold(f64::INFINITY, f64::min),
            r.rep_medians.iter().cloned().fold(0.0, f64::max)
        );
        println!(
            "{:<16} {:>6} {:>8.2} {:>8.2} {:>9.2} {:>9.2} {:>9.1} {:>13} {:>6} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>6}",
            r.label,
            r.steps,
            pct(&r.cont, 0.5),
            pct(&r.cont, 0.99),
            pct(&r.cont, 1.0),
            pct(&r.cont_raw, 0.99),
            pct(&r.cont_raw, 1.0),
            spread,
            r.recoveries,
            pct(&r.rec, 0.5),
            pct(&r.rec, 0.99),
            pct(&r.rec, 1.0),
            pct(&r.commanded, 0.5),
            r.allocs
        );
        let k = format!("mpc.{}", r.label);
        let kv = [
            ("median_us", pct(&r.cont, 0.5)),
            ("p99_us", pct(&r.cont, 0.99)),
            ("max_us", pct(&r.cont, 1.0)),
            ("raw_median_us", pct(&r.cont_raw, 0.5)),
            ("raw_p99_us", pct(&r.cont_raw, 0.99)),
            ("raw_max_us", pct(&r.cont_raw, 1.0)),
            ("rec_median_us", pct(&r.rec, 0.5)),
            ("rec_p99_us", pct(&r.rec, 0.99)),
            ("rec_max_us", pct(&r.rec, 1.0)),
            ("cmd_median_us", pct(&r.commanded, 0.5)),
            ("cmd_p99_us", pct(&r.commanded, 0.99)),
            ("cmd_max_us", pct(&r.commanded, 1.0)),
        ];
        for (name, v) in kv {
            println!("BENCH {k}.{name} {v:.3}");
        }
        println!("BENCH {k}.steps {}", r.steps);
        println!("BENCH {k}.reps {}", r.reps);
        println!("BENCH {k}.recoveries {}", r.recoveries);
        println!("BENCH {k}.allocs {}", r.allocs);
    }
    let (bdot_ns, bdot_allocs) = bench_bdot(&traj, bdot_reps);
    println!(
        "\nB-dot step: {bdot_ns:.1} ns (median of {bdot_reps} batches of {steps}); allocations: {bdot_allocs}"
    );
    println!("BENCH bdot.step_ns {bdot_ns:.2}");
    println!("BENCH bdot.allocs {bdot_allocs}");
    let total: u64 = results.iter().map(|r| r.allocs).sum::<u64>() + bdot_allocs;
    println!("heap allocations during all timed updates and recoveries: {total} (must be 0)");
    assert_eq!(total, 0, "a controller update allocated on the heap");
}
