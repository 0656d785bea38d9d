//! The step sequence: which Syncs fit it.

use protocol::Sync;

/// Plausibility of the step sequence. The CRC-8 and the 4-bit counter let one forged or stray
/// frame in 256 x 16 through; a Sync is also the frame that can end the run, so it must fit the
/// sequence: tick 1..=16 ahead of the last one and simulated time advancing by the same period.
/// A Sync that does not fit is dropped, unless the next one continues it (the plant restarted).
#[derive(Debug, Default)]
pub struct SyncTrack {
    last: Option<(u16, f64)>,
    period: Option<f64>,
    candidate: Option<(u16, f64)>,
}

/// What [`SyncTrack::accept`] made of a Sync.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Track {
    /// It does not fit the sequence: dropped.
    Dropped,
    /// The next step of the sequence, or the first Sync of all.
    Next,
    /// It continues a Sync dropped before: a new sequence is adopted; the old one had got to
    /// `from` (tick, time). With time going backwards, the plant restarted.
    Resync {
        /// The last (tick, time) of the old sequence.
        from: (u16, f64),
    },
}

impl SyncTrack {
    fn fits(&self, from: (u16, f64), s: &Sync) -> bool {
        let d = s.tick.wrapping_sub(from.0);
        let dt = s.time_s - from.1;
        (1..=16).contains(&d)
            && dt > 0.0
            && self
                .period
                .is_none_or(|p| libm::fabs(dt - d as f64 * p) <= 0.5 * p)
    }

    /// Takes a Sync: whether it continues the sequence (and then it becomes the last one).
    pub fn accept(&mut self, s: &Sync) -> Track {
        let track = match self.last {
            None => Track::Next,
            Some(last) if self.fits(last, s) => Track::Next,
            Some(last) if self.candidate.is_some_and(|c| self.fits(c, s)) => {
                Track::Resync { from: last }
            }
            Some(_) => Track::Dropped,
        };
        if track == Track::Dropped {
            self.candidate = Some((s.tick, s.time_s));
        } else {
            if let Some(last) = self.last.filter(|l| self.fits(*l, s)) {
                let d = s.tick.wrapping_sub(last.0) as f64;
                self.period.get_or_insert((s.time_s - last.1) / d);
            }
            self.last = Some((s.tick, s.time_s));
            self.candidate = None;
        }
        track
    }

    /// The last Sync accepted: (tick, simulated time s).
    pub fn last(&self) -> Option<(u16, f64)> {
        self.last
    }

    /// The control period of the sequence, s, once two Syncs have shown it.
    pub fn period(&self) -> Option<f64> {
        self.period
    }
}
