//! CAN log formats teams record, read and written through one record type: candump (`-l`,
//! `-L`), Vector ASC and BLF (CANalyzer/CANoe), PEAK TRC (PCAN-View, versions 1.x and 2.x) and
//! python-can's CSV.
//!
//! Every reader streams (a line or one BLF container at a time, each with a size cap), reports
//! a malformed line or object with its number and the reason (the error type of
//! [`crate::candump`]), and hands on every frame it recognises, classic or not: what a
//! consumer cannot use (CAN FD, remote, error frames, another channel) it counts with
//! [`Skipped`] and names in its report, nothing is dropped silently.

mod asc;
mod blf;
mod candump_fmt;
mod csv;
pub(crate) mod lines;
mod time;
mod trc;

pub use crate::candump::{ParseError, ReadError};
use crate::CanFrame;
use std::io::{self, BufRead, Write};
use std::path::Path;
use std::time::Duration;

/// A log file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// candump `-l`/`-L`: `(secs.micros) iface id#data` (`.log`).
    Candump,
    /// Vector ASC text (`.asc`).
    Asc,
    /// Vector BLF binary (`.blf`).
    Blf,
    /// PEAK PCAN-View trace (`.trc`).
    Trc,
    /// python-can CSV (`.csv`).
    Csv,
}

impl Format {
    /// Every format, in the order the docs list them.
    pub const ALL: [Format; 5] = [
        Format::Candump,
        Format::Asc,
        Format::Blf,
        Format::Trc,
        Format::Csv,
    ];

    /// The format's name on a command line (`candump`, `asc`, `blf`, `trc`, `csv`).
    pub fn name(self) -> &'static str {
        match self {
            Format::Candump => "candump",
            Format::Asc => "asc",
            Format::Blf => "blf",
            Format::Trc => "trc",
            Format::Csv => "csv",
        }
    }

    /// The format named `s` (its name, or its file extension `log`).
    pub fn from_name(s: &str) -> Result<Format, String> {
        match s.to_ascii_lowercase().as_str() {
            "candump" | "log" => Ok(Format::Candump),
            "asc" => Ok(Format::Asc),
            "blf" => Ok(Format::Blf),
            "trc" => Ok(Format::Trc),
            "csv" => Ok(Format::Csv),
            _ => Err(format!(
                "unknown log format {s:?} (known: candump, asc, blf, trc, csv)"
            )),
        }
    }

    /// The format of `path` from its extension (`.log` candump, `.asc`, `.blf`, `.trc`, `.csv`).
    pub fn from_path(path: &Path) -> Result<Format, String> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or_default();
        Format::from_name(ext).map_err(|_| {
            format!(
                "cannot tell the log format of {} from its extension (.log candump, .asc, .blf, .trc, .csv): name it with --format",
                path.display()
            )
        })
    }

    /// `explicit` if given, else the format of `path`'s extension.
    pub fn choose(explicit: Option<Format>, path: &Path) -> Result<Format, String> {
        match explicit {
            Some(f) => Ok(f),
            None => Format::from_path(path),
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a record carries.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Kind {
    /// A classic data frame.
    Data(CanFrame),
    /// A classic remote frame.
    Remote(CanFrame),
    /// An error frame (the controller's report; no frame).
    Error,
    /// A CAN FD frame (up to 64 bytes: not a frame the protocol carries).
    Fd {
        /// Identifier.
        id: u32,
        /// 29-bit identifier.
        extended: bool,
        /// Payload.
        data: Vec<u8>,
    },
}

/// One frame or bus event of a log, whatever its format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Unix time when the file says when it started (or writes Unix times), else the time
    /// since its start (see [`TimeBase`]).
    pub time: Duration,
    /// The channel: candump's interface name, or the channel number of the other formats
    /// (`1`, `2` ...: Vector and PEAK count from 1).
    pub channel: String,
    /// What it carries.
    pub kind: Kind,
}

/// The time base a log gives its time stamps.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TimeBase {
    /// The Unix time of the file's start (`None`: the file has none, or its stamps are
    /// Unix times themselves, then [`TimeBase::absolute`]).
    pub start: Option<Duration>,
    /// The stamps are Unix times (candump, python-can CSV) or the start is known, so
    /// [`Record::time`] is a Unix time.
    pub absolute: bool,
    /// Where the base came from, for a report (`ASC Begin Triggerblock Fri Dec 18 ...`).
    pub source: String,
}

impl TimeBase {
    /// A one-line description: `absolute (Unix time stamps)`, `relative to 2026-12-18
    /// 04:34:14.123 UTC (TRC $STARTTIME)`, `relative, start unknown`.
    pub fn describe(&self) -> String {
        match (self.start, self.absolute) {
            (Some(s), _) => format!("relative to {} UTC ({})", time::iso(s), self.source),
            (None, true) => format!("absolute ({})", self.source),
            (None, false) => format!("relative, start unknown ({})", self.source),
        }
    }
}

/// Frames a consumer read but could not use, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Skipped {
    /// CAN FD frames.
    pub fd: u64,
    /// Remote frames.
    pub remote: u64,
    /// Error frames.
    pub error: u64,
    /// Frames of a channel other than the chosen one.
    pub other_channel: u64,
}

impl Skipped {
    /// All skipped frames.
    pub fn total(&self) -> u64 {
        self.fd + self.remote + self.error + self.other_channel
    }

    /// The classic data frame of `rec` if it is one on `channel` (any channel when `None`);
    /// otherwise counts it here by kind and returns `None`.
    pub fn usable(&mut self, rec: &Record, channel: Option<&str>) -> Option<CanFrame> {
        if channel.is_some_and(|c| c != rec.channel) {
            self.other_channel += 1;
            return None;
        }
        match &rec.kind {
            Kind::Data(f) => Some(*f),
            Kind::Remote(_) => {
                self.remote += 1;
                None
            }
            Kind::Error => {
                self.error += 1;
                None
            }
            Kind::Fd { .. } => {
                self.fd += 1;
                None
            }
        }
    }

    /// `CAN FD 2, remote 0, error 1, other channel 0`.
    pub fn describe(&self) -> String {
        format!(
            "CAN FD {}, remote {}, error {}, other channel {}",
            self.fd, self.remote, self.error, self.other_channel
        )
    }
}

/// The longest text line any text reader reads (bytes without the newline): as candump's,
/// a longer line means the input is not such a log and is refused before it fills memory.
pub const MAX_LINE: usize = crate::candump::MAX_LINE;

/// A streaming reader of one format; each item is a record or the error of its line (or BLF
/// object). An error of the input itself (not the format, a line too long, a BLF object over
/// its cap) is [`ReadError::Io`] and ends the stream.
pub enum Reader<R: BufRead> {
    /// candump.
    Candump(candump_fmt::Reader<R>),
    /// Vector ASC.
    Asc(asc::Reader<R>),
    /// Vector BLF.
    Blf(blf::Reader<R>),
    /// PEAK TRC.
    Trc(trc::Reader<R>),
    /// python-can CSV.
    Csv(csv::Reader<R>),
}

impl<R: BufRead> Reader<R> {
    /// A reader of `format` over `input`.
    pub fn new(format: Format, input: R) -> Self {
        match format {
            Format::Candump => Reader::Candump(candump_fmt::Reader::new(input)),
            Format::Asc => Reader::Asc(asc::Reader::new(input)),
            Format::Blf => Reader::Blf(blf::Reader::new(input)),
            Format::Trc => Reader::Trc(trc::Reader::new(input)),
            Format::Csv => Reader::Csv(csv::Reader::new(input)),
        }
    }

    /// The number of the last line (BLF: object) read, 1-based.
    pub fn line_no(&self) -> u64 {
        match self {
            Reader::Candump(r) => r.line_no(),
            Reader::Asc(r) => r.line_no(),
            Reader::Blf(r) => r.line_no(),
            Reader::Trc(r) => r.line_no(),
            Reader::Csv(r) => r.line_no(),
        }
    }

    /// The time base read so far (complete once the first record is read).
    pub fn time_base(&self) -> TimeBase {
        match self {
            Reader::Candump(r) => r.time_base(),
            Reader::Asc(r) => r.time_base(),
            Reader::Blf(r) => r.time_base(),
            Reader::Trc(r) => r.time_base(),
            Reader::Csv(r) => r.time_base(),
        }
    }

    /// Lines (or BLF objects) that are bus events but no frame (ASC `Start of measurement`,
    /// statistics, TRC status lines, other BLF object types): counted, not returned.
    pub fn events(&self) -> u64 {
        match self {
            Reader::Candump(_) | Reader::Csv(_) => 0,
            Reader::Asc(r) => r.events(),
            Reader::Blf(r) => r.events(),
            Reader::Trc(r) => r.events(),
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Reader::Candump(r) => r.next(),
            Reader::Asc(r) => r.next(),
            Reader::Blf(r) => r.next(),
            Reader::Trc(r) => r.next(),
            Reader::Csv(r) => r.next(),
        }
    }
}

/// Why a record cannot be written in a format.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The format has no way to write this kind of record (counted by the caller).
    #[error("{format} cannot record {what}")]
    Unsupported {
        /// The format.
        format: Format,
        /// What it cannot record.
        what: &'static str,
    },
    /// The output failed.
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// A writer of one format. Time stamps are taken as Unix times (as [`Record::time`] is when
/// the input's start is known); the files' own start is the first record's time.
/// [`Writer::finish`] writes what a format needs at its end (ASC's `End TriggerBlock`, BLF's
/// last container and its header) and must be called.
pub enum Writer<W: Write + io::Seek> {
    /// candump `-l`.
    Candump(candump_fmt::Writer<W>),
    /// Vector ASC.
    Asc(asc::Writer<W>),
    /// Vector BLF.
    Blf(blf::Writer<W>),
    /// PEAK TRC 2.1.
    Trc(trc::Writer<W>),
    /// python-can CSV.
    Csv(csv::Writer<W>),
}

impl<W: Write + io::Seek> Writer<W> {
    /// A writer of `format` over `out` (BLF seeks back to fill in its header).
    pub fn new(format: Format, out: W) -> Self {
        match format {
            Format::Candump => Writer::Candump(candump_fmt::Writer::new(out)),
            Format::Asc => Writer::Asc(asc::Writer::new(out)),
            Format::Blf => Writer::Blf(blf::Writer::new(out)),
            Format::Trc => Writer::Trc(trc::Writer::new(out)),
            Format::Csv => Writer::Csv(csv::Writer::new(out)),
        }
    }

    /// Appends one record.
    pub fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        match self {
            Writer::Candump(w) => w.write(rec),
            Writer::Asc(w) => w.write(rec),
            Writer::Blf(w) => w.write(rec),
            Writer::Trc(w) => w.write(rec),
            Writer::Csv(w) => w.write(rec),
        }
    }

    /// Ends the file and returns the output.
    pub fn finish(self) -> io::Result<W> {
        match self {
            Writer::Candump(w) => w.finish(),
            Writer::Asc(w) => w.finish(),
            Writer::Blf(w) => w.finish(),
            Writer::Trc(w) => w.finish(),
            Writer::Csv(w) => w.finish(),
        }
    }
}

/// The channel number of `channel` for the formats that number channels: itself if it is a
/// number, else the digits it ends with plus one (`vcan0` -> 1, as python-can counts), else 1.
pub(crate) fn channel_number(channel: &str) -> u32 {
    if let Ok(n) = channel.parse::<u32>() {
        return n;
    }
    let digits: String = channel
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_digit())
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    digits
        .parse::<u32>()
        .ok()
        .and_then(|n| n.checked_add(1))
        .unwrap_or(1)
}

/// A classic frame's id, extended flag, remote flag, DLC and data.
pub(crate) fn parts(f: &CanFrame) -> (u32, bool, bool, usize, &[u8]) {
    use embedded_can::Frame;
    (
        f.raw_id(),
        f.is_extended(),
        f.is_remote_frame(),
        f.dlc(),
        f.data(),
    )
}

/// A classic data frame (`None`: id out of range or more than 8 bytes).
pub fn frame_kind(id: u32, extended: bool, data: &[u8]) -> Option<Kind> {
    frame(id, extended, false, data.len(), data)
}

/// A classic frame from its parts (`None`: id out of range or more than 8 bytes).
pub(crate) fn frame(
    id: u32,
    extended: bool,
    remote: bool,
    dlc: usize,
    data: &[u8],
) -> Option<Kind> {
    use embedded_can::{ExtendedId, Frame, StandardId};
    if remote {
        let f = if extended {
            ExtendedId::new(id).and_then(|i| CanFrame::new_remote(i, dlc))
        } else {
            u16::try_from(id)
                .ok()
                .and_then(StandardId::new)
                .and_then(|i| CanFrame::new_remote(i, dlc))
        };
        return f.map(Kind::Remote);
    }
    let f = if extended {
        CanFrame::extended(id, data)
    } else {
        u16::try_from(id)
            .ok()
            .and_then(|r| CanFrame::standard(r, data))
    };
    f.map(Kind::Data)
}

/// What [`convert`] wrote and left out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Converted {
    /// Records written.
    pub written: u64,
    /// Records the output format cannot hold, by kind (`other_channel`: not the chosen one).
    pub not_written: Skipped,
    /// Bus events of the input that are no frame (not carried over).
    pub events: u64,
}

impl std::fmt::Display for Converted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} records written", self.written)?;
        if self.not_written.total() > 0 {
            write!(f, "; not written: {}", self.not_written.describe())?;
        }
        if self.events > 0 {
            write!(f, "; {} non-frame events not carried over", self.events)?;
        }
        Ok(())
    }
}

/// Copies every record of `input` (only `channel`'s if named) into `out`. A malformed line
/// ends the copy with its error (`line N: why`); records the output format cannot hold are
/// counted by kind, not written.
pub fn convert<R: BufRead, W: Write + io::Seek>(
    input: Reader<R>,
    out: &mut Writer<W>,
    channel: Option<&str>,
) -> Result<Converted, String> {
    let mut input = input;
    let mut c = Converted::default();
    for item in input.by_ref() {
        let rec = item.map_err(|e| e.to_string())?;
        if channel.is_some_and(|ch| ch != rec.channel) {
            c.not_written.other_channel += 1;
            continue;
        }
        match out.write(&rec) {
            Ok(()) => c.written += 1,
            Err(WriteError::Unsupported { .. }) => match rec.kind {
                Kind::Fd { .. } => c.not_written.fd += 1,
                Kind::Error => c.not_written.error += 1,
                Kind::Remote(_) => c.not_written.remote += 1,
                Kind::Data(_) => return Err("a data frame was refused".into()),
            },
            Err(WriteError::Io(e)) => return Err(e.to_string()),
        }
    }
    c.events = input.events();
    Ok(c)
}

/// Reads every record of `input`, for tests and small files.
pub fn read_all<R: BufRead>(format: Format, input: R) -> (Vec<Record>, Vec<ReadError>, TimeBase) {
    let mut r = Reader::new(format, input);
    let (mut ok, mut bad) = (Vec::new(), Vec::new());
    for item in r.by_ref() {
        match item {
            Ok(x) => ok.push(x),
            Err(e) => bad.push(e),
        }
    }
    (ok, bad, r.time_base())
}

#[cfg(test)]
mod tests;
