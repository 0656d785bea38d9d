//! Seeded ensembles: the closed loop is chaotic, so control results are judged over many runs
//! with perturbed initial rates, never on one.
//!
//! Each run is one JSON line, so an ensemble splits into shards (`--shard i/n`: the runs whose
//! index is i modulo n) that any scheduler (a Slurm job array, GNU parallel) can run on many
//! machines; `merge` reads the lines back and gives the statistics. Every line carries the
//! ensemble's settings ([`EnsembleInfo`]: merge refuses to mix ensembles) and the member's exact
//! inputs ([`MemberInputs`]: `hil run --member FILE K` reruns member K bit for bit).

pub mod dispersion;
pub mod records;
pub mod rerun;

use crate::run::{run_in_process, RunOptions, Summary};
use dispersion::{fnv64, Dispersions};
use plant::end::StopFlag;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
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
    /// The flight software's own detumble decision against the truth (absent in files of
    /// older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub declaration: Option<plant::node::Declaration>,
    /// The ensemble's settings (absent in files of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<EnsembleInfo>,
    /// The member's exact inputs (absent in files of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<MemberInputs>,
}

/// The settings every member of one ensemble shares; `merge` refuses records that differ.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EnsembleInfo {
    /// Members in the whole ensemble (all shards).
    pub runs: usize,
    /// "bdot" or "mpc".
    pub controller: String,
    /// Simulated duration of each member, s.
    pub duration_s: f64,
    /// Initial-rate perturbation per axis, rad/s.
    pub sigma_rad_s: f64,
    /// The noise seed varies per member (`--vary-seed` or `[ensemble] vary_seed`).
    pub vary_seed: bool,
    /// FNV-1a 64 (hex) of the base scenario as TOML, after the command-line flags.
    pub scenario_hash: String,
    /// FNV-1a 64 (hex) of the flight settings file's text ("" when none was given).
    pub flight_hash: String,
    /// FNV-1a 64 (hex) of the `[ensemble]` table as JSON ("none" without one).
    pub dispersions_hash: String,
}

/// What member K ran with, exactly: enough to run it again alone.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MemberInputs {
    /// Initial attitude, scalar first.
    pub q0_wxyz: [f64; 4],
    /// Mean anomaly at epoch, deg.
    pub mean_anomaly_deg: f64,
    /// Seed of the bus fault generators.
    pub fault_seed: u64,
    /// The values drawn from the `[ensemble]` table, by scenario key.
    pub dispersed: BTreeMap<String, f64>,
    /// The member's whole scenario (TOML; floats round-trip exactly).
    pub scenario_toml: String,
    /// The flight settings file's text, when `--flight-settings` gave one.
    pub flight_settings_toml: Option<String>,
}

/// A member that ended with an error: its line in the results file, so the failure is kept.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FailedMember {
    /// Member index.
    pub index: usize,
    /// The error.
    pub failed: String,
    /// The ensemble's settings.
    pub ensemble: EnsembleInfo,
    /// The member's inputs (to rerun it).
    pub inputs: MemberInputs,
}

/// One line of a results file.
// One per member, held only while an ensemble's lines are written or merged: their size
// does not matter, and a box would only add noise at every use.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A member that ran (complete or diverged).
    Done(MemberResult),
    /// A member that failed.
    Failed(FailedMember),
}

impl Record {
    /// The member index.
    pub fn index(&self) -> usize {
        match self {
            Record::Done(m) => m.index,
            Record::Failed(f) => f.index,
        }
    }
    /// The ensemble's settings, when recorded.
    pub fn ensemble(&self) -> Option<&EnsembleInfo> {
        match self {
            Record::Done(m) => m.ensemble.as_ref(),
            Record::Failed(f) => Some(&f.ensemble),
        }
    }
    /// The member's inputs, when recorded.
    pub fn inputs(&self) -> Option<&MemberInputs> {
        match self {
            Record::Done(m) => m.inputs.as_ref(),
            Record::Failed(f) => Some(&f.inputs),
        }
    }
    /// The JSON line.
    pub fn to_line(&self) -> Result<String, String> {
        match self {
            Record::Done(m) => serde_json::to_string(m),
            Record::Failed(f) => serde_json::to_string(f),
        }
        .map_err(|e| e.to_string())
    }
    /// Parses one line (a failed member has a `failed` key).
    pub fn from_line(line: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
        if v.get("failed").is_some() {
            serde_json::from_value(v)
                .map(Record::Failed)
                .map_err(|e| e.to_string())
        } else {
            serde_json::from_value(v)
                .map(Record::Done)
                .map_err(|e| e.to_string())
        }
    }
}

/// One whole ensemble: the base run, the perturbation and the dispersions.
#[derive(Clone)]
pub struct Ensemble {
    /// The nominal run (scenario after the flags, flight settings).
    pub base: RunOptions,
    /// The initial-rate perturbation and `--vary-seed`.
    pub perturbation: Perturbation,
    /// The `[ensemble]` table, if any.
    pub dispersions: Option<Dispersions>,
    /// The flight settings file's text, if one was given (recorded for reruns).
    pub flight_settings_toml: Option<String>,
    /// Members in the whole ensemble.
    pub runs: usize,
}

fn hex_hash(s: &str) -> String {
    format!("{:016x}", fnv64(s))
}

impl Ensemble {
    /// An ensemble of `runs` members without an `[ensemble]` table.
    pub fn new(base: RunOptions, perturbation: Perturbation, runs: usize) -> Self {
        Self {
            base,
            perturbation,
            dispersions: None,
            flight_settings_toml: None,
            runs,
        }
    }

    /// The settings every record carries.
    pub fn info(&self) -> EnsembleInfo {
        let controller = match self.base.flight.controller {
            flight::ControllerChoice::Bdot => "bdot",
            flight::ControllerChoice::Mpc => "mpc",
        };
        EnsembleInfo {
            runs: self.runs,
            controller: controller.into(),
            duration_s: self.base.scenario.sim.duration_s,
            sigma_rad_s: self.perturbation.omega_sigma_rad_s,
            vary_seed: self.perturbation.vary_seed
                || self.dispersions.as_ref().is_some_and(|d| d.vary_seed),
            scenario_hash: hex_hash(&self.base.scenario.to_toml_string()),
            flight_hash: hex_hash(self.flight_settings_toml.as_deref().unwrap_or("")),
            dispersions_hash: match &self.dispersions {
                Some(d) => hex_hash(&serde_json::to_string(d).unwrap_or_default()),
                None => "none".into(),
            },
        }
    }

    /// Member `index`'s run options and inputs.
    pub fn member(&self, index: usize) -> Result<(RunOptions, MemberInputs), String> {
        let mut o = member_options(&self.base, &self.perturbation, index);
        let dispersed = match &self.dispersions {
            Some(d) => d.apply(&mut o.scenario, self.base.scenario.sim.seed, index)?,
            None => BTreeMap::new(),
        };
        let s = &o.scenario;
        let inputs = MemberInputs {
            q0_wxyz: s.initial.q0_wxyz,
            mean_anomaly_deg: s.orbit.mean_anomaly_deg,
            fault_seed: s.faults.bus.seed,
            dispersed,
            scenario_toml: s.to_toml_string(),
            flight_settings_toml: self.flight_settings_toml.clone(),
        };
        Ok((o, inputs))
    }
}

/// The record of a member that ran with `o` and ended with `sum`.
pub fn result_from_summary(index: usize, o: &RunOptions, sum: &Summary) -> MemberResult {
    MemberResult {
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
        declaration: Some(sum.declaration),
        ensemble: None,
        inputs: None,
    }
}

/// SplitMix64 then Box-Muller: a tiny, fixed, stateless generator, so any member's numbers
/// follow from (seed, index) alone and repeat on any machine (`hil run --member`).
fn gaussian(seed: u64, k: u64) -> f64 {
    let mix = dispersion::splitmix;
    let u = dispersion::unit_of;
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

/// Runs the members `indices` on `jobs` threads; results come back in index order. Any failed
/// member makes it an error (see [`run_ensemble`] to keep the others).
pub fn run_members(
    base: &RunOptions,
    p: &Perturbation,
    indices: &[usize],
    jobs: usize,
    mut on_result: impl FnMut(&MemberResult) + Send,
) -> Result<Vec<MemberResult>, String> {
    let runs = indices.iter().max().map_or(0, |m| m + 1);
    let e = Ensemble::new(base.clone(), *p, runs);
    let records = run_ensemble(&e, indices, jobs, |r| {
        if let Record::Done(m) = r {
            on_result(m)
        }
    })?;
    let mut errors = Vec::new();
    let mut done = Vec::new();
    for r in records {
        match r {
            Record::Done(m) => done.push(m),
            Record::Failed(f) => errors.push(format!("member {}: {}", f.index, f.failed)),
        }
    }
    if !errors.is_empty() {
        return Err(errors.join("; "));
    }
    Ok(done)
}

/// Runs the members `indices` of `e` on `jobs` threads, calling `on_record` as each ends;
/// the records come back in index order, failed members included. An error only when a
/// member's inputs cannot be made (checked for all before any runs).
pub fn run_ensemble(
    e: &Ensemble,
    indices: &[usize],
    jobs: usize,
    on_record: impl FnMut(&Record) + Send,
) -> Result<Vec<Record>, String> {
    run_ensemble_until(e, indices, jobs, None, on_record)
}

/// [`run_ensemble`] that starts no further member once `stop` is requested (a signal): the
/// members running then finish, so every record is whole; the rest are not run (the caller
/// compares the records' count with `indices`).
pub fn run_ensemble_until(
    e: &Ensemble,
    indices: &[usize],
    jobs: usize,
    stop: Option<&StopFlag>,
    mut on_record: impl FnMut(&Record) + Send,
) -> Result<Vec<Record>, String> {
    let info = e.info();
    let members: Vec<(usize, RunOptions, MemberInputs)> = indices
        .iter()
        .map(|&k| e.member(k).map(|(o, i)| (k, o, i)))
        .collect::<Result<_, _>>()?;
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    let sink = Mutex::new(&mut on_record);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                if stop.and_then(StopFlag::requested).is_some() {
                    break;
                }
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some((index, o, inputs)) = members.get(i) else {
                    break;
                };
                let r = match run_in_process(o) {
                    Ok(sum) => Record::Done(MemberResult {
                        ensemble: Some(info.clone()),
                        inputs: Some(inputs.clone()),
                        ..result_from_summary(*index, o, &sum)
                    }),
                    Err(err) => Record::Failed(FailedMember {
                        index: *index,
                        failed: err,
                        ensemble: info.clone(),
                        inputs: inputs.clone(),
                    }),
                };
                (sink.lock().unwrap_or_else(|e| e.into_inner()))(&r);
                results.lock().unwrap_or_else(|e| e.into_inner()).push(r);
            });
        }
    });
    let mut r = results.into_inner().unwrap_or_else(|e| e.into_inner());
    r.sort_by_key(Record::index);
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
    /// Members that detumbled whose flight software declared it within 5 min of the truth
    /// (`declaration.verdict` = agrees; of `detumbled`).
    pub declared_agreeing: usize,
    /// Members with a declaration made while some true rate was above 0.2 deg/s.
    pub declared_unfounded: usize,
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
        declared_agreeing: ok()
            .filter(|r| r.detumble_all_s.is_some())
            .filter(|r| {
                r.declaration
                    .is_some_and(|d| d.verdict == plant::node::Verdict::Agrees)
            })
            .count(),
        declared_unfounded: results
            .iter()
            .filter(|r| r.declaration.is_some_and(|d| d.unfounded_reports > 0))
            .count(),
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
            declaration: None,
            ensemble: None,
            inputs: None,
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
