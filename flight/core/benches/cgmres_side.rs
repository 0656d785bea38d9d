//! Rust side of the side-by-side benchmark against the C++ C/GMRES peer
//! (`../shared/baselines/cgmres`, `cgmres_cmp`); `scripts/bench-cgmres` drives both.
//!
//! * `cgmres_side dump TRAJ [STEPS]`: runs the closed loop (the shared test plant of
//!   `flight/core/tests/common`, `Mpc<10, 10>` with [`baseline_settings`]) and writes the
//!   baseline's trajectory format: line 1 `m_x v rho` of the initial solve, then
//!   `t wx wy wz bx by bz` per 10 Hz sample (3000 samples by default).
//! * `cgmres_side time TRAJ REPS [n10.k5,...]`: the mirror of `cgmres_cmp time`: per replay a
//!   fresh controller started from the file's `U` (with `U' = 0`) at sample 0, then every
//!   later sample is one update, timed alone (`Instant` around `Controller::update`; the C++
//!   side uses `steady_clock` around `update`). Per update the best of the replays; prints
//!   `RESULT rust nN.kK best_median .. best_p99 .. pooled_median .. pooled_p99 ..` lines.
//! * `cgmres_side equiv N K TRAJ OUT`: the mirror of `cgmres_cmp equiv`: per update
//!   `||F|| m_x v rho` (`||F||` before the update, `U[0]` after it), then a `U ...` line.
//! * `cgmres_side micro TRAJ`: the mirror of `cgmres_cmp micro`: ns per `F` evaluation.
//!
//! Settings: the baseline's compiled-in problem (the flight core's former default): Tf 25,
//! alpha 0.5, zeta 10, h 1e-6, R1 1e-2, R2 1e-5, m_max 10, held field, weight condition 1
//! throughout, `U[0]` after the update applied, recovery off, no budget below `K + 3`.
//!
//! The predicted-field problem (the flight core's default, against the project's own C++ OCP
//! `scripts/cgmres/ocp_detumble_predicted.hpp` and harness `predicted_cmp`), `cgmres_side pred
//! ...` with [`pred_settings`]: `MpcSettings::default()` (field predicted, `x = [w; B]`, Tf 22,
//! R2 0.1, budget 13, ...) with weight condition 1 throughout and recovery off, as the peer:
//! * `pred dump TRAJ [STEPS]`: the closed loop with the flight default [`DefaultMpcF32`] (f32,
//!   analytic), the same plant and format as `dump` (its initial U is f32, so exact in both
//!   precisions).
//! * `pred time TRAJ REPS [configs] [VARIANT]`: as `time`; VARIANT `f32` (default: the flight
//!   default, f32 with analytic products), `f64` (f64 analytic) or `f64diff` (f64 with the
//!   peer's forward differences).
//! * `pred equiv VARIANT N K TRAJ OUT`: as `equiv`, for a VARIANT.
//! * `pred jac N TRAJ OUT`: the dense `F_U` (f64, exact products) at the state and `U` of the
//!   first update, one row per line (for its condition number in scripts/bench-cgmres).

use flight_core::mpc::{
    ApplyInput, DefaultMpcF32, FieldModel, Jacobian, Mpc, MpcSettings, RecoveryMode, UVec,
    DEFAULT_K, DEFAULT_N,
};
use flight_core::{Controller, Measurement, Real};
use std::hint::black_box;
use std::io::Write;
use std::time::Instant;

#[path = "../tests/common/mod.rs"]
mod common;
use common::{field_orbit, Plant};

/// The C++ peer's compiled-in settings (`cgmres_cmp.cpp`, `ocp_detumble.hpp`).
fn baseline_settings() -> MpcSettings {
    let d = MpcSettings::default();
    MpcSettings {
        tf_s: 25.0,
        alpha: 0.5,
        zeta: 10.0,
        h: 1.0e-6,
        dt_s: 0.1,
        r1: 1.0e-2,
        r2: 1.0e-5,
        m_max: 10.0,
        // Condition 1 only (the peer has one Q): both conditions the same weights.
        q2: d.q1,
        field_model: FieldModel::Hold,
        apply: ApplyInput::Updated,
        recovery: RecoveryMode::Off,
        // No cap below K + 3 (the peer always runs k_max iterations).
        max_residual_evals: 1000,
        // The peer's forward differences with step h (not the default's analytic products).
        jacobian: Jacobian::Difference,
        ..d
    }
}

/// The flight core's default problem ([`MpcSettings::default`]: predicted field, Tf 22 s,
/// alpha 0.5, zeta 10, R1 1e-2, R2 0.1, m_max 10, `U[0]` after the update, budget 13 = `K + 3`
/// at the default K = 10) with `jacobian`, weight condition 1 throughout (both conditions the
/// same weights, as the peer's one Q) and recovery off (the peer has none; triggers are
/// counted and reported).
fn pred_settings(jacobian: Jacobian) -> MpcSettings {
    let d = MpcSettings::default();
    assert_eq!(d.field_model, FieldModel::Predict);
    assert_eq!((d.n, d.k_max), (DEFAULT_N, DEFAULT_K));
    MpcSettings {
        q2: d.q1,
        recovery: RecoveryMode::Off,
        jacobian,
        ..d
    }
}

const DT: f64 = 0.1;
const RATE_LSB: f64 = 0.002 * std::f64::consts::PI / 180.0;
const FIELD_LSB: f64 = 2.0e-9;

fn quantise(x: f64, lsb: f64) -> f64 {
    (x / lsb).round() * lsb
}

fn dump<const N: usize, const K: usize, R: Real>(settings: MpcSettings, path: &str, steps: usize) {
    let mut ctrl: Box<Mpc<N, K, R>> = Box::new(Mpc::new(settings));
    let mut p = Plant::paper();
    let mut lines = Vec::with_capacity(steps);
    let mut init = [0.0; 3];
    for k in 0..steps {
        let t = k as f64 * DT;
        let b = p.b_body(&field_orbit);
        let m = Measurement {
            t_s: t,
            omega_rad_s: p.w.map(|x| quantise(x, RATE_LSB)),
            b_body_t: b.map(|x| quantise(x, FIELD_LSB)),
        };
        let mx = ctrl.update(&m).m_x_am2;
        if k == 0 {
            let u0 = ctrl.u()[0];
            assert!(ctrl.u().iter().all(|u| *u == u0));
            init = u0.map(R::to_f64);
        }
        // `{}` prints the shortest decimal that reads back to the same f64 (as %.17g does).
        let (w, b) = (m.omega_rad_s, m.b_body_t);
        lines.push(format!(
            "{} {} {} {} {} {} {}",
            m.t_s, w[0], w[1], w[2], b[0], b[1], b[2]
        ));
        for _ in 0..5 {
            p.step(0.02, &field_orbit, &|_, _| [mx, 0.0, 0.0]);
        }
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("create TRAJ"));
    writeln!(f, "{} {} {}", init[0], init[1], init[2]).unwrap();
    for l in &lines {
        writeln!(f, "{l}").unwrap();
    }
    let w = p.w.map(f64::to_degrees);
    eprintln!(
        "wrote {path}: {steps} samples ({:.1} min), w at end [{:+.3} {:+.3} {:+.3}] deg/s, \
         triggers (recovery off) {}",
        steps as f64 * DT / 60.0,
        w[0],
        w[1],
        w[2],
        ctrl.trigger_count()
    );
}

fn load(path: &str) -> ([f64; 3], Vec<Measurement>) {
    let text = std::fs::read_to_string(path).expect("read TRAJ");
    let mut lines = text.lines();
    let nums = |l: &str| -> Vec<f64> { l.split_whitespace().map(|s| s.parse().unwrap()).collect() };
    let i = nums(lines.next().expect("empty TRAJ"));
    let traj = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v = nums(l);
            Measurement {
                t_s: v[0],
                omega_rad_s: [v[1], v[2], v[3]],
                b_body_t: [v[4], v[5], v[6]],
            }
        })
        .collect();
    ([i[0], i[1], i[2]], traj)
}

/// A controller at sample 0 with `U = [init; N]`, `U' = 0` (as the peer's `set_uc`).
fn start<const N: usize, const K: usize, R: Real>(
    ctrl: &mut Mpc<N, K, R>,
    init: [f64; 3],
    m0: &Measurement,
) {
    ctrl.reset();
    ctrl.update(m0); // initial solve at t = 0 (not timed), then the file's U
    let u: UVec<N, R> = [init.map(R::from_f64); N];
    ctrl.set_u(&u);
}

fn pct(s: &[f64], q: f64) -> f64 {
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[i]
}

fn timeit<const N: usize, const K: usize, R: Real>(
    settings: MpcSettings,
    init: [f64; 3],
    traj: &[Measurement],
    reps: usize,
) {
    let mut ctrl: Box<Mpc<N, K, R>> = Box::new(Mpc::new(settings));
    let n = traj.len() - 1;
    let (mut best, mut pooled, mut t, mut repmed) =
        (vec![f64::INFINITY; n], Vec::new(), vec![0.0; n], Vec::new());
    let (mut sink, mut triggers) = (0.0, 0);
    for _ in 0..reps {
        start(&mut *ctrl, init, &traj[0]);
        for (i, m) in traj[1..].iter().enumerate() {
            let t0 = Instant::now();
            let o = ctrl.update(black_box(m));
            let t1 = Instant::now();
            t[i] = (t1 - t0).as_secs_f64() * 1e6;
            sink += o.m_x_am2;
        }
        triggers = triggers.max(ctrl.trigger_count());
        for (b, x) in best.iter_mut().zip(&t) {
            *b = b.min(*x);
        }
        pooled.extend_from_slice(&t);
        let mut s = t.clone();
        s.sort_by(f64::total_cmp);
        repmed.push(pct(&s, 0.5));
    }
    best.sort_by(f64::total_cmp);
    pooled.sort_by(f64::total_cmp);
    let (lo, hi) = repmed
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(*x), b.max(*x)));
    println!(
        "RESULT rust n{N}.k{K} best_median {:.4} best_p99 {:.4} pooled_median {:.4} pooled_p99 {:.4} \
         rep_median_min {lo:.4} rep_median_max {hi:.4} steps {n} reps {reps} sink {sink:.6}{}",
        pct(&best, 0.5),
        pct(&best, 0.99),
        pct(&pooled, 0.5),
        pct(&pooled, 0.99),
        // The held problem's line as before; the predicted one also says whether any update
        // of a replay fired a (counted, recovery off) trigger.
        if settings.field_model == FieldModel::Predict {
            format!(" triggers {triggers}")
        } else {
            String::new()
        },
    );
}

fn equiv<const N: usize, const K: usize, R: Real>(
    settings: MpcSettings,
    init: [f64; 3],
    traj: &[Measurement],
    out: &str,
) {
    let mut ctrl: Box<Mpc<N, K, R>> = Box::new(Mpc::new(settings));
    start(&mut *ctrl, init, &traj[0]);
    let mut f = std::io::BufWriter::new(std::fs::File::create(out).expect("create OUT"));
    for m in &traj[1..] {
        let o = ctrl.update(m);
        let u = ctrl.u()[0].map(R::to_f64);
        writeln!(f, "{:e} {:e} {:e} {:e}", o.f_norm, u[0], u[1], u[2]).unwrap();
    }
    write!(f, "U").unwrap();
    for u in ctrl.u() {
        for x in u {
            write!(f, " {:e}", x.to_f64()).unwrap();
        }
    }
    writeln!(f).unwrap();
}

/// The mirror of `cgmres_cmp micro`: one `F` evaluation (`Mpc::residual`: the problem
/// snapshot, `T(t)` and the forward/backward pass) at sample 101, min over batches of 200.
fn micro<const N: usize>(init: [f64; 3], traj: &[Measurement], iters: usize) -> f64 {
    let ctrl: Mpc<N, 1> = Mpc::new(baseline_settings());
    let m = &traj[101];
    let mut sol: UVec<N> = [init; N];
    let mut out: UVec<N> = [[0.0; 3]; N];
    let mut best = f64::INFINITY;
    for b in 0..iters / 200 {
        let t0 = Instant::now();
        for i in 0..200 {
            sol[0][0] = (b * 200 + i) as f64 * 1e-9;
            ctrl.residual(black_box(&sol), &m.omega_rad_s, &m.b_body_t, 10.0, &mut out);
            black_box(&mut out);
        }
        best = best.min(t0.elapsed().as_secs_f64() * 1e9 / 200.0);
    }
    best
}

macro_rules! configs {
    ($x:ident) => {
        $x!(10, 5);
        $x!(10, 10);
        $x!(20, 5);
        $x!(20, 10);
        $x!(50, 5);
        $x!(50, 10);
    };
}

/// The dense `F_U` of the predicted problem (f64, exact products: [`Mpc::residual_tangent`]
/// along each unit vector) at the first update's state and the file's `U`, rows
/// `dF_i / dU` per line.
fn jac<const N: usize>(init: [f64; 3], traj: &[Measurement], out: &str) {
    let ctrl: Mpc<N, 1> = Mpc::new(pred_settings(Jacobian::Analytic));
    let m = &traj[1];
    let (w, b) = (m.omega_rad_s, m.b_body_t);
    let x = [w[0], w[1], w[2], b[0], b[1], b[2]];
    let t = m.t_s - traj[0].t_s;
    let u: UVec<N> = [init; N];
    let mut cols = vec![[[0.0; 3]; N]; 3 * N];
    for (j, col) in cols.iter_mut().enumerate() {
        let mut du: UVec<N> = [[0.0; 3]; N];
        du[j / 3][j % 3] = 1.0;
        ctrl.residual_tangent(&u, &x, t, (&du, &[0.0; 6], 0.0), col);
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(out).expect("create OUT"));
    for i in 0..3 * N {
        let row: Vec<String> = cols
            .iter()
            .map(|c| format!("{:e}", c[i / 3][i % 3]))
            .collect();
        writeln!(f, "{}", row.join(" ")).unwrap();
    }
}

/// `cgmres_side pred ...` (module documentation): the predicted-field problem.
fn pred(a: &[&str]) {
    let variant = |v: &str| -> (MpcSettings, bool) {
        match v {
            "f32" => (pred_settings(Jacobian::Analytic), true),
            "f64" => (pred_settings(Jacobian::Analytic), false),
            "f64diff" => (pred_settings(Jacobian::Difference), false),
            _ => {
                eprintln!("cgmres_side pred: unknown variant {v} (f32, f64, f64diff)");
                std::process::exit(2);
            }
        }
    };
    match a {
        ["dump", path, rest @ ..] => {
            let steps = rest.first().map_or(3000, |s| s.parse().unwrap());
            // The flight default's type: DefaultMpcF32 = Mpc<DEFAULT_N, DEFAULT_K, f32>.
            let _: fn(MpcSettings) -> DefaultMpcF32 = Mpc::new;
            dump::<DEFAULT_N, DEFAULT_K, f32>(pred_settings(Jacobian::Analytic), path, steps);
        }
        ["time", path, reps, rest @ ..] => {
            let (init, traj) = load(path);
            let reps = reps.parse().unwrap();
            let only = rest.first().copied().unwrap_or("");
            let (settings, single) = variant(rest.get(1).copied().unwrap_or("f32"));
            macro_rules! tm {
                ($n:literal, $k:literal) => {
                    if only.is_empty() || only.contains(concat!("n", $n, ".k", $k, ",")) {
                        if single {
                            timeit::<$n, $k, f32>(settings, init, &traj, reps);
                        } else {
                            timeit::<$n, $k, f64>(settings, init, &traj, reps);
                        }
                    }
                };
            }
            configs!(tm);
        }
        ["equiv", v, n, k, path, out] => {
            let (init, traj) = load(path);
            let (settings, single) = variant(v);
            let (n, k): (usize, usize) = (n.parse().unwrap(), k.parse().unwrap());
            macro_rules! eq {
                ($n:literal, $k:literal) => {
                    if n == $n && k == $k {
                        if single {
                            return equiv::<$n, $k, f32>(settings, init, &traj, out);
                        }
                        return equiv::<$n, $k, f64>(settings, init, &traj, out);
                    }
                };
            }
            configs!(eq);
            eprintln!("pred equiv: no configuration n{n}.k{k}");
            std::process::exit(3);
        }
        ["jac", n, path, out] => {
            let (init, traj) = load(path);
            match *n {
                "10" => jac::<10>(init, &traj, out),
                "20" => jac::<20>(init, &traj, out),
                "50" => jac::<50>(init, &traj, out),
                _ => {
                    eprintln!("pred jac: N = 10, 20 or 50");
                    std::process::exit(3);
                }
            }
        }
        _ => {
            eprintln!(
                "cgmres_side pred: dump TRAJ [STEPS] | time TRAJ REPS [configs] [f32|f64|f64diff] \
                 | equiv f32|f64|f64diff N K TRAJ OUT | jac N TRAJ OUT; bad arguments {a:?}"
            );
            std::process::exit(2);
        }
    }
}

fn main() {
    // `cargo bench` passes `--bench`; scripts/bench-cgmres runs the binary directly.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    match a.as_slice() {
        ["dump", path, rest @ ..] => dump::<10, 10, f64>(
            baseline_settings(),
            path,
            rest.first().map_or(3000, |s| s.parse().unwrap()),
        ),
        ["time", path, reps, rest @ ..] => {
            let (init, traj) = load(path);
            let reps = reps.parse().unwrap();
            let only = rest.first().copied().unwrap_or("");
            macro_rules! tm {
                ($n:literal, $k:literal) => {
                    if only.is_empty() || only.contains(concat!("n", $n, ".k", $k, ",")) {
                        timeit::<$n, $k, f64>(baseline_settings(), init, &traj, reps);
                    }
                };
            }
            configs!(tm);
        }
        ["micro", path] => {
            let (init, traj) = load(path);
            for _ in 0..3 {
                println!(
                    "MICRO rust F eval ns: N=10 {:.1} N=20 {:.1} N=50 {:.1}",
                    micro::<10>(init, &traj, 200_000),
                    micro::<20>(init, &traj, 100_000),
                    micro::<50>(init, &traj, 40_000)
                );
            }
        }
        ["equiv", n, k, path, out] => {
            let (init, traj) = load(path);
            let (n, k): (usize, usize) = (n.parse().unwrap(), k.parse().unwrap());
            macro_rules! eq {
                ($n:literal, $k:literal) => {
                    if n == $n && k == $k {
                        return equiv::<$n, $k, f64>(baseline_settings(), init, &traj, out);
                    }
                };
            }
            configs!(eq);
            eprintln!("equiv: no configuration n{n}.k{k}");
            std::process::exit(3);
        }
        ["pred", rest @ ..] => pred(rest),
        [] => eprintln!("cgmres_side: dump TRAJ [STEPS] | time TRAJ REPS [configs] | equiv N K TRAJ OUT | micro TRAJ | pred ... (scripts/bench-cgmres)"),
        _ => {
            eprintln!("cgmres_side: bad arguments {a:?}");
            std::process::exit(2);
        }
    }
}
