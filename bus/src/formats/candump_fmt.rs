//! candump through the common record: [`crate::candump`]'s reader and line format, unchanged.

use super::{Kind, Record, TimeBase, WriteError};
use crate::candump::{self, ReadError};
use embedded_can::Frame;
use std::io::{self, BufRead, Write};

/// candump `-l`/`-L` lines as records.
pub struct Reader<R>(candump::Reader<R>);

impl<R: BufRead> Reader<R> {
    pub(crate) fn new(input: R) -> Self {
        Self(candump::Reader::new(input))
    }
    pub(crate) fn line_no(&self) -> u64 {
        self.0.line_no()
    }
    pub(crate) fn time_base(&self) -> TimeBase {
        TimeBase {
            start: None,
            absolute: true,
            source: "candump: Unix time stamps".into(),
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.0.next().map(|r| {
            r.map(|r| Record {
                time: r.time,
                channel: r.interface,
                kind: if r.frame.is_remote_frame() {
                    Kind::Remote(r.frame)
                } else {
                    Kind::Data(r.frame)
                },
            })
        })
    }
}

/// candump `-l` lines; a numbered channel `n` (other formats) is written as `vcan{n-1}`.
pub struct Writer<W: Write> {
    out: W,
}

impl<W: Write> Writer<W> {
    pub(crate) fn new(out: W) -> Self {
        Self { out }
    }
    pub(crate) fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        let iface = match rec.channel.parse::<u32>() {
            Ok(n) => format!("vcan{}", n.saturating_sub(1)),
            Err(_) => rec.channel.clone(),
        };
        let frame = match &rec.kind {
            Kind::Data(f) | Kind::Remote(f) => f,
            // candump logs error frames as id 0x20000000-flagged frames of the socket's own
            // coding, and FD as `##`: neither is a frame the readers here give back as it was.
            Kind::Error => return Err(unsupported("error frames")),
            Kind::Fd { .. } => return Err(unsupported("CAN FD frames")),
        };
        writeln!(
            self.out,
            "{}",
            candump::format_record(rec.time, &iface, frame)
        )?;
        Ok(())
    }
    pub(crate) fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

fn unsupported(what: &'static str) -> WriteError {
    WriteError::Unsupported {
        format: super::Format::Candump,
        what,
    }
}
