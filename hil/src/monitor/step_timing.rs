//! The wall-clock timing a receiver sees: when each Sync arrives (its period and how far the
//! period strays from the usual one) and how long after it the step's DipoleCommand comes. The
//! plant measures the lateness against its own schedule (summary.json `sync_lateness_us`);
//! here the monitor, a passive node, measures what reaches the bus.

use std::collections::VecDeque;
use std::time::Instant;

/// Steps the figures cover (the most recent).
pub const WINDOW: usize = 1000;

/// Sync periods and answer latencies over the last [`WINDOW`] steps.
#[derive(Debug, Clone, Default)]
pub struct WallTiming {
    last_sync: Option<Instant>,
    /// Wall time between consecutive Syncs, us.
    periods_us: VecDeque<u32>,
    /// From a Sync to the first DipoleCommand of its tick, us.
    latencies_us: VecDeque<u32>,
}

fn push(v: &mut VecDeque<u32>, us: u128) {
    if v.len() == WINDOW {
        v.pop_front();
    }
    v.push_back(u32::try_from(us).unwrap_or(u32::MAX));
}

/// (median, p99, max) by nearest rank.
fn percentiles(v: &VecDeque<u32>) -> Option<(u32, u32, u32)> {
    if v.is_empty() {
        return None;
    }
    let mut s: Vec<u32> = v.iter().copied().collect();
    s.sort_unstable();
    let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    Some((rank(0.5), rank(0.99), s[s.len() - 1]))
}

impl WallTiming {
    /// A Sync arrived at `at`.
    pub fn sync(&mut self, at: Instant) {
        if let Some(prev) = self.last_sync {
            push(
                &mut self.periods_us,
                at.saturating_duration_since(prev).as_micros(),
            );
        }
        self.last_sync = Some(at);
    }

    /// The current step's first command arrived at `at`.
    pub fn answer(&mut self, at: Instant) {
        if let Some(s) = self.last_sync {
            push(
                &mut self.latencies_us,
                at.saturating_duration_since(s).as_micros(),
            );
        }
    }

    /// Sync period (median) and its jitter: |period - median|, p99 and max, us.
    pub fn period(&self) -> Option<(u32, u32, u32)> {
        let (median, ..) = percentiles(&self.periods_us)?;
        let dev: VecDeque<u32> = self.periods_us.iter().map(|p| p.abs_diff(median)).collect();
        let (_, p99, max) = percentiles(&dev)?;
        Some((median, p99, max))
    }

    /// Answer latency (median, p99, max), us.
    pub fn latency(&self) -> Option<(u32, u32, u32)> {
        percentiles(&self.latencies_us)
    }

    /// The dashboard's lines.
    pub fn lines(&self) -> Vec<String> {
        let ms = |us: u32| us as f64 / 1000.0;
        vec![
            match self.period() {
                Some((m, p, x)) => format!(
                    "Sync period   {:.3} ms, jitter p99 {:.3} / max {:.3} ms (last {WINDOW})",
                    ms(m),
                    ms(p),
                    ms(x)
                ),
                None => "Sync period   -".into(),
            },
            match self.latency() {
                Some((m, p, x)) => format!(
                    "answer        {:.3} / {:.3} / {:.3} ms after Sync (median / p99 / max)",
                    ms(m),
                    ms(p),
                    ms(x)
                ),
                None => "answer        -".into(),
            },
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn period_jitter_and_latency() {
        let t0 = Instant::now();
        let mut w = WallTiming::default();
        assert_eq!(w.period(), None);
        for k in 0..101u64 {
            // 100 ms periods, one Sync 3 ms late; answers 200 us after each Sync.
            let late = if k == 50 { 3000 } else { 0 };
            let at = t0 + Duration::from_micros(k * 100_000 + late);
            w.sync(at);
            w.answer(at + Duration::from_micros(200));
        }
        let (median, p99, max) = w.period().unwrap();
        assert_eq!(median, 100_000);
        // Two periods stray by 3 ms (the late Sync's and the next): the p99 of 100 is one of them.
        assert_eq!((p99, max), (3000, 3000));
        assert_eq!(w.latency(), Some((200, 200, 200)));
        assert!(w.lines()[0].contains("100.000 ms"), "{:?}", w.lines());
        for _ in 0..2 * WINDOW {
            w.sync(t0);
        }
        assert_eq!(w.periods_us.len(), WINDOW, "bounded");
    }
}
