//! The per-step comparison: answers and recorded commands matched to their steps by tick echo,
//! each step judged (matched, mismatched, late, missing, unreferenced) and counted.

use super::options::{ReplayOptions, Target, Timing};
use super::report::{
    Histogram, IssueCounts, ReplayReport, SkippedFrames, StepResult, StepStatus, KEEP,
};
use super::source::{Cmd, Counters, IssueLog, Played, Source, Step};
use super::ReplayError;
use bus::candump;
use bus::CanFrame;
use protocol::{decode, encode, Heartbeat, Message, NodeState, PlantHeartbeat};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Steps an answer or a recorded command can lag behind its sync and still be matched (one
/// period of the 4-bit alive counter).
pub const WINDOW: usize = 16;
#[derive(Debug, Clone, Copy)]
struct Answer {
    m_x: f64,
    enable: bool,
    frame: CanFrame,
    latency_s: Option<f64>,
    late: bool,
}

struct Pending {
    iteration: u32,
    line: u64,
    tick: u16,
    t_s: f64,
    log_time: Duration,
    sent_at: Option<Instant>,
    closed: bool,
    reference: Option<Cmd>,
    answer: Option<Answer>,
}
pub(super) struct Core {
    pub(super) o: ReplayOptions,
    issues: IssueLog,
    pub(super) n: Counters,
    pending: VecDeque<Pending>,
    pub(super) iteration: u32,
    pub(super) report: ReplayReport,
    latency: Histogram,
    steps_csv: Option<BufWriter<File>>,
    record: Option<candump::Writer<BufWriter<File>>>,
    /// Time stamp for recorded frames in lockstep: the current step's log time.
    stamp: Duration,
    realtime_stamps: bool,
    /// Whether answers can be late (not for the pull bus).
    track_late: bool,
    /// Counter of the next PlantHeartbeat the replayer sends.
    hb_counter: u8,
}

fn create(p: &Path) -> Result<BufWriter<File>, ReplayError> {
    File::create(p)
        .map(|f| BufWriter::with_capacity(1 << 16, f))
        .map_err(|e| ReplayError::Io(format!("cannot create {}: {e}", p.display())))
}

fn wall_now() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

impl Core {
    // Long: the replay's state with its outputs opened, field by field.
    pub(super) fn new(o: ReplayOptions, log: String) -> Result<Self, ReplayError> {
        let steps_csv = match &o.steps_csv {
            Some(p) => {
                let mut w = create(p)?;
                writeln!(w, "iteration,line,tick,t_s,status,logged_mx_am2,replay_mx_am2,diff_am2,identical,latency_ms")
                    .map_err(|e| ReplayError::Io(e.to_string()))?;
                Some(w)
            }
            None => None,
        };
        let record = match &o.record {
            Some(p) => Some(candump::Writer::new(create(p)?, o.target.name())),
            None => None,
        };
        let track_late = o.target != Target::Direct;
        let realtime_stamps =
            matches!(o.timing, Timing::Original { .. }) && o.target != Target::Direct;
        let timing = match (&o.target, o.timing) {
            (Target::Direct, _) => "direct (pull, no bus)".to_string(),
            (_, Timing::Lockstep { timeout }) => {
                format!("lockstep, timeout {} ms", timeout.as_millis())
            }
            (_, Timing::Original { speed }) => format!("original x{speed}"),
        };
        let report = ReplayReport {
            bus: o.target.name().to_string(),
            timing,
            tolerance_am2: o.tolerance_am2,
            format: o
                .format
                .unwrap_or(bus::formats::Format::Candump)
                .to_string(),
            channel: o.channel.clone(),
            ..ReplayReport::empty(log)
        };
        Ok(Self {
            issues: IssueLog {
                counts: IssueCounts::default(),
                first: Vec::new(),
                on_error: o.on_error,
            },
            o,
            n: Counters {
                lines: 0,
                not_played: 0,
                undecodable_played: 0,
                undecodable_logged: 0,
                skipped: bus::formats::Skipped::default(),
                events: 0,
                time_base: bus::formats::TimeBase::default(),
            },
            pending: VecDeque::with_capacity(WINDOW + 1),
            iteration: 0,
            report,
            latency: Histogram::new(),
            steps_csv,
            record,
            stamp: Duration::ZERO,
            realtime_stamps,
            track_late,
            hb_counter: 0,
        })
    }

    pub(super) fn next_step(&mut self, src: &mut Source) -> Result<Option<Step>, ReplayError> {
        src.next_step(&self.o, &mut self.issues, &mut self.n)
    }

    /// Registers a step about to be played: a pending comparison if its sync is played, and
    /// the commands the log recorded in it.
    pub(super) fn open_step(&mut self, step: &Step) -> Result<(), ReplayError> {
        if let Some((s, line)) = step.sync {
            let log_time = step.frames.first().map(|f| f.time).unwrap_or_default();
            self.pending.push_back(Pending {
                iteration: self.iteration,
                line,
                tick: s.tick,
                t_s: s.time_s,
                log_time,
                sent_at: None,
                closed: false,
                reference: None,
                answer: None,
            });
            self.report.steps += 1;
            if self.pending.len() > WINDOW {
                let p = self.pending.pop_front().expect("non-empty");
                self.finalize(p)?;
            }
        }
        for c in &step.logged {
            if let Some(p) = self
                .pending
                .iter_mut()
                .rev()
                .find(|p| p.tick == c.tick && p.reference.is_none())
            {
                p.reference = Some(*c);
            }
        }
        Ok(())
    }

    /// A frame is about to go out.
    pub(super) fn sending(&mut self, p: &Played) -> Result<(), ReplayError> {
        if !self.realtime_stamps {
            self.stamp = p.time;
        }
        if p.is_sync {
            // The newest pending step is this sync's (open_step ran before); with real timing
            // the earlier steps are now past their deadline.
            if self.track_late {
                for q in self.pending.iter_mut() {
                    q.closed = true;
                }
            }
            if let Some(q) = self.pending.back_mut() {
                q.closed = false;
                q.sent_at = Some(Instant::now());
                if !self.realtime_stamps {
                    self.stamp = q.log_time;
                }
            }
        }
        self.report.frames_played += 1;
        if let Some(w) = self.record.as_mut() {
            let t = if self.realtime_stamps {
                wall_now()
            } else {
                self.stamp
            };
            w.write(t, &p.frame)
                .map_err(|e| ReplayError::Io(format!("--record: {e}")))?;
        }
        Ok(())
    }

    /// A frame came from the target.
    pub(super) fn received(&mut self, f: &CanFrame) -> Result<(), ReplayError> {
        let now = Instant::now();
        self.report.frames_received += 1;
        if let Some(w) = self.record.as_mut() {
            let t = if self.realtime_stamps {
                wall_now()
            } else {
                self.stamp
            };
            w.write(t, f)
                .map_err(|e| ReplayError::Io(format!("--record: {e}")))?;
        }
        let Ok(d) = decode(f) else { return Ok(()) };
        let Message::DipoleCommand(c) = d.message else {
            return Ok(());
        };
        match self
            .pending
            .iter_mut()
            .rev()
            .find(|p| p.tick == c.tick && p.answer.is_none())
        {
            Some(p) => {
                p.answer = Some(Answer {
                    m_x: if c.enable { c.m_x_am2 } else { 0.0 },
                    enable: c.enable,
                    frame: *f,
                    latency_s: p.sent_at.map(|t| (now - t).as_secs_f64()),
                    late: p.closed,
                });
            }
            None => self.report.unmatched_answers += 1,
        }
        Ok(())
    }

    /// Whether the newest step has its answer.
    pub(super) fn answered(&self) -> bool {
        self.pending.back().is_none_or(|p| p.answer.is_some())
    }

    /// Marks every step as past its deadline (lockstep timeout).
    pub(super) fn close_all(&mut self) {
        for p in self.pending.iter_mut() {
            p.closed = true;
        }
    }

    fn finalize(&mut self, p: Pending) -> Result<(), ReplayError> {
        let tol = self.o.tolerance_am2 * (1.0 + 1e-9) + 1e-15;
        let (status, diff, identical) = match (&p.answer, &p.reference) {
            (None, _) => (StepStatus::Missing, None, false),
            (Some(_), None) => (StepStatus::Unreferenced, None, false),
            (Some(a), Some(r)) => {
                let d = a.m_x - r.m_x;
                let ok = d.abs() <= tol && a.enable == r.enable;
                let s = if !ok {
                    StepStatus::Mismatched
                } else if a.late {
                    StepStatus::Late
                } else {
                    StepStatus::Matched
                };
                (s, Some(d), a.frame == r.frame)
            }
        };
        let r = &mut self.report;
        if let Some(a) = &p.answer {
            if let Some(l) = a.latency_s {
                self.latency.add(l);
            }
        }
        if let Some(d) = diff {
            r.compared += 1;
            r.max_abs_diff_am2 = r.max_abs_diff_am2.max(d.abs());
            if identical {
                r.identical += 1;
            }
        }
        match status {
            StepStatus::Matched => r.matched += 1,
            StepStatus::Mismatched => r.mismatched += 1,
            StepStatus::Late => r.late += 1,
            StepStatus::Missing => r.missing += 1,
            StepStatus::Unreferenced => r.unreferenced += 1,
        }
        let keep = !matches!(status, StepStatus::Matched | StepStatus::Unreferenced)
            && r.problems.len() < KEEP;
        if keep || self.steps_csv.is_some() {
            let res = StepResult {
                iteration: p.iteration,
                line: p.line,
                tick: p.tick,
                t_s: p.t_s,
                status,
                logged_m_x_am2: p.reference.map(|c| c.m_x),
                replay_m_x_am2: p.answer.map(|a| a.m_x),
                diff_am2: diff,
                identical,
                latency_ms: p.answer.and_then(|a| a.latency_s).map(|l| l * 1e3),
            };
            if let Some(w) = self.steps_csv.as_mut() {
                let f = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{}",
                    res.iteration,
                    res.line,
                    res.tick,
                    res.t_s,
                    serde_json::to_value(res.status)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default(),
                    f(res.logged_m_x_am2),
                    f(res.replay_m_x_am2),
                    f(res.diff_am2),
                    res.identical as u8,
                    f(res.latency_ms)
                )
                .map_err(|e| ReplayError::Io(format!("--steps-csv: {e}")))?;
            }
            if keep {
                r.problems.push(res);
            }
        }
        Ok(())
    }

    fn finalize_all(&mut self) -> Result<(), ReplayError> {
        while let Some(p) = self.pending.pop_front() {
            self.finalize(p)?;
        }
        Ok(())
    }

    pub(super) fn finished_heartbeat(&mut self) -> CanFrame {
        let hb = Message::PlantHeartbeat(PlantHeartbeat(Heartbeat {
            state: NodeState::Finished,
            faults: 0,
            rejected: 0,
            tick: self
                .pending
                .back()
                .map(|p| p.tick.wrapping_add(1))
                .unwrap_or(0),
            version: protocol::PROTOCOL_VERSION,
        }));
        let c = self.hb_counter;
        self.hb_counter = (c + 1) & 0x0F;
        encode(&hb, c).expect("a heartbeat always encodes")
    }

    /// Tracks the counter of played PlantHeartbeats so the final one follows them.
    pub(super) fn note_played(&mut self, p: &Played) {
        if p.frame.standard_id() == Some(protocol::id::PLANT_HEARTBEAT) {
            if let Ok(d) = decode(&p.frame) {
                self.hb_counter = (d.counter + 1) & 0x0F;
            }
        }
    }

    pub(super) fn finish(mut self, wall: Instant) -> Result<ReplayReport, ReplayError> {
        self.finalize_all()?;
        if let Some(w) = self.steps_csv.as_mut() {
            w.flush().map_err(|e| ReplayError::Io(e.to_string()))?;
        }
        if let Some(w) = self.record.as_mut() {
            w.flush().map_err(|e| ReplayError::Io(e.to_string()))?;
        }
        let mut r = self.report;
        r.latency = self.latency.summary();
        r.lines_read = self.n.lines;
        r.records_not_played = self.n.not_played;
        let k = self.n.skipped;
        r.skipped = SkippedFrames {
            fd: k.fd,
            remote: k.remote,
            error: k.error,
            other_channel: k.other_channel,
        };
        r.events = self.n.events;
        r.time_base = self.n.time_base.describe();
        r.undecodable_played = self.n.undecodable_played;
        r.undecodable_logged = self.n.undecodable_logged;
        r.issue_counts = self.issues.counts;
        r.issues = self.issues.first;
        r.wall_time_s = wall.elapsed().as_secs_f64();
        r.frames_per_s = if r.wall_time_s > 0.0 {
            r.frames_played as f64 / r.wall_time_s
        } else {
            0.0
        };
        let mut why = Vec::new();
        if r.compared == 0 {
            why.push("no step compared (does the log hold DipoleCommand frames?)".to_string());
        }
        for (n, what) in [
            (r.mismatched, "mismatched"),
            (r.late, "late"),
            (r.missing, "missing"),
        ] {
            if n > 0 {
                why.push(format!("{n} {what}"));
            }
        }
        r.pass = why.is_empty();
        r.reason = why.join(", ");
        Ok(r)
    }
}
