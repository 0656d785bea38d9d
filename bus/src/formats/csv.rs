//! python-can's CSV log: a header `timestamp,arbitration_id,extended,remote,error,dlc,data`,
//! then `1797568454.1,0x20,0,0,0,8,ABEiM0RVZnc=` (Unix time, hex id, flags, base64 data).
//! It has no channel column: every record is channel `1`.

use super::lines::{Line, Lines};
use super::{frame, parts, Kind, ReadError, Record, TimeBase, WriteError};
use base64::Engine;
use std::io::{self, BufRead, Write};

const HEADER: &str = "timestamp,arbitration_id,extended,remote,error,dlc,data";

/// CSV rows as records.
pub struct Reader<R> {
    lines: Lines<R>,
    header: bool,
}

impl<R: BufRead> Reader<R> {
    pub(crate) fn new(input: R) -> Self {
        Self {
            lines: Lines::new(input, "python-can CSV"),
            header: false,
        }
    }
    pub(crate) fn line_no(&self) -> u64 {
        self.lines.line_no()
    }
    pub(crate) fn time_base(&self) -> TimeBase {
        TimeBase {
            start: None,
            absolute: true,
            source: "python-can CSV: Unix time stamps".into(),
        }
    }
}

fn parse(line: &Line<'_>) -> Result<Record, ReadError> {
    let f: Vec<&str> = line.text.split(',').collect();
    let [ts, id, ext, remote, error, dlc, data] = f.as_slice() else {
        return Err(line.bad("not 7 comma-separated fields"));
    };
    let time = super::time::decimal_secs(ts).ok_or_else(|| line.bad("bad timestamp"))?;
    let flag = |s: &str| match s {
        "0" => Ok(false),
        "1" => Ok(true),
        _ => Err(line.bad("flag not 0 or 1")),
    };
    let (ext, remote, error) = (flag(ext)?, flag(remote)?, flag(error)?);
    let raw = match id.strip_prefix("0x").or_else(|| id.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => id.parse(),
    }
    .map_err(|_| line.bad("bad arbitration_id"))?;
    let channel = "1".to_string();
    if error {
        return Ok(Record {
            time,
            channel,
            kind: Kind::Error,
        });
    }
    let dlc: usize = dlc.parse().map_err(|_| line.bad("bad dlc"))?;
    if data.len() > 120 {
        return Err(line.bad("data longer than a CAN FD frame"));
    }
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(data)
        .map_err(|_| line.bad("data not base64"))?;
    if bytes.len() > 8 {
        return Ok(Record {
            time,
            channel,
            kind: Kind::Fd {
                id: raw,
                extended: ext,
                data: bytes,
            },
        });
    }
    if !remote && dlc != bytes.len() {
        return Err(line.bad("dlc differs from the data's length"));
    }
    let kind = frame(raw, ext, remote, dlc, &bytes)
        .ok_or_else(|| line.bad("identifier or dlc out of range"))?;
    Ok(Record {
        time,
        channel,
        kind,
    })
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        let line = match self.lines.next_line()? {
            Ok(l) => l,
            Err(e) => return Some(Err(e)),
        };
        if !self.header {
            self.header = true;
            if line.text == HEADER {
                return self.next();
            }
            return Some(Err(line.bad("not python-can's CSV header")));
        }
        Some(parse(&line))
    }
}

/// python-can's CSV.
pub struct Writer<W: Write> {
    out: W,
    header: bool,
}

impl<W: Write> Writer<W> {
    pub(crate) fn new(out: W) -> Self {
        Self { out, header: false }
    }
    fn head(&mut self) -> io::Result<()> {
        if !self.header {
            writeln!(self.out, "{HEADER}")?;
            self.header = true;
        }
        Ok(())
    }
    pub(crate) fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        self.head()?;
        let b64 = |d: &[u8]| base64::engine::general_purpose::STANDARD.encode(d);
        // Microseconds: what the other formats keep, and exact in an f64 of today's Unix time.
        let t = format!("{}.{:06}", rec.time.as_secs(), rec.time.subsec_micros());
        match &rec.kind {
            Kind::Data(f) | Kind::Remote(f) => {
                let (raw, ext, remote, dlc, data) = parts(f);
                writeln!(
                    self.out,
                    "{t},{raw:#x},{},{},0,{dlc},{}",
                    ext as u8,
                    remote as u8,
                    b64(data)
                )?;
            }
            Kind::Error => writeln!(self.out, "{t},0x0,0,0,1,0,")?,
            // No FD column: an FD frame of up to 8 bytes would read back as a classic one.
            Kind::Fd { .. } => {
                return Err(WriteError::Unsupported {
                    format: super::Format::Csv,
                    what: "CAN FD frames",
                })
            }
        }
        Ok(())
    }
    pub(crate) fn finish(mut self) -> io::Result<W> {
        self.head()?;
        self.out.flush()?;
        Ok(self.out)
    }
}
