//! Reading ensemble results files back: one record per line, checked before any statistics
//! are made (one ensemble only, each member once, the missing and failed ones named).

use super::{EnsembleInfo, FailedMember, MemberResult, Record};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A record and where it was read (`file:line`).
#[derive(Debug, Clone)]
pub struct Located {
    /// The record.
    pub record: Record,
    /// `file:line`.
    pub at: String,
}

/// Longest line of a results file, bytes.
const MAX_RECORD_LINE: usize = 1 << 20;

/// Reads every record of `files`; a line that is not a record is an error naming it.
pub fn read_files(files: &[PathBuf]) -> Result<Vec<Located>, String> {
    let mut out = Vec::new();
    for f in files {
        let file =
            std::fs::File::open(f).map_err(|e| format!("cannot open {}: {e}", f.display()))?;
        // A record is a few kB (its scenario as TOML): a longer line is not one of ours.
        let lines = outputs::LimitedLines::new(std::io::BufReader::new(file), MAX_RECORD_LINE);
        for (k, line) in lines.enumerate() {
            let at = format!("{}:{}", f.display(), k + 1);
            let line = line.map_err(|e| format!("{at}: {e}"))?;
            if line.trim().is_empty() {
                continue;
            }
            let record = Record::from_line(&line)
                .map_err(|e| format!("{at}: not an ensemble record: {e}"))?;
            if let Record::Done(m) = &record {
                check_result(m).map_err(|e| format!("{at}: member {}: {e}", m.index))?;
            }
            out.push(Located { record, at });
        }
    }
    Ok(out)
}

/// The values a member's results can take: times within the run, rates finite. A line that
/// breaks them was edited or corrupted, and would bend the statistics.
fn check_result(m: &MemberResult) -> Result<(), String> {
    let horizon = m.ensemble.as_ref().map_or(f64::INFINITY, |i| i.duration_s);
    for (name, t) in [
        ("detumble_x_s", m.detumble_x_s),
        ("detumble_all_s", m.detumble_all_s),
        ("last_f_norm_over_1_5_s", m.last_f_norm_over_1_5_s),
    ] {
        if let Some(t) = t {
            if !(t.is_finite() && (0.0..=horizon).contains(&t)) {
                return Err(format!(
                    "{name} = {t} is not a time within the run (0..={horizon} s)"
                ));
            }
        }
    }
    let rates = m.final_rates_deg_s.iter().chain(&m.peak_rates_deg_s);
    if !m.diverged && rates.clone().any(|r| !r.is_finite()) {
        return Err("a final or peak rate is not finite in a member that did not diverge".into());
    }
    if m.wall_time_s < 0.0 || !m.wall_time_s.is_finite() {
        return Err(format!("wall_time_s = {} is not a duration", m.wall_time_s));
    }
    Ok(())
}

/// The records of one ensemble, checked.
#[derive(Debug, Clone)]
pub struct Merged {
    /// The shared settings (None: files of an older version that did not record them).
    pub info: Option<EnsembleInfo>,
    /// The members that ran, by index.
    pub results: Vec<MemberResult>,
    /// The members that failed, by index.
    pub failed: Vec<FailedMember>,
    /// Indices below `info.runs` with no record at all (a shard not run, or lost).
    pub missing: Vec<usize>,
}

impl Merged {
    /// "member 3 failed: ...; members 5, 7 missing" or None when complete.
    pub fn incomplete(&self) -> Option<String> {
        let mut parts: Vec<String> = self
            .failed
            .iter()
            .map(|f| format!("member {} failed: {}", f.index, f.failed))
            .collect();
        if !self.missing.is_empty() {
            let m: Vec<String> = self.missing.iter().map(|k| k.to_string()).collect();
            parts.push(format!(
                "{} member(s) missing (no record in any file: a shard not run, or its file lost): {}",
                m.len(),
                m.join(", ")
            ));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

/// The first setting in which `a` and `b` differ, as "name: a vs b".
fn first_difference(a: &EnsembleInfo, b: &EnsembleInfo) -> String {
    let (va, vb) = (
        serde_json::to_value(a).unwrap_or_default(),
        serde_json::to_value(b).unwrap_or_default(),
    );
    if let (Some(ma), Some(mb)) = (va.as_object(), vb.as_object()) {
        for (k, x) in ma {
            if mb.get(k) != Some(x) {
                return format!("{k}: {x} vs {}", mb.get(k).cloned().unwrap_or_default());
            }
        }
    }
    "(no field differs)".into()
}

/// Checks that `records` are one ensemble, each member once, and sorts them by index.
pub fn merge(records: Vec<Located>) -> Result<Merged, String> {
    let Some(first) = records.first() else {
        return Err("no ensemble records in the files given".into());
    };
    let info = first.record.ensemble().cloned();
    let first_at = first.at.clone();
    let mut seen: BTreeMap<usize, String> = BTreeMap::new();
    let (mut results, mut failed) = (Vec::new(), Vec::new());
    for l in records {
        match (&info, l.record.ensemble()) {
            (Some(a), Some(b)) if a != b => {
                return Err(format!(
                    "{} is from another ensemble than {first_at} ({}): merge only the shards of one ensemble",
                    l.at,
                    first_difference(a, b)
                ))
            }
            (Some(_), None) | (None, Some(_)) => {
                return Err(format!(
                    "{} and {first_at}: one records its ensemble's settings and the other does not (files of different versions); merge only the shards of one ensemble",
                    l.at
                ))
            }
            _ => {}
        }
        let index = l.record.index();
        if let Some(runs) = info.as_ref().map(|i| i.runs) {
            if index >= runs {
                return Err(format!(
                    "{}: member {index} is outside the ensemble's {runs} members",
                    l.at
                ));
            }
        }
        if let Some(prev) = seen.insert(index, l.at.clone()) {
            return Err(format!(
                "member {index} appears twice, at {prev} and {} (the same shard given twice, or shards of two runs of one ensemble?)",
                l.at
            ));
        }
        match l.record {
            Record::Done(m) => results.push(m),
            Record::Failed(f) => failed.push(f),
        }
    }
    results.sort_by_key(|m| m.index);
    failed.sort_by_key(|f| f.index);
    let missing = match &info {
        Some(i) => (0..i.runs).filter(|k| !seen.contains_key(k)).collect(),
        None => vec![],
    };
    Ok(Merged {
        info,
        results,
        failed,
        missing,
    })
}

/// Finds member `index`'s record in `file`.
pub fn find_member(file: &Path, index: usize) -> Result<Record, String> {
    let all = read_files(&[file.to_path_buf()])?;
    let mut hits = all.into_iter().filter(|l| l.record.index() == index);
    let hit = hits.next().ok_or_else(|| {
        format!(
            "{}: no record of member {index} (a shard holds only its own members)",
            file.display()
        )
    })?;
    if let Some(again) = hits.next() {
        return Err(format!(
            "member {index} appears twice, at {} and {}",
            hit.at, again.at
        ));
    }
    Ok(hit.record)
}

/// The result fields in which `rerun` differs from `recorded` (wall time, settings and
/// inputs left out), as "name: recorded vs rerun".
pub fn differences(recorded: &MemberResult, rerun: &MemberResult) -> Vec<String> {
    let strip = |m: &MemberResult| {
        let mut v = serde_json::to_value(MemberResult {
            ensemble: None,
            inputs: None,
            wall_time_s: 0.0,
            ..m.clone()
        })
        .unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("wall_time_s");
        }
        v
    };
    let (a, b) = (strip(recorded), strip(rerun));
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return vec!["(not comparable)".into()];
    };
    a.iter()
        .filter(|(k, x)| b.get(*k) != Some(*x))
        .map(|(k, x)| format!("{k}: {x} vs {}", b.get(k).cloned().unwrap_or_default()))
        .collect()
}
