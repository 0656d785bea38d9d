//! candump log files (`candump -l` format): `(1436509052.249713) vcan0 123#0011223344556677`.
//!
//! Written here rather than taken from socketcan's `dump` module because that crate only
//! builds on Linux and its reader reports no line numbers; a test checks that both parsers
//! read the same lines the same way. Reading streams line by line, so logs of millions of
//! frames never sit in memory.

use crate::CanFrame;
use embedded_can::Frame;
use std::io::{self, BufRead, Write};
use std::time::Duration;

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Time stamp since the Unix epoch (microsecond resolution in the file).
    pub time: Duration,
    /// Interface name as written in the log.
    pub interface: String,
    /// The frame.
    pub frame: CanFrame,
}

/// Why a line of a log is not a candump record.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ParseError {
    /// Not of the form `(secs.micros) iface id#data`.
    #[error("line {line}: {what}: {text:?}")]
    Malformed {
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        what: &'static str,
        /// The offending line (cut to 120 characters).
        text: String,
    },
}

/// Formats one record as a candump log line (no newline).
pub fn format_record(time: Duration, interface: &str, frame: &CanFrame) -> String {
    let mut s = String::with_capacity(48 + interface.len());
    push_record(&mut s, time, interface, frame);
    s
}

/// Appends [`format_record`]'s line to `out`, without allocating (once `out` has grown): the
/// bus log writes every frame of a run through it, and `format!` per field made it a quarter
/// of a B-dot run's time.
pub fn push_record(out: &mut String, time: Duration, interface: &str, frame: &CanFrame) {
    out.push('(');
    push_decimal(out, time.as_secs(), 1);
    out.push('.');
    push_decimal(out, u64::from(time.subsec_micros()), 6);
    out.push_str(") ");
    out.push_str(interface);
    out.push(' ');
    let width = if frame.is_extended() { 8 } else { 3 };
    push_hex(out, u64::from(frame.raw_id()), width);
    out.push('#');
    if frame.is_remote_frame() {
        out.push('R');
        if frame.dlc() > 0 {
            push_decimal(out, frame.dlc() as u64, 1);
        }
    } else {
        for &b in frame.data() {
            push_hex(out, u64::from(b), 2);
        }
    }
}

/// `v` in decimal, zero-padded to `width` digits (as `{:0width$}`).
fn push_decimal(out: &mut String, mut v: u64, width: usize) {
    let mut buf = [b'0'; 20];
    let mut n = 0;
    while v > 0 || n < width {
        buf[19 - n] = b'0' + (v % 10) as u8;
        v /= 10;
        n += 1;
    }
    push_ascii(out, &buf[20 - n..]);
}

/// `v` in upper-case hex, zero-padded to `width` digits (as `{:0width$X}`).
fn push_hex(out: &mut String, mut v: u64, width: usize) {
    const DIGITS: &[u8; 16] = b"0123456789ABCDEF";
    let mut buf = [b'0'; 16];
    let mut n = 0;
    while v > 0 || n < width {
        buf[15 - n] = DIGITS[(v & 0xF) as usize];
        v >>= 4;
        n += 1;
    }
    push_ascii(out, &buf[16 - n..]);
}

fn push_ascii(out: &mut String, digits: &[u8]) {
    for &d in digits {
        out.push(d as char);
    }
}

/// Parses one candump log line (`line_no` only for the error message).
pub fn parse_line(text: &str, line_no: u64) -> Result<Record, ParseError> {
    let bad = |what| ParseError::Malformed {
        line: line_no,
        what,
        text: text.chars().take(120).collect(),
    };
    let mut parts = text.split_ascii_whitespace();
    let ts = parts.next().ok_or(bad("empty line"))?;
    let iface = parts.next().ok_or(bad("missing interface"))?;
    let frame = parts.next().ok_or(bad("missing frame"))?;
    // Anything after the frame (candump's trailing flags column is absent in -l logs) is an error.
    if parts.next().is_some() {
        return Err(bad("trailing text after the frame"));
    }
    let ts = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or(bad("time stamp not in parentheses"))?;
    let (secs, frac) = ts
        .split_once('.')
        .ok_or(bad("time stamp without fraction"))?;
    if frac.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("bad time stamp fraction"));
    }
    let secs: u64 = secs.parse().map_err(|_| bad("bad time stamp seconds"))?;
    let nanos: u32 = format!("{frac:0<9}")
        .parse()
        .map_err(|_| bad("bad time stamp fraction"))?;
    let (id, data) = frame.split_once('#').ok_or(bad("frame without '#'"))?;
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad("bad identifier"));
    }
    let raw = u32::from_str_radix(id, 16).map_err(|_| bad("bad identifier"))?;
    if data.starts_with('#') {
        return Err(bad("CAN FD frames are not supported"));
    }
    let frame = if let Some(dlc) = data.strip_prefix('R') {
        let dlc: usize = if dlc.is_empty() {
            0
        } else {
            dlc.parse().map_err(|_| bad("bad remote DLC"))?
        };
        let f = if id.len() > 3 {
            embedded_can::ExtendedId::new(raw).and_then(|i| CanFrame::new_remote(i, dlc))
        } else {
            embedded_can::StandardId::new(raw as u16).and_then(|i| CanFrame::new_remote(i, dlc))
        };
        f.ok_or(bad("bad remote frame"))?
    } else {
        if data.len() % 2 != 0 || data.len() > 16 || !data.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad("bad data bytes"));
        }
        let bytes: Vec<u8> = (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap_or(0))
            .collect();
        let f = if id.len() > 3 {
            CanFrame::extended(raw, &bytes)
        } else {
            u16::try_from(raw)
                .ok()
                .and_then(|r| CanFrame::standard(r, &bytes))
        };
        f.ok_or(bad("identifier out of range"))?
    };
    Ok(Record {
        time: Duration::new(secs, nanos),
        interface: iface.to_string(),
        frame,
    })
}

/// The longest line [`Reader`] reads by default (bytes, without the newline): a candump line
/// is under 100 bytes, so a longer one means the input is not a candump log (`/dev/zero`, a
/// binary file) and is refused before it fills the memory.
pub const MAX_LINE: usize = 4096;

/// Streams the records of a candump log; each item is a record or the error of its line. A
/// line longer than its limit ([`MAX_LINE`] unless [`Reader::with_max_line`]) is an
/// [`ReadError::Io`] naming it, and ends the stream (at most the limit + 1 bytes are read).
pub struct Reader<R> {
    lines: crate::formats::lines::Lines<R>,
}

impl<R: BufRead> Reader<R> {
    /// A reader over `input`.
    pub fn new(input: R) -> Self {
        Self {
            lines: crate::formats::lines::Lines::new(input, "candump"),
        }
    }

    /// The same reader with lines of at most `max_line` bytes.
    pub fn with_max_line(mut self, max_line: usize) -> Self {
        self.lines.set_max_line(max_line);
        self
    }

    /// The number of the last line read (1-based).
    pub fn line_no(&self) -> u64 {
        self.lines.line_no()
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        let line = match self.lines.next_line()? {
            Ok(l) => l,
            Err(e) => return Some(Err(e)),
        };
        Some(if line.complete {
            parse_line(line.text, line.no).map_err(ReadError::Parse)
        } else {
            // A last line without newline is a truncated file unless it parses.
            parse_line(line.text, line.no).map_err(|_| ReadError::Truncated { line: line.no })
        })
    }
}

/// Why reading a log failed at a line.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ReadError {
    /// A malformed line.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// The file ends in the middle of a line.
    #[error("line {line}: file ends in the middle of a record (truncated log?)")]
    Truncated {
        /// 1-based line number.
        line: u64,
    },
    /// The file could not be read (or is not UTF-8).
    #[error("line {line}: read error: {message}")]
    Io {
        /// 1-based line number.
        line: u64,
        /// The I/O error.
        message: String,
    },
}

/// Writes candump log lines to any `Write`, flushing on drop through its buffer.
pub struct Writer<W: Write> {
    out: W,
    interface: String,
    written: u64,
    /// The line being written, kept between records so that writing allocates nothing.
    line: String,
}

impl<W: Write> Writer<W> {
    /// A writer naming `interface` in each line.
    pub fn new(out: W, interface: &str) -> Self {
        Self {
            out,
            interface: interface.to_string(),
            written: 0,
            line: String::with_capacity(64),
        }
    }

    /// Appends one record.
    pub fn write(&mut self, time: Duration, frame: &CanFrame) -> io::Result<()> {
        self.written += 1;
        self.line.clear();
        push_record(&mut self.line, time, &self.interface, frame);
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The formatting `format_record` had before it wrote digits itself: the oracle.
    fn with_format(time: Duration, interface: &str, frame: &CanFrame) -> String {
        let mut s = format!(
            "({}.{:06}) {} ",
            time.as_secs(),
            time.subsec_micros(),
            interface
        );
        if frame.is_extended() {
            s.push_str(&format!("{:08X}#", frame.raw_id()));
        } else {
            s.push_str(&format!("{:03X}#", frame.raw_id()));
        }
        if frame.is_remote_frame() {
            s.push('R');
            if frame.dlc() > 0 {
                s.push_str(&format!("{}", frame.dlc()));
            }
        } else {
            for b in frame.data() {
                s.push_str(&format!("{b:02X}"));
            }
        }
        s
    }

    #[test]
    fn formats_as_format_did() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for i in 0..20_000u32 {
            let len = rng.gen_range(0..=8);
            let data: Vec<u8> = (0..len).map(|_| rng.gen()).collect();
            let f = match i % 4 {
                0 => CanFrame::standard(rng.gen_range(0..=0x7FF), &data),
                1 => CanFrame::extended(rng.gen_range(0..=0x1FFF_FFFF), &data),
                2 => embedded_can::StandardId::new(rng.gen_range(0..=0x7FF))
                    .and_then(|id| CanFrame::new_remote(id, len)),
                _ => CanFrame::standard([0, 1, 0x7FF][i as usize % 3], &data),
            }
            .unwrap();
            let t = match i % 5 {
                0 => Duration::ZERO,
                1 => Duration::new(u64::MAX, 999_999_999),
                _ => Duration::new(
                    rng.gen_range(0..4_000_000_000),
                    rng.gen_range(0..1_000_000_000),
                ),
            };
            assert_eq!(
                format_record(t, "vcan0", &f),
                with_format(t, "vcan0", &f),
                "{f:?} at {t:?}"
            );
        }
    }

    #[test]
    fn formats_like_candump() {
        let f =
            CanFrame::standard(0x123, &[0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]).unwrap();
        let s = format_record(Duration::new(1_436_509_052, 249_713_000), "vcan0", &f);
        assert_eq!(s, "(1436509052.249713) vcan0 123#0011223344556677");
        let e = CanFrame::extended(0x1ABCDEF, &[]).unwrap();
        assert_eq!(
            format_record(Duration::ZERO, "can0", &e),
            "(0.000000) can0 01ABCDEF#"
        );
        let r = CanFrame::new_remote(embedded_can::StandardId::new(0x7).unwrap(), 2).unwrap();
        assert_eq!(
            format_record(Duration::ZERO, "can0", &r),
            "(0.000000) can0 007#R2"
        );
    }

    #[test]
    fn parses_what_it_writes() {
        for f in [
            CanFrame::standard(0x7FF, &[1, 2, 3]).unwrap(),
            CanFrame::standard(0x0, &[]).unwrap(),
            CanFrame::extended(0x1FFF_FFFF, &[9; 8]).unwrap(),
            CanFrame::new_remote(embedded_can::StandardId::new(0x55).unwrap(), 8).unwrap(),
        ] {
            let t = Duration::new(12, 345_678_000);
            let r = parse_line(&format_record(t, "vcan0", &f), 1).unwrap();
            assert_eq!((r.time, r.interface.as_str(), r.frame), (t, "vcan0", f));
        }
    }

    #[test]
    fn reports_bad_lines_with_their_number() {
        let log = "(1.000000) vcan0 030#00\n\ngarbage here\n(2.0) vcan0 030#0G\n(3.000000) vcan0 800#00\n(4.000000) vcan0 030#00";
        let got: Vec<_> = Reader::new(log.as_bytes()).collect();
        assert!(got[0].is_ok());
        assert!(matches!(
            &got[1],
            Err(ReadError::Parse(ParseError::Malformed { line: 3, .. }))
        ));
        assert!(matches!(
            &got[2],
            Err(ReadError::Parse(ParseError::Malformed {
                line: 4,
                what: "bad data bytes",
                ..
            }))
        ));
        assert!(matches!(
            &got[3],
            Err(ReadError::Parse(ParseError::Malformed {
                line: 5,
                what: "identifier out of range",
                ..
            }))
        ));
        // The last line has no newline but parses: accepted.
        assert!(got[4].is_ok());
        let truncated = "(1.000000) vcan0 030#00\n(2.000000) vcan0 03";
        let got: Vec<_> = Reader::new(truncated.as_bytes()).collect();
        assert_eq!(got[1], Err(ReadError::Truncated { line: 2 }));
        let msg = parse_line("(1.5) vcan0", 9).unwrap_err().to_string();
        assert!(msg.starts_with("line 9: missing frame"), "{msg}");
    }

    #[test]
    fn a_line_too_long_ends_the_log_without_reading_it_all() {
        // `hil replay /dev/zero`: one error at line 1, then the end, at once.
        let zero = std::io::BufReader::new(std::fs::File::open("/dev/zero").unwrap());
        let got: Vec<_> = Reader::new(zero).collect();
        assert_eq!(got.len(), 1);
        let msg = got[0].as_ref().unwrap_err().to_string();
        assert!(
            msg.starts_with("line 1: read error: longer than 4096 bytes"),
            "{msg}"
        );
        // The limit counts the line without its newline; lines before a long one are read.
        let ok = "(1.000000) vcan0 030#00";
        let log = format!("{ok}\n{ok}\n{}\n{ok}\n", "x".repeat(30));
        let got: Vec<_> = Reader::new(log.as_bytes())
            .with_max_line(ok.len())
            .collect();
        assert!(got[0].is_ok() && got[1].is_ok());
        assert!(
            matches!(&got[2], Err(ReadError::Io { line: 3, message }) if message.contains(&format!("longer than {} bytes", ok.len()))),
            "{got:?}"
        );
        assert_eq!(got.len(), 3, "the stream ends at the long line");
        // A line of exactly MAX_LINE bytes is read (and reported as what it is).
        let long = format!("(1.000000) vcan0 030#00 {}\n", "y".repeat(MAX_LINE - 24));
        let got: Vec<_> = Reader::new(long.as_bytes()).collect();
        assert!(
            matches!(
                &got[0],
                Err(ReadError::Parse(ParseError::Malformed {
                    what: "trailing text after the frame",
                    ..
                }))
            ),
            "{got:?}"
        );
        // Not UTF-8: as before, an I/O error for the line, and reading goes on.
        let bad = b"\xff\xfe\n(1.000000) vcan0 030#00\n";
        let got: Vec<_> = Reader::new(&bad[..]).collect();
        assert!(
            matches!(&got[0], Err(ReadError::Io { line: 1, message }) if message.contains("UTF-8"))
        );
        assert!(got[1].is_ok());
    }
}
