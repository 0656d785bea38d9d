//! PEAK TRC (PCAN-View traces), versions 1.x and 2.x. Comments start with `;`; the header's
//! `;$FILEVERSION=`, `;$STARTTIME=` (days since 1899-12-30) and, in 2.x, `;$COLUMNS=` say how
//! to read the lines:
//! 1.1 `     1)     17535.4  Rx         0300  8  00 00 00 00 00 00 00 00` (`Warng`/`Error`
//! types are error frames, `RTR` data a remote frame; 1.0 has no type column);
//! 2.x `      1      1059.900 DT  1      0300 Rx -  8    00 00 ...` (types `DT` data, `RR`
//! remote, `FD`/`FB`/`FE`/`BI` CAN FD, `ER` error; status lines counted as events).

use super::lines::{next_record, Line, LineParser, Lines};
use super::{channel_number, frame, parts, time, Kind, ReadError, Record, TimeBase, WriteError};
use std::io::{self, BufRead, Write};
use std::time::Duration;

/// TRC lines as records.
pub struct Reader<R> {
    lines: Lines<R>,
    version: Option<(u32, u32)>,
    start: Option<(Duration, String)>,
    columns: Vec<char>,
    events: u64,
}

impl<R: BufRead> Reader<R> {
    pub(crate) fn new(input: R) -> Self {
        Self {
            lines: Lines::new(input, "PEAK TRC"),
            version: None,
            start: None,
            columns: Vec::new(),
            events: 0,
        }
    }
    pub(crate) fn line_no(&self) -> u64 {
        self.lines.line_no()
    }
    pub(crate) fn events(&self) -> u64 {
        self.events
    }
    pub(crate) fn time_base(&self) -> TimeBase {
        match &self.start {
            Some((t, s)) => TimeBase {
                start: Some(*t),
                absolute: true,
                source: s.clone(),
            },
            None => TimeBase {
                start: None,
                absolute: false,
                source: "TRC without $STARTTIME".into(),
            },
        }
    }

    fn header(&mut self, line: &Line<'_>) -> Result<(), ReadError> {
        let t = line.text;
        if let Some(v) = t.strip_prefix(";$FILEVERSION=") {
            let (a, b) = v
                .trim()
                .split_once('.')
                .ok_or_else(|| line.bad("bad $FILEVERSION"))?;
            let v = (
                a.parse().map_err(|_| line.bad("bad $FILEVERSION"))?,
                b.parse().map_err(|_| line.bad("bad $FILEVERSION"))?,
            );
            if v.0 != 1 && v.0 != 2 {
                return Err(line.bad("TRC version not 1.x or 2.x"));
            }
            self.version = Some(v);
        } else if let Some(s) = t.strip_prefix(";$STARTTIME=") {
            let days: f64 = s.trim().parse().map_err(|_| line.bad("bad $STARTTIME"))?;
            let start = time::from_ole_days(days).ok_or_else(|| line.bad("bad $STARTTIME"))?;
            self.start = Some((start, format!("TRC $STARTTIME={}", s.trim())));
        } else if let Some(c) = t.strip_prefix(";$COLUMNS=") {
            let cols: Option<Vec<char>> = c
                .trim()
                .split(',')
                .map(|x| {
                    let mut ch = x.trim().chars();
                    match (ch.next(), ch.next()) {
                        (Some(c), None) => Some(c),
                        _ => None,
                    }
                })
                .collect();
            self.columns = cols.ok_or_else(|| line.bad("bad $COLUMNS"))?;
        }
        Ok(())
    }

    fn offset(&self, ms: &str, line: &Line<'_>) -> Result<Duration, ReadError> {
        let rel = time::decimal_secs(ms).ok_or_else(|| line.bad("bad time offset"))? / 1000;
        Ok(match &self.start {
            Some((s, _)) => *s + rel,
            None => rel,
        })
    }

    /// A 1.x line: `N) offset [type] id dlc data...`.
    fn parse_v1(&mut self, line: &Line<'_>) -> Result<Option<Record>, ReadError> {
        let t: Vec<&str> = line.text.split_ascii_whitespace().collect();
        if t.len() < 4 || !t[0].ends_with(')') {
            return Err(line.bad("not a TRC 1.x message line"));
        }
        let time = self.offset(t[1], line)?;
        let (ty, rest) =
            if t[2].bytes().all(|b| b.is_ascii_hexdigit()) && !matches!(t[2], "Rx" | "Tx") {
                ("Rx", &t[2..])
            } else {
                (t[2], &t[3..])
            };
        let channel = "1".to_string();
        match ty {
            "Warng" | "Error" => {
                return Ok(Some(Record {
                    time,
                    channel,
                    kind: Kind::Error,
                }))
            }
            "Rx" | "Tx" => {}
            _ => {
                self.events += 1;
                return Ok(None);
            }
        }
        let [id, dlc, data @ ..] = rest else {
            return Err(line.bad("TRC line without id and DLC"));
        };
        let kind = classic(id, dlc, data, data.first() == Some(&"RTR"), line)?;
        Ok(Some(Record {
            time,
            channel,
            kind,
        }))
    }

    /// A 2.x line, read by its `$COLUMNS`.
    fn parse_v2(&mut self, line: &Line<'_>) -> Result<Option<Record>, ReadError> {
        let t: Vec<&str> = line.text.split_ascii_whitespace().collect();
        let default21 = ['N', 'O', 'T', 'B', 'I', 'd', 'R', 'L', 'D'];
        let default20 = ['N', 'O', 'T', 'I', 'd', 'l', 'D'];
        let cols: &[char] = if !self.columns.is_empty() {
            &self.columns
        } else if self.version == Some((2, 0)) {
            &default20
        } else {
            &default21
        };
        let col = |c: char| {
            cols.iter()
                .position(|&x| x == c)
                .and_then(|i| t.get(i).copied())
        };
        let time = self.offset(
            col('O').ok_or_else(|| line.bad("TRC line without time offset"))?,
            line,
        )?;
        let channel = col('B').unwrap_or("1").to_string();
        let ty = col('T').unwrap_or("DT");
        let remote = match ty {
            "DT" => false,
            "RR" => true,
            "ER" => {
                return Ok(Some(Record {
                    time,
                    channel,
                    kind: Kind::Error,
                }))
            }
            "FD" | "FB" | "FE" | "BI" => {
                let id = col('I').ok_or_else(|| line.bad("TRC line without id"))?;
                let raw = u32::from_str_radix(id, 16).map_err(|_| line.bad("bad identifier"))?;
                let start = cols
                    .iter()
                    .position(|&x| x == 'D')
                    .unwrap_or(t.len())
                    .min(t.len());
                let data: Option<Vec<u8>> = t[start..]
                    .iter()
                    .take(64)
                    .map(|b| u8::from_str_radix(b, 16).ok())
                    .collect();
                let data = data.ok_or_else(|| line.bad("bad data bytes"))?;
                return Ok(Some(Record {
                    time,
                    channel,
                    kind: Kind::Fd {
                        id: raw,
                        extended: id.len() > 4,
                        data,
                    },
                }));
            }
            _ => {
                self.events += 1;
                return Ok(None);
            }
        };
        let id = col('I').ok_or_else(|| line.bad("TRC line without id"))?;
        let dlc = col('L')
            .or_else(|| col('l'))
            .ok_or_else(|| line.bad("TRC line without DLC"))?;
        let start = cols
            .iter()
            .position(|&x| x == 'D')
            .unwrap_or(t.len())
            .min(t.len());
        let kind = classic(id, dlc, &t[start..], remote, line)?;
        Ok(Some(Record {
            time,
            channel,
            kind,
        }))
    }
}

/// A classic frame from TRC's hex id (over 4 digits: 29-bit), DLC and data columns.
fn classic(
    id: &str,
    dlc: &str,
    data: &[&str],
    remote: bool,
    line: &Line<'_>,
) -> Result<Kind, ReadError> {
    if id.is_empty() || id.len() > 8 {
        return Err(line.bad("bad identifier"));
    }
    let raw = u32::from_str_radix(id, 16).map_err(|_| line.bad("bad identifier"))?;
    let dlc: usize = dlc.parse().map_err(|_| line.bad("bad DLC"))?;
    if dlc > 8 {
        return Err(line.bad("DLC over 8 in a classic frame"));
    }
    let bytes = if remote {
        Vec::new()
    } else {
        if data.len() < dlc {
            return Err(line.bad("fewer data bytes than the DLC"));
        }
        let b: Option<Vec<u8>> = data[..dlc]
            .iter()
            .map(|b| {
                (b.len() == 2)
                    .then(|| u8::from_str_radix(b, 16).ok())
                    .flatten()
            })
            .collect();
        b.ok_or_else(|| line.bad("bad data bytes"))?
    };
    frame(raw, id.len() > 4, remote, dlc, &bytes).ok_or_else(|| line.bad("identifier out of range"))
}

impl<R: BufRead> LineParser for Reader<R> {
    type Input = R;
    fn lines(&mut self) -> &mut Lines<R> {
        &mut self.lines
    }
    fn parse_line(&mut self, line: &Line<'_>) -> Result<Option<Record>, ReadError> {
        if line.text.starts_with(';') {
            self.header(line).map(|_| None)
        } else if self.version.is_some_and(|v| v.0 == 2) {
            self.parse_v2(line)
        } else {
            self.parse_v1(line)
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        next_record(self)
    }
}

/// TRC 2.1 as python-can writes it (columns `N,O,T,B,I,d,R,L,D`), offsets from the first
/// record, in microseconds.
pub struct Writer<W: Write> {
    out: W,
    start: Option<Duration>,
    n: u64,
}

impl<W: Write> Writer<W> {
    pub(crate) fn new(out: W) -> Self {
        Self {
            out,
            start: None,
            n: 0,
        }
    }
    fn header(&mut self, start: Duration) -> io::Result<()> {
        writeln!(self.out, ";$FILEVERSION=2.1")?;
        writeln!(self.out, ";$STARTTIME={:.12}", time::to_ole_days(start))?;
        writeln!(self.out, ";$COLUMNS=N,O,T,B,I,d,R,L,D")?;
        writeln!(self.out, ";")?;
        writeln!(self.out, ";   Start time: {} UTC", time::iso(start))?;
        writeln!(self.out, ";   Generated by hil (qli-hil)")?;
        writeln!(
            self.out,
            ";---+-- ------+------ +- +- --+----- +- +- +--- +- -- -- -- -- -- -- --"
        )?;
        self.start = Some(start);
        Ok(())
    }
    pub(crate) fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        let start = match self.start {
            Some(s) => s,
            None => {
                self.header(rec.time)?;
                rec.time
            }
        };
        let ms = rec.time.saturating_sub(start).as_secs_f64() * 1e3;
        let ch = channel_number(&rec.channel);
        self.n += 1;
        let n = self.n;
        let hex = |d: &[u8]| {
            d.iter()
                .map(|b| format!("{b:02X}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let idf = |id: u32, ext: bool| {
            if ext {
                format!("{id:08X}")
            } else {
                format!("{id:04X}")
            }
        };
        match &rec.kind {
            Kind::Data(f) | Kind::Remote(f) => {
                let (raw, ext, remote, dlc, data) = parts(f);
                let ty = if remote { "RR" } else { "DT" };
                writeln!(
                    self.out,
                    "{n:>7} {ms:13.3} {ty} {ch:>2} {:>8} Rx -  {dlc:<4} {}",
                    idf(raw, ext),
                    hex(data)
                )?;
            }
            Kind::Error => {
                return Err(WriteError::Unsupported {
                    format: super::Format::Trc,
                    what: "error frames",
                })
            }
            Kind::Fd { id, extended, data } => {
                writeln!(
                    self.out,
                    "{n:>7} {ms:13.3} FD {ch:>2} {:>8} Rx -  {:<4} {}",
                    idf(*id, *extended),
                    data.len(),
                    hex(data)
                )?;
            }
        }
        Ok(())
    }
    pub(crate) fn finish(mut self) -> io::Result<W> {
        if self.start.is_none() {
            self.header(Duration::ZERO)?;
        }
        self.out.flush()?;
        Ok(self.out)
    }
}
