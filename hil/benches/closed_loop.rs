//! Wall time of the closed loop (the paper's 250 simulated minutes), on the in-process bus and
//! with the bus replaced by a direct function call, for B-dot and MPC.
//!
//! `cargo bench -p hil --bench closed_loop` (quick: one run of each); `BENCH_MODE=full` for
//! three interleaved runs of each (medians). Without `--bench` (`cargo test --benches`) it only
//! smoke-runs 30 simulated seconds.
//!
//! Cases: B-dot, the default MPC (f32, analytic Jacobians) and the same MPC problem in f64 with
//! forward differences (`mpc_f64diff`), the default's baseline.
//!
//! * bus: `hil::run::run_in_process(&RunOptions::paper(c))`, lockstep, no output files: the
//!   plant node and the flight node on the virtual bus, current-thread tokio runtime.
//! * direct: the same `plant::Simulation` and the same controller (`FlightConfig::
//!   build_controller`, boxed as in the node) called in one loop: per step the plant's truth row
//!   (as the plant node logs it), time quantised as the Sync frame carries it, the gyro and
//!   magnetometer samples (already quantised by the sensor models as on the bus), the flight
//!   node's freshness/staleness rules, the update, the command quantised as the DipoleCommand
//!   frame carries it, `advance`.
//!
//! Wall time (what `Summary::realtime_factor` uses) and this thread's on-CPU time are both
//! reported: on shared cores the CPU time is the steadier measure. The ratio bus/direct is what
//! the bus costs: encoding, E2E CRC and checking, the channel, the
//! async machinery, the nodes' bookkeeping. The final rates and the recovery count of the two
//! paths are compared (they must agree bit for bit: same inputs, same code).

use flight::ControllerChoice;
use flight_core::{Measurement, Output};
use hil::run::{run_in_process, RunOptions};
use plant::simulation::Simulation;
use std::time::Instant;

struct Direct {
    wall_s: f64,
    sim_s: f64,
    final_w: [f64; 3],
    recoveries: u64,
}

fn direct(opts: &RunOptions) -> Direct {
    let cfg = &opts.flight;
    let mut sim = Simulation::new(&opts.scenario).expect("scenario");
    let mut ctrl = cfg.build_controller();
    let dt = opts.scenario.sim.control_period_s;
    let steps = (opts.scenario.sim.duration_s / dt + 1e-9).round() as u64;
    let mpc = cfg.controller == ControllerChoice::Mpc;
    let mut last_gyro: Option<(f64, [f64; 3])> = None;
    let mut last_mag: Option<(f64, [f64; 3])> = None;
    let mut recoveries = 0;
    let mut peak = [0.0f64; 3];
    let wall = Instant::now();
    for _ in 0..steps {
        // Plant side: the truth row it logs every step (detumble statistics).
        let row = sim.truth();
        for (p, w) in peak.iter_mut().zip(row.w_rad_s) {
            *p = p.max(w.abs());
        }
        // The Sync frame's time field: 0.1 ms steps in a u32.
        let t = protocol::scale::quantize_unsigned(
            sim.time_s(),
            protocol::scale::TIME_LSB_S,
            u32::MAX as f64,
        )
        .map(|(c, _)| c as f64 * protocol::scale::TIME_LSB_S)
        .unwrap_or(0.0);
        let g = sim.sample_gyro();
        let m = sim.sample_mag();
        // Flight side: the node's rules (flight/step/src/lib.rs, finish_step).
        if g.fresh || last_gyro.is_none() {
            last_gyro = Some((t, g.rate_rad_s));
        }
        if m.fresh || last_mag.is_none() {
            last_mag = Some((t, m.field_t));
        }
        let age_ok = |s: Option<f64>| s.is_some_and(|ts| t - ts <= cfg.max_sample_age_s + 1e-9);
        let stale = (mpc && !age_ok(last_gyro.map(|x| x.0))) || !age_ok(last_mag.map(|x| x.0));
        let mut out = Output::ZERO;
        let mut valid = !stale;
        if valid {
            let meas = Measurement {
                t_s: t,
                omega_rad_s: last_gyro.map(|g| g.1).unwrap_or([0.0; 3]),
                b_body_t: last_mag.map(|m| m.1).unwrap_or([0.0; 3]),
            };
            let bdot_held = !mpc && !m.fresh;
            if !bdot_held {
                out = ctrl.update(&meas);
            }
            if !out.m_x_am2.is_finite() {
                out = Output::ZERO;
                valid = false;
            }
        }
        if out.recovered {
            recoveries += 1;
        }
        // The DipoleCommand frame carries m_x in 1e-6 A m^2 steps (i32).
        let m_x = if valid { out.m_x_am2 } else { 0.0 };
        let m_x = protocol::scale::quantize_i32(m_x, protocol::scale::DIPOLE_LSB_AM2)
            .map(|(c, _)| c as f64 * protocol::scale::DIPOLE_LSB_AM2)
            .unwrap_or(0.0);
        sim.command_dipole(m_x);
        sim.advance(dt).expect("advance");
    }
    std::hint::black_box(peak);
    Direct {
        wall_s: wall.elapsed().as_secs_f64(),
        sim_s: sim.time_s(),
        final_w: sim.omega_rad_s(),
        recoveries,
    }
}

/// On-CPU time of this thread, s (Linux `/proc/thread-self/schedstat`, ns resolution): unlike
/// wall time it does not count the time other processes hold the (shared) cores.
fn cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

// Long: the bench's cases side by side in print order (each with its baseline), a table, not
// logic.
fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    let full = std::env::var("BENCH_MODE").is_ok_and(|m| m == "full");
    let runs = if full { 3 } else { 1 };
    println!(
        "closed loop, paper scenario, lockstep, no output files; {runs} interleaved run(s) each"
    );
    println!(
        "{:<11} {:>8} {:>8} {:>9} {:>8} {:>10} {:>11} {:>8} {:>9} {:>9} {:>5}",
        "ctrl",
        "sim min",
        "bus s",
        "direct s",
        "bus RTF",
        "direct RTF",
        "bus/direct",
        "bus cpu",
        "direct cpu",
        "cpu ratio",
        "same"
    );
    // The third: the default MPC's problem in f64 with forward differences (the paper's
    // C/GMRES, the default before f32), the baseline the default must not be slower than.
    for (name, c, f64_difference) in [
        ("bdot", ControllerChoice::Bdot, false),
        ("mpc", ControllerChoice::Mpc, false),
        ("mpc_f64diff", ControllerChoice::Mpc, true),
    ] {
        let mut opts = RunOptions::paper(c);
        if f64_difference {
            opts.flight.mpc_precision = flight::config::MpcPrecision::F64;
            opts.flight.mpc.jacobian = flight_core::mpc::Jacobian::Difference;
        }
        if !bench {
            opts.scenario.sim.duration_s = 30.0;
        }
        let (mut bus_s, mut dir_s) = (Vec::new(), Vec::new());
        let (mut bus_cpu, mut dir_cpu) = (Vec::new(), Vec::new());
        let mut same = true;
        let mut sim_s = 0.0;
        for _ in 0..runs {
            let c0 = cpu_s();
            let s = run_in_process(&opts).expect("in-process run");
            let c1 = cpu_s();
            let d = direct(&opts);
            let c2 = cpu_s();
            if let (Some(c0), Some(c1), Some(c2)) = (c0, c1, c2) {
                bus_cpu.push(c1 - c0);
                dir_cpu.push(c2 - c1);
            }
            let w = [
                s.final_rates_deg_s.x,
                s.final_rates_deg_s.y,
                s.final_rates_deg_s.z,
            ];
            let dw = d.final_w.map(f64::to_degrees);
            same &= w == dw && s.recoveries == d.recoveries && s.commands_missed == 0;
            if !same {
                println!(
                    "  {name}: bus final w {w:?} rec {} missed {}, direct {dw:?} rec {}",
                    s.recoveries, s.commands_missed, d.recoveries
                );
            }
            bus_s.push(s.duration_s / s.realtime_factor);
            dir_s.push(d.wall_s);
            sim_s = d.sim_s;
        }
        let (b, d) = (median(bus_s), median(dir_s));
        let (bc, dc) = if bus_cpu.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            (median(bus_cpu), median(dir_cpu))
        };
        println!(
            "{name:<11} {:>8.1} {b:>8.3} {d:>9.3} {:>8.0} {:>10.0} {:>11.2} {bc:>8.3} {dc:>9.3} {:>9.2} {:>5}",
            sim_s / 60.0,
            sim_s / b,
            sim_s / d,
            b / d,
            bc / dc,
            if same { "yes" } else { "NO" }
        );
        println!("BENCH loop.{name}.sim_s {sim_s:.1}");
        println!("BENCH loop.{name}.bus_wall_s {b:.4}");
        println!("BENCH loop.{name}.direct_wall_s {d:.4}");
        println!("BENCH loop.{name}.bus_rtf {:.1}", sim_s / b);
        println!("BENCH loop.{name}.direct_rtf {:.1}", sim_s / d);
        println!("BENCH loop.{name}.bus_cpu_s {bc:.4}");
        println!("BENCH loop.{name}.direct_cpu_s {dc:.4}");
        println!("BENCH loop.{name}.same_result {}", same as u8);
        assert!(same, "direct call and bus disagree for {name}");
    }
}
