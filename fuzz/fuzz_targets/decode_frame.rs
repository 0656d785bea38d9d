//! `protocol::decode` through two `embedded_can::Frame` implementations: the real
//! `bus::CanFrame`, and `OddFrame` (data longer than 8 bytes, DLC disagreeing with the data).
//!
//! Input: `[ctl, id0, id1, id2, id3, data...]`; ctl bit 0: extended id, bit 1: remote frame,
//! bit 2: use `OddFrame`, bits 4-7: the DLC of a remote frame (or of an `OddFrame`).
//! Properties: never panics; accepts only 8-byte standard data frames under a protocol id, with
//! the same result as `decode_raw`; anything accepted re-encodes to the same bytes, and
//! `encode` of the decoded message gives back an equal frame.
#![no_main]
use bus::CanFrame;
use embedded_can::{Frame, Id};
use hil_fuzz::{make_id, OddFrame};
use libfuzzer_sys::fuzz_target;
use protocol::{decode, decode_raw, encode, encode_bytes, DecodeError};

/// Checks `decode(f)`; returns `encode(decode(f))` when `f` was accepted.
fn check<F: Frame + core::fmt::Debug>(f: &F) -> Option<F> {
    match decode(f) {
        Ok(d) => {
            let Id::Standard(sid) = f.id() else {
                panic!("accepted an extended id: {f:?}")
            };
            assert!(!f.is_remote_frame(), "accepted a remote frame: {f:?}");
            assert_eq!(decode_raw(sid.as_raw(), f.data()), Ok(d));
            let bytes = encode_bytes(&d.message, d.counter).expect("accepted but not encodable");
            assert_eq!(&bytes[..], f.data(), "re-encode of {f:?}");
            let back: F = encode(&d.message, d.counter).expect("accepted but no frame");
            assert_eq!(back.id(), f.id());
            assert_eq!(back.data(), f.data());
            Some(back)
        }
        Err(e) => {
            match (f.id(), e) {
                (Id::Extended(x), DecodeError::ExtendedId(r)) => assert_eq!(x.as_raw(), r),
                (Id::Extended(_), _) => panic!("extended id not reported as such: {e:?}"),
                (Id::Standard(s), DecodeError::Remote(r)) => {
                    assert!(f.is_remote_frame() && s.as_raw() == r)
                }
                (Id::Standard(s), other) => {
                    assert!(!f.is_remote_frame(), "remote frame not reported: {other:?}");
                    assert_eq!(decode_raw(s.as_raw(), f.data()), Err(other));
                }
            }
            let _ = format!("{e}");
            None
        }
    }
}

fuzz_target!(|input: &[u8]| {
    if input.len() < 5 {
        return;
    }
    let ctl = input[0];
    let raw = u32::from_le_bytes([input[1], input[2], input[3], input[4]]);
    let id = make_id(ctl & 1 != 0, raw);
    let remote = ctl & 2 != 0;
    let data = &input[5..];
    let dlc = (ctl >> 4) as usize;
    if ctl & 4 != 0 {
        let f = OddFrame {
            id,
            remote,
            dlc,
            data: if remote { Vec::new() } else { data.to_vec() },
        };
        check(&f);
    } else {
        let f = if remote {
            CanFrame::new_remote(id, dlc.min(8)).unwrap()
        } else {
            CanFrame::new(id, &data[..data.len().min(8)]).unwrap()
        };
        if let Some(back) = check(&f) {
            assert_eq!(back, f, "encode(decode(f)) != f");
        }
    }
});
