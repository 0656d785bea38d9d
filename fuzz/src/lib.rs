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

/// The properties every log reader of `bus::formats` keeps over arbitrary bytes: it never
/// panics and ends (text: at most one item per line; BLF: at most one per 16 inflated bytes,
/// the smallest object, zlib inflating at most ~1032 times), line (object) numbers never go back, and the records it gives, written
/// with the same format's writer, read back as records of the same kinds in the same order.
pub fn check_log_reader(format: bus::formats::Format, input: &[u8]) {
    use bus::formats::{Format, Reader, WriteError, Writer};
    let bound = match format {
        Format::Blf => (input.len() as u64 + 1) * 1100 / 16 + 2,
        _ => input.split(|&b| b == b'\n').count() as u64,
    };
    let mut reader = Reader::new(format, input);
    let (mut items, mut prev) = (0u64, 0u64);
    let mut records = Vec::new();
    while let Some(item) = reader.next() {
        items += 1;
        assert!(items <= bound, "{items} items from {} bytes", input.len());
        let line = reader.line_no();
        assert!(line >= prev, "line numbers went back: {line} after {prev}");
        prev = line;
        match item {
            Ok(r) => records.push(r),
            Err(e) => {
                let _ = e.to_string();
            }
        }
    }
    let _ = reader.time_base().describe();
    let mut w = Writer::new(format, std::io::Cursor::new(Vec::new()));
    let mut written = Vec::new();
    for r in &records {
        match w.write(r) {
            Ok(()) => written.push(r),
            Err(WriteError::Unsupported { .. }) => {}
            Err(e) => panic!("writing to memory failed: {e}"),
        }
    }
    let bytes = w.finish().expect("finish in memory").into_inner();
    let (back, errors, _) = bus::formats::read_all(format, &bytes[..]);
    assert!(
        errors.is_empty(),
        "written log does not read back: {errors:?}"
    );
    assert_eq!(back.len(), written.len());
    for (b, r) in back.iter().zip(written) {
        assert_eq!(b.kind, r.kind, "{format}");
    }
}
