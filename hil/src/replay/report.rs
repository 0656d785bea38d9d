//! What a replay reports: log issues, per-step verdicts, latency (its histogram), the
//! [`ReplayReport`] (serialized as the `--json` file) and its text table.

use serde::Serialize;
use std::fmt;

/// Issues and problem steps kept in full in the report (all are counted).
pub const KEEP: usize = 100;
/// The kind of a log issue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IssueKind {
    /// Not a candump record.
    Malformed,
    /// The last line ends without a newline and does not parse.
    Truncated,
    /// The file could not be read (always stops).
    ReadError,
    /// An id the protocol does not define (or a 29-bit id).
    UnknownId,
    /// A sync that does not follow the previous one (tick skipped, time jump or backwards).
    Gap,
}

impl fmt::Display for IssueKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IssueKind::Malformed => "malformed line",
            IssueKind::Truncated => "truncated",
            IssueKind::ReadError => "read error",
            IssueKind::UnknownId => "unknown id",
            IssueKind::Gap => "gap",
        })
    }
}

/// One problem of the log, at a line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Issue {
    /// 1-based line number.
    pub line: u64,
    /// What kind.
    pub kind: IssueKind,
    /// Details.
    pub message: String,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}: {}", self.line, self.kind, self.message)
    }
}

/// Issue counts by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct IssueCounts {
    /// Malformed lines.
    pub malformed: u64,
    /// Truncated last line.
    pub truncated: u64,
    /// Read errors.
    pub read_error: u64,
    /// Unknown ids.
    pub unknown_id: u64,
    /// Gaps.
    pub gap: u64,
}

impl IssueCounts {
    /// All issues.
    pub fn total(&self) -> u64 {
        self.malformed + self.truncated + self.read_error + self.unknown_id + self.gap
    }
}
/// The verdict on one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    /// Within tolerance, same enable flag, on time.
    Matched,
    /// Off by more than the tolerance, or a different enable flag.
    Mismatched,
    /// The right value, but after the deadline.
    Late,
    /// No answer at all.
    Missing,
    /// Answered, but the log holds no command to compare with.
    Unreferenced,
}

/// One step's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct StepResult {
    /// Iteration (0-based).
    pub iteration: u32,
    /// Line of the step's sync.
    pub line: u64,
    /// Tick.
    pub tick: u16,
    /// Simulated time of the sync, s.
    pub t_s: f64,
    /// Verdict.
    pub status: StepStatus,
    /// m_x the log recorded (0 if disabled), A m^2.
    pub logged_m_x_am2: Option<f64>,
    /// m_x the target answered (0 if disabled), A m^2.
    pub replay_m_x_am2: Option<f64>,
    /// replay - logged, A m^2.
    pub diff_am2: Option<f64>,
    /// The two DipoleCommand frames are identical byte for byte.
    pub identical: bool,
    /// Wall-clock time from sending the sync to receiving the answer, ms.
    pub latency_ms: Option<f64>,
}

/// Latency statistics, ms.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Latency {
    /// Answers measured.
    pub count: u64,
    /// Mean.
    pub mean_ms: f64,
    /// Median (upper edge of its histogram bin, 10 bins per decade).
    pub p50_ms: f64,
    /// 99th percentile (upper edge of its bin).
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

/// Frames of the log the replay cannot play, by kind (never dropped silently).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SkippedFrames {
    /// CAN FD frames.
    pub fd: u64,
    /// Remote frames.
    pub remote: u64,
    /// Error frames.
    pub error: u64,
    /// Frames of another channel than `--channel`.
    pub other_channel: u64,
}

impl SkippedFrames {
    /// All of them.
    pub fn total(&self) -> u64 {
        self.fd + self.remote + self.error + self.other_channel
    }
}

/// What a replay did and found.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The log.
    pub log: String,
    /// Target: `none`, `virtual` or the interface.
    pub bus: String,
    /// `lockstep`, `original xS` or `direct`.
    pub timing: String,
    /// In-process flight software: its controller ("bdot"/"mpc"); null for SocketCAN.
    pub controller: Option<String>,
    /// Whether the controller was taken from the log's FlightStatus frames.
    pub controller_from_log: bool,
    /// Iterations played.
    pub iterations: u32,
    /// Steps played (syncs sent).
    pub steps: u64,
    /// Steps with both an answer and a recorded command.
    pub compared: u64,
    /// Steps whose answer frame equals the recorded one byte for byte.
    pub identical: u64,
    /// Matched steps.
    pub matched: u64,
    /// Mismatched steps.
    pub mismatched: u64,
    /// Late steps (right value).
    pub late: u64,
    /// Steps without an answer.
    pub missing: u64,
    /// Answered steps the log has no command for.
    pub unreferenced: u64,
    /// Answers that matched no open step (duplicates, or too late to match).
    pub unmatched_answers: u64,
    /// Largest |dm_x| over compared steps, A m^2.
    pub max_abs_diff_am2: f64,
    /// Tolerance, A m^2.
    pub tolerance_am2: f64,
    /// Answer latency.
    pub latency: Latency,
    /// Frames sent to the target.
    pub frames_played: u64,
    /// Frames received from the target.
    pub frames_received: u64,
    /// The log's format (`candump`, `asc`, `blf`, `trc`, `csv`).
    pub format: String,
    /// The channel played (`--channel`); null: all.
    pub channel: Option<String>,
    /// The log's time base: absolute, or relative to the start it records (ASC `Begin
    /// Triggerblock`, TRC `$STARTTIME`, BLF's header).
    pub time_base: String,
    /// Frames not played for their kind or channel.
    pub skipped: SkippedFrames,
    /// Bus events of the log that are no frame (ASC, TRC, BLF: statistics, status ...).
    pub events: u64,
    /// Log lines read (all iterations; BLF: objects).
    pub lines_read: u64,
    /// Records not played (other ids, other interfaces, outside the window).
    pub records_not_played: u64,
    /// Played frames that do not decode (CRC, length ...): played as recorded anyway.
    pub undecodable_played: u64,
    /// Recorded DipoleCommands that do not decode (not used as reference).
    pub undecodable_logged: u64,
    /// Log issues by kind.
    pub issue_counts: IssueCounts,
    /// The first issues in full.
    pub issues: Vec<Issue>,
    /// The first problem steps (not matched, not unreferenced) in full.
    pub problems: Vec<StepResult>,
    /// Frames the in-process flight software rejected (its E2E checker).
    pub flight_rejected: u64,
    /// In-process flight nodes started (one per iteration, more if a run ended mid-log).
    pub flight_starts: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Frames played per wall second.
    pub frames_per_s: f64,
    /// The verdict.
    pub pass: bool,
    /// Why it failed (empty on a pass).
    pub reason: String,
}

impl ReplayReport {
    /// The report of a replay of `log` before anything was played: every count 0, no verdict.
    pub fn empty(log: String) -> Self {
        Self {
            log,
            bus: String::new(),
            timing: String::new(),
            controller: None,
            controller_from_log: false,
            iterations: 0,
            steps: 0,
            compared: 0,
            identical: 0,
            matched: 0,
            mismatched: 0,
            late: 0,
            missing: 0,
            unreferenced: 0,
            unmatched_answers: 0,
            max_abs_diff_am2: 0.0,
            tolerance_am2: 0.0,
            latency: Latency::default(),
            frames_played: 0,
            frames_received: 0,
            format: String::new(),
            channel: None,
            time_base: String::new(),
            skipped: SkippedFrames::default(),
            events: 0,
            lines_read: 0,
            records_not_played: 0,
            undecodable_played: 0,
            undecodable_logged: 0,
            issue_counts: IssueCounts::default(),
            issues: Vec::new(),
            problems: Vec::new(),
            flight_rejected: 0,
            flight_starts: 0,
            wall_time_s: 0.0,
            frames_per_s: 0.0,
            pass: false,
            reason: String::new(),
        }
    }

    /// The short table printed at the end of a replay.
    // Long: the report's table, row by row; each row is one line of output.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let ctl = self
            .controller
            .as_ref()
            .map(|c| {
                format!(
                    " (flight in-process: {c}{})",
                    if self.controller_from_log {
                        ", as recorded"
                    } else {
                        ""
                    }
                )
            })
            .unwrap_or_default();
        s += &format!("replay           {} -> {}{ctl}\n", self.log, self.bus);
        s += &format!(
            "log              {}{}, time base {}\n",
            self.format,
            self.channel
                .as_ref()
                .map(|c| format!(" channel {c}"))
                .unwrap_or_default(),
            self.time_base
        );
        let k = &self.skipped;
        if k.total() + self.events > 0 {
            s += &format!(
                "not played       CAN FD {}, remote {}, error {}, other channel {}; events {}\n",
                k.fd, k.remote, k.error, k.other_channel, self.events
            );
        }
        s += &format!(
            "timing           {}, {} iteration(s)\n",
            self.timing, self.iterations
        );
        s += &format!(
            "steps            {} (compared {}, identical bytes {})\n",
            self.steps, self.compared, self.identical
        );
        s += &format!(
            "matched          {} (max |dm_x| {:.3e} A m^2, tolerance {:.1e})\n",
            self.matched, self.max_abs_diff_am2, self.tolerance_am2
        );
        s += &format!(
            "mismatched/late/missing  {} / {} / {}\n",
            self.mismatched, self.late, self.missing
        );
        if self.unreferenced + self.unmatched_answers > 0 {
            s += &format!(
                "unreferenced     {} (answers matching no step: {})\n",
                self.unreferenced, self.unmatched_answers
            );
        }
        let l = &self.latency;
        if l.count > 0 {
            s += &format!(
                "latency ms       mean {:.3}, p50 {:.3}, p99 {:.3}, max {:.3}\n",
                l.mean_ms, l.p50_ms, l.p99_ms, l.max_ms
            );
        }
        let c = &self.issue_counts;
        s += &format!(
            "log issues       {} (malformed {}, truncated {}, unknown id {}, gap {}, read {})\n",
            c.total(),
            c.malformed,
            c.truncated,
            c.unknown_id,
            c.gap,
            c.read_error
        );
        for i in self.issues.iter().take(10) {
            s += &format!("  {i}\n");
        }
        if self.issues.len() > 10 || c.total() > self.issues.len() as u64 {
            s += &format!(
                "  ... {} more\n",
                c.total() - self.issues.len().min(10) as u64
            );
        }
        for p in self.problems.iter().take(10) {
            let f = |x: Option<f64>| x.map(|v| format!("{v:+.6}")).unwrap_or("-".into());
            s += &format!(
                "  line {} tick {} t={:.1} s: {:?}: log {} replay {}{}\n",
                p.line,
                p.tick,
                p.t_s,
                p.status,
                f(p.logged_m_x_am2),
                f(p.replay_m_x_am2),
                p.latency_ms
                    .map(|l| format!(" ({l:.1} ms)"))
                    .unwrap_or_default()
            );
        }
        s += &format!(
            "frames           played {}, received {} (flight rejected {})\n",
            self.frames_played, self.frames_received, self.flight_rejected
        );
        s += &format!(
            "speed            {:.2} s wall, {:.0} frames/s\n",
            self.wall_time_s, self.frames_per_s
        );
        s += &format!(
            "result           {}\n",
            if self.pass {
                "PASS".to_string()
            } else {
                format!("FAIL: {}", self.reason)
            }
        );
        s
    }
}
/// Histogram of latencies: 10 bins per decade from 1 us.
pub(super) struct Histogram {
    bins: Vec<u64>,
    count: u64,
    sum: f64,
    max: f64,
}

impl Histogram {
    const BINS: usize = 100;
    pub(super) fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS],
            count: 0,
            sum: 0.0,
            max: 0.0,
        }
    }
    pub(super) fn add(&mut self, s: f64) {
        let us = (s * 1e6).max(1.0);
        let k = ((us.log10() * 10.0).floor() as usize).min(Self::BINS - 1);
        self.bins[k] += 1;
        self.count += 1;
        self.sum += s;
        self.max = self.max.max(s);
    }
    fn quantile_ms(&self, q: f64) -> f64 {
        let want = (q * self.count as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (k, &c) in self.bins.iter().enumerate() {
            acc += c;
            if acc >= want {
                return (10f64.powf((k + 1) as f64 / 10.0) * 1e-3).min(self.max * 1e3);
            }
        }
        self.max * 1e3
    }
    pub(super) fn summary(&self) -> Latency {
        if self.count == 0 {
            return Latency::default();
        }
        Latency {
            count: self.count,
            mean_ms: self.sum / self.count as f64 * 1e3,
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            max_ms: self.max * 1e3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles_are_bin_edges() {
        let mut h = Histogram::new();
        for _ in 0..99 {
            h.add(50e-6);
        }
        h.add(0.2);
        let l = h.summary();
        assert_eq!(l.count, 100);
        assert!(l.p50_ms >= 0.05 && l.p50_ms < 0.05 * 1.26, "{l:?}");
        assert!(l.p99_ms < 0.07, "{l:?}");
        assert!((l.max_ms - 200.0).abs() < 1e-9);
    }
}
