//! Reading the log (any format of [`bus::formats`]) into steps: a sync and the lines after it, with the log's issues
//! (malformed lines, unknown ids, gaps) counted and reported.

use super::options::{OnError, ReplayOptions};
use super::report::{Issue, IssueCounts, IssueKind, KEEP};
use super::ReplayError;
use bus::candump::{self, ReadError};
use bus::formats::{Format, Reader, Skipped, TimeBase};
use bus::CanFrame;
use flight::ControllerChoice;
use protocol::{decode, encode, ControllerKind, DecodeError, Decoded, Message, Sync};
use std::io::BufRead;
use std::time::Duration;

/// A frame to play.
#[derive(Debug, Clone)]
pub(super) struct Played {
    pub(super) frame: CanFrame,
    pub(super) time: Duration,
    pub(super) is_sync: bool,
}

/// A command recorded in the log.
#[derive(Debug, Clone, Copy)]
pub(super) struct Cmd {
    pub(super) tick: u16,
    pub(super) m_x: f64,
    pub(super) enable: bool,
    pub(super) frame: CanFrame,
}

#[derive(Debug, Clone)]
pub(super) struct Step {
    /// Sync (if played: the step is compared), its line and time.
    pub(super) sync: Option<(Sync, u64)>,
    pub(super) frames: Vec<Played>,
    pub(super) logged: Vec<Cmd>,
}

pub(super) struct IssueLog {
    pub(super) counts: IssueCounts,
    pub(super) first: Vec<Issue>,
    pub(super) on_error: OnError,
}

impl IssueLog {
    fn report(&mut self, issue: Issue, in_window: bool) -> Result<(), ReplayError> {
        let c = &mut self.counts;
        match issue.kind {
            IssueKind::Malformed => c.malformed += 1,
            IssueKind::Truncated => c.truncated += 1,
            IssueKind::ReadError => c.read_error += 1,
            IssueKind::UnknownId => c.unknown_id += 1,
            IssueKind::Gap => c.gap += 1,
        }
        let stop =
            issue.kind == IssueKind::ReadError || (in_window && self.on_error == OnError::Stop);
        if stop {
            return Err(ReplayError::Log(issue));
        }
        if self.first.len() < KEEP {
            self.first.push(issue);
        }
        Ok(())
    }
}

pub(super) type Input = Box<dyn BufRead + Send>;

pub(super) struct Source {
    pub(super) reader: Reader<Input>,
    first_time: Option<Duration>,
    current: Option<Step>,
    /// The previous sync (tick, time, line), for the gap check.
    prev_sync: Option<(u16, f64)>,
    in_window: bool,
    done: bool,
    strip_last: bool,
}

pub(super) struct Counters {
    pub(super) lines: u64,
    pub(super) not_played: u64,
    pub(super) undecodable_played: u64,
    pub(super) undecodable_logged: u64,
    /// Frames of kinds or channels the replay cannot play (CAN FD, remote, error, other channel).
    pub(super) skipped: Skipped,
    /// Bus events of the log that are no frame (ASC, TRC, BLF).
    pub(super) events: u64,
    /// The log's time base (of the last iteration read).
    pub(super) time_base: TimeBase,
}

impl Source {
    pub(super) fn new(input: Input, format: Format, strip_last: bool, from_s: f64) -> Self {
        Self {
            reader: Reader::new(format, input),
            first_time: None,
            current: None,
            prev_sync: None,
            in_window: from_s <= 0.0,
            done: false,
            strip_last,
        }
    }

    /// The next step (or the frames before the first sync), `None` at the end of the log.
    // Long: one pass over the records applying, in order, the map, the id, the window, the
    // gap and the step-boundary rules; they share the reader's state and its early exits.
    pub(super) fn next_step(
        &mut self,
        o: &ReplayOptions,
        issues: &mut IssueLog,
        n: &mut Counters,
    ) -> Result<Option<Step>, ReplayError> {
        while !self.done {
            if o.stop.as_ref().is_some_and(|s| s.requested().is_some()) {
                self.done = true;
                break;
            }
            let Some(item) = self.reader.next() else {
                self.done = true;
                break;
            };
            let rec = match item {
                Ok(r) => r,
                Err(e) => {
                    let issue = issue_of(e);
                    issues.report(issue, self.in_window)?;
                    continue;
                }
            };
            let line = self.reader.line_no();
            let first = *self.first_time.get_or_insert(rec.time);
            let rel = rec.time.saturating_sub(first).as_secs_f64();
            if !o.map.is_empty() && !o.map.iter().any(|m| m.0 == rec.channel) {
                n.not_played += 1;
                continue;
            }
            let Some(rec_frame) = n.skipped.usable(&rec, o.channel.as_deref()) else {
                continue;
            };
            let rec = candump::Record {
                time: rec.time,
                interface: rec.channel,
                frame: rec_frame,
            };
            let id = rec.frame.standard_id();
            let known =
                id.is_some_and(|i| protocol::id::ALL.contains(&i) || o.explicit_ids.contains(&i));
            if !known {
                let what = match id {
                    Some(i) => format!("id 0x{i:03X} is not a frame of the protocol"),
                    None => format!(
                        "29-bit id 0x{:08X} (the protocol uses 11-bit ids)",
                        rec.frame.raw_id()
                    ),
                };
                issues.report(
                    Issue {
                        line,
                        kind: IssueKind::UnknownId,
                        message: what,
                    },
                    self.in_window,
                )?;
                continue;
            }
            let id = id.unwrap_or_default();
            let decoded = decode(&rec.frame);
            let mut frame = rec.frame;
            let mut boundary = None;
            if let Ok(d) = &decoded {
                if let Message::Sync(s) = d.message {
                    boundary = Some(s);
                    if self.strip_last && s.last {
                        let s2 = Sync { last: false, ..s };
                        if let Ok(f) = encode::<CanFrame>(&Message::Sync(s2), d.counter) {
                            frame = f;
                        }
                    }
                }
            }
            if let Some(s) = boundary {
                if rel >= o.to_s {
                    self.done = true;
                    break;
                }
                self.in_window = rel >= o.from_s;
                if self.in_window {
                    if let Some(message) = self.prev_sync.and_then(|p| gap_reason(p, &s, o)) {
                        self.prev_sync = Some((s.tick, s.time_s));
                        issues.report(
                            Issue {
                                line,
                                kind: IssueKind::Gap,
                                message,
                            },
                            true,
                        )?;
                    }
                }
                self.prev_sync = Some((s.tick, s.time_s));
                let played = self.in_window && o.play_ids.contains(&id);
                let step = Step {
                    sync: played.then_some((s, line)),
                    frames: Vec::with_capacity(4),
                    logged: Vec::new(),
                };
                let done = if self.in_window {
                    self.current.replace(step)
                } else {
                    self.current.take()
                };
                if played {
                    self.current
                        .as_mut()
                        .expect("just set")
                        .frames
                        .push(Played {
                            frame,
                            time: rec.time,
                            is_sync: true,
                        });
                } else {
                    n.not_played += 1;
                }
                if done.is_some() {
                    return Ok(done);
                }
                continue;
            }
            // Frames before the first sync: the window is judged frame by frame.
            if self.prev_sync.is_none() {
                self.in_window = rel >= o.from_s && rel < o.to_s;
            }
            if !self.in_window {
                n.not_played += 1;
                continue;
            }
            let step = self.current.get_or_insert_with(|| Step {
                sync: None,
                frames: Vec::new(),
                logged: Vec::new(),
            });
            add_frame(step, id, decoded, frame, rec.time, o, n);
        }
        Ok(self.current.take())
    }
}

/// A read error of the log as a replay issue.
fn issue_of(e: ReadError) -> Issue {
    match e {
        ReadError::Parse(candump::ParseError::Malformed {
            line, what, text, ..
        }) => Issue {
            line,
            kind: IssueKind::Malformed,
            message: format!("{what}: {text:?}"),
        },
        ReadError::Truncated { line } => Issue {
            line,
            kind: IssueKind::Truncated,
            message: "the file ends in the middle of a record (truncated log?)".into(),
        },
        ReadError::Io { line, message } => Issue {
            line,
            kind: IssueKind::ReadError,
            message,
        },
    }
}

/// Why sync `s` does not follow the previous one `(tick, time)` (a gap), if it does not.
fn gap_reason((pt, ptime): (u16, f64), s: &Sync, o: &ReplayOptions) -> Option<String> {
    let dt = s.time_s - ptime;
    if s.tick != pt.wrapping_add(1) {
        Some(format!(
            "sync tick {} (t={:.4} s) follows tick {pt} (t={ptime:.4} s)",
            s.tick, s.time_s
        ))
    } else if dt > o.max_gap_s + 1e-9 {
        Some(format!(
            "sync tick {} jumps {dt:.4} s of simulated time (more than {} s)",
            s.tick, o.max_gap_s
        ))
    } else if dt < 0.0 {
        Some(format!(
            "sync tick {} goes back {:.4} s in simulated time",
            s.tick, -dt
        ))
    } else {
        None
    }
}

/// A frame after a step's sync: a recorded command to compare with, a frame to play, or
/// one not played.
fn add_frame(
    step: &mut Step,
    id: u16,
    decoded: Result<Decoded, DecodeError>,
    frame: CanFrame,
    time: Duration,
    o: &ReplayOptions,
    n: &mut Counters,
) {
    if id == protocol::id::DIPOLE_COMMAND {
        match decoded {
            Ok(d) => {
                if let Message::DipoleCommand(c) = d.message {
                    step.logged.push(Cmd {
                        tick: c.tick,
                        m_x: if c.enable { c.m_x_am2 } else { 0.0 },
                        enable: c.enable,
                        frame,
                    });
                }
            }
            Err(_) => n.undecodable_logged += 1,
        }
        n.not_played += 1;
    } else if o.play_ids.contains(&id) {
        if decoded.is_err() {
            n.undecodable_played += 1;
        }
        step.frames.push(Played {
            frame,
            time,
            is_sync: false,
        });
    } else {
        n.not_played += 1;
    }
}

/// Reads the controller kind from the first FlightStatus frames of a log.
pub fn controller_in_log(format: Format, input: impl BufRead) -> Option<ControllerChoice> {
    for r in Reader::new(format, input).take(5000).flatten() {
        let bus::formats::Kind::Data(frame) = r.kind else {
            continue;
        };
        if let Ok(d) = decode(&frame) {
            if let Message::FlightStatus(s) = d.message {
                match s.controller {
                    ControllerKind::Bdot => return Some(ControllerChoice::Bdot),
                    ControllerKind::Mpc => return Some(ControllerChoice::Mpc),
                    _ => {}
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::options::Target;

    #[test]
    fn steps_are_a_sync_and_the_lines_after_it() {
        let sync = |tick: u16| {
            let m = Message::Sync(Sync {
                tick,
                time_s: tick as f64 * 0.1,
                gyro_follows: false,
                mag_follows: false,
                last: false,
            });
            let f: CanFrame = encode(&m, (tick & 0xF) as u8).unwrap();
            candump::format_record(Duration::from_millis(100 * tick as u64), "vcan0", &f)
        };
        let text = format!(
            "{}\n{}\n(0.150000) vcan0 701#00\n{}\n",
            sync(0),
            sync(1),
            sync(3)
        );
        let o = ReplayOptions::new(Target::Direct);
        let mut issues = IssueLog {
            counts: IssueCounts::default(),
            first: Vec::new(),
            on_error: OnError::Skip,
        };
        let mut n = Counters {
            lines: 0,
            not_played: 0,
            undecodable_played: 0,
            undecodable_logged: 0,
            skipped: Skipped::default(),
            events: 0,
            time_base: TimeBase::default(),
        };
        let mut src = Source::new(
            Box::new(std::io::Cursor::new(text.into_bytes())),
            Format::Candump,
            false,
            0.0,
        );
        let mut ticks = Vec::new();
        while let Some(s) = src.next_step(&o, &mut issues, &mut n).unwrap() {
            ticks.push((s.sync.map(|x| x.0.tick), s.frames.len()));
        }
        assert_eq!(ticks, vec![(Some(0), 1), (Some(1), 1), (Some(3), 1)]);
        assert_eq!(n.not_played, 1);
        assert_eq!(issues.counts.gap, 1);
        assert_eq!(issues.first[0].line, 4);
    }
}
