//! The host side of the estimator in the MCU cycle bench: its lines (`N`, `S`) of the QEMU log
//! against the host's replay, bit for bit, and its instructions per step, alone and with the
//! f32 MPC update of the same step, against the 0.1 s period. Nothing here is in the image.

/// Whether a log line is the estimator's (the rest is `analysis`'s, unchanged by it).
pub fn is_estimator_line(l: &str) -> bool {
    matches!(l.as_bytes().first(), Some(b'N' | b'S'))
}

/// Instructions of one estimator step and what it did.
struct Step {
    k: usize,
    insn: f64,
    /// What the step did: the magnetometer sample started the filter ([`Kind::Init`]),
    /// updated it ([`Kind::Update`]), or there was none ([`Kind::Propagate`]).
    kind: Kind,
}

/// What an estimator step did with its samples.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Init,
    Update,
    Propagate,
}

/// What the estimator's report needs from the rest of the analysis.
pub struct Context<'a> {
    /// Ticks of a log line's clock column to instructions (calibration subtracted).
    pub insn: &'a dyn Fn(f64) -> f64,
    /// Instructions of the f32 MPC's update at each step `k` (the initial solve at 0).
    pub mpc32: &'a [(usize, f64)],
    /// The f32 MPC's bound for any state (its cost model at the evaluation budget).
    pub mpc32_bound: f64,
    /// CPI range of the f32 MPC.
    pub cpi32: (f64, f64),
    /// CPI range of the estimator's steps, and its source.
    pub cpi_est: (f64, f64, &'a str),
    /// Instructions per step of steps 1 and 2 as the exec trace of the profile run counted
    /// them (cross-checked against icount), if profiled.
    pub profiled: Option<f64>,
}

/// Columns of an `S` line: exact integers (step, magnetometer given, running, the three
/// counters) and the estimate's 15 `f64`s as bits; column 2 holds the ticks.
const S_INT: [usize; 6] = [1, 3, 4, 5, 6, 7];
const S_HEX: core::ops::RangeInclusive<usize> = 8..=22;

/// Compares the estimator's lines of the MCU (`mcu`) with the host's (`host`), all outputs
/// bit for bit, and reads its instructions per step.
fn compare(
    mcu: &[&str],
    host: &[String],
    insn: &dyn Fn(f64) -> f64,
) -> Result<(f64, Vec<Step>, usize), String> {
    if mcu.len() != host.len() {
        return Err(format!(
            "{} estimator lines from the MCU, {} from the host run",
            mcu.len(),
            host.len()
        ));
    }
    let (mut new, mut steps, mut compared) = (f64::NAN, Vec::new(), 0);
    let mut running = false;
    for (m, h) in mcu.iter().zip(host) {
        let mf: Vec<&str> = m.split(' ').collect();
        let hf: Vec<&str> = h.split(' ').collect();
        let num = |s: &str| s.parse::<f64>().map_err(|e| format!("{s}: {e}"));
        let disagree = || format!("MCU and host disagree: '{m}' vs '{h}'");
        match (mf[0], hf[0]) {
            ("N", "N") if mf.len() == 2 && hf.len() == 2 => new = insn(num(mf[1])?),
            // 23 columns: a line cut short by the line buffer would fail here.
            ("S", "S") if mf.len() == 23 && hf.len() == 23 => {
                if S_INT.iter().any(|&i| mf[i] != hf[i]) {
                    return Err(disagree());
                }
                for i in S_HEX {
                    // Bit patterns (NaN included): one that differs fails the gate.
                    compared += 1;
                    if mf[i] != hf[i] {
                        return Err(format!(
                            "estimator output {i} not bit-identical: {}",
                            disagree()
                        ));
                    }
                }
                let now_running = mf[4] == "1";
                let kind = match (mf[3] == "1", running) {
                    (false, _) => Kind::Propagate,
                    (true, true) => Kind::Update,
                    (true, false) => Kind::Init,
                };
                running = now_running;
                steps.push(Step {
                    k: mf[1].parse().map_err(|_| disagree())?,
                    insn: insn(num(mf[2])?),
                    kind,
                });
            }
            _ => return Err(format!("estimator line mismatch: MCU '{m}' vs host '{h}'")),
        }
    }
    Ok((new, steps, compared))
}

/// Median, p99 and max of `v` (sorted here), `NaN` when empty.
fn stats(mut v: Vec<f64>) -> (usize, f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if v.is_empty() {
            return f64::NAN;
        }
        v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
    };
    (v.len(), q(0.5), q(0.99), q(1.0))
}

/// Share of the 0.1 s period at 80 MHz of `cycles`, %.
fn share_80(cycles: f64) -> f64 {
    cycles / 80e6 / 0.1 * 100.0
}

/// Checks the estimator's lines and prints its statistics and `BENCH mcu.*estimator*` lines.
// Long: the estimator's section of the report in print order (identity, per-step counts,
// the step with the MPC, the BENCH lines); later parts use the earlier figures.
pub fn report(mcu: &[&str], host: &[String], cx: &Context) -> Result<(), String> {
    let (new, steps, compared) = compare(mcu, host, cx.insn)?;
    let of = |kind: Kind| -> Vec<f64> {
        let it = steps.iter().filter(|s| s.k > 0 && s.kind == kind);
        it.map(|s| s.insn).collect()
    };
    let first = steps.first().map_or(f64::NAN, |s| s.insn);
    let inits = steps.iter().filter(|s| s.kind == Kind::Init).count();
    let all = stats(steps.iter().filter(|s| s.k > 0).map(|s| s.insn).collect());
    let upd = stats(of(Kind::Update));
    let prop = stats(of(Kind::Propagate));
    println!(
        "estimator (f32, IGRF degree 8, the test plant's orbit; magnetometer after each \
         torquer-off period of realistic_pwm.toml's 10-period cycle):"
    );
    println!(
        "  MCU vs host: {compared} of {compared} estimator outputs bit-identical (15 f64 per \
         step and its counters; required: all)"
    );
    println!("  construction (parses the IGRF-14 table, once at start-up): {new:.0} instructions");
    println!(
        "  step 0 (first sample: the filter starts from the field direction): {first:.0}; \
         initialisations: {inits}"
    );
    println!(
        "  {:<30} {:>6} {:>10} {:>10} {:>10}",
        "", "n", "median", "p99", "max"
    );
    for (name, (n, med, p99, max)) in [
        ("step with magnetometer update", upd),
        ("step, propagate only", prop),
        ("every step after the first", all),
    ] {
        println!("  {name:<30} {n:>6} {med:>10.0} {p99:>10.0} {max:>10.0}");
    }

    if let Some(p) = cx.profiled {
        let s12: Vec<f64> = steps
            .iter()
            .filter(|s| matches!(s.k, 1 | 2))
            .map(|s| s.insn)
            .collect();
        let icount = s12.iter().sum::<f64>() / s12.len().max(1) as f64;
        println!(
            "  cross-check: steps 1-2 counted by the exec trace {p:.0}, by icount {icount:.0} \
             per step (the trace includes the marker calls)"
        );
        // As for the f32 MPC: the marker calls and the code between them and the timer reads
        // are a few dozen instructions.
        if (p - icount).abs() > 64.0 {
            return Err("the exec trace and icount disagree (estimator)".into());
        }
    }

    // With the f32 MPC update of the same step (the flight step runs both, estimator first).
    let mpc_at = |k: usize| cx.mpc32.iter().find(|m| m.0 == k).map(|m| m.1);
    let (mut worst, mut worst_k, mut worst_split) = (0.0, 0, (0.0, 0.0));
    for s in &steps {
        let Some(m) = mpc_at(s.k) else {
            return Err(format!("no f32 MPC update at step {}", s.k));
        };
        if s.insn + m > worst {
            (worst, worst_k, worst_split) = (s.insn + m, s.k, (s.insn, m));
        }
    }
    let bound = all.3.max(first) + cx.mpc32_bound;
    let (lo, hi, source) = cx.cpi_est;
    let cycles =
        |(e, m): (f64, f64), pick: fn((f64, f64)) -> f64| e * pick((lo, hi)) + m * pick(cx.cpi32);
    let bound_split = (all.3.max(first), cx.mpc32_bound);
    println!(
        "  estimator + f32 MPC update, same step: worst {worst:.0} instructions (step \
         {worst_k}: {:.0} + {:.0})",
        worst_split.0, worst_split.1
    );
    println!(
        "  cycles: the estimator at CPI {lo:.3}-{hi:.3} ({source}), the MPC at CPI \
         {:.3}-{:.3}; at 80 MHz, share of the 0.1 s period:",
        cx.cpi32.0, cx.cpi32.1
    );
    for (name, split) in [
        ("estimator step max", (all.3, 0.0)),
        ("estimator + f32 MPC worst", worst_split),
        ("estimator max + MPC bound", bound_split),
    ] {
        let (c_lo, c_hi) = (cycles(split, |c| c.0), cycles(split, |c| c.1));
        println!(
            "  {name:<26} {:>9.0} instructions  {:>6.3}-{:<6.3} ms  {:>5.2}-{:<5.2} %",
            split.0 + split.1,
            c_lo / 80e3,
            c_hi / 80e3,
            share_80(c_lo),
            share_80(c_hi)
        );
    }
    println!(
        "  bound: the largest estimator step + the f32 MPC's bound for any state (budget) = \
         {bound:.0} instructions"
    );

    let kv: [(&str, f64); 14] = [
        ("insn.estimator_new", new),
        ("insn.estimator_first", first),
        ("insn.estimator_step_median", all.1),
        ("insn.estimator_step_p99", all.2),
        ("insn.estimator_step_max", all.3),
        ("insn.estimator_update_median", upd.1),
        ("insn.estimator_update_max", upd.3),
        ("insn.estimator_propagate_median", prop.1),
        ("insn.estimator_propagate_max", prop.3),
        ("insn.estimator_updates", upd.0 as f64),
        ("insn.estimator_plus_mpc_worst", worst),
        ("insn.estimator_plus_mpc_bound", bound),
        ("check.estimator_identical", compared as f64),
        ("check.estimator_compared", compared as f64),
    ];
    for (k, v) in kv {
        println!("BENCH mcu.{k} {v:.0}");
    }
    for (what, split) in [("worst", worst_split), ("bound", bound_split)] {
        let (c_lo, c_hi) = (cycles(split, |c| c.0), cycles(split, |c| c.1));
        println!(
            "BENCH mcu.pct.estimator_plus_mpc_{what}_80mhz_lo {:.3}",
            share_80(c_lo)
        );
        println!(
            "BENCH mcu.pct.estimator_plus_mpc_{what}_80mhz_hi {:.3}",
            share_80(c_hi)
        );
    }
    Ok(())
}
