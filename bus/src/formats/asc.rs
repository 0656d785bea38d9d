//! Vector ASC (CANalyzer/CANoe text logs): a `date` and `base hex|dec timestamps
//! absolute|relative` header, `Begin Triggerblock <date>`, then one event a line:
//! `   0.001000 1  123             Rx   d 8 00 11 22 33 44 55 66 77` (extended ids end in
//! `x`, remote frames are `r`), `   0.002000 1  ErrorFrame`, `   0.003000 CANFD   1 Rx ...`.
//! Other events (`Start of measurement`, statistics, status) are counted, not returned.

use super::lines::{next_record, Line, LineParser, Lines};
use super::{channel_number, frame, parts, time, Kind, ReadError, Record, TimeBase, WriteError};
use std::io::{self, BufRead, Write};
use std::time::Duration;

/// ASC events as records.
pub struct Reader<R> {
    lines: Lines<R>,
    hex: bool,
    relative: bool,
    /// Start from `date` (used when there is no `Begin Triggerblock` date).
    date: Option<(Duration, String)>,
    /// Start from `Begin Triggerblock <date>`.
    trigger: Option<(Duration, String)>,
    last: Duration,
    events: u64,
}

impl<R: BufRead> Reader<R> {
    pub(crate) fn new(input: R) -> Self {
        Self {
            lines: Lines::new(input, "Vector ASC"),
            hex: true,
            relative: false,
            date: None,
            trigger: None,
            last: Duration::ZERO,
            events: 0,
        }
    }
    pub(crate) fn line_no(&self) -> u64 {
        self.lines.line_no()
    }
    pub(crate) fn events(&self) -> u64 {
        self.events
    }
    fn start(&self) -> Option<&(Duration, String)> {
        self.trigger.as_ref().or(self.date.as_ref())
    }
    pub(crate) fn time_base(&self) -> TimeBase {
        match self.start() {
            Some((t, src)) => TimeBase {
                start: Some(*t),
                absolute: true,
                source: src.clone(),
            },
            None => TimeBase {
                start: None,
                absolute: false,
                source: "ASC without a date".into(),
            },
        }
    }
}

/// What one line is.
enum Parsed {
    Header,
    Event,
    Record(Duration, String, Kind),
}

impl<R: BufRead> Reader<R> {
    // Long: the header keywords and the three frame layouts of one line, in the order a
    // file has them; each arm is a few lines.
    fn parse(&mut self, line: &Line<'_>) -> Result<Parsed, ReadError> {
        let text = line.text;
        let lower = text.to_ascii_lowercase();
        if text.starts_with("//")
            || lower.contains("internal events logged")
            || lower.starts_with("end triggerblock")
        {
            return Ok(Parsed::Header);
        }
        if let Some(d) = text.strip_prefix("date ") {
            let t = time::parse_asc_date(d).ok_or_else(|| line.bad("bad ASC date"))?;
            self.date = Some((t, format!("ASC date {}", d.trim())));
            return Ok(Parsed::Header);
        }
        if lower.starts_with("base ") {
            let t: Vec<&str> = lower.split_ascii_whitespace().collect();
            match t.as_slice() {
                ["base", b, "timestamps", ts]
                    if (*b == "hex" || *b == "dec") && (*ts == "absolute" || *ts == "relative") =>
                {
                    self.hex = *b == "hex";
                    self.relative = *ts == "relative";
                }
                ["base", b] if *b == "hex" || *b == "dec" => self.hex = *b == "hex",
                _ => return Err(line.bad("bad ASC base line")),
            }
            return Ok(Parsed::Header);
        }
        if lower.starts_with("begin triggerblock") {
            let d = text["begin triggerblock".len()..].trim();
            if !d.is_empty() {
                let t = time::parse_asc_date(d)
                    .ok_or_else(|| line.bad("bad Begin Triggerblock date"))?;
                self.trigger = Some((t, format!("ASC Begin Triggerblock {d}")));
            }
            return Ok(Parsed::Header);
        }
        let mut tok = text.split_ascii_whitespace();
        let ts = tok.next().unwrap_or_default();
        if !ts.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(line.bad("not an ASC event (no time stamp)"));
        }
        let offset = time::decimal_secs(ts).ok_or_else(|| line.bad("bad ASC time stamp"))?;
        let rel = if self.relative {
            self.last + offset
        } else {
            offset
        };
        self.last = rel;
        let t = match self.start() {
            Some((s, _)) => *s + rel,
            None => rel,
        };
        let rest: Vec<&str> = tok.collect();
        match rest.as_slice() {
            ["CANFD", ch, _dir, id, more @ ..] => {
                let (id, ext) = self
                    .id(id)
                    .ok_or_else(|| line.bad("bad CAN FD identifier"))?;
                // An optional symbolic name sits before BRS (0/1).
                let more = match more.first() {
                    Some(s) if *s != "0" && *s != "1" => &more[1..],
                    _ => more,
                };
                let data = match more {
                    [_brs, _esi, _dlc, len, rest @ ..] => {
                        let n: usize = len
                            .parse()
                            .map_err(|_| line.bad("bad CAN FD data length"))?;
                        if n > 64 || rest.len() < n {
                            return Err(line.bad("CAN FD line shorter than its data length"));
                        }
                        self.bytes(&rest[..n])
                            .ok_or_else(|| line.bad("bad CAN FD data bytes"))?
                    }
                    _ => return Err(line.bad("CAN FD line without BRS ESI DLC length")),
                };
                Ok(Parsed::Record(
                    t,
                    ch_name(ch, line)?,
                    Kind::Fd {
                        id,
                        extended: ext,
                        data,
                    },
                ))
            }
            [ch, "ErrorFrame", ..] if is_channel(ch) => {
                Ok(Parsed::Record(t, ch.to_string(), Kind::Error))
            }
            [ch, id, dir, dt, more @ ..]
                if is_channel(ch)
                    && (*dir == "Rx" || *dir == "Tx")
                    && (*dt == "d" || *dt == "r") =>
            {
                let (id, ext) = self.id(id).ok_or_else(|| line.bad("bad identifier"))?;
                let dlc = more
                    .first()
                    .and_then(|d| u8::from_str_radix(d, 16).ok())
                    .ok_or_else(|| line.bad("bad DLC"))? as usize;
                let remote = *dt == "r";
                let data = if remote {
                    Vec::new()
                } else {
                    if dlc > 8 || more.len() < 1 + dlc {
                        return Err(line.bad("fewer data bytes than the DLC"));
                    }
                    self.bytes(&more[1..1 + dlc])
                        .ok_or_else(|| line.bad("bad data bytes"))?
                };
                if remote && dlc > 8 {
                    return Err(line.bad("bad DLC"));
                }
                let kind = frame(id, ext, remote, dlc, &data)
                    .ok_or_else(|| line.bad("identifier out of range"))?;
                Ok(Parsed::Record(t, ch.to_string(), kind))
            }
            _ => Ok(Parsed::Event),
        }
    }

    fn id(&self, s: &str) -> Option<(u32, bool)> {
        let (digits, ext) = match s.strip_suffix(['x', 'X']) {
            Some(d) => (d, true),
            None => (s, false),
        };
        let id = u32::from_str_radix(digits, if self.hex { 16 } else { 10 }).ok()?;
        let max = if ext { 0x1FFF_FFFF } else { 0x7FF };
        (id <= max).then_some((id, ext))
    }

    fn bytes(&self, t: &[&str]) -> Option<Vec<u8>> {
        t.iter()
            .map(|b| u8::from_str_radix(b, if self.hex { 16 } else { 10 }).ok())
            .collect()
    }
}

fn is_channel(s: &str) -> bool {
    !s.is_empty() && s.len() <= 3 && s.bytes().all(|b| b.is_ascii_digit())
}

fn ch_name(s: &str, line: &Line<'_>) -> Result<String, ReadError> {
    if is_channel(s) {
        Ok(s.to_string())
    } else {
        Err(line.bad("bad channel"))
    }
}

impl<R: BufRead> LineParser for Reader<R> {
    type Input = R;
    fn lines(&mut self) -> &mut Lines<R> {
        &mut self.lines
    }
    fn parse_line(&mut self, line: &Line<'_>) -> Result<Option<Record>, ReadError> {
        Ok(match self.parse(line)? {
            Parsed::Header => None,
            Parsed::Event => {
                self.events += 1;
                None
            }
            Parsed::Record(time, channel, kind) => Some(Record {
                time,
                channel,
                kind,
            }),
        })
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        next_record(self)
    }
}

/// ASC as python-can writes it: `base hex timestamps absolute`, stamps from the first record.
pub struct Writer<W: Write> {
    out: W,
    start: Option<Duration>,
}

impl<W: Write> Writer<W> {
    pub(crate) fn new(out: W) -> Self {
        Self { out, start: None }
    }
    fn header(&mut self, start: Duration) -> io::Result<()> {
        let d = time::format_asc_date(start);
        writeln!(self.out, "date {d}")?;
        writeln!(self.out, "base hex  timestamps absolute")?;
        writeln!(self.out, "internal events logged")?;
        writeln!(self.out, "// version 9.0.0")?;
        writeln!(self.out, "Begin Triggerblock {d}")?;
        writeln!(self.out, "{:>11.6} Start of measurement", 0.0)?;
        self.start = Some(start);
        Ok(())
    }
    pub(crate) fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        let start = match self.start {
            Some(s) => s,
            None => {
                // The header's date has milliseconds: the start is the first record's
                // time cut to them, so that every stamp is read back to the microsecond.
                let s = Duration::from_millis(rec.time.as_millis() as u64);
                self.header(s)?;
                s
            }
        };
        let t = rec.time.saturating_sub(start).as_secs_f64();
        let ch = channel_number(&rec.channel);
        let id = |id: u32, ext: bool| {
            if ext {
                format!("{id:X}x")
            } else {
                format!("{id:X}")
            }
        };
        let hex = |d: &[u8]| {
            d.iter()
                .map(|b| format!("{b:02X}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        match &rec.kind {
            Kind::Data(f) | Kind::Remote(f) => {
                let (raw, ext, remote, dlc, data) = parts(f);
                let (dt, data) = if remote {
                    ("r", String::new())
                } else {
                    ("d", hex(data))
                };
                writeln!(
                    self.out,
                    "{t:>11.6} {ch}  {:<15} Rx   {dt} {dlc:x} {data}",
                    id(raw, ext)
                )?;
            }
            Kind::Error => writeln!(self.out, "{t:>11.6} {ch}  ErrorFrame")?,
            Kind::Fd {
                id: raw,
                extended,
                data,
            } => writeln!(
                self.out,
                "{t:>11.6} CANFD {ch:>3} Rx   {:>8} 0 0 {:x} {:>2} {}",
                id(*raw, *extended),
                fd_dlc(data.len()),
                data.len(),
                hex(data)
            )?,
        }
        Ok(())
    }
    pub(crate) fn finish(mut self) -> io::Result<W> {
        if self.start.is_none() {
            self.header(Duration::ZERO)?;
        }
        writeln!(self.out, "End TriggerBlock")?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The CAN FD DLC code of a payload length.
fn fd_dlc(len: usize) -> usize {
    match len {
        0..=8 => len,
        9..=12 => 9,
        13..=16 => 10,
        17..=20 => 11,
        21..=24 => 12,
        25..=32 => 13,
        33..=48 => 14,
        _ => 15,
    }
}
