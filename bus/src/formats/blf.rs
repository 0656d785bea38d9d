//! Vector BLF (binary logging format), read and written here. A 144-byte `LOGG` file header
//! (with the start as a SYSTEMTIME), then `LOBJ` objects, in practice LOG_CONTAINER (10)
//! objects whose zlib-compressed payload is a run of inner objects, an inner object free to
//! continue in the next container. Frames: CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_ERROR (2),
//! CAN_ERROR_EXT (73), CAN_FD_MESSAGE (100), CAN_FD_MESSAGE_64 (101); other objects are
//! counted as events. Every length read from the file is checked against a cap before
//! anything is allocated for it.
//!
//! Written by hand (README's dependency table says why): the crates for it read whole files
//! into memory, have no size caps, or only read.

use super::{
    channel_number, parts, time, Kind, ParseError, ReadError, Record, TimeBase, WriteError,
};
use flate2::{read::ZlibDecoder, write::ZlibEncoder, Compression};
use std::io::{self, BufRead, Read, Seek, SeekFrom, Write};
use std::time::Duration;

const FILE_HEADER: usize = 144;
const BASE: usize = 16;
const LOG_CONTAINER: u32 = 10;
const CAN_MESSAGE: u32 = 1;
const CAN_ERROR: u32 = 2;
const CAN_ERROR_EXT: u32 = 73;
const CAN_MESSAGE2: u32 = 86;
const CAN_FD_MESSAGE: u32 = 100;
const CAN_FD_MESSAGE_64: u32 = 101;
/// The largest object (outer, compressed) and container payload (uncompressed) read: Vector
/// and python-can write containers of 128 KiB, so 16 MiB is a corrupt or hostile file.
pub const MAX_OBJECT: usize = 16 << 20;
/// The uncompressed size of the containers written (python-can's and CANoe's).
const CONTAINER: usize = 128 << 10;

fn u16le(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32le(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn u64le(b: &[u8], at: usize) -> u64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(x)
}

/// BLF objects as records. `line_no` counts objects (outer and inner), the "line" of an
/// error.
pub struct Reader<R> {
    input: R,
    header: Option<Option<Duration>>,
    /// Uncompressed bytes of the containers read, from `pos` not yet parsed.
    data: Vec<u8>,
    pos: usize,
    objects: u64,
    offset: u64,
    events: u64,
    done: bool,
}

impl<R: BufRead> Reader<R> {
    pub(crate) fn new(input: R) -> Self {
        Self {
            input,
            header: None,
            data: Vec::new(),
            pos: 0,
            objects: 0,
            offset: 0,
            events: 0,
            done: false,
        }
    }
    pub(crate) fn line_no(&self) -> u64 {
        self.objects
    }
    pub(crate) fn events(&self) -> u64 {
        self.events
    }
    pub(crate) fn time_base(&self) -> TimeBase {
        match self.header.flatten() {
            Some(s) => TimeBase {
                start: Some(s),
                absolute: true,
                source: "BLF header start time (milliseconds)".into(),
            },
            None => TimeBase {
                start: None,
                absolute: false,
                source: "BLF without a start time".into(),
            },
        }
    }

    /// A fatal error: the rest of a binary file cannot be found again.
    fn fatal(&mut self, message: String) -> ReadError {
        self.done = true;
        ReadError::Io {
            line: self.objects + 1,
            message: format!("BLF at byte {}: {message}", self.offset),
        }
    }

    /// Reads exactly `n` bytes, or fewer at the end of the file.
    fn read_n(&mut self, n: usize) -> io::Result<Vec<u8>> {
        let mut buf = Vec::with_capacity(n.min(1 << 16));
        (&mut self.input).take(n as u64).read_to_end(&mut buf)?;
        self.offset += buf.len() as u64;
        Ok(buf)
    }

    fn read_header(&mut self) -> Result<(), ReadError> {
        let h = self
            .read_n(FILE_HEADER)
            .map_err(|e| self.fatal(e.to_string()))?;
        if h.len() < 72 || &h[..4] != b"LOGG" {
            return Err(self.fatal("not a BLF file (no LOGG header)".into()));
        }
        let size = u32le(&h, 4) as usize;
        if !(72..=4096).contains(&size) {
            return Err(self.fatal(format!("file header size {size} out of range")));
        }
        if h.len() < size.min(FILE_HEADER) {
            return Err(self.fatal(format!("the file ends inside its {size}-byte header")));
        }
        if size > FILE_HEADER {
            self.read_n(size - FILE_HEADER)
                .map_err(|e| self.fatal(e.to_string()))?;
        } else if size < FILE_HEADER {
            // The bytes read past a short header belong to the first object.
            self.data.extend_from_slice(&h[size..]);
        }
        let mut st = [0u16; 8];
        for (i, v) in st.iter_mut().enumerate() {
            *v = u16le(&h, 40 + 2 * i);
        }
        self.header = Some(time::from_systemtime(st));
        Ok(())
    }

    /// Reads the next outer object into `data`; `false` at the end of the file.
    fn fill(&mut self) -> Result<bool, ReadError> {
        let base = self.read_n(BASE).map_err(|e| self.fatal(e.to_string()))?;
        if base.is_empty() {
            return Ok(false);
        }
        self.objects += 1;
        if base.len() < BASE || &base[..4] != b"LOBJ" {
            return Err(self.fatal("object without its LOBJ header (truncated or corrupt)".into()));
        }
        let size = u32le(&base, 8) as usize;
        let ty = u32le(&base, 12);
        if !(BASE..=MAX_OBJECT).contains(&size) {
            return Err(self.fatal(format!("object size {size} outside {BASE}..={MAX_OBJECT}")));
        }
        let body = self
            .read_n(size - BASE)
            .map_err(|e| self.fatal(e.to_string()))?;
        if body.len() < size - BASE {
            return Err(self.fatal("file ends inside an object (truncated?)".into()));
        }
        // Objects are padded to 4 bytes (python-can reads `size % 4` bytes after each).
        self.read_n(size % 4)
            .map_err(|e| self.fatal(e.to_string()))?;
        if ty != LOG_CONTAINER {
            // A frame outside containers: parsed as if it were in one.
            self.compact();
            self.data.extend_from_slice(&base);
            self.data.extend_from_slice(&body);
            return Ok(true);
        }
        if body.len() < 16 {
            return Err(self.fatal("container shorter than its header".into()));
        }
        let method = u16le(&body, 0);
        let unc = u32le(&body, 8) as usize;
        if unc > MAX_OBJECT {
            return Err(self.fatal(format!("container of {unc} bytes (at most {MAX_OBJECT})")));
        }
        self.compact();
        match method {
            0 => self.data.extend_from_slice(&body[16..]),
            2 => {
                let before = self.data.len();
                let mut z = ZlibDecoder::new(&body[16..]).take(MAX_OBJECT as u64 + 1);
                z.read_to_end(&mut self.data)
                    .map_err(|e| self.fatal(format!("bad zlib data: {e}")))?;
                if self.data.len() - before > MAX_OBJECT {
                    return Err(self.fatal(format!("container inflates past {MAX_OBJECT} bytes")));
                }
            }
            m => {
                return Err(self.fatal(format!("unknown container compression {m}")));
            }
        }
        Ok(true)
    }

    /// Drops the parsed bytes, keeping the tail that continues in the next container.
    fn compact(&mut self) {
        self.data.drain(..self.pos);
        self.pos = 0;
    }

    /// The next inner object in `data`, if it is all there: `Ok(None)` asks for more.
    // Long: the object header's checks, then the six frame layouts, each a few lines of
    // offsets that read best side by side.
    fn inner(&mut self) -> Result<Option<Option<Record>>, ReadError> {
        // Objects inside containers are padded; python-can looks for LOBJ within 8 bytes.
        let avail = &self.data[self.pos..];
        let Some(skip) = avail.windows(4).take(8).position(|w| w == b"LOBJ") else {
            if avail.len() >= 12 {
                return Err(
                    self.fatal("no object where one should start (corrupt container)".into())
                );
            }
            return Ok(None);
        };
        let at = self.pos + skip;
        if self.data.len() < at + BASE {
            return Ok(None);
        }
        let b = &self.data[at..];
        let (hsize, hver, size, ty) = (
            u16le(b, 4) as usize,
            u16le(b, 6),
            u32le(b, 8) as usize,
            u32le(b, 12),
        );
        if !(BASE..=MAX_OBJECT).contains(&size) || hsize < BASE || hsize > size {
            return Err(self.fatal(format!(
                "inner object of size {size}, header {hsize}: corrupt"
            )));
        }
        if self.data.len() < at + size {
            return Ok(None); // continues in the next container
        }
        self.objects += 1;
        let obj = self.data[at..at + size].to_vec();
        self.pos = at + size;
        let (flags, stamp) = match hver {
            1 if hsize >= 32 => (u32le(&obj, 16), u64le(&obj, 24)),
            2 if hsize >= 40 => (u32le(&obj, 16), u64le(&obj, 24)),
            _ => {
                self.events += 1;
                return Ok(Some(None));
            }
        };
        let rel = if flags == 1 {
            Duration::from_micros(stamp.saturating_mul(10).min(u64::MAX / 2))
        } else {
            Duration::from_nanos(stamp)
        };
        let time = self.header.flatten().map_or(rel, |s| s + rel);
        let body = &obj[hsize..];
        let bad = |what: &'static str, objects: u64| {
            ReadError::Parse(ParseError::Malformed {
                line: objects,
                what,
                text: format!("object type {ty} of {size} bytes"),
            })
        };
        let rec = match ty {
            CAN_MESSAGE | CAN_MESSAGE2 => {
                if body.len() < 16 {
                    return Err(bad("CAN message shorter than 16 bytes", self.objects));
                }
                let ch = u16le(body, 0);
                let (fl, dlc, id) = (body[2], body[3] as usize, u32le(body, 4));
                let ext = id & 0x8000_0000 != 0;
                let n = dlc.min(8);
                let kind = super::frame(id & 0x1FFF_FFFF, ext, fl & 0x80 != 0, n, &body[8..8 + n])
                    .ok_or_else(|| bad("identifier out of range", self.objects))?;
                Record {
                    time,
                    channel: ch.to_string(),
                    kind,
                }
            }
            CAN_ERROR | CAN_ERROR_EXT => {
                if body.len() < 2 {
                    return Err(bad("error frame shorter than its channel", self.objects));
                }
                Record {
                    time,
                    channel: u16le(body, 0).to_string(),
                    kind: Kind::Error,
                }
            }
            CAN_FD_MESSAGE => {
                if body.len() < 84 {
                    return Err(bad("CAN FD message shorter than 84 bytes", self.objects));
                }
                let id = u32le(body, 4);
                let n = (body[14] as usize).min(64);
                let kind = Kind::Fd {
                    id: id & 0x1FFF_FFFF,
                    extended: id & 0x8000_0000 != 0,
                    data: body[20..20 + n].to_vec(),
                };
                Record {
                    time,
                    channel: u16le(body, 0).to_string(),
                    kind,
                }
            }
            CAN_FD_MESSAGE_64 => {
                if body.len() < 40 {
                    return Err(bad("CAN FD 64 message shorter than 40 bytes", self.objects));
                }
                let id = u32le(body, 4);
                let n = (body[2] as usize).min(64).min(body.len() - 40);
                let kind = Kind::Fd {
                    id: id & 0x1FFF_FFFF,
                    extended: id & 0x8000_0000 != 0,
                    data: body[40..40 + n].to_vec(),
                };
                Record {
                    time,
                    channel: body[0].to_string(),
                    kind,
                }
            }
            _ => {
                self.events += 1;
                return Ok(Some(None));
            }
        };
        Ok(Some(Some(rec)))
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        if self.header.is_none() {
            if let Err(e) = self.read_header() {
                return Some(Err(e));
            }
        }
        loop {
            match self.inner() {
                Err(e) => return Some(Err(e)),
                Ok(Some(Some(rec))) => return Some(Ok(rec)),
                Ok(Some(None)) => continue,
                Ok(None) => {}
            }
            match self.fill() {
                Err(e) => return Some(Err(e)),
                Ok(true) => continue,
                Ok(false) => {
                    self.done = true;
                    // Padding may end the last container; anything else is a cut object.
                    if self.data[self.pos..].iter().any(|&b| b != 0) {
                        return Some(Err(ReadError::Truncated {
                            line: self.objects + 1,
                        }));
                    }
                    return None;
                }
            }
        }
    }
}

/// BLF as python-can writes it: CAN_MESSAGE objects (nanosecond stamps from the first
/// record) in zlib containers of 128 KiB, split wherever the size falls (an object may
/// straddle two containers), the file header filled in at the end.
pub struct Writer<W: Write + Seek> {
    out: W,
    buf: Vec<u8>,
    start: Option<Duration>,
    last: Duration,
    count: u32,
    file_size: u64,
    uncompressed: u64,
    started: bool,
}

impl<W: Write + Seek> Writer<W> {
    pub(crate) fn new(out: W) -> Self {
        Self {
            out,
            buf: Vec::new(),
            start: None,
            last: Duration::ZERO,
            count: 0,
            file_size: 0,
            uncompressed: 0,
            started: false,
        }
    }

    fn begin(&mut self) -> io::Result<()> {
        if !self.started {
            self.out.write_all(&[0u8; FILE_HEADER])?;
            self.file_size = FILE_HEADER as u64;
            self.uncompressed = FILE_HEADER as u64;
            self.started = true;
        }
        Ok(())
    }

    pub(crate) fn write(&mut self, rec: &Record) -> Result<(), WriteError> {
        self.begin()?;
        let start = *self
            .start
            .get_or_insert(Duration::from_millis(rec.time.as_millis() as u64));
        self.last = self.last.max(rec.time);
        let ch = channel_number(&rec.channel).min(u16::MAX as u32) as u16;
        let (ty, body) = match &rec.kind {
            Kind::Data(f) | Kind::Remote(f) => {
                let (raw, ext, remote, dlc, data) = parts(f);
                let mut b = Vec::with_capacity(16);
                b.extend_from_slice(&ch.to_le_bytes());
                b.push(if remote { 0x80 } else { 0 });
                b.push(dlc as u8);
                b.extend_from_slice(&(raw | if ext { 0x8000_0000 } else { 0 }).to_le_bytes());
                let mut d = [0u8; 8];
                d[..data.len()].copy_from_slice(data);
                b.extend_from_slice(&d);
                (CAN_MESSAGE, b)
            }
            Kind::Error => {
                // CAN_ERROR: channel and length.
                let mut b = ch.to_le_bytes().to_vec();
                b.extend_from_slice(&0u16.to_le_bytes());
                (CAN_ERROR, b)
            }
            Kind::Fd { .. } => {
                return Err(WriteError::Unsupported {
                    format: super::Format::Blf,
                    what: "CAN FD frames",
                })
            }
        };
        let ns = rec
            .time
            .saturating_sub(start)
            .as_nanos()
            .min(u64::MAX as u128) as u64;
        let size = 32 + body.len();
        self.buf.extend_from_slice(b"LOBJ");
        self.buf.extend_from_slice(&32u16.to_le_bytes());
        self.buf.extend_from_slice(&1u16.to_le_bytes());
        self.buf.extend_from_slice(&(size as u32).to_le_bytes());
        self.buf.extend_from_slice(&ty.to_le_bytes());
        self.buf.extend_from_slice(&2u32.to_le_bytes()); // TIME_ONE_NANS
        self.buf.extend_from_slice(&[0u8; 4]); // client index, object version
        self.buf.extend_from_slice(&ns.to_le_bytes());
        self.buf.extend_from_slice(&body);
        self.buf.extend(std::iter::repeat_n(0u8, body.len() % 4));
        self.count += 1;
        while self.buf.len() >= CONTAINER {
            let rest = self.buf.split_off(CONTAINER);
            let chunk = std::mem::replace(&mut self.buf, rest);
            self.container(&chunk)?;
        }
        Ok(())
    }

    fn container(&mut self, chunk: &[u8]) -> io::Result<()> {
        let mut z = ZlibEncoder::new(Vec::new(), Compression::default());
        z.write_all(chunk)?;
        let packed = z.finish()?;
        let size = 32 + packed.len();
        let mut h = Vec::with_capacity(32);
        h.extend_from_slice(b"LOBJ");
        h.extend_from_slice(&16u16.to_le_bytes());
        h.extend_from_slice(&1u16.to_le_bytes());
        h.extend_from_slice(&(size as u32).to_le_bytes());
        h.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        h.extend_from_slice(&2u16.to_le_bytes()); // zlib
        h.extend_from_slice(&[0u8; 6]);
        h.extend_from_slice(&(chunk.len() as u32).to_le_bytes());
        h.extend_from_slice(&[0u8; 4]);
        self.out.write_all(&h)?;
        self.out.write_all(&packed)?;
        self.out.write_all(&vec![0u8; size % 4])?;
        self.file_size += (size + size % 4) as u64;
        self.uncompressed += (32 + chunk.len()) as u64;
        Ok(())
    }

    pub(crate) fn finish(mut self) -> io::Result<W> {
        self.begin()?;
        if !self.buf.is_empty() {
            let chunk = std::mem::take(&mut self.buf);
            self.container(&chunk)?;
        }
        let start = self.start.unwrap_or_default();
        let mut h = Vec::with_capacity(FILE_HEADER);
        h.extend_from_slice(b"LOGG");
        h.extend_from_slice(&(FILE_HEADER as u32).to_le_bytes());
        // Application id 5 (python-can's), application version 0.0.0, BLF version 2.6.8.1.
        h.extend_from_slice(&[5, 0, 0, 0, 2, 6, 8, 1]);
        h.extend_from_slice(&self.file_size.to_le_bytes());
        h.extend_from_slice(&self.uncompressed.to_le_bytes());
        h.extend_from_slice(&self.count.to_le_bytes());
        h.extend_from_slice(&0u32.to_le_bytes());
        for v in time::to_systemtime(start)
            .into_iter()
            .chain(time::to_systemtime(self.last.max(start)))
        {
            h.extend_from_slice(&v.to_le_bytes());
        }
        h.resize(FILE_HEADER, 0);
        self.out.seek(SeekFrom::Start(0))?;
        self.out.write_all(&h)?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        Ok(self.out)
    }
}
