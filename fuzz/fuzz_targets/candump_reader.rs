//! `bus::candump::Reader` over arbitrary bytes (a whole log: many lines, blank lines, CRLF,
//! invalid UTF-8, a truncated last line).
//!
//! Properties: never panics and always ends (at most one item per line); line numbers only
//! grow; every record formats to a line that parses to the same record; and writing all
//! records with `Writer` and reading that back gives the same records.
#![no_main]
use bus::candump::{ReadError, Reader, Writer};
use libfuzzer_sys::fuzz_target;
use std::collections::BTreeMap;

fuzz_target!(|input: &[u8]| {
    let lines = input.split(|&b| b == b'\n').count() as u64;
    let mut records = Vec::new();
    let mut items = 0u64;
    let mut prev_line = 0u64;
    let mut reader = Reader::new(input);
    while let Some(item) = reader.next() {
        items += 1;
        assert!(items <= lines, "{items} items from {lines} lines");
        let line = match &item {
            Ok(_) => reader.line_no(),
            Err(ReadError::Parse(bus::candump::ParseError::Malformed { line, .. })) => *line,
            Err(ReadError::Truncated { line }) | Err(ReadError::Io { line, .. }) => *line,
        };
        assert!(
            line >= prev_line,
            "line numbers went back: {line} after {prev_line}"
        );
        prev_line = line;
        if let Err(e) = &item {
            let _ = e.to_string();
        }
        if let Ok(rec) = item {
            hil_fuzz::check_record_roundtrip(&rec);
            records.push(rec);
        }
    }

    // Write them back, one writer per interface, and read them again.
    let mut by_iface: BTreeMap<&str, Vec<&bus::candump::Record>> = BTreeMap::new();
    for r in &records {
        by_iface.entry(r.interface.as_str()).or_default().push(r);
    }
    for (iface, recs) in by_iface {
        let mut out = Vec::new();
        let mut w = Writer::new(&mut out, iface);
        for r in &recs {
            w.write(r.time, &r.frame).unwrap();
        }
        assert_eq!(w.written(), recs.len() as u64);
        w.flush().unwrap();
        drop(w);
        let back: Vec<_> = Reader::new(&out[..]).collect();
        assert_eq!(back.len(), recs.len());
        for (b, r) in back.into_iter().zip(recs) {
            let b = b.unwrap_or_else(|e| panic!("written record does not read back: {e}"));
            assert_eq!(b.interface, r.interface);
            assert_eq!(b.frame, r.frame);
            assert_eq!(b.time, hil_fuzz::micros(r.time));
        }
    }
});
