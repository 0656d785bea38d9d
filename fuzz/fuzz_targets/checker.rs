//! `protocol::checker::Checker::check` over an arbitrary sequence of frames.
//!
//! Input: `[max_delta, own_mask]` then 11-byte records `[ctl, id_lo, id_hi, d0..d7]`:
//! ctl bits 0-3: DLC (above 8 means 8), bit 4: extended id (raw id `id_lo | id_hi << 8`),
//! bit 5: remote frame, bit 6: write the correct CRC into d0 (so that sequences of valid
//! frames are common), bit 7: call `resync()` before this frame. Bit i of `own_mask`
//! declares `id::ALL[i]` as the node's own id.
//!
//! Properties: never panics; after every frame ok + rejected == frames seen and every count
//! matches the verdicts returned; an accepted frame always decodes (to the same message, and
//! re-encodes to its bytes); a frame that decodes carries no error and vice versa; a frame of
//! one of the node's own ids is never accepted (`with_own_ids`); and the sequence verdicts follow
//! the rule in the module documentation (checked against a small model of it).
#![no_main]
use bus::CanFrame;
use embedded_can::{Frame, Id};
use hil_fuzz::make_id;
use libfuzzer_sys::fuzz_target;
use protocol::checker::{Checker, Counts, Verdict};
use protocol::e2e::{counter_delta, crc};
use protocol::{decode, encode_bytes, id};

fuzz_target!(|input: &[u8]| {
    if input.len() < 2 {
        return;
    }
    let max_delta = input[0];
    let own_mask = input[1];
    let own: Vec<u16> = (0..8)
        .filter(|i| own_mask & (1 << i) != 0)
        .map(|i| id::ALL[i])
        .collect();
    let mut checker = Checker::new(max_delta).with_own_ids(&own);
    let max_delta = max_delta.clamp(1, 14);
    let mut tally = Counts::default();
    let mut seen: u32 = 0;
    // The model of the sequence rule: the reference counter per id.
    let mut last: [Option<u8>; 8] = [None; 8];

    for rec in input[2..].chunks_exact(11) {
        let ctl = rec[0];
        let raw = u16::from_le_bytes([rec[1], rec[2]]) as u32;
        let mut d = [0u8; 8];
        d.copy_from_slice(&rec[3..11]);
        let len = ((ctl & 0x0F) as usize).min(8);
        let ext = ctl & 0x10 != 0;
        let remote = ctl & 0x20 != 0;
        if ctl & 0x40 != 0 && !ext {
            d[0] = crc((raw & 0x7FF) as u16, &d);
        }
        if ctl & 0x80 != 0 {
            checker.resync();
            last = [None; 8];
        }
        let frame_id = make_id(ext, raw);
        let frame = if remote {
            CanFrame::new_remote(frame_id, len).unwrap()
        } else {
            CanFrame::new(frame_id, &d[..len]).unwrap()
        };

        let c = checker.check(&frame);
        seen += 1;

        // Decoded xor error, and `accepted()` agrees with the verdict.
        assert_eq!(c.decoded.is_some(), c.error.is_none(), "{c:?}");
        assert_eq!(c.accepted().is_some(), c.verdict.accepted(), "{c:?}");
        let decoded = decode(&frame);
        match (&decoded, &c.decoded) {
            (Ok(a), Some(b)) => assert_eq!(a, b),
            (Err(a), None) => assert_eq!(Some(*a), c.error),
            _ => panic!("checker and decode disagree on {frame:?}: {c:?} vs {decoded:?}"),
        }
        if let Some(acc) = c.accepted() {
            assert_eq!(
                decode(&frame).as_ref(),
                Ok(acc),
                "accepted frame does not decode"
            );
            assert_eq!(
                &encode_bytes(&acc.message, acc.counter).unwrap()[..],
                frame.data()
            );
            assert!(
                !own.contains(&acc.message.id()),
                "own id {:#05x} accepted from the bus (with_own_ids({own:x?})): {frame:?}",
                acc.message.id()
            );
        }
        if let Id::Standard(s) = frame.id() {
            if c.decoded.is_some() && own.contains(&s.as_raw()) {
                assert_eq!(c.verdict, Verdict::Invalid, "own id {frame:?}");
            }
        }

        // The sequence rule, for frames that decode under a foreign id.
        if let Some(dec) = &c.decoded {
            let slot = id::ALL.iter().position(|&i| i == dec.message.id()).unwrap();
            if !own.contains(&dec.message.id()) {
                let expect = match last[slot] {
                    None => Verdict::Ok,
                    Some(prev) => match counter_delta(prev, dec.counter) {
                        0 => Verdict::Repeated,
                        1 => Verdict::Ok,
                        n if n <= max_delta => Verdict::OkSomeLost { lost: n - 1 },
                        _ => Verdict::WrongSequence,
                    },
                };
                assert_eq!(
                    c.verdict, expect,
                    "sequence of {frame:?} after {:?}",
                    last[slot]
                );
                if expect != Verdict::Repeated {
                    last[slot] = Some(dec.counter);
                }
            }
        } else {
            assert!(!c.verdict.accepted());
        }

        // Counts.
        match c.verdict {
            Verdict::Ok => tally.ok += 1,
            Verdict::OkSomeLost { lost } => {
                assert!(
                    lost >= 1 && lost < max_delta,
                    "lost {lost}, max_delta {max_delta}"
                );
                tally.ok += 1;
                tally.lost += lost as u32;
            }
            Verdict::Repeated => tally.repeated += 1,
            Verdict::WrongSequence => tally.wrong_sequence += 1,
            Verdict::CrcError => tally.crc_error += 1,
            Verdict::WrongLength => tally.wrong_length += 1,
            Verdict::UnknownId => tally.unknown_id += 1,
            Verdict::Invalid => tally.invalid += 1,
        }
        let n = checker.counts();
        assert_eq!(n.ok + n.rejected(), seen, "ok + rejected != seen: {n:?}");
        assert_eq!(*n, tally);
    }
});
