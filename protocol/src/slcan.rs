//! The serial-line CAN protocol of USB-CAN adapters and Linux's `slcand` (LAWICEL ASCII,
//! "slcan"): parse and emit of its lines, checked lengths, no allocation.
//!
//! A line is ASCII ended by `\r` (a `\n` also ends one, so `\r\n` works; empty lines are
//! skipped). The commands handled:
//!
//! | line | meaning |
//! | --- | --- |
//! | `tIIILDD..` | data frame, 11-bit id (3 hex digits), DLC `L` (0-8), `L` data bytes in hex |
//! | `TIIIIIIIILDD..` | data frame, 29-bit id (8 hex digits) |
//! | `rIIIL` / `RIIIIIIIIL` | remote frame, 11-bit / 29-bit id |
//! | `O` / `L` / `C` | open the channel / open listen-only / close it |
//! | `Sn` | bitrate `n`: 0..8 = 10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M bit/s |
//! | `V` / `N` / `F` | version / serial number / status flags query |
//! | `Zn` | timestamps off (0) / on (1): a frame may then carry 4 more hex digits (ms) |
//!
//! Plus one line of this project, `X`: a step report of the flight firmware
//! (`XTTTTCCCCCCCCEEEE`: tick, compute time in timer ticks and serial lines refused so far,
//! 4, 8 and 4 hex digits). Linux's slcan
//! driver ignores lines that are not frames, so an `slcand` interface carries it harmlessly.
//!
//! The adapter's replies: `\r` (ok) and `\x07` (BEL, error). Bad input (garbage, a wrong
//! length, a frame cut mid-line, a line longer than any valid one) is a [`ParseError`]; the
//! [`LineReader`] counts it and skips to the next line end, so one bad line costs one line.

use crate::CanFrame;
use embedded_can::{ExtendedId, Frame, Id, StandardId};

/// The longest valid line without its terminator: `T`, 8 id digits, DLC, 16 data digits,
/// 4 timestamp digits.
pub const MAX_LINE: usize = 1 + 8 + 1 + 16 + 4;

/// The "ok" reply of an adapter.
pub const OK: u8 = b'\r';
/// The "error" reply of an adapter (BEL).
pub const ERROR: u8 = 0x07;

/// A bitrate of the `Sn` command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bitrate {
    /// 10 kbit/s (`S0`).
    K10,
    /// 20 kbit/s (`S1`).
    K20,
    /// 50 kbit/s (`S2`).
    K50,
    /// 100 kbit/s (`S3`).
    K100,
    /// 125 kbit/s (`S4`).
    K125,
    /// 250 kbit/s (`S5`).
    K250,
    /// 500 kbit/s (`S6`).
    K500,
    /// 800 kbit/s (`S7`).
    K800,
    /// 1 Mbit/s (`S8`).
    M1,
}

impl Bitrate {
    const ALL: [Bitrate; 9] = [
        Bitrate::K10,
        Bitrate::K20,
        Bitrate::K50,
        Bitrate::K100,
        Bitrate::K125,
        Bitrate::K250,
        Bitrate::K500,
        Bitrate::K800,
        Bitrate::M1,
    ];

    /// The bitrate of code `n` (`Sn`), if 0..=8.
    pub fn from_code(n: u8) -> Option<Self> {
        Self::ALL.get(n as usize).copied()
    }

    /// The digit of the `Sn` command.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Bits per second.
    pub fn bits_per_s(self) -> u32 {
        [
            10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
        ][self as usize]
    }
}

/// One parsed line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// A frame (`t`, `T`, `r`, `R`) to send or that was received.
    Frame(CanFrame),
    /// `O`: open the channel.
    Open,
    /// `L`: open the channel listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `Sn`: set the bitrate.
    Bitrate(Bitrate),
    /// `V`: version query.
    Version,
    /// `N`: serial number query.
    SerialNumber,
    /// `F`: status flags query.
    StatusFlags,
    /// `Zn`: timestamps on or off.
    Timestamps(bool),
    /// `X`: the flight firmware's step report (this project's extension).
    StepReport(StepReport),
    /// The adapter's error reply (a BEL byte, `0x07`), as [`LineReader`] reads it.
    ErrorReply,
}

/// What the flight firmware reports after answering a step: its tick and the timer ticks
/// its compute took (the MCU's APB timer, see `flight/firmware`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepReport {
    /// Tick of the step.
    pub tick: u16,
    /// Compute time in timer ticks.
    pub ticks: u32,
    /// Serial lines the firmware refused so far (saturating).
    pub line_errors: u16,
}

/// Why a line was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParseError {
    /// The first byte is no command of the protocol.
    UnknownCommand,
    /// A character that should be a hex digit is not one.
    BadHex,
    /// The line is too short or too long for its command (a frame cut mid-line, say).
    BadLength,
    /// The DLC is above 8.
    BadDlc,
    /// A standard id above 0x7FF or an extended id above 0x1FFF_FFFF.
    IdOutOfRange,
    /// `Sn` with `n` not 0..=8, or `Zn` with `n` not 0/1.
    BadArgument,
    /// The line is longer than any valid one ([`MAX_LINE`]); skipped to its end.
    Overlong,
    /// A byte outside printable ASCII.
    NotAscii,
}

impl ParseError {
    /// Every reason, in the order of [`Counts::by_reason`].
    pub const ALL: [ParseError; 8] = [
        ParseError::UnknownCommand,
        ParseError::BadHex,
        ParseError::BadLength,
        ParseError::BadDlc,
        ParseError::IdOutOfRange,
        ParseError::BadArgument,
        ParseError::Overlong,
        ParseError::NotAscii,
    ];

    /// A short name for counts and logs.
    pub fn name(self) -> &'static str {
        match self {
            ParseError::UnknownCommand => "unknown_command",
            ParseError::BadHex => "bad_hex",
            ParseError::BadLength => "bad_length",
            ParseError::BadDlc => "bad_dlc",
            ParseError::IdOutOfRange => "id_out_of_range",
            ParseError::BadArgument => "bad_argument",
            ParseError::Overlong => "overlong",
            ParseError::NotAscii => "not_ascii",
        }
    }
}

fn hex_digit(c: u8) -> Result<u32, ParseError> {
    match c {
        b'0'..=b'9' => Ok((c - b'0') as u32),
        b'a'..=b'f' => Ok((c - b'a' + 10) as u32),
        b'A'..=b'F' => Ok((c - b'A' + 10) as u32),
        _ => Err(ParseError::BadHex),
    }
}

fn hex(s: &[u8]) -> Result<u32, ParseError> {
    s.iter()
        .try_fold(0u32, |a, &c| Ok((a << 4) | hex_digit(c)?))
}

/// Parses one line (without its terminator).
pub fn parse(line: &[u8]) -> Result<Command, ParseError> {
    if line.len() > MAX_LINE {
        return Err(ParseError::Overlong);
    }
    if line.iter().any(|&c| !(0x20..0x7F).contains(&c)) {
        return Err(ParseError::NotAscii);
    }
    let Some((&cmd, rest)) = line.split_first() else {
        return Err(ParseError::BadLength);
    };
    let no_arg = |c: Command| {
        if rest.is_empty() {
            Ok(c)
        } else {
            Err(ParseError::BadLength)
        }
    };
    match cmd {
        b't' | b'T' | b'r' | b'R' => parse_frame(cmd, rest).map(Command::Frame),
        b'O' => no_arg(Command::Open),
        b'L' => no_arg(Command::ListenOnly),
        b'C' => no_arg(Command::Close),
        b'V' => no_arg(Command::Version),
        b'N' => no_arg(Command::SerialNumber),
        b'F' => no_arg(Command::StatusFlags),
        b'S' => match rest {
            [n] => Bitrate::from_code(hex_digit(*n)? as u8)
                .map(Command::Bitrate)
                .ok_or(ParseError::BadArgument),
            _ => Err(ParseError::BadLength),
        },
        b'Z' => match rest {
            [b'0'] => Ok(Command::Timestamps(false)),
            [b'1'] => Ok(Command::Timestamps(true)),
            [_] => Err(ParseError::BadArgument),
            _ => Err(ParseError::BadLength),
        },
        b'X' => match rest.len() {
            16 => Ok(Command::StepReport(StepReport {
                tick: hex(&rest[..4])? as u16,
                ticks: hex(&rest[4..12])?,
                line_errors: hex(&rest[12..])? as u16,
            })),
            _ => Err(ParseError::BadLength),
        },
        _ => Err(ParseError::UnknownCommand),
    }
}

fn parse_frame(cmd: u8, rest: &[u8]) -> Result<CanFrame, ParseError> {
    let extended = cmd.is_ascii_uppercase();
    let remote = cmd == b'r' || cmd == b'R';
    let id_len = if extended { 8 } else { 3 };
    if rest.len() < id_len + 1 {
        return Err(ParseError::BadLength);
    }
    let raw_id = hex(&rest[..id_len])?;
    let dlc = hex_digit(rest[id_len])? as usize;
    if dlc > 8 {
        return Err(ParseError::BadDlc);
    }
    let body = &rest[id_len + 1..];
    let data_len = if remote { 0 } else { 2 * dlc };
    // Exactly the data, or the data and a 4-digit timestamp (ignored).
    if body.len() != data_len && body.len() != data_len + 4 {
        return Err(ParseError::BadLength);
    }
    let mut data = [0u8; 8];
    for (i, d) in data.iter_mut().enumerate().take(data_len / 2) {
        *d = hex(&body[2 * i..2 * i + 2])? as u8;
    }
    hex(&body[data_len..])?; // the timestamp digits must be hex too
    let id: Id = if extended {
        ExtendedId::new(raw_id)
            .ok_or(ParseError::IdOutOfRange)?
            .into()
    } else {
        StandardId::new(raw_id as u16)
            .ok_or(ParseError::IdOutOfRange)?
            .into()
    };
    let frame = if remote {
        CanFrame::new_remote(id, dlc)
    } else {
        CanFrame::new(id, &data[..dlc])
    };
    frame.ok_or(ParseError::BadDlc)
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// A line to send, with its `\r`: at most [`MAX_LINE`] + 1 bytes.
#[derive(Clone, Copy)]
pub struct Line {
    buf: [u8; MAX_LINE + 1],
    len: usize,
}

impl Line {
    fn new(cmd: u8) -> Self {
        let mut l = Line {
            buf: [0; MAX_LINE + 1],
            len: 0,
        };
        l.push(cmd);
        l
    }

    fn push(&mut self, b: u8) {
        // Every line built here is within MAX_LINE + 1 by construction.
        if self.len < self.buf.len() {
            self.buf[self.len] = b;
            self.len += 1;
        }
    }

    fn hex(&mut self, v: u32, digits: usize) {
        for i in (0..digits).rev() {
            self.push(HEX[((v >> (4 * i)) & 0xF) as usize]);
        }
    }

    fn end(mut self) -> Self {
        self.push(b'\r');
        self
    }

    /// The bytes, `\r` included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

/// The line of a frame (`t`, `T`, `r` or `R`), with its `\r`.
pub fn emit_frame<F: Frame>(frame: &F) -> Line {
    let (ext, raw) = match frame.id() {
        Id::Standard(s) => (false, s.as_raw() as u32),
        Id::Extended(e) => (true, e.as_raw()),
    };
    let cmd = match (frame.is_remote_frame(), ext) {
        (false, false) => b't',
        (false, true) => b'T',
        (true, false) => b'r',
        (true, true) => b'R',
    };
    let mut l = Line::new(cmd);
    l.hex(raw, if ext { 8 } else { 3 });
    let dlc = frame.dlc().min(8);
    l.hex(dlc as u32, 1);
    if !frame.is_remote_frame() {
        for &b in frame.data().iter().take(dlc) {
            l.hex(b as u32, 2);
        }
    }
    l.end()
}

/// The line of a command that is not a frame, with its `\r`.
pub fn emit(cmd: &Command) -> Line {
    let simple = |c| Line::new(c).end();
    match cmd {
        Command::Frame(f) => emit_frame(f),
        Command::Open => simple(b'O'),
        Command::ListenOnly => simple(b'L'),
        Command::Close => simple(b'C'),
        Command::Version => simple(b'V'),
        Command::SerialNumber => simple(b'N'),
        Command::StatusFlags => simple(b'F'),
        Command::Bitrate(b) => {
            let mut l = Line::new(b'S');
            l.hex(b.code() as u32, 1);
            l.end()
        }
        Command::Timestamps(on) => {
            let mut l = Line::new(b'Z');
            l.push(if *on { b'1' } else { b'0' });
            l.end()
        }
        Command::ErrorReply => {
            let mut l = Line::new(ERROR);
            l.len = 1; // a bare BEL, no `\r`
            l
        }
        Command::StepReport(r) => {
            let mut l = Line::new(b'X');
            l.hex(r.tick as u32, 4);
            l.hex(r.ticks, 8);
            l.hex(r.line_errors as u32, 4);
            l.end()
        }
    }
}

/// Lines read and refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Counts {
    /// Lines parsed.
    pub ok: u32,
    /// Lines refused, indexed like [`ParseError::ALL`].
    pub by_reason: [u32; 8],
}

impl Counts {
    /// All lines refused.
    pub fn rejected(&self) -> u32 {
        self.by_reason.iter().fold(0, |a, &b| a.saturating_add(b))
    }

    fn count(&mut self, r: &Result<Command, ParseError>) {
        match r {
            Ok(_) => self.ok = self.ok.saturating_add(1),
            Err(e) => {
                let k = ParseError::ALL.iter().position(|x| x == e).unwrap_or(0);
                self.by_reason[k] = self.by_reason[k].saturating_add(1);
            }
        }
    }
}

/// Splits a byte stream into lines and parses them, counting what it refuses.
///
/// A line longer than [`MAX_LINE`] is refused once ([`ParseError::Overlong`]) and skipped
/// up to its end; nothing of it is parsed, so the bytes after a lost `\r` cannot make a frame.
pub struct LineReader {
    buf: [u8; MAX_LINE],
    len: usize,
    overlong: bool,
    counts: Counts,
}

impl Default for LineReader {
    fn default() -> Self {
        Self::new()
    }
}

impl LineReader {
    /// An empty reader.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            overlong: false,
            counts: Counts {
                ok: 0,
                by_reason: [0; 8],
            },
        }
    }

    /// Feeds one byte; at a line end, the parsed line (empty lines give `None`). A BEL byte
    /// is the adapter's error reply: [`Command::ErrorReply`] (a partial line before it is
    /// counted as cut).
    pub fn push(&mut self, b: u8) -> Option<Result<Command, ParseError>> {
        if b == ERROR {
            self.discard_partial();
            return Some(Ok(Command::ErrorReply));
        }
        if b == b'\r' || b == b'\n' {
            let r = if self.overlong {
                Some(Err(ParseError::Overlong))
            } else if self.len == 0 {
                None
            } else {
                Some(parse(&self.buf[..self.len]))
            };
            self.len = 0;
            self.overlong = false;
            if let Some(r) = &r {
                self.counts.count(r);
            }
            return r;
        }
        if self.len < MAX_LINE {
            self.buf[self.len] = b;
            self.len += 1;
        } else {
            self.overlong = true;
        }
        None
    }

    /// Whether part of a line is buffered (a frame cut mid-line at the end of the input).
    pub fn pending(&self) -> bool {
        self.len > 0 || self.overlong
    }

    /// Drops a buffered partial line, counting it as cut ([`ParseError::BadLength`]).
    pub fn discard_partial(&mut self) {
        if self.pending() {
            self.counts.count(&Err(ParseError::BadLength));
        }
        self.len = 0;
        self.overlong = false;
    }

    /// The counts so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(line: &[u8]) -> CanFrame {
        match parse(line) {
            Ok(Command::Frame(f)) => f,
            r => panic!("{:?}: {r:?}", core::str::from_utf8(line)),
        }
    }

    #[test]
    fn frames_parse_and_emit_back_to_the_same_line() {
        for line in [
            &b"t1238DEADBEEF00112233"[..],
            b"t7FF0",
            b"T1FFFFFFF2ABCD",
            b"r1003",
            b"R000001238",
            b"t0001FF",
        ] {
            let f = frame(line);
            let l = emit_frame(&f);
            assert_eq!(&l.as_bytes()[..line.len()], line);
            assert_eq!(l.as_bytes()[line.len()], b'\r');
            assert_eq!(l.as_bytes().len(), line.len() + 1);
        }
        let f = frame(b"t12380011223344556677");
        assert_eq!(f.standard_id(), Some(0x123));
        assert_eq!(f.data(), &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
        let f = frame(b"r1003");
        assert!(f.is_remote_frame() && f.dlc() == 3 && f.data().is_empty());
        // Lower-case hex and a timestamp are accepted.
        assert_eq!(frame(b"t1232abcd"), frame(b"t1232ABCD"));
        assert_eq!(frame(b"t1232ABCD1234"), frame(b"t1232ABCD"));
    }

    #[test]
    fn commands_round_trip() {
        for c in [
            Command::Open,
            Command::ListenOnly,
            Command::Close,
            Command::Version,
            Command::SerialNumber,
            Command::StatusFlags,
            Command::Bitrate(Bitrate::M1),
            Command::Bitrate(Bitrate::K10),
            Command::Timestamps(true),
            Command::Timestamps(false),
            Command::StepReport(StepReport {
                tick: 0xBEEF,
                ticks: 0x0123_4567,
                line_errors: 7,
            }),
        ] {
            let l = emit(&c);
            let b = l.as_bytes();
            assert_eq!(b.last(), Some(&b'\r'));
            assert_eq!(parse(&b[..b.len() - 1]), Ok(c));
        }
        assert_eq!(
            Bitrate::from_code(8).map(Bitrate::bits_per_s),
            Some(1_000_000)
        );
        assert_eq!(Bitrate::from_code(9), None);
    }

    #[test]
    fn bad_lines_are_refused_with_their_reason() {
        use ParseError::*;
        for (line, why) in [
            (&b""[..], BadLength),
            (b"x123", UnknownCommand),
            (b"t12", BadLength),             // cut in the id
            (b"t1234DEAD", BadLength),       // cut in the data
            (b"t1234DEADBEEF00", BadLength), // data too long
            (b"t123G", BadHex),
            (b"t1232DEAG", BadHex),
            (b"t1239", BadDlc),
            (b"t8000", IdOutOfRange),
            (b"T200000000", IdOutOfRange),
            (b"S9", BadArgument),
            (b"S", BadLength),
            (b"Z2", BadArgument),
            (b"O1", BadLength),
            (b"t123\x01", NotAscii),
            (b"t12\xff0", NotAscii),
            (b"X1234", BadLength),
            (b"T1FFFFFFF8001122334455667712345", Overlong),
        ] {
            assert_eq!(parse(line), Err(why), "{line:?}");
        }
    }

    #[test]
    fn the_reader_counts_and_skips_bad_input_and_keeps_the_good_lines() {
        let mut r = LineReader::new();
        let mut good = 0;
        let mut bad = [0u32; 8];
        let mut input = [0u8; 400];
        let mut n = 0;
        let mut add = |b: &[u8]| {
            input[n..n + b.len()].copy_from_slice(b);
            n += b.len();
        };
        add(b"t1230\r");
        add(b"garbage!\r");
        add(&[b'A'; 300]); // an overlong line: one error
        add(b"\r\n\r");
        add(b"t12380011"); // a frame cut mid-line, then a new line
        add(b"t4561AA\r");
        add(b"\xff\xfe\r");
        add(b"t4561BB\r\n");
        for &b in &input[..n] {
            match r.push(b) {
                Some(Ok(Command::Frame(_))) => good += 1,
                Some(Ok(c)) => panic!("{c:?}"),
                Some(Err(e)) => bad[ParseError::ALL.iter().position(|&x| x == e).unwrap()] += 1,
                None => {}
            }
        }
        assert_eq!(good, 2);
        assert_eq!(r.counts().ok, 2);
        assert_eq!(r.counts().by_reason, bad);
        assert_eq!(r.counts().rejected(), 4);
        assert_eq!(bad[6], 1, "overlong");
        assert_eq!(bad[7], 1, "not ascii");
        assert_eq!(bad[0], 1, "garbage");
        // The cut frame ran into the next one: too long for a 'BadLength' check, or overlong.
        assert_eq!(bad[2] + bad[6], 2);
        // A partial line at the end of the input is counted when dropped.
        r.push(b't');
        assert!(r.pending());
        r.discard_partial();
        assert_eq!(r.counts().rejected(), 5);
    }

    #[test]
    fn any_byte_stream_is_survived() {
        // A cheap deterministic fuzz: no panic, every line ends counted.
        let mut r = LineReader::new();
        let mut x: u32 = 12345;
        let mut lines = 0u32;
        for _ in 0..200_000 {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let b = match (x >> 16) % 8 {
                0 => b'\r',
                1 => b't',
                2..=4 => HEX[((x >> 20) % 16) as usize],
                _ => (x >> 24) as u8,
            };
            // A BEL (the error reply) cuts a partial line, which counts as a refused one.
            if b == ERROR && r.pending() {
                lines += 1;
            }
            match r.push(b) {
                Some(Ok(Command::ErrorReply)) | None => {}
                Some(_) => lines += 1,
            }
        }
        assert_eq!(r.counts().ok + r.counts().rejected(), lines);
    }
}
