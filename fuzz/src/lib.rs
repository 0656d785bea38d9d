//! Shared pieces of the fuzz targets: the byte layouts the targets read their input in (kept
//! simple and fixed so that the seed corpus can be written from real frames, see
//! `gen_corpus.py`), and a deliberately odd `embedded_can::Frame` implementation.
//!
//! Every property is an `assert!`: a failing one aborts the run like a panic, and libFuzzer
//! saves the input under `fuzz/artifacts/<target>/`.

use bus::candump::{format_record, parse_line, Record};
use embedded_can::{ExtendedId, Frame, Id, StandardId};
use std::time::Duration;

/// A frame type that conforms only as far as the trait's signatures force it to: `data()` may
/// be longer than 8 bytes and `dlc()` need not agree with it. `protocol::decode` must cope
/// with any `Frame`, even a buggy driver's.
#[derive(Debug, Clone)]
pub struct OddFrame {
    pub id: Id,
    pub remote: bool,
    pub dlc: usize,
    pub data: Vec<u8>,
}

impl Frame for OddFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Some(Self {
            id: id.into(),
            remote: false,
            dlc: data.len(),
            data: data.to_vec(),
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        Some(Self {
            id: id.into(),
            remote: true,
            dlc,
            data: Vec::new(),
        })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.dlc
    }
    fn data(&self) -> &[u8] {
        &self.data
    }
}

/// An 11- or 29-bit id from raw bits (masked into range).
pub fn make_id(extended: bool, raw: u32) -> Id {
    if extended {
        ExtendedId::new(raw & 0x1FFF_FFFF).unwrap().into()
    } else {
        StandardId::new((raw & 0x7FF) as u16).unwrap().into()
    }
}

/// The record's time as the candump file can hold it (microseconds; the file has 6 digits).
pub fn micros(t: Duration) -> Duration {
    Duration::new(t.as_secs(), t.subsec_micros() * 1000)
}

/// The candump round-trip property: a parsed record formats to a line that parses back to the
/// same record. Returns the formatted line.
///
/// The time is compared at microsecond resolution: `parse_line` accepts up to 9 fraction
/// digits but `format_record` writes 6 (candump's own format), so sub-microsecond digits of a
/// hand-edited log are dropped. That is reported in fuzz/README.md; when `parse_line` rejects
/// more than 6 digits, the truncation below becomes the identity and the check is exact.
pub fn check_record_roundtrip(rec: &Record) -> String {
    assert!(
        !rec.interface.is_empty(),
        "empty interface accepted: {rec:?}"
    );
    let line = format_record(rec.time, &rec.interface, &rec.frame);
    let back = match parse_line(&line, 1) {
        Ok(b) => b,
        Err(e) => panic!("formatted record does not parse: {line:?}: {e} (from {rec:?})"),
    };
    assert_eq!(back.interface, rec.interface, "interface of {line:?}");
    assert_eq!(back.frame, rec.frame, "frame of {line:?}");
    assert_eq!(back.time, micros(rec.time), "time of {line:?}");
    // And formatting is a fixed point from then on.
    assert_eq!(format_record(back.time, &back.interface, &back.frame), line);
    line
}
