//! Seeded fault injection on a node's transmit path: drop (per id), duplicate, corrupt a bit,
//! truncate (wrong DLC), delay (release after later frames, so frames arrive out of order) and
//! burst outages. Wrap any [`CanBus`] in a [`FaultyBus`]; each frame the node sends draws one
//! fault at most, from a generator seeded by the spec (ChaCha20, the plant's sensor-noise
//! generator too), so a run repeats exactly, on any platform.

use crate::{BusError, CanBus, CanFrame};
use embedded_can::Frame;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;
use std::collections::VecDeque;
use std::time::Duration;

/// What to inject, as probabilities per frame sent (0 = never).
///
/// With the `serde` feature this is also the scenario file's `[faults.bus]` table: the same
/// keys as the fields, all optional (default 0), unknown keys rejected, and `drop_ids` a table
/// of hex-id strings, `drop_ids = { "0x030" = 0.1 }`.
#[derive(Debug, Clone, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct FaultSpec {
    /// Drop the frame.
    pub drop: f64,
    /// Per-id drop probabilities, overriding `drop` for those ids (the first entry of an id
    /// counts; in a file the keys are sorted as text).
    #[cfg_attr(feature = "serde", serde(with = "hex_ids"))]
    pub drop_ids: Vec<(u16, f64)>,
    /// Send the frame twice (the copy right after the original: a repeated counter).
    pub duplicate: f64,
    /// Flip one data bit (the CRC catches it).
    pub corrupt: f64,
    /// Cut the DLC to 4 (wrong length).
    pub truncate: f64,
    /// Hold the frame back and send it after `delay_frames` later frames (out of order).
    pub delay: f64,
    /// How many later frames overtake a delayed one.
    pub delay_frames: usize,
    /// Every this many frames, an outage starts (0 = no outages).
    pub burst_every_frames: u64,
    /// Frames dropped in each outage.
    pub burst_len_frames: u64,
    /// Seed of the generator.
    pub seed: u64,
}

impl FaultSpec {
    /// Whether anything at all is injected.
    pub fn is_active(&self) -> bool {
        self.drop > 0.0
            || self.drop_ids.iter().any(|x| x.1 > 0.0)
            || self.duplicate > 0.0
            || self.corrupt > 0.0
            || self.truncate > 0.0
            || self.delay > 0.0
            || (self.burst_every_frames > 0 && self.burst_len_frames > 0)
    }

    /// Checks every probability is in 0..=1 and the total at most 1; names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let p = [
            ("drop", self.drop),
            ("duplicate", self.duplicate),
            ("corrupt", self.corrupt),
            ("truncate", self.truncate),
            ("delay", self.delay),
        ];
        for (k, v) in p
            .iter()
            .copied()
            .chain(self.drop_ids.iter().map(|x| ("drop_ids", x.1)))
        {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("fault {k}: probability must be in 0..=1, got {v}"));
            }
        }
        let worst_drop = self.drop_ids.iter().map(|x| x.1).fold(self.drop, f64::max);
        let total = worst_drop + self.duplicate + self.corrupt + self.truncate + self.delay;
        if total > 1.0 + 1e-12 {
            return Err(format!(
                "faults: probabilities add up to {total} > 1 (one fault per frame at most)"
            ));
        }
        Ok(())
    }

    fn drop_for(&self, id: Option<u16>) -> f64 {
        id.and_then(|i| self.drop_ids.iter().find(|x| x.0 == i).map(|x| x.1))
            .unwrap_or(self.drop)
    }
}

/// `drop_ids` as a table of hex-string keys (TOML keys are strings): `{ "0x030" = 0.1 }`.
#[cfg(feature = "serde")]
mod hex_ids {
    use serde::ser::SerializeMap;
    use serde::{Deserialize, Deserializer, Serializer};
    use std::collections::BTreeMap;

    /// An 11-bit id written in hex, with or without `0x` ("0x030", "30").
    fn parse_hex_id(key: &str) -> Option<u16> {
        let t = key.trim_start_matches("0x").trim_start_matches("0X");
        u16::from_str_radix(t, 16).ok().filter(|i| *i <= 0x7FF)
    }

    pub fn serialize<S: Serializer>(ids: &[(u16, f64)], s: S) -> Result<S::Ok, S::Error> {
        // One key per id: only an id's first entry counts, and a table cannot repeat a key.
        let mut m = s.serialize_map(None)?;
        for (i, (id, p)) in ids.iter().enumerate() {
            if !ids[..i].iter().any(|x| x.0 == *id) {
                m.serialize_entry(&format!("0x{id:03X}"), p)?;
            }
        }
        m.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(u16, f64)>, D::Error> {
        BTreeMap::<String, f64>::deserialize(d)?
            .into_iter()
            .map(|(k, p)| {
                parse_hex_id(&k).map(|id| (id, p)).ok_or_else(|| {
                    serde::de::Error::custom(format!(
                        "drop_ids: {k:?} is not an 11-bit hex id like \"0x030\""
                    ))
                })
            })
            .collect()
    }
}

/// How many of each fault were injected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Frames sent to the wrapper.
    pub frames: u64,
    /// Dropped (random).
    pub dropped: u64,
    /// Dropped in a burst outage.
    pub burst_dropped: u64,
    /// Sent twice.
    pub duplicated: u64,
    /// One bit flipped.
    pub corrupted: u64,
    /// DLC cut.
    pub truncated: u64,
    /// Held back and sent out of order.
    pub delayed: u64,
}

/// A [`CanBus`] whose transmit path injects faults.
pub struct FaultyBus<B> {
    inner: B,
    spec: FaultSpec,
    rng: ChaCha20Rng,
    held: VecDeque<(CanFrame, usize)>,
    counts: FaultCounts,
    /// `spec.is_active()`: without faults a frame passes straight through (no draws, which
    /// only decide faults; a chacha draw per frame was a tenth of the bus path).
    active: bool,
}

impl<B: CanBus> FaultyBus<B> {
    /// Wraps `inner`.
    pub fn new(inner: B, spec: FaultSpec) -> Self {
        let rng = ChaCha20Rng::seed_from_u64(spec.seed);
        Self {
            inner,
            active: spec.is_active(),
            spec,
            rng,
            held: VecDeque::new(),
            counts: FaultCounts::default(),
        }
    }

    /// What was injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    async fn release_due(&mut self) -> Result<(), BusError> {
        for h in self.held.iter_mut() {
            h.1 = h.1.saturating_sub(1);
        }
        while self.held.front().is_some_and(|h| h.1 == 0) {
            let (f, _) = self.held.pop_front().expect("front");
            self.inner.send(&f).await?;
        }
        Ok(())
    }
}

impl<B: CanBus> CanBus for FaultyBus<B> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.counts.frames += 1;
        if !self.active {
            return self.inner.send(frame).await;
        }
        let n = self.counts.frames;
        let s = &self.spec;
        if s.burst_every_frames > 0
            && s.burst_len_frames > 0
            && (n - 1) % s.burst_every_frames
                >= s.burst_every_frames - s.burst_len_frames.min(s.burst_every_frames)
        {
            self.counts.burst_dropped += 1;
            return self.release_due().await;
        }
        let u: f64 = self.rng.gen();
        let p_drop = self.spec.drop_for(frame.standard_id());
        let (pd, pc, pt, pl) = (
            self.spec.duplicate,
            self.spec.corrupt,
            self.spec.truncate,
            self.spec.delay,
        );
        let bit = self.rng.next_u64() as usize;
        let result = if u < p_drop {
            self.counts.dropped += 1;
            Ok(())
        } else if u < p_drop + pd {
            self.counts.duplicated += 1;
            self.inner.send(frame).await?;
            self.inner.send(frame).await
        } else if u < p_drop + pd + pc {
            self.counts.corrupted += 1;
            self.inner.send(&frame.with_bit_flipped(bit)).await
        } else if u < p_drop + pd + pc + pt {
            self.counts.truncated += 1;
            let short =
                CanFrame::new(frame.id(), &frame.data()[..frame.dlc().min(4)]).unwrap_or(*frame);
            self.inner.send(&short).await
        } else if u < p_drop + pd + pc + pt + pl && self.spec.delay_frames > 0 {
            self.counts.delayed += 1;
            self.held.push_back((*frame, self.spec.delay_frames + 1));
            Ok(())
        } else {
            self.inner.send(frame).await
        };
        result?;
        self.release_due().await
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        self.inner.recv().await
    }

    async fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        self.inner.recv_timeout(timeout).await
    }

    async fn recv_until(
        &mut self,
        deadline: std::time::Instant,
    ) -> Result<Option<CanFrame>, BusError> {
        self.inner.recv_until(deadline).await
    }

    fn interface(&self) -> &str {
        self.inner.interface()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::virtual_bus::VirtualBus;

    async fn run(spec: FaultSpec, n: u16) -> (Vec<CanFrame>, FaultCounts) {
        let bus = VirtualBus::new();
        let mut a = FaultyBus::new(bus.connect(), spec);
        let mut b = bus.connect();
        for i in 0..n {
            a.send(
                &CanFrame::standard(0x30, &[i as u8, (i >> 8) as u8, 0, 0, 0, 0, 0, 0]).unwrap(),
            )
            .await
            .unwrap();
        }
        let mut got = Vec::new();
        while let Some(f) = b.try_recv() {
            got.push(f);
        }
        (got, a.counts())
    }

    #[tokio::test]
    async fn rates_match_the_spec_and_repeat_with_the_seed() {
        let spec = FaultSpec {
            drop: 0.05,
            duplicate: 0.02,
            corrupt: 0.03,
            truncate: 0.01,
            seed: 9,
            ..Default::default()
        };
        let (got, c) = run(spec.clone(), 20_000).await;
        // Binomial 5-sigma bounds on 20 000 frames.
        let near = |k: u64, p: f64| {
            ((k as f64) - 20_000.0 * p).abs() < 5.0 * (20_000.0 * p * (1.0 - p)).sqrt()
        };
        assert!(
            near(c.dropped, 0.05)
                && near(c.duplicated, 0.02)
                && near(c.corrupted, 0.03)
                && near(c.truncated, 0.01),
            "{c:?}"
        );
        assert_eq!(got.len() as u64, 20_000 - c.dropped + c.duplicated);
        assert_eq!(
            got.iter().filter(|f| f.dlc() == 4).count() as u64,
            c.truncated
        );
        let (got2, c2) = run(spec, 20_000).await;
        assert_eq!((got, c), (got2, c2), "same seed, same faults");
    }

    #[tokio::test]
    async fn delay_reorders_and_bursts_drop_runs() {
        let (got, c) = run(
            FaultSpec {
                delay: 1.0,
                delay_frames: 2,
                ..Default::default()
            },
            3,
        )
        .await;
        assert_eq!(c.delayed, 3);
        // The first frame goes out after two later frames passed through; the others are held.
        assert_eq!(got.len(), 1);
        let (got, c) = run(
            FaultSpec {
                delay: 0.2,
                delay_frames: 2,
                seed: 3,
                ..Default::default()
            },
            1000,
        )
        .await;
        let order: Vec<u16> = got
            .iter()
            .map(|f| f.data()[0] as u16 | (f.data()[1] as u16) << 8)
            .collect();
        assert!(
            order.windows(2).any(|w| w[1] < w[0]),
            "some frames out of order"
        );
        assert!(c.delayed > 100);
        let (got, c) = run(
            FaultSpec {
                burst_every_frames: 10,
                burst_len_frames: 3,
                ..Default::default()
            },
            100,
        )
        .await;
        assert_eq!((c.burst_dropped, got.len()), (30, 70));
        assert!(FaultSpec {
            drop: 1.5,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(FaultSpec {
            drop: 0.6,
            corrupt: 0.6,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
