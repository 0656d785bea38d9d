//! `hil ensemble`: seeded members in parallel, one JSON line each, and their statistics.

use super::common::{load_all, Common};
use super::{Command, Exit};
use crate::ensemble::{self, Ensemble, Perturbation, Record};
use plant::end::StopFlag;
use plant::output;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `hil ensemble`'s flags.
#[derive(clap::Args)]
pub(crate) struct EnsembleArgs {
    #[command(flatten)]
    common: Common,
    /// Members (at least 1).
    #[arg(long, default_value_t = 8)]
    runs: usize,
    /// Standard deviation of the initial-rate perturbation per axis, rad/s (at most 1).
    #[arg(long, default_value_t = 1e-3)]
    sigma_rad_s: f64,
    /// Also vary the noise seed per member.
    #[arg(long)]
    vary_seed: bool,
    /// Run only shard i of n (members with index = i mod n).
    #[arg(long)]
    shard: Option<String>,
    /// Parallel runs (default: all cores; at most the members of this shard).
    #[arg(long)]
    jobs: Option<usize>,
    /// JSON-lines output file (default: stdout); an existing one only with --force.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing --out file.
    #[arg(long)]
    force: bool,
    /// Check the settings and make every member's inputs, run nothing; prints the
    /// ensemble's settings record (JSON).
    #[arg(long)]
    dry_run: bool,
}

impl Command for EnsembleArgs {
    fn validate(&self) -> Result<(), String> {
        if self.runs == 0 {
            return Err("--runs must be at least 1".into());
        }
        // A perturbation, not a new initial condition: 1 rad/s keeps every member (within
        // 5 sigma) under the 20 rad/s limit of a scenario's initial rate.
        let s = self.sigma_rad_s;
        if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
            return Err(format!("--sigma-rad-s must be within 0..=1 rad/s, got {s}"));
        }
        if self.jobs == Some(0) {
            return Err("--jobs must be at least 1".into());
        }
        let (_, n) = self.shard()?;
        if n > self.runs {
            return Err(format!(
                "--shard i/{n}: {n} shards of {} members leave shards without a member; use at most --shard i/{}",
                self.runs, self.runs
            ));
        }
        if let Some(path) = &self.out {
            output::check_new_file(path, self.force)?;
        }
        Ok(())
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil ensemble");
        for f in self.common.inputs() {
            p.input(f);
        }
        if let Some(o) = &self.out {
            p.file(o);
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let e = self.ensemble()?;
        let (i, n) = self.shard()?;
        let indices: Vec<usize> = (0..self.runs).filter(|k| k % n == i).collect();
        // Every member's inputs are made (and checked) before the file is created.
        for &k in &indices {
            e.member(k)?;
        }
        if self.dry_run {
            println!(
                "{}",
                serde_json::to_string_pretty(&e.info()).map_err(|e| e.to_string())?
            );
            return Ok(0);
        }
        let jobs = self.jobs(indices.len());
        let stop =
            StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
        let records = run_into(&e, &indices, jobs, &stop, self.out.as_deref(), self.force)?;
        report(
            &records,
            indices.len(),
            self.out.is_some(),
            stop.requested(),
        )
    }
}

impl EnsembleArgs {
    fn shard(&self) -> Result<(usize, usize), String> {
        match &self.shard {
            Some(s) => ensemble::parse_shard(s),
            None => Ok((0, 1)),
        }
    }

    /// Threads: as asked (or the cores), never more than there are members to run.
    fn jobs(&self, members: usize) -> usize {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let asked = self.jobs.unwrap_or(cores);
        if asked > members {
            if self.jobs.is_some() {
                eprintln!("hil: --jobs {asked}: running {members} (one thread per member)");
            }
            return members.max(1);
        }
        asked
    }

    /// The ensemble the flags and the scenario's `[ensemble]` table describe.
    fn ensemble(&self) -> Result<Ensemble, String> {
        let loaded = load_all(&self.common)?;
        let base = loaded.opts;
        let dispersions = match loaded.ensemble {
            Some(v) => {
                let file = self.common.scenario.as_deref().unwrap_or(Path::new(""));
                let d = ensemble::dispersion::Dispersions::from_value(v)
                    .map_err(|e| format!("{}: {e}", file.display()))?;
                d.check_keys(&base.scenario)?;
                Some(d)
            }
            None => None,
        };
        Ok(Ensemble {
            dispersions,
            flight_settings_toml: loaded.flight_settings_toml,
            ..Ensemble::new(
                base,
                Perturbation {
                    omega_sigma_rad_s: self.sigma_rad_s,
                    vary_seed: self.vary_seed,
                },
                self.runs,
            )
        })
    }
}

/// Runs the members, writing each line to `out` (or stdout) as it ends, with a progress bar.
/// `out` is written under a temporary name and renamed into place at the end (an interrupted
/// ensemble's file too: it holds the whole lines of the members that ran).
fn run_into(
    e: &Ensemble,
    indices: &[usize],
    jobs: usize,
    stop: &StopFlag,
    out: Option<&Path>,
    force: bool,
) -> Result<Vec<Record>, String> {
    let mut file = match out {
        Some(path) => Some(outputs::AtomicFile::create(path, force)?),
        None => None,
    };
    let mut stdout = std::io::stdout();
    let bar = member_progress(indices.len());
    let mut write_error = None;
    let records = ensemble::run_ensemble_until(e, indices, jobs, Some(stop), |r| {
        let sink: &mut dyn Write = match file.as_mut() {
            Some(f) => f,
            None => &mut stdout,
        };
        let line = r.to_line().and_then(|line| {
            writeln!(sink, "{line}")
                .and_then(|()| sink.flush())
                .map_err(|e| e.to_string())
        });
        if let (Err(err), None) = (line, &write_error) {
            write_error = Some(err);
        }
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    if let Some(err) = write_error {
        return Err(format!("cannot write the results: {err}"));
    }
    if let Some(f) = file {
        f.commit()?;
    }
    Ok(records)
}

/// The statistics of the members done, what failed, and an interruption.
fn report(
    records: &[Record],
    planned: usize,
    to_file: bool,
    signal: Option<i32>,
) -> Result<Exit, String> {
    let done: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            Record::Done(m) => Some(m.clone()),
            Record::Failed(_) => None,
        })
        .collect();
    let st = ensemble::stats(&done);
    let text = serde_json::to_string_pretty(&st).map_err(|e| e.to_string())?;
    if to_file {
        println!("{text}");
    } else {
        eprintln!("{text}");
    }
    if st.diverged > 0 {
        eprintln!(
            "hil: {} of {} members diverged (their state went non-finite; `\"diverged\": true` in their lines)",
            st.diverged, st.runs
        );
    }
    let failed: Vec<String> = records
        .iter()
        .filter_map(|r| match r {
            Record::Failed(f) => Some(format!("member {}: {}", f.index, f.failed)),
            Record::Done(_) => None,
        })
        .collect();
    if let Some(sig) = signal {
        eprintln!(
            "hil: ensemble interrupted by signal {sig}: {} of {planned} members ran ({} failed); the lines and statistics above are of those",
            records.len(),
            failed.len()
        );
        return Ok((128 + sig).clamp(1, 255) as u8);
    }
    if !failed.is_empty() {
        return Err(format!(
            "{} of {} members failed (their lines say why; `hil run --member FILE K` reruns one): {}",
            failed.len(),
            records.len(),
            failed.join("; ")
        ));
    }
    Ok(0)
}

/// A progress bar of members done on stderr (hidden when stderr is not a terminal).
fn member_progress(n: usize) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(n as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} members  {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb
}
