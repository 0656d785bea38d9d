//! Gaps in the dipole commands, for the log: the first ones one by one, later ones summarised
//! every few seconds (the counts themselves are in the report).

use super::rejected::StepAnswers;
use super::PlantNode;
use std::time::{Duration, Instant};

/// Gaps in the dipole commands, for the log (the counts are in the report).
#[derive(Debug, Default)]
pub(super) struct GapLog {
    in_a_row: u64,
    episodes: u64,
    held_episodes: u64,
    held_steps: u64,
    since: Option<Instant>,
}

impl GapLog {
    const VERBOSE_EPISODES: u64 = 10;
    const SUMMARY_EVERY: Duration = Duration::from_secs(5);

    /// The summary of the gaps not told one by one, when one is due (or `force`d).
    pub(super) fn summary(&mut self, tick: u16, force: bool) -> Option<String> {
        if self.held_steps == 0 {
            return None;
        }
        let since = *self.since.get_or_insert_with(Instant::now);
        if !force && since.elapsed() < Self::SUMMARY_EVERY {
            return None;
        }
        let m = format!(
            "{} more gaps in the commands, {} steps without one, in the last {:.0} s (up to tick {tick}): is the flight software too slow for this control rate?",
            self.held_episodes,
            self.held_steps,
            since.elapsed().as_secs_f64()
        );
        self.held_episodes = 0;
        self.held_steps = 0;
        self.since = Some(Instant::now());
        Some(m)
    }
}

impl PlantNode {
    /// Counts a step's answer or its absence, and says so on the first miss, every 10th of a
    /// run of misses, and when answers come back: a silent wait would look like a stall.
    pub(super) fn note_answer(&mut self, answered: bool, tick: u16, timeout: Option<Duration>) {
        let g = &mut self.gaps;
        if !answered {
            self.report.commands_missed += 1;
            g.in_a_row += 1;
            if g.in_a_row == 1 {
                g.episodes += 1;
            }
        }
        // The first gaps are told one by one; after that (a flight node too slow for the
        // control rate misses every few steps) one summary every few seconds, so the log stays
        // readable. Long outages are still told every 10 steps, or every 100 after that.
        let verbose = g.episodes <= GapLog::VERBOSE_EPISODES;
        let mut msgs = Vec::new();
        if answered {
            if g.in_a_row > 0 && verbose {
                msgs.push(format!(
                    "commands back at tick {tick} after {} missed steps",
                    g.in_a_row
                ));
            }
            g.in_a_row = 0;
        } else {
            if !verbose {
                g.held_steps += 1;
                if g.in_a_row == 1 {
                    g.held_episodes += 1;
                    if g.episodes == GapLog::VERBOSE_EPISODES + 1 {
                        msgs.push(format!(
                            "more than {} gaps in the commands: further ones are summarised every {} s",
                            GapLog::VERBOSE_EPISODES,
                            GapLog::SUMMARY_EVERY.as_secs()
                        ));
                    }
                }
            }
            let every = if verbose { 10 } else { 100 };
            if (verbose && g.in_a_row == 1) || g.in_a_row.is_multiple_of(every) {
                let wait = timeout
                    .map(|t| format!(" within {} ms", t.as_millis()))
                    .unwrap_or_default();
                let a = &self.answers;
                msgs.push(match (a.rejected, a.other_tick) {
                    // The board answered, but the checker dropped its frame: say which and why.
                    (Some(r), _) => format!(
                        "step {tick}: {}{}; no valid DipoleCommand for tick {tick}{wait} ({} in a row)",
                        r.describe(),
                        if a.rejected_n > 1 {
                            format!(" (the last of {} rejected in this step)", a.rejected_n)
                        } else {
                            String::new()
                        },
                        g.in_a_row
                    ),
                    (None, Some(t)) => format!(
                        "no DipoleCommand for tick {tick}{wait} ({} in a row): the last one received echoed tick {t} (late)",
                        g.in_a_row
                    ),
                    (None, None) => format!(
                        "no DipoleCommand for tick {tick}{wait} ({} in a row): is the flight software running?",
                        g.in_a_row
                    ),
                });
            }
        }
        self.answers = StepAnswers::default();
        if let Some(m) = g.summary(tick, false) {
            msgs.push(m);
        }
        for m in msgs {
            self.log(&m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::GapLog;

    #[test]
    fn gap_summary_tells_the_held_counts_once() {
        let mut g = GapLog {
            held_episodes: 3,
            held_steps: 7,
            ..Default::default()
        };
        // Not due yet: the first call only starts the period.
        assert!(g.summary(5, false).is_none());
        let m = g.summary(5, true).expect("forced summary");
        assert!(m.contains("3 more gaps") && m.contains("7 steps"), "{m}");
        assert!(g.summary(6, true).is_none(), "counts reset after a summary");
    }
}
