//! Seeded ensembles: the closed loop is chaotic, so control results are judged over many runs
//! with perturbed initial rates, never on one.
//!
//! Each run is one JSON line, so an ensemble splits into shards (`--shard i/n`: the runs whose
//! index is i modulo n) that any scheduler (a Slurm job array, GNU parallel) can run on many
//! machines; `merge` reads the lines back and gives the statistics.

use crate::run::{run_in_process, RunOptions};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// What perturbs each member.
#[derive(Debug, Clone, Copy)]
pub struct Perturbation {
    /// Standard deviation of the added initial rate per axis, rad/s.
    pub omega_sigma_rad_s: f64,
    /// Also vary the sensor noise seed (only matters in realistic sensor mode).
    pub vary_seed: bool,
}

/// One member's result (one JSON line).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MemberResult {
    /// Member index.
    pub index: usize,
    /// Scenario seed used.
    pub seed: u64,
    /// Initial rates used, rad/s.
    pub omega0_rad_s: [f64; 3],
    /// Controller.
    pub controller: String,
    /// |w_x| below threshold for good, s.
    pub detumble_x_s: Option<f64>,
    /// All |w_i| below threshold for good, s.
    pub detumble_all_s: Option<f64>,
    /// Final rates, deg/s.
    pub final_rates_deg_s: [f64; 3],
    /// Peak |w_i|, deg/s.
    pub peak_rates_deg_s: [f64; 3],
    /// Largest ||F|| away from switches.
    pub max_f_norm_no_switch: f64,
    /// The last time ||F|| was above 1.5 away from switches, s.
    #[serde(default)]
    pub last_f_norm_over_1_5_s: Option<f64>,
    /// Smallest v.
    pub min_v_am2: f64,
    /// Frames rejected.
    pub frames_rejected: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// The simulated state stopped being finite (the run ended there; its times and rates are
    /// those of the last finite state).
    #[serde(default)]
    pub diverged: bool,
    /// MPC recoveries started (a re-solve spread over several updates counts once).
    #[serde(default)]
    pub recoveries: u64,
    /// MPC recovery triggers by reason (as in summary.json).
    #[serde(default)]
    pub recovery_triggers: std::collections::BTreeMap<String, u64>,
}

/// SplitMix64 then Box-Muller: a tiny, fixed generator so members repeat on any machine.
fn gaussian(seed: u64, k: u64) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let u = |z: u64| ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let a = mix(seed.wrapping_mul(0x1000_0000_01B3) ^ (2 * k));
    let b = mix(a ^ (2 * k + 1));
    (-2.0 * u(a).ln()).sqrt() * (2.0 * std::f64::consts::PI * u(b)).cos()
}

/// The options of member `index`.
pub fn member_options(base: &RunOptions, p: &Perturbation, index: usize) -> RunOptions {
    let mut o = base.clone();
    o.out_dir = None;
    o.quiet = true;
    o.progress = false;
    let seed = base.scenario.sim.seed;
    for (axis, w) in o.scenario.initial.omega0_rad_s.iter_mut().enumerate() {
        *w += p.omega_sigma_rad_s * gaussian(seed, (index * 3 + axis) as u64);
    }
    if p.vary_seed {
        o.scenario.sim.seed = seed.wrapping_add(index as u64);
    }
    o
}

/// Runs the members `indices` on `jobs` threads; results come back in index order.
pub fn run_members(
    base: &RunOptions,
    p: &Perturbation,
    indices: &[usize],
    jobs: usize,
    mut on_result: impl FnMut(&MemberResult) + Send,
) -> Result<Vec<MemberResult>, String> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    let errors = Mutex::new(Vec::new());
    let sink = Mutex::new(&mut on_result);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&index) = indices.get(i) else { break };
                let o = member_options(base, p, index);
                match run_in_process(&o) {
                    Ok(sum) => {
                        let r = MemberResult {
                            index,
                            seed: o.scenario.sim.seed,
                            omega0_rad_s: o.scenario.initial.omega0_rad_s,
                            controller: sum.controller.clone(),
                            detumble_x_s: sum.detumble_x_s,
                            detumble_all_s: sum.detumble_all_s,
                            final_rates_deg_s: [
                                sum.final_rates_deg_s.x,
                                sum.final_rates_deg_s.y,
                                sum.final_rates_deg_s.z,
                            ],
                            peak_rates_deg_s: [
                                sum.peak_rates_deg_s.x,
                                sum.peak_rates_deg_s.y,
                                sum.peak_rates_deg_s.z,
                            ],
                            max_f_norm_no_switch: sum.max_f_norm_no_switch,
                            last_f_norm_over_1_5_s: sum.last_f_norm_over_1_5_s,
                            min_v_am2: sum.min_v_am2,
                            frames_rejected: sum.frames_rejected,
                            wall_time_s: sum.wall_time_s,
                            diverged: matches!(sum.end, plant::end::RunEnd::Diverged { .. }),
                            recoveries: sum.recoveries,
                            recovery_triggers: sum.recovery_triggers.clone(),
                        };
                        (sink.lock().unwrap_or_else(|e| e.into_inner()))(&r);
                        results.lock().unwrap_or_else(|e| e.into_inner()).push(r);
                    }
                    Err(e) => errors
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push(format!("member {index}: {e}")),
                }
            });
        }
    });
    let errors = errors.into_inner().unwrap_or_else(|e| e.into_inner());
    if !errors.is_empty() {
        return Err(errors.join("; "));
    }
    let mut r = results.into_inner().unwrap_or_else(|e| e.into_inner());
    r.sort_by_key(|m| m.index);
    Ok(r)
}

/// Ensemble statistics.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Stats {
    /// Members.
    pub runs: usize,
    /// Members in which all axes detumbled.
    pub detumbled: usize,
    /// detumbled / runs.
    pub fraction: f64,
    /// Median detumble time of the members that detumbled, s.
    pub median_s: Option<f64>,
    /// Shortest, s.
    pub min_s: Option<f64>,
    /// Longest, s.
    pub max_s: Option<f64>,
    /// Same for w_x alone.
    pub x_detumbled: usize,
    /// Median time of w_x alone, s.
    pub x_median_s: Option<f64>,
    /// Members whose simulated state went non-finite (counted in `runs`, never as detumbled).
    pub diverged: usize,
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Statistics over member results (from one run or merged shards).
pub fn stats(results: &[MemberResult]) -> Stats {
    let ok = || results.iter().filter(|r| !r.diverged);
    let mut all: Vec<f64> = ok().filter_map(|r| r.detumble_all_s).collect();
    let mut x: Vec<f64> = ok().filter_map(|r| r.detumble_x_s).collect();
    let runs = results.len();
    Stats {
        runs,
        detumbled: all.len(),
        fraction: if runs > 0 {
            all.len() as f64 / runs as f64
        } else {
            0.0
        },
        min_s: all.iter().copied().reduce(f64::min),
        max_s: all.iter().copied().reduce(f64::max),
        median_s: median(&mut all),
        x_detumbled: x.len(),
        x_median_s: median(&mut x),
        diverged: results.iter().filter(|r| r.diverged).count(),
    }
}

/// Parses `i/n`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let err = || format!("--shard {s:?}: expected i/n with 0 <= i < n, e.g. 0/4");
    let (i, n) = s.split_once('/').ok_or_else(err)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| err())?,
        n.trim().parse().map_err(|_| err())?,
    );
    if n == 0 || i >= n {
        return Err(err());
    }
    Ok((i, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_and_stats() {
        assert_eq!(parse_shard("1/4"), Ok((1, 4)));
        assert!(parse_shard("4/4").is_err());
        assert!(parse_shard("x").is_err());
        let m = |i, t: Option<f64>| MemberResult {
            index: i,
            seed: 1,
            omega0_rad_s: [0.1; 3],
            controller: "mpc".into(),
            detumble_x_s: t,
            detumble_all_s: t,
            final_rates_deg_s: [0.0; 3],
            peak_rates_deg_s: [0.0; 3],
            max_f_norm_no_switch: 0.0,
            last_f_norm_over_1_5_s: None,
            min_v_am2: 0.0,
            frames_rejected: 0,
            wall_time_s: 0.0,
            diverged: false,
            recoveries: 0,
            recovery_triggers: Default::default(),
        };
        let blown = MemberResult {
            diverged: true,
            ..m(4, Some(5.0))
        };
        let s = stats(&[
            m(0, Some(30.0)),
            m(1, None),
            m(2, Some(10.0)),
            m(3, Some(20.0)),
            blown,
        ]);
        assert_eq!((s.runs, s.detumbled, s.fraction), (5, 3, 0.6));
        assert_eq!(
            s.diverged, 1,
            "a diverged member is counted, never as detumbled"
        );
        assert_eq!(
            (s.median_s, s.min_s, s.max_s),
            (Some(20.0), Some(10.0), Some(30.0))
        );
    }

    #[test]
    fn perturbations_are_seeded_and_distinct() {
        let a: Vec<f64> = (0..6).map(|k| gaussian(1, k)).collect();
        let b: Vec<f64> = (0..6).map(|k| gaussian(1, k)).collect();
        assert_eq!(a, b);
        assert!(a.windows(2).all(|w| w[0] != w[1]));
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|k| gaussian(7, k)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // 5 sigma bounds of the sample mean and variance for n = 20 000.
        assert!(mean.abs() < 5.0 / (n as f64).sqrt(), "{mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt(), "{var}");
    }
}
