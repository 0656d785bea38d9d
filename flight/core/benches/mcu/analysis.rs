//! The host side of the MCU cycle bench (`benches/mcu_cycles.rs`): the reference run of the
//! same driver (`--reference`), the comparison with the MCU log and its statistics
//! (`--analyze LOG`: bit-identity check, instructions per call, cycles, the cost model and the
//! whole runs), and the instruction-mix profile (`--profile LOG BEGIN END [WHAT]`,
//! `m4_timing`).
//! Nothing here is in the MCU image.

use super::estimator_report::{self, is_estimator_line};
use super::{drive, m4_timing, mpc_f32, plant, STEPS};
use flight_core::mpc::DefaultMpc;
use flight_core::Controller;

/// The host's lines of the closed loop (the MCU's, with a clock that reads 0).
fn reference() -> Vec<String> {
    let mut lines = Vec::new();
    drive(
        STEPS,
        || 0,
        || {},
        |_, _| {},
        |l| lines.push(String::from_utf8_lossy(&l[..l.len() - 2]).into_owned()),
    );
    lines
}

// Long: the report of the QEMU run, section by section in print order (per-update counts, the
// CPI model, the whole-run worst case, the budget bound, the estimator's section); later
// sections use earlier totals.
fn analyze(path: &str, cpi64: Cpi, cpi32: Cpi, cpi_est: Cpi) -> Result<(), String> {
    let Cpi {
        lo: cpi_lo,
        hi: cpi_hi,
        source: cpi_source,
        profiled,
    } = cpi64;
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let mcu: Vec<&str> = text
        .lines()
        .filter(|l| {
            matches!(
                l.as_bytes().first(),
                Some(b'C' | b'I' | b'U' | b'R' | b'E' | b'P' | b'F')
            )
        })
        .collect();
    if mcu.iter().any(|l| *l == "PANIC" || *l == "FAULT") {
        return Err("the MCU image panicked or faulted".into());
    }
    // The estimator's lines are checked and counted on their own (estimator_report), so the
    // controllers' comparison and its counts are what they were without it.
    let mcu_est: Vec<&str> = text.lines().filter(|l| is_estimator_line(l)).collect();
    let (host_est, host): (Vec<String>, Vec<String>) =
        reference().into_iter().partition(|l| is_estimator_line(l));
    if mcu.len() != host.len() {
        return Err(format!(
            "{} lines from the MCU, {} from the host run (incomplete log?)",
            mcu.len(),
            host.len()
        ));
    }
    let num = |s: &str| s.parse::<f64>().map_err(|e| format!("{s}: {e}"));
    let f64_of = |s: &str| {
        u64::from_str_radix(s, 16)
            .map(f64::from_bits)
            .map_err(|e| format!("{s}: {e}"))
    };

    // Calibration.
    let c: Vec<&str> = mcu[0].split(' ').collect();
    let (empty, nop) = (num(c[1])?, num(c[2])?);
    // -icount shift=8: 256 ns per instruction, 25 MHz timer: 6.4 ticks per instruction exactly;
    // the 1000-nop block must agree (to the +-1 tick of reading the timer).
    let tpi = 6.4;
    let measured_tpi = (nop - empty) / 1000.0;
    if (measured_tpi / tpi - 1.0).abs() > 1e-3 {
        return Err(format!(
            "calibration: {measured_tpi} ticks per instruction, expected {tpi} (QEMU not run \
             with -icount shift=8?)"
        ));
    }
    let insn = |ticks: f64| ((ticks - empty) / tpi).round();

    let (mut cont, mut rec, mut cmd, mut bdot) = (vec![], vec![], vec![], vec![]);
    // (F evaluations, instructions) of every update, for the cost model of whole runs.
    let mut per_eval: Vec<(f64, f64)> = vec![];
    let mut initial = 0.0;
    let mut first_updates = [0.0; 2];
    // The same for the f32 MPC (analytic Jacobians).
    let (mut cont32, mut rec32, mut cmd32) = (vec![], vec![], vec![]);
    let mut per_eval32: Vec<(f64, f64)> = vec![];
    let mut initial32 = 0.0;
    let mut first_updates32 = [0.0; 2];
    // (step, instructions) of every f32 MPC update (the initial solve at 0), for the estimator.
    let mut by_step32: Vec<(usize, f64)> = vec![];
    let (mut compared, mut identical, mut max_rel) = (0usize, 0usize, 0.0f64);
    // Columns holding outputs (hex f64 bits) and exact integers; the others are clock ticks.
    for (m, h) in mcu.iter().zip(&host) {
        let mf: Vec<&str> = m.split(' ').collect();
        let hf: Vec<&str> = h.split(' ').collect();
        if mf.len() != hf.len() || mf[0] != hf[0] {
            return Err(format!("line mismatch: MCU '{m}' vs host '{h}'"));
        }
        let (ticks_cols, hex_cols, int_cols): (&[usize], &[usize], &[usize]) = match mf[0] {
            "I" => (&[1, 4], &[2, 3, 5, 6], &[]),
            "U" => (
                &[2, 8, 11],
                &[6, 7, 9, 12, 13],
                &[1, 3, 4, 5, 10, 14, 15, 16],
            ),
            "R" => (&[2, 4], &[3, 5], &[1]),
            "E" => (&[], &[], &[1]),
            _ => (&[1, 2], &[], &[]),
        };
        for &i in int_cols {
            if mf[i] != hf[i] {
                return Err(format!("MCU and host disagree: '{m}' vs '{h}'"));
            }
        }
        for &i in hex_cols {
            let (a, b) = (f64_of(mf[i])?, f64_of(hf[i])?);
            compared += 1;
            if a.to_bits() == b.to_bits() {
                identical += 1;
            } else {
                let rel = (a - b).abs() / a.abs().max(b.abs()).max(f64::MIN_POSITIVE);
                max_rel = max_rel.max(rel);
            }
        }
        let _ = ticks_cols;
        match mf[0] {
            "I" => {
                initial = insn(num(mf[1])?);
                initial32 = insn(num(mf[4])?);
                by_step32.push((0, initial32));
            }
            "U" => {
                let v = insn(num(mf[2])?);
                let v32 = insn(num(mf[11])?);
                let k = mf[1].parse::<usize>().map_err(|e| format!("{m}: {e}"))?;
                if let 1..=2 = k {
                    first_updates[k - 1] = v;
                    first_updates32[k - 1] = v32;
                }
                by_step32.push((k, v32));
                if mf[14] == "1" {
                    rec32.push(v32)
                } else {
                    cont32.push(v32)
                }
                per_eval32.push((num(mf[15])?, v32));
                if mf[3] == "1" {
                    rec.push(v)
                } else {
                    cont.push(v)
                }
                bdot.push(insn(num(mf[8])?));
                per_eval.push((num(mf[10])?, v));
            }
            "R" => {
                cmd.push(insn(num(mf[2])?));
                cmd32.push(insn(num(mf[4])?));
            }
            _ => {}
        }
    }
    // Bit-identical means every bit pattern equal (NaN included, which a relative difference
    // would drop): one differing output fails the gate.
    if identical != compared {
        return Err(format!(
            "MCU outputs differ from the host run: {} of {compared} not bit-identical, max \
             relative difference {max_rel:e}",
            compared - identical
        ));
    }
    for v in [
        &mut cont,
        &mut rec,
        &mut cmd,
        &mut bdot,
        &mut cont32,
        &mut rec32,
        &mut cmd32,
    ] {
        v.sort_by(f64::total_cmp);
    }
    let pct = |s: &[f64], q: f64| -> f64 {
        if s.is_empty() {
            return f64::NAN;
        }
        s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
    };
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;

    println!(
        "calibration: 1000 nops read as {measured_tpi:.4} timer ticks per instruction (exact: \
         {tpi} = 25 MHz x 256 ns); harness overhead {empty} ticks = {:.1} instructions \
         (subtracted)",
        empty / tpi
    );
    println!("MCU vs host: {identical} of {compared} outputs bit-identical (required: all)");
    println!("instructions per call (Cortex-M4F, thumbv7em-none-eabihf, f64 in software):");
    println!(
        "  {:<30} {:>6} {:>10} {:>10} {:>10} {:>10}",
        "", "n", "median", "p99", "max", "min"
    );
    let rows: [(&str, &[f64]); 7] = [
        ("MPC update (continuation)", &cont),
        ("MPC update with recovery", &rec),
        ("Mpc::recover (commanded)", &cmd),
        ("B-dot step", &bdot),
        ("f32 MPC update (analytic)", &cont32),
        ("f32 MPC update with recovery", &rec32),
        ("f32 Mpc::recover (commanded)", &cmd32),
    ];
    for (name, s) in rows {
        println!(
            "  {name:<30} {:>6} {:>10.0} {:>10.0} {:>10.0} {:>10.0}",
            s.len(),
            pct(s, 0.5),
            pct(s, 0.99),
            pct(s, 1.0),
            pct(s, 0.0)
        );
    }
    println!("  first update (initial solve): {initial:.0} (f32: {initial32:.0})");
    println!(
        "  f64 / f32 median update: {:.2} (f32 = same settings, analytic Jacobians, f32 FPU)",
        pct(&cont, 0.5) / pct(&cont32, 0.5)
    );
    if let Some(p) = profiled {
        // The profile run traced updates 1 and 2 instruction by instruction.
        let first_two = (first_updates[0] + first_updates[1]) / 2.0;
        println!(
            "cross-check: updates 1-2 counted by the exec trace {p:.0}, by icount {first_two:.0} \
             per update (the trace includes the ~7 instructions of the marker calls)"
        );
        if (p / first_two - 1.0).abs() > 1e-4 {
            return Err("the exec trace and icount disagree".into());
        }
    }
    if let Some(p) = cpi32.profiled {
        let first_two = (first_updates32[0] + first_updates32[1]) / 2.0;
        println!(
            "cross-check (f32): updates 1-2 counted by the exec trace {p:.0}, by icount \
             {first_two:.0} per update (the trace includes the marker calls)"
        );
        // The marker calls and the code between them and the timer reads are a few dozen
        // instructions (36 when measured): 1e-4 of the f64 update, 5e-4 of the f32 one.
        if (p - first_two).abs() > 64.0 {
            return Err("the exec trace and icount disagree (f32 MPC)".into());
        }
    }
    let longest = pct(&rec, 1.0).max(pct(&cmd, 1.0));
    if longest * tpi > 3.9e9 {
        return Err("a call came close to the 32-bit timer's wrap (671 M instructions)".into());
    }

    // Cycles: instructions times a CPI range (from the instruction-mix profile, or a default).
    let worst = pct(&cont, 1.0).max(pct(&rec, 1.0)).max(pct(&cmd, 1.0));
    println!(
        "cycles at CPI {cpi_lo:.3}-{cpi_hi:.3} ({cpi_source}); time at 168 MHz / 80 MHz; share of \
         the 0.1 s period:"
    );
    for (name, n) in [
        ("MPC median", pct(&cont, 0.5)),
        ("MPC max", pct(&cont, 1.0)),
        ("recovery update median", pct(&rec, 0.5)),
        ("worst call", worst),
        ("B-dot", pct(&bdot, 0.5)),
    ] {
        let (lo, hi) = (n * cpi_lo, n * cpi_hi);
        println!(
            "  {name:<24} {:>7.3}-{:<7.3} Mcycles  {:>7.3}-{:<7.3} ms @168  {:>7.3}-{:<7.3} ms @80  \
             {:>6.2}-{:<6.2} % @168  {:>6.2}-{:<6.2} % @80",
            lo / 1e6,
            hi / 1e6,
            lo / 168e3,
            hi / 168e3,
            lo / 80e3,
            hi / 80e3,
            lo / 168e6 / 0.1 * 100.0,
            hi / 168e6 / 0.1 * 100.0,
            lo / 80e6 / 0.1 * 100.0,
            hi / 80e6 / 0.1 * 100.0
        );
    }

    let worst32 = pct(&cont32, 1.0).max(pct(&rec32, 1.0));
    println!(
        "f32 MPC: cycles at CPI {:.3}-{:.3} ({}); time at 168 MHz / 80 MHz:",
        cpi32.lo, cpi32.hi, cpi32.source
    );
    for (name, n) in [
        ("f32 MPC median", pct(&cont32, 0.5)),
        ("f32 MPC max", pct(&cont32, 1.0)),
        ("f32 worst update", worst32),
        ("f32 Mpc::recover max", pct(&cmd32, 1.0)),
    ] {
        let (lo, hi) = (n * cpi32.lo, n * cpi32.hi);
        println!(
            "  {name:<24} {:>7.3}-{:<7.3} Mcycles  {:>7.3}-{:<7.3} ms @168  {:>7.3}-{:<7.3} ms @80",
            lo / 1e6,
            hi / 1e6,
            lo / 168e3,
            hi / 168e3,
            lo / 80e3,
            hi / 80e3,
        );
    }
    let goal = pct(&cont32, 0.5) * cpi32.hi / 168e3;
    println!(
        "goal: f32 normal update <= 2 ms at 168 MHz: median {goal:.3} ms at the high \
         CPI: {}",
        if goal <= 2.0 { "met" } else { "NOT met" }
    );

    // Whole runs: instructions = a + b * (F evaluations) fitted on the QEMU updates (exact
    // counts), plus the largest positive deviation from the fit; the F evaluations of every
    // update of whole 250-min closed loops (host, same plant and controller, seeded initial
    // rates) give the worst update; the budget gives the bound whatever the state.
    let (a, b, dev) = fit(&per_eval);
    let budget = flight_core::mpc::MpcSettings::default().max_residual_evals as f64;
    let (runs, minutes) = whole_run_args();
    let whole = whole_runs(runs, minutes, || Box::new(DefaultMpc::default()));
    let est = |e: f64| a + b * e + dev;
    println!(
        "cost model: instructions = {a:.0} + {b:.0} x (F evaluations), max deviation +{dev:.0} ({} QEMU updates)",
        per_eval.len()
    );
    let worst_e = print_whole_runs("", &whole, minutes, &est, (cpi_lo, cpi_hi));
    println!(
        "  bound (max_residual_evals = {budget:.0}, any state): {:.2} M instructions = {:.1} % at 80 MHz (CPI 1)",
        est(budget) / 1e6,
        est(budget) / 80e6 / 0.1 * 100.0
    );
    let (a32, b32, dev32) = fit(&per_eval32);
    let est32 = |e: f64| a32 + b32 * e + dev32;
    println!(
        "f32 cost model: instructions = {a32:.0} + {b32:.0} x (F evaluations), max deviation \
         +{dev32:.0}; bound (budget {budget:.0}): {:.3} M instructions = {:.3}-{:.3} ms at 168 MHz",
        est32(budget) / 1e6,
        est32(budget) * cpi32.lo / 168e3,
        est32(budget) * cpi32.hi / 168e3
    );
    // The flight default (f32): its own whole runs, as the f64 ones above.
    let whole32 = whole_runs(runs, minutes, || Box::new(mpc_f32()));
    let worst_e32 = print_whole_runs("f32 ", &whole32, minutes, &est32, (cpi32.lo, cpi32.hi));
    println!("BENCH mcu.insn.f32_whole_run_worst {:.0}", est32(worst_e32));
    println!("BENCH mcu.evals.f32_whole_run_worst {worst_e32:.0}");
    println!("BENCH mcu.insn.per_eval {b:.0}");
    println!("BENCH mcu.insn.f32_per_eval {b32:.0}");
    println!("BENCH mcu.insn.f32_budget_bound {:.0}", est32(budget));
    println!("BENCH mcu.insn.whole_run_worst {:.0}", est(worst_e));
    println!("BENCH mcu.insn.budget_bound {:.0}", est(budget));
    println!("BENCH mcu.evals.whole_run_worst {worst_e:.0}");

    let kv: [(&str, f64); 22] = [
        ("insn.mpc_update_median", pct(&cont, 0.5)),
        ("insn.mpc_update_mean", mean(&cont)),
        ("insn.mpc_update_p99", pct(&cont, 0.99)),
        ("insn.mpc_update_max", pct(&cont, 1.0)),
        ("insn.mpc_update_min", pct(&cont, 0.0)),
        ("insn.mpc_initial", initial),
        ("insn.recovery_median", pct(&rec, 0.5)),
        ("insn.recovery_max", pct(&rec, 1.0)),
        ("insn.recover_cmd_median", pct(&cmd, 0.5)),
        ("insn.recover_cmd_p99", pct(&cmd, 0.99)),
        ("insn.recover_cmd_max", pct(&cmd, 1.0)),
        ("insn.bdot_update", pct(&bdot, 0.5)),
        ("insn.bdot_update_max", pct(&bdot, 1.0)),
        ("insn.harness_overhead", (empty / tpi).round()),
        ("insn.updates", cont.len() as f64),
        ("insn.recoveries", rec.len() as f64),
        ("insn.recover_cmd_count", cmd.len() as f64),
        ("check.host_identical", identical as f64),
        ("check.host_compared", compared as f64),
        ("cycles.mpc_update_median_lo", pct(&cont, 0.5) * cpi_lo),
        ("cycles.mpc_update_median_hi", pct(&cont, 0.5) * cpi_hi),
        ("cycles.mpc_update_max_hi", pct(&cont, 1.0) * cpi_hi),
    ];
    for (k, v) in kv {
        println!("BENCH mcu.{k} {v:.0}");
    }
    let kv32: [(&str, f64); 8] = [
        ("insn.f32_mpc_update_median", pct(&cont32, 0.5)),
        ("insn.f32_mpc_update_max", pct(&cont32, 1.0)),
        ("insn.f32_mpc_initial", initial32),
        ("insn.f32_recovery_median", pct(&rec32, 0.5)),
        ("insn.f32_recover_cmd_max", pct(&cmd32, 1.0)),
        ("insn.f32_recoveries", rec32.len() as f64),
        (
            "cycles.f32_mpc_update_median_hi",
            pct(&cont32, 0.5) * cpi32.hi,
        ),
        ("cycles.f32_worst_hi", worst32 * cpi32.hi),
    ];
    for (k, v) in kv32 {
        println!("BENCH mcu.{k} {v:.0}");
    }
    println!(
        "BENCH mcu.ratio.f64_over_f32_median {:.3}",
        pct(&cont, 0.5) / pct(&cont32, 0.5)
    );
    for (mhz, tag) in [(168e6, "168mhz"), (80e6, "80mhz")] {
        for (what, n) in [("median", pct(&cont32, 0.5)), ("worst", worst32)] {
            println!(
                "BENCH mcu.ms.f32_{what}_{tag}_lo {:.4}",
                n * cpi32.lo / mhz * 1e3
            );
            println!(
                "BENCH mcu.ms.f32_{what}_{tag}_hi {:.4}",
                n * cpi32.hi / mhz * 1e3
            );
        }
    }
    for (mhz, tag) in [(168e6, "168mhz"), (80e6, "80mhz")] {
        println!(
            "BENCH mcu.ms.mpc_update_median_{tag}_lo {:.3}",
            pct(&cont, 0.5) * cpi_lo / mhz * 1e3
        );
        println!(
            "BENCH mcu.ms.mpc_update_median_{tag}_hi {:.3}",
            pct(&cont, 0.5) * cpi_hi / mhz * 1e3
        );
        println!(
            "BENCH mcu.ms.worst_{tag}_hi {:.3}",
            worst * cpi_hi / mhz * 1e3
        );
    }
    estimator_report::report(
        &mcu_est,
        &host_est,
        &estimator_report::Context {
            insn: &insn,
            mpc32: &by_step32,
            mpc32_bound: est32(budget),
            cpi32: (cpi32.lo, cpi32.hi),
            cpi_est: (cpi_est.lo, cpi_est.hi, cpi_est.source),
            profiled: cpi_est.profiled,
        },
    )
}

/// Prints the whole runs `whole` (seed, most F evaluations of one update, updates in a
/// recovery) of one precision, `label` first, with instructions by the cost model `est` and
/// the period's share at 80 MHz at CPI 1 and over `cpi`; returns the worst evaluation count.
fn print_whole_runs(
    label: &str,
    whole: &[(usize, u16, u64)],
    minutes: f64,
    est: &dyn Fn(f64) -> f64,
    cpi: (f64, f64),
) -> f64 {
    let worst_e = whole.iter().map(|w| w.1).max().unwrap_or(0) as f64;
    let share = |n: f64| n / 80e6 / 0.1 * 100.0;
    println!("{label}whole runs (host, {minutes} min each, F evaluations per update):");
    for (seed, worst, rec) in whole {
        println!(
            "  seed {seed}: worst update {worst} evaluations = {:.3} M instructions; {rec} updates in a recovery",
            est(f64::from(*worst)) / 1e6
        );
    }
    println!(
        "  worst over the {} runs: {worst_e:.0} evaluations = {:.3} M instructions = {:.2} % of the 0.1 s period at 80 MHz (CPI 1), {:.2}-{:.2} % at CPI {:.2}-{:.2}",
        whole.len(),
        est(worst_e) / 1e6,
        share(est(worst_e)),
        share(est(worst_e) * cpi.0),
        share(est(worst_e) * cpi.1),
        cpi.0,
        cpi.1
    );
    worst_e
}

/// A CPI range of the cycle model and where it comes from; `profiled` is the instructions per
/// update the exec trace counted (cross-checked against icount).
#[derive(Clone, Copy)]
struct Cpi {
    lo: f64,
    hi: f64,
    source: &'static str,
    profiled: Option<f64>,
}

/// Least squares `y = a + b x` over `(x, y)` and the largest `y - (a + b x)`.
fn fit(p: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = p.len() as f64;
    let (sx, sy) = p.iter().fold((0.0, 0.0), |s, q| (s.0 + q.0, s.1 + q.1));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = p.iter().map(|q| (q.0 - mx) * (q.0 - mx)).sum();
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    let b = if sxx > 0.0 {
        sxy / sxx
    } else {
        my / mx.max(1.0)
    };
    let a = my - b * mx;
    let dev = p.iter().map(|q| q.1 - a - b * q.0).fold(0.0, f64::max);
    (a, b, dev)
}

/// `--runs N --minutes M` of `--analyze` (default 8 runs of 250 min).
fn whole_run_args() -> (usize, f64) {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1)?.parse::<f64>().ok())
    };
    (
        get("--runs").unwrap_or(8.0) as usize,
        get("--minutes").unwrap_or(250.0),
    )
}

/// Whole closed loops on the host (the bench's plant, the controller `make` builds), initial
/// rates of seed `s > 0` perturbed by a fixed pattern of up to +-1e-3 rad/s: per run (seed, the
/// most F evaluations of one update, updates in a recovery).
fn whole_runs(
    runs: usize,
    minutes: f64,
    make: fn() -> Box<dyn Controller + Send>,
) -> Vec<(usize, u16, u64)> {
    let steps = (minutes * 600.0) as usize;
    let job = |seed: usize| {
        let mut plant = plant::Plant::paper();
        plant.perturb(seed);
        let mut mpc = make();
        let (mut worst, mut rec) = (0u16, 0u64);
        for k in 0..steps {
            let o = mpc.update(&plant.measure(k as f64 * plant::DT));
            worst = worst.max(o.residual_evals);
            rec += o.recovered as u64;
            for _ in 0..5 {
                plant.step(0.02, o.m_x_am2);
            }
        }
        (seed, worst, rec)
    };
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..runs).map(|i| s.spawn(move || job(i))).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

/// The command line of the host build (see the bench's docs).
pub fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--reference") {
        for l in reference() {
            println!("{l}");
        }
    } else if let Some(i) = args.iter().position(|a| a == "--profile") {
        let arg = |k: usize| args.get(i + k).cloned().unwrap_or_default();
        let addr = |s: String| u32::from_str_radix(s.trim_start_matches("0x"), 16).ok();
        let (Some(begin), Some(end)) = (addr(arg(2)), addr(arg(3))) else {
            eprintln!("mcu_cycles: --profile LOG BEGIN END [WHAT] (marker addresses, hex)");
            std::process::exit(2);
        };
        // What the marked regions are, for the report (the MPC's profile runs name none).
        let what = Some(arg(4)).filter(|w| !w.is_empty());
        let what = what.as_deref().unwrap_or("MPC updates");
        if let Err(e) = m4_timing::profile(&arg(1), begin & !1, end & !1, what) {
            eprintln!("mcu_cycles: {e}");
            std::process::exit(1);
        }
    } else if let Some(i) = args.iter().position(|a| a == "--analyze") {
        let Some(path) = args.get(i + 1) else {
            eprintln!("mcu_cycles: --analyze needs the QEMU log");
            std::process::exit(2);
        };
        let cpi_of = |flag: &str| {
            let j = args.iter().position(|a| a == flag)?;
            let at = |k: usize| args.get(j + k)?.parse::<f64>().ok();
            Some(Cpi {
                lo: at(1)?,
                hi: at(2)?,
                source: "from the instruction-mix profile",
                profiled: at(3),
            })
        };
        let default = Cpi {
            lo: 1.2,
            hi: 1.6,
            source: "default range, no profile",
            profiled: None,
        };
        let (c64, c32, c_est) = (
            cpi_of("--cpi").unwrap_or(default),
            cpi_of("--cpi32").unwrap_or(default),
            cpi_of("--cpi-est").unwrap_or(default),
        );
        if let Err(e) = analyze(path, c64, c32, c_est) {
            eprintln!("mcu_cycles: {e}");
            std::process::exit(1);
        }
    } else {
        println!(
            "mcu_cycles: instructions per controller update on the MCU. Run scripts/mcu-cycles \
             (builds this bench for thumbv7em-none-eabihf, runs it in qemu-system-arm \
             -M mps2-an386 -icount shift=8, then this binary with --analyze LOG to compare \
             with the host and print the statistics; --reference prints the host lines)"
        );
    }
}
