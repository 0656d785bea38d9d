//! Property tests of the candump log parser (the fuzz targets `candump_line` and
//! `candump_reader` in fuzz/ check the same properties over arbitrary bytes):
//!
//! * any record formats to a line that parses back to the same record, and formatting is
//!   then a fixed point;
//! * `parse_line` never panics, on any text and on near-miss lines built from a grammar of
//!   candump lines, and whatever it accepts round-trips (time at the file's microseconds);
//! * `Reader` reads back what `Writer` wrote, with blank lines, CRLF and surrounding blanks,
//!   with the right line numbers; on a log cut anywhere it returns the complete lines' records
//!   and then at most one record or `Truncated`; on any bytes it never panics and ends.
use bus::candump::{format_record, parse_line, ParseError, ReadError, Reader, Record, Writer};
use bus::CanFrame;
use embedded_can::{ExtendedId, Frame, StandardId};
use proptest::prelude::*;
use std::time::Duration;

fn frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        (0u16..0x800, prop::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::standard(id, &d).unwrap()),
        (0u32..0x2000_0000, prop::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::extended(id, &d).unwrap()),
        (0u16..0x800, 0usize..=8).prop_map(|(id, dlc)| CanFrame::new_remote(
            StandardId::new(id).unwrap(),
            dlc
        )
        .unwrap()),
        (0u32..0x2000_0000, 0usize..=8).prop_map(|(id, dlc)| CanFrame::new_remote(
            ExtendedId::new(id).unwrap(),
            dlc
        )
        .unwrap()),
    ]
}

/// A time the file can hold: whole microseconds.
fn time() -> impl Strategy<Value = Duration> {
    prop_oneof![
        (0u64..4_000_000_000, 0u32..1_000_000),
        (any::<u64>(), 0u32..1_000_000),
    ]
    .prop_map(|(s, us)| Duration::new(s, us * 1000))
}

/// Interface names: the usual ones, and any text without ASCII white space (what the format
/// can carry: fields are separated by ASCII white space).
fn interface() -> impl Strategy<Value = String> {
    prop_oneof![
        "(v?can|slcan|vxcan)[0-9]{1,2}",
        "[^ \t\r\n\u{b}\u{c}\u{85}\u{a0}\u{1680}\u{2000}-\u{200a}\u{2028}\u{2029}\u{202f}\u{205f}\u{3000}]{1,16}"
    ]
}

fn record() -> impl Strategy<Value = Record> {
    (time(), interface(), frame()).prop_map(|(time, interface, frame)| Record {
        time,
        interface,
        frame,
    })
}

fn micros(t: Duration) -> Duration {
    Duration::new(t.as_secs(), t.subsec_micros() * 1000)
}

/// Whatever `parse_line` accepted formats to a line that parses to the same record.
fn assert_roundtrip(rec: &Record) -> Result<(), TestCaseError> {
    let line = format_record(rec.time, &rec.interface, &rec.frame);
    let back = parse_line(&line, 1).map_err(|e| TestCaseError::fail(format!("{line:?}: {e}")))?;
    prop_assert_eq!(&back.interface, &rec.interface);
    prop_assert_eq!(back.frame, rec.frame);
    // The file has microseconds; `parse_line` accepts up to nanoseconds (see fuzz/README.md).
    prop_assert_eq!(back.time, micros(rec.time));
    prop_assert_eq!(format_record(back.time, &back.interface, &back.frame), line);
    Ok(())
}

/// Pieces of candump lines, some right and some nearly right, joined into a line.
fn near_line() -> impl Strategy<Value = String> {
    let ts = prop_oneof![
        4 => "\\([0-9]{1,20}\\.[0-9]{1,10}\\)",
        1 => "\\(\\+?[0-9]{0,3}\\.?[0-9]{0,3}\\)?",
        1 => "[0-9.()]{0,8}",
    ];
    let iface = prop_oneof![2 => "vcan0", 2 => "can[0-9]", 1 => "[^ ]{0,4}"];
    let id = prop_oneof![4 => "[0-9A-Fa-f]{1,9}", 1 => "[0-9A-Fa-fxG+-]{0,4}"];
    let data = prop_oneof![
        4 => "([0-9A-Fa-f]{2}){0,9}",
        2 => "R[0-9+]{0,2}",
        1 => "#?[0-9A-Fa-fR]{0,5}",
    ];
    let sep = prop_oneof![6 => Just(" "), 1 => Just("  "), 1 => Just("\t"), 1 => Just(""), 1 => Just("\u{a0}")];
    (
        ts,
        sep.clone(),
        iface,
        sep,
        id,
        prop_oneof![6 => Just("#"), 1 => Just(""), 1 => Just("##")],
        data,
        prop_oneof![6 => Just(""), 1 => Just(" "), 1 => Just(" x")],
    )
        .prop_map(|(ts, s1, iface, s2, id, hash, data, tail)| {
            format!("{ts}{s1}{iface}{s2}{id}{hash}{data}{tail}")
        })
}

/// Blank-ish text around and between lines that the reader must skip.
fn blank() -> impl Strategy<Value = &'static str> {
    prop_oneof![Just(""), Just(""), Just(" "), Just("\t"), Just("\r")]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn every_record_roundtrips(rec in record()) {
        let line = format_record(rec.time, &rec.interface, &rec.frame);
        let back = parse_line(&line, 3).map_err(|e| TestCaseError::fail(format!("{line:?}: {e}")))?;
        prop_assert_eq!(&back, &rec);
        assert_roundtrip(&back)?;
    }

    #[test]
    fn parse_line_never_panics(text in "\\PC{0,80}") {
        match parse_line(&text, 5) {
            Ok(rec) => assert_roundtrip(&rec)?,
            Err(ParseError::Malformed { line, .. }) => prop_assert_eq!(line, 5),
        }
    }

    #[test]
    fn near_lines_parse_or_fail_cleanly(text in near_line()) {
        if let Ok(rec) = parse_line(&text, 1) {
            assert_roundtrip(&rec)?;
        }
    }

    #[test]
    fn reader_reads_what_writer_wrote(
        recs in prop::collection::vec(record(), 0..20),
        gaps in prop::collection::vec((blank(), 0usize..3, blank(), any::<bool>()), 20),
    ) {
        // One interface per log, as Writer writes it.
        let iface = recs.first().map(|r| r.interface.clone()).unwrap_or_else(|| "vcan0".into());
        let mut out = Vec::new();
        let mut w = Writer::new(&mut out, &iface);
        for r in &recs {
            w.write(r.time, &r.frame).unwrap();
        }
        prop_assert_eq!(w.written(), recs.len() as u64);
        w.flush().unwrap();
        drop(w);
        let written = String::from_utf8(out).unwrap();

        // Re-lay the lines out with blank lines, blanks around them and CRLF endings.
        let mut log = String::new();
        let mut line_of = Vec::new();
        let mut line_no = 0u64;
        for (l, (pre, empty, post, crlf)) in written.lines().zip(&gaps) {
            for _ in 0..*empty {
                log.push_str(if *crlf { "\r\n" } else { "\n" });
                line_no += 1;
            }
            line_no += 1;
            line_of.push(line_no);
            log.push_str(pre);
            log.push_str(l);
            log.push_str(post);
            log.push_str(if *crlf { "\r\n" } else { "\n" });
        }
        let mut reader = Reader::new(log.as_bytes());
        let mut got = Vec::new();
        while let Some(item) = reader.next() {
            let rec = item.map_err(|e| TestCaseError::fail(format!("{e} in {log:?}")))?;
            got.push((reader.line_no(), rec));
        }
        prop_assert_eq!(got.len(), recs.len());
        for ((n, g), (r, want_line)) in got.iter().zip(recs.iter().zip(&line_of)) {
            prop_assert_eq!(n, want_line);
            prop_assert_eq!(&g.interface, &iface);
            prop_assert_eq!(g.frame, r.frame);
            prop_assert_eq!(g.time, r.time);
        }
    }

    #[test]
    fn reader_on_a_cut_log(recs in prop::collection::vec(record(), 1..10), cut in any::<prop::sample::Index>()) {
        let mut log = String::new();
        for r in &recs {
            log.push_str(&format_record(r.time, &r.interface, &r.frame));
            log.push('\n');
        }
        // Cut at a character boundary.
        let mut at = cut.index(log.len() + 1);
        while !log.is_char_boundary(at) {
            at -= 1;
        }
        let cut_log = &log[..at];
        let complete = cut_log.matches('\n').count();
        let items: Vec<_> = Reader::new(cut_log.as_bytes()).collect();
        prop_assert!(items.len() == complete || items.len() == complete + 1, "{} items, {complete} lines", items.len());
        for (item, r) in items.iter().zip(&recs).take(complete) {
            prop_assert_eq!(item.as_ref().ok(), Some(r));
        }
        if items.len() > complete {
            match &items[complete] {
                // The cut left a line that still parses (e.g. fewer data bytes): accepted.
                Ok(rec) => assert_roundtrip(rec)?,
                Err(ReadError::Truncated { line }) => prop_assert_eq!(*line, complete as u64 + 1),
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }

    #[test]
    fn reader_never_panics(bytes in prop::collection::vec(
        prop_oneof![4 => any::<u8>(), 1 => Just(b'\n'), 1 => Just(b' '), 1 => Just(b'#')], 0..300)
    ) {
        let lines = bytes.split(|&b| b == b'\n').count();
        let mut n = 0;
        let mut last_line = 0;
        let mut reader = Reader::new(&bytes[..]);
        while let Some(item) = reader.next() {
            n += 1;
            prop_assert!(n <= lines);
            let line = match &item {
                Ok(rec) => {
                    assert_roundtrip(rec)?;
                    reader.line_no()
                }
                Err(ReadError::Parse(ParseError::Malformed { line, .. }))
                | Err(ReadError::Truncated { line })
                | Err(ReadError::Io { line, .. }) => *line,
            };
            prop_assert!(line >= last_line);
            last_line = line;
        }
    }
}

/// The grammar above is only useful if a fair share of its lines are accepted.
#[test]
fn near_lines_are_often_valid() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let lines = near_line();
    let ok = (0..2000)
        .filter(|_| parse_line(&lines.new_tree(&mut runner).unwrap().current(), 1).is_ok())
        .count();
    assert!(ok >= 100, "only {ok} of 2000 near lines parse");
}
