//! Test campaigns (`hil campaign FILE.toml`): a list of cases, each a `hil run`, `hil
//! ensemble` or `hil replay` of its own (a subprocess of this binary, writing into
//! OUT/<case>), and expectations on what it wrote. [`spec`] reads the file, [`expect`] and
//! [`series`] judge a case's outputs, [`junit`] and [`report`] write the results;
//! docs/CAMPAIGNS.md describes the file and the results.

pub mod expect;
pub mod fields;
pub mod junit;
pub mod report;
pub mod series;
pub mod spec;

use expect::Verdict;
use plant::end::StopFlag;
use spec::{Campaign, Case, Kind};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How a case ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every expectation held.
    Passed,
    /// It ran and some expectation failed.
    Failed,
    /// It could not run, or its outputs could not be read (why).
    Error(String),
    /// Not run (why: `MCU_TESTS=0`, interrupted).
    Skipped(String),
}

/// One case's result.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// The case as the file gives it.
    pub case: Case,
    /// How it ended.
    pub outcome: Outcome,
    /// Each expectation's verdict (those checked).
    pub verdicts: Vec<Verdict>,
    /// Wall time of its subprocess.
    pub wall: Duration,
    /// Its output folder.
    pub folder: PathBuf,
    /// Its stdout and stderr.
    pub log: PathBuf,
}

/// The results of a campaign.
#[derive(Debug, Clone)]
pub struct CampaignResult {
    /// The campaign's name.
    pub name: String,
    /// Its cases, in the file's order (only those selected).
    pub cases: Vec<CaseResult>,
    /// Wall time of the whole campaign.
    pub wall: Duration,
    /// The signal that stopped it early, if any.
    pub signal: Option<i32>,
}

impl CampaignResult {
    /// Cases by outcome: passed, failed, errors, skipped.
    pub fn counts(&self) -> [usize; 4] {
        let mut c = [0; 4];
        for r in &self.cases {
            c[match r.outcome {
                Outcome::Passed => 0,
                Outcome::Failed => 1,
                Outcome::Error(_) => 2,
                Outcome::Skipped(_) => 3,
            }] += 1;
        }
        c
    }

    /// 0 all passed, 1 an expectation failed, 2 a case could not run (2 wins); a signal's
    /// 128 + N wins over all.
    pub fn exit_code(&self) -> u8 {
        let [_, failed, errors, _] = self.counts();
        match self.signal {
            Some(s) => (128 + s).clamp(1, 255) as u8,
            None if errors > 0 => 2,
            None if failed > 0 => 1,
            None => 0,
        }
    }
}

/// How to run a campaign.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The campaign's output folder (one folder per case inside).
    pub out: PathBuf,
    /// Passed on to each case: reuse folders an earlier campaign's cases wrote.
    pub force: bool,
    /// Cases run at once.
    pub jobs: usize,
    /// The `hil` binary the cases run.
    pub hil: PathBuf,
    /// Skip the cases that require the MCU firmware (`MCU_TESTS=0`).
    pub skip_mcu: bool,
    /// Stops starting cases once requested (the running ones end by themselves).
    pub stop: Option<StopFlag>,
}

/// The files the campaign writes into its output folder itself, for the cases `cases`
/// (each case's log; the case folders are the cases' own).
pub fn own_files(cases: &[Case]) -> Vec<String> {
    let mut v: Vec<String> = cases.iter().map(|c| format!("{}.log", c.name)).collect();
    v.push(report::FILE.to_string());
    v
}

struct Running {
    index: usize,
    child: Child,
    started: Instant,
    _claim: Option<outputs::OutDir>,
}

/// Runs the cases of `c` (those `selected`, in order; a case starts when the cases it needs
/// have ended), `s.jobs` at a time, printing a progress line per case on stderr.
pub fn run(c: &Campaign, selected: &[Case], s: &Settings) -> CampaignResult {
    let t0 = Instant::now();
    let mut results: Vec<Option<CaseResult>> = vec![None; selected.len()];
    let mut running: Vec<Running> = Vec::new();
    let mut next = 0;
    loop {
        let stopping = s.stop.as_ref().and_then(StopFlag::requested);
        while stopping.is_none() && running.len() < s.jobs && next < selected.len() {
            if !needs_done(&selected[next], selected, &results) {
                break;
            }
            match start(c, &selected[next], s, &results, selected) {
                Ok(Some(child)) => running.push(Running {
                    index: next,
                    ..child
                }),
                Ok(None) => {}
                Err(outcome) => finish(
                    &mut results,
                    selected,
                    s,
                    next,
                    outcome,
                    Duration::ZERO,
                    vec![],
                ),
            }
            next += 1;
        }
        if running.is_empty() && (next >= selected.len() || stopping.is_some()) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
        reap(&mut running, &mut results, selected, s);
    }
    let signal = s.stop.as_ref().and_then(StopFlag::requested);
    let cases = results
        .into_iter()
        .zip(selected)
        .map(|(r, case)| r.unwrap_or_else(|| not_run(case, s)))
        .collect();
    CampaignResult {
        name: c.name.clone(),
        cases,
        wall: t0.elapsed(),
        signal,
    }
}

fn not_run(case: &Case, s: &Settings) -> CaseResult {
    result(
        case,
        s,
        Outcome::Skipped("not run: the campaign was interrupted".into()),
        Duration::ZERO,
    )
}

fn result(case: &Case, s: &Settings, outcome: Outcome, wall: Duration) -> CaseResult {
    CaseResult {
        case: case.clone(),
        outcome,
        verdicts: Vec::new(),
        wall,
        folder: s.out.join(&case.name),
        log: s.out.join(format!("{}.log", case.name)),
    }
}

/// Whether every case `case` needs has ended.
fn needs_done(case: &Case, all: &[Case], results: &[Option<CaseResult>]) -> bool {
    case.needs.iter().all(|n| {
        all.iter()
            .position(|c| &c.name == n)
            .is_none_or(|k| results[k].is_some())
    })
}

/// Records a case's end and prints its progress line.
fn finish(
    results: &mut [Option<CaseResult>],
    all: &[Case],
    s: &Settings,
    k: usize,
    outcome: Outcome,
    wall: Duration,
    verdicts: Vec<Verdict>,
) {
    let mut r = result(&all[k], s, outcome, wall);
    r.verdicts = verdicts;
    report::progress(&r, k, all.len());
    results[k] = Some(r);
}

/// Starts one case (`Ok(None)`: it was skipped or judged at once; `Err`: it cannot run).
fn start(
    c: &Campaign,
    case: &Case,
    s: &Settings,
    results: &[Option<CaseResult>],
    all: &[Case],
) -> Result<Option<Running>, Outcome> {
    if case.requires.as_deref() == Some("mcu") && s.skip_mcu {
        eprintln!(
            "hil campaign: SKIPPING case {} (MCU_TESTS=0: it needs the MCU firmware in QEMU)",
            case.name
        );
        return Err(Outcome::Skipped(
            "MCU_TESTS=0: needs the MCU firmware in QEMU".into(),
        ));
    }
    for n in &case.needs {
        let bad = all
            .iter()
            .position(|x| &x.name == n)
            .and_then(|k| results[k].as_ref())
            .is_some_and(|r| matches!(r.outcome, Outcome::Error(_) | Outcome::Skipped(_)));
        if bad || !all.iter().any(|x| &x.name == n) {
            return Err(Outcome::Error(format!(
                "needs case {n}, which did not run (or --filter left it out)"
            )));
        }
    }
    let (cmd, claim) = command(c, case, s).map_err(Outcome::Error)?;
    spawn(cmd, case, s).map(|child| {
        Some(Running {
            index: 0,
            child,
            started: Instant::now(),
            _claim: claim,
        })
    })
}

/// The case's command line, and the claim of its folder when the campaign writes it.
fn command(
    c: &Campaign,
    case: &Case,
    s: &Settings,
) -> Result<(Command, Option<outputs::OutDir>), String> {
    let out = outputs::Plan::resolve(&s.out);
    let dir = out.join(&case.name);
    let mut cmd = Command::new(&s.hil);
    cmd.current_dir(&c.base).arg(case.kind.name());
    let out_text = out.to_string_lossy();
    cmd.args(case.args.iter().map(|a| a.replace("{out}", &out_text)));
    let claim = match case.kind {
        Kind::Run => {
            cmd.arg("--out").arg(&dir);
            None
        }
        Kind::Ensemble => {
            cmd.arg("--out").arg(dir.join("members.jsonl"));
            Some(outputs::claim_shared(
                &dir,
                &["members.jsonl", "statistics.json"],
                s.force,
                "hil campaign",
            )?)
        }
        Kind::Replay => {
            cmd.arg("--json").arg(dir.join("replay.json"));
            Some(outputs::claim_shared(
                &dir,
                &["replay.json"],
                s.force,
                "hil campaign",
            )?)
        }
    };
    if s.force {
        cmd.arg("--force");
    }
    Ok((cmd, claim))
}

/// Starts the subprocess, its stdout and stderr into OUT/<case>.log (an ensemble's stdout,
/// its statistics, into its folder's statistics.json).
fn spawn(mut cmd: Command, case: &Case, s: &Settings) -> Result<Child, Outcome> {
    let io = |e: std::io::Error| Outcome::Error(format!("cannot start {}: {e}", s.hil.display()));
    let log = std::fs::File::create(s.out.join(format!("{}.log", case.name))).map_err(io)?;
    let stdout = match case.kind {
        Kind::Ensemble => {
            std::fs::File::create(s.out.join(&case.name).join(case.json_file())).map_err(io)?
        }
        _ => log.try_clone().map_err(io)?,
    };
    cmd.stdin(Stdio::null()).stdout(stdout).stderr(log);
    cmd.spawn().map_err(io)
}

/// Collects the cases that ended and judges their outputs.
fn reap(
    running: &mut Vec<Running>,
    results: &mut [Option<CaseResult>],
    all: &[Case],
    s: &Settings,
) {
    let mut k = 0;
    while k < running.len() {
        let r = &mut running[k];
        match r.child.try_wait() {
            Ok(None) => k += 1,
            ended => {
                let wall = r.started.elapsed();
                let status = ended.ok().flatten();
                let index = r.index;
                running.swap_remove(k);
                let (outcome, verdicts) = judge(&all[index], &s.out.join(&all[index].name), status);
                finish(results, all, s, index, outcome, wall, verdicts);
            }
        }
    }
}

/// A case's outcome from its folder: its JSON file read, every check made.
fn judge(
    case: &Case,
    dir: &Path,
    status: Option<std::process::ExitStatus>,
) -> (Outcome, Vec<Verdict>) {
    let code = status.map_or("unknown".to_string(), |s| match s.code() {
        Some(c) => c.to_string(),
        None => format!("{s}"),
    });
    let file = dir.join(case.json_file());
    let doc = match std::fs::read_to_string(&file) {
        Ok(t) => match serde_json::from_str::<serde_json::Value>(&t) {
            Ok(v) => v,
            Err(e) => {
                return (
                    Outcome::Error(format!(
                        "{} is not JSON ({e}); exit status {code}",
                        file.display()
                    )),
                    vec![],
                )
            }
        },
        Err(_) => {
            return (
                Outcome::Error(format!(
                    "it wrote no {} (exit status {code}): see its log",
                    case.kind.json_file()
                )),
                vec![],
            );
        }
    };
    let mut v: Vec<Verdict> = case.expect.iter().map(|e| e.check(&doc)).collect();
    for sc in &case.series {
        match sc.check(dir) {
            Ok(x) => v.push(x),
            Err(e) => return (Outcome::Error(e), v),
        }
    }
    for ev in &case.events {
        match ev.check(dir) {
            Ok(x) => v.push(x),
            Err(e) => return (Outcome::Error(e), v),
        }
    }
    let outcome = if v.iter().all(|x| x.pass) {
        Outcome::Passed
    } else {
        Outcome::Failed
    };
    (outcome, v)
}
