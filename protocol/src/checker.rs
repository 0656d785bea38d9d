//! The receiver side of the E2E protection: every frame is classified and counted.
//!
//! A frame is acted on only when [`Checker::check`] returns `Ok`. The sequence rule follows
//! AUTOSAR E2E profile 1's state machine, simplified: per id, the counter must advance by 1
//! (`Ok`) or by up to `max_delta` (`Ok` with frames lost, counted); the same counter again is
//! `Repeated`; a larger jump is `WrongSequence`. Both are rejected. After a wrong sequence the
//! checker takes the new counter as its reference, so it re-synchronises on the next frame in
//! sequence instead of rejecting forever (a restarted sender recovers after one frame).

use crate::e2e::counter_delta;
use crate::{decode, id, DecodeError, Decoded};
use embedded_can::Frame;

/// How a received frame was classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Valid, in sequence (or the first of its id).
    Ok,
    /// Valid, but `lost` frames of this id were skipped before it.
    OkSomeLost {
        /// How many counter values were skipped.
        lost: u8,
    },
    /// Same counter as the last accepted frame of this id: a duplicate.
    Repeated,
    /// Counter jumped by more than `max_delta` (or went backwards).
    WrongSequence,
    /// CRC mismatch: corrupted, or sent under the wrong id.
    CrcError,
    /// DLC other than 8.
    WrongLength,
    /// An id the protocol does not define (or a 29-bit id).
    UnknownId,
    /// CRC fine but contents undefined (bad enum, reserved bit, NaN), or a remote frame.
    Invalid,
}

impl Verdict {
    /// Whether the frame may be acted on.
    pub fn accepted(self) -> bool {
        matches!(self, Verdict::Ok | Verdict::OkSomeLost { .. })
    }
}

/// Counts of every verdict since the checker was made (Serialize with the `serde` feature;
/// the field names are the JSON keys).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Counts {
    /// Accepted frames.
    pub ok: u32,
    /// Frames known lost from counter gaps of accepted frames.
    pub lost: u32,
    /// Rejected: repeated counter.
    pub repeated: u32,
    /// Rejected: counter out of sequence.
    pub wrong_sequence: u32,
    /// Rejected: CRC error.
    pub crc_error: u32,
    /// Rejected: wrong DLC.
    pub wrong_length: u32,
    /// Rejected: unknown or extended id.
    pub unknown_id: u32,
    /// Rejected: invalid contents or remote frame.
    pub invalid: u32,
}

impl Counts {
    /// All rejected frames.
    pub fn rejected(&self) -> u32 {
        self.rejected_by_reason().iter().map(|(_, n)| n).sum()
    }

    /// The rejected frames by verdict, named as the fields (`repeated`, `wrong_sequence`,
    /// `crc_error`, `wrong_length`, `unknown_id`, `invalid`), in the checker's order.
    pub fn rejected_by_reason(&self) -> [(&'static str, u32); 6] {
        [
            ("repeated", self.repeated),
            ("wrong_sequence", self.wrong_sequence),
            ("crc_error", self.crc_error),
            ("wrong_length", self.wrong_length),
            ("unknown_id", self.unknown_id),
            ("invalid", self.invalid),
        ]
    }
}

/// The result of checking one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked {
    /// The classification.
    pub verdict: Verdict,
    /// The decoded message, when the frame decoded (even if its sequence was rejected).
    pub decoded: Option<Decoded>,
    /// The decode error, for rejected frames that did not decode.
    pub error: Option<DecodeError>,
}

impl Checked {
    /// The decoded frame, only if accepted.
    pub fn accepted(&self) -> Option<&Decoded> {
        if self.verdict.accepted() {
            self.decoded.as_ref()
        } else {
            None
        }
    }
}

/// Per-id sequence state and verdict counts. No allocation: fixed-size state per protocol id.
#[derive(Debug, Clone)]
pub struct Checker {
    last: [Option<u8>; id::ALL.len()],
    own: [bool; id::ALL.len()],
    max_delta: u8,
    counts: Counts,
}

impl Default for Checker {
    fn default() -> Self {
        Self::new(Self::DEFAULT_MAX_DELTA)
    }
}

impl Checker {
    /// Default largest counter step still accepted: up to 3 frames of an id lost in a row.
    pub const DEFAULT_MAX_DELTA: u8 = 4;

    /// A checker accepting counter steps of 1..=`max_delta` (clamped to 1..=14).
    pub fn new(max_delta: u8) -> Self {
        Self {
            last: [None; id::ALL.len()],
            own: [false; id::ALL.len()],
            max_delta: max_delta.clamp(1, 14),
            counts: Counts::default(),
        }
    }

    /// Declares the ids this node itself sends: receiving one of them means another node is
    /// impersonating this one (or replaying its frames), so such frames are `Invalid`.
    pub fn with_own_ids(mut self, ids: &[u16]) -> Self {
        for (slot, i) in id::ALL.iter().enumerate() {
            self.own[slot] = ids.contains(i);
        }
        self
    }

    /// The counts so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Forgets every id's last counter: the next frame of each id is taken as the first.
    pub fn resync(&mut self) {
        self.last = [None; id::ALL.len()];
    }

    /// Classifies `frame`, updates the sequence state and the counts.
    pub fn check<F: Frame>(&mut self, frame: &F) -> Checked {
        self.check_then(frame, |_| true)
    }

    /// [`Checker::check`], but a decoded frame's counter becomes its id's reference (in
    /// sequence, or re-synchronising after a `WrongSequence`) only if `keep` (the receiver's
    /// own check of the decoded content, e.g. the plant's tick echo) says so. The CRC is
    /// public, so a node sending random payloads with a computed CRC gets frames decoded; one
    /// that fails the receiver's check must not move the sequence, or the genuine sender's next
    /// frame would be rejected. Verdicts and counts are those of `check` either way.
    pub fn check_then<F: Frame>(
        &mut self,
        frame: &F,
        keep: impl FnOnce(&Decoded) -> bool,
    ) -> Checked {
        match decode(frame) {
            Ok(d) => self.sequence(d, keep),
            Err(e) => {
                let verdict = match e {
                    DecodeError::UnknownId(_) | DecodeError::ExtendedId(_) => Verdict::UnknownId,
                    DecodeError::WrongLength { .. } => Verdict::WrongLength,
                    DecodeError::Crc { .. } => Verdict::CrcError,
                    DecodeError::Remote(_) | DecodeError::InvalidValue { .. } => Verdict::Invalid,
                };
                self.count(verdict);
                Checked {
                    verdict,
                    decoded: None,
                    error: Some(e),
                }
            }
        }
    }

    fn sequence(&mut self, d: Decoded, keep: impl FnOnce(&Decoded) -> bool) -> Checked {
        let slot = id::ALL
            .iter()
            .position(|&i| i == d.message.id())
            .unwrap_or(0);
        if self.own[slot] {
            // Another node sends under one of this node's ids: impersonation or a replay.
            self.count(Verdict::Invalid);
            return Checked {
                verdict: Verdict::Invalid,
                decoded: Some(d),
                error: None,
            };
        }
        let verdict = match self.last[slot] {
            None => Verdict::Ok,
            Some(prev) => match counter_delta(prev, d.counter) {
                0 => Verdict::Repeated,
                1 => Verdict::Ok,
                n if n <= self.max_delta => Verdict::OkSomeLost { lost: n - 1 },
                _ => Verdict::WrongSequence,
            },
        };
        if verdict != Verdict::Repeated && keep(&d) {
            self.last[slot] = Some(d.counter);
        }
        self.count(verdict);
        Checked {
            verdict,
            decoded: Some(d),
            error: None,
        }
    }

    fn count(&mut self, v: Verdict) {
        let c = &mut self.counts;
        let slot = match v {
            Verdict::Ok => &mut c.ok,
            Verdict::OkSomeLost { lost } => {
                c.lost = c.lost.saturating_add(lost as u32);
                &mut c.ok
            }
            Verdict::Repeated => &mut c.repeated,
            Verdict::WrongSequence => &mut c.wrong_sequence,
            Verdict::CrcError => &mut c.crc_error,
            Verdict::WrongLength => &mut c.wrong_length,
            Verdict::UnknownId => &mut c.unknown_id,
            Verdict::Invalid => &mut c.invalid,
        };
        *slot = slot.saturating_add(1);
    }
}
