//! How the steps kept time on the wall clock: how late each Sync left against its schedule (real
//! time only; lockstep has no schedule) and how long the flight side took to answer it (both
//! modes). Measured, not assumed: a real-time run on a loaded host or a slow board shows here.
//!
//! One `u32` of microseconds per step and measure (8 bytes a step: a day at 10 Hz is 7 MB), so
//! the percentiles at the end are exact rather than binned.

use std::time::{Duration, Instant};

/// Median, 99th percentile and maximum of one measure over a run, us.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Percentiles {
    /// Samples.
    pub n: u64,
    /// Median, us.
    pub median_us: u32,
    /// 99th percentile (nearest rank), us.
    pub p99_us: u32,
    /// Largest, us.
    pub max_us: u32,
}

impl Percentiles {
    /// The percentiles of `samples` (`None` when there are none).
    pub fn of(samples: &[u32]) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let mut s = samples.to_vec();
        s.sort_unstable();
        // Nearest rank: the smallest value with at least q of the samples at or below it.
        let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Some(Self {
            n: s.len() as u64,
            median_us: rank(0.5),
            p99_us: rank(0.99),
            max_us: s[s.len() - 1],
        })
    }
}

/// The wall-clock timing of a run's steps.
#[derive(Debug, Clone, Default)]
pub struct StepTiming {
    /// Real time: per step, how late its Sync was handed to the bus against the schedule, us.
    sync_lateness_us: Vec<u32>,
    /// Per answered step, from its Sync to the first accepted command of its tick, us.
    answer_latency_us: Vec<u32>,
    /// When the current step's Sync was handed to the bus.
    sync_sent_at: Option<Instant>,
}

/// Whole microseconds of `d`, saturating at `u32::MAX` (71 min: "never" for a step).
fn micros(d: Duration) -> u32 {
    u32::try_from(d.as_micros()).unwrap_or(u32::MAX)
}

impl StepTiming {
    /// The current step's Sync goes out now; `scheduled`: when it was due (real time).
    pub(super) fn sync_sent(&mut self, scheduled: Option<Instant>) {
        let now = Instant::now();
        if let Some(at) = scheduled {
            self.sync_lateness_us
                .push(micros(now.saturating_duration_since(at)));
        }
        self.sync_sent_at = Some(now);
    }

    /// The current step's own command was accepted now (its first: later ones are not
    /// answers).
    pub(super) fn answered(&mut self) {
        if let Some(at) = self.sync_sent_at.take() {
            self.answer_latency_us.push(micros(at.elapsed()));
        }
    }

    /// Sync lateness over the run (`None` in lockstep, or before the first step).
    pub fn sync_lateness(&self) -> Option<Percentiles> {
        Percentiles::of(&self.sync_lateness_us)
    }

    /// Answer latency over the run (`None` if no step was answered).
    pub fn answer_latency(&self) -> Option<Percentiles> {
        Percentiles::of(&self.answer_latency_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<u32> = (1..=100).collect();
        let p = Percentiles::of(&v).unwrap();
        assert_eq!((p.n, p.median_us, p.p99_us, p.max_us), (100, 50, 99, 100));
        let p = Percentiles::of(&[7]).unwrap();
        assert_eq!((p.median_us, p.p99_us, p.max_us), (7, 7, 7));
        assert_eq!(Percentiles::of(&[]), None);
        // Order does not matter; one outlier is the max, not the p99 of 200 samples.
        let mut v = vec![10u32; 199];
        v.insert(17, 5000);
        let p = Percentiles::of(&v).unwrap();
        assert_eq!((p.median_us, p.p99_us, p.max_us), (10, 10, 5000));
    }

    #[test]
    fn answers_count_once_per_sync() {
        let mut t = StepTiming::default();
        t.sync_sent(None);
        t.answered();
        t.answered();
        assert_eq!(t.answer_latency().unwrap().n, 1);
        assert_eq!(t.sync_lateness(), None);
        let due = Instant::now();
        std::thread::sleep(Duration::from_millis(2));
        t.sync_sent(Some(due));
        let late = t.sync_lateness().unwrap();
        assert!(late.max_us >= 2000, "{late:?}");
        assert_eq!(micros(Duration::from_secs(1 << 40)), u32::MAX);
    }
}
