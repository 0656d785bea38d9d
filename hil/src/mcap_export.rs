//! A run folder as one MCAP file, for Foxglove and PlotJuggler (`hil mcap`, `hil run --mcap`).
//!
//! Channels (JSON messages, each channel with a JSON schema):
//! * `/can/frames`: every frame of `bus.log` as logged (id, name, dlc, data bytes, interface);
//! * `/can/<Name>` (`/can/Sync`, `/can/Gyro`, ...): each frame decoded into its signals, with
//!   its alive counter; a frame that does not decode (bad CRC, length, contents) goes to
//!   `/can/undecoded` with the decoder's error instead;
//! * `/truth`: the rows of `truth.csv`, one field per column;
//! * `/flight_status`: the rows of `flight_status.csv`, one field per column.
//!
//! Log times are bus.log's stamps (the scenario's epoch plus the simulated time); truth and
//! flight status rows are put on the same clock through the first Sync frame (its stamp minus
//! its simulated time), or on the simulated time alone without a bus.log. Messages are written
//! in time order (the three files are merged as they are read, never held in memory). A line
//! that cannot be read is skipped and counted ([`ExportReport::skipped`]), never guessed at.

use bus::formats::{self, Format, Skipped};
use embedded_can::Frame;
use protocol::Message;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportReport {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Lines that could not be read, in all files.
    pub skipped: u64,
    /// The first few of them, "file:line: why".
    pub skipped_examples: Vec<String>,
    /// Frames of the bus log not exported, by kind (CAN FD, remote, error frames).
    pub frames_not_exported: Skipped,
}

impl ExportReport {
    fn skip(&mut self, what: String) {
        self.skipped += 1;
        if self.skipped_examples.len() < 5 {
            self.skipped_examples.push(what);
        }
    }

    /// One line for people: "12345 messages on 9 channels (...)".
    pub fn describe(&self) -> String {
        let total: u64 = self.messages.values().sum();
        let per: Vec<String> = self
            .messages
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect();
        let mut s = format!(
            "{total} messages on {} channels ({})",
            self.messages.len(),
            per.join(", ")
        );
        let k = &self.frames_not_exported;
        if k.total() > 0 {
            s += &format!("; frames not exported: {}", k.describe());
        }
        if self.skipped > 0 {
            s += &format!(
                "; {} unreadable lines skipped, e.g. {}",
                self.skipped,
                self.skipped_examples.join("; ")
            );
        }
        s
    }
}

/// One message to write: log time (ns), topic, JSON object.
struct Item {
    time_ns: u64,
    topic: String,
    fields: Map<String, Value>,
}

fn ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

fn bits(b: [bool; 3]) -> Value {
    json!(b)
}

/// A decoded message's signals, named with their units as in `protocol/PROTOCOL.md`.
fn signals(m: &Message) -> Map<String, Value> {
    let v = match m {
        Message::DipoleCommand(c) => json!({
            "tick": c.tick, "m_x_am2": c.m_x_am2, "enable": c.enable, "saturated": c.saturated,
        }),
        Message::Sync(s) => json!({
            "tick": s.tick, "time_s": s.time_s, "gyro_follows": s.gyro_follows,
            "mag_follows": s.mag_follows, "last": s.last,
        }),
        Message::Gyro(g) => json!({
            "rate_x_rad_s": g.rate_rad_s[0], "rate_y_rad_s": g.rate_rad_s[1],
            "rate_z_rad_s": g.rate_rad_s[2],
            "rate_x_deg_s": g.rate_rad_s[0].to_degrees(),
            "rate_y_deg_s": g.rate_rad_s[1].to_degrees(),
            "rate_z_deg_s": g.rate_rad_s[2].to_degrees(),
            "saturated": bits(g.saturated), "fresh": g.fresh,
        }),
        Message::Mag(g) => json!({
            "field_x_t": g.field_t[0], "field_y_t": g.field_t[1], "field_z_t": g.field_t[2],
            "saturated": bits(g.saturated), "fresh": g.fresh,
        }),
        Message::FlightStatus(s) => json!({
            "tick": s.tick, "mode": format!("{:?}", s.mode), "mode_code": s.mode as u8,
            "controller": format!("{:?}", s.controller), "faults": s.faults,
            "compute_time_s": s.compute_time_s,
            "compute_time_saturated": s.compute_time_saturated,
            "measuring": s.measuring, "detumbled": s.detumbled,
        }),
        Message::MpcStatus(s) => json!({
            "f_norm": s.f_norm, "v_am2": s.v_am2, "switched": s.switched,
            "recovered": s.recovered, "v_saturated": s.v_saturated,
        }),
        Message::PlantHeartbeat(protocol::PlantHeartbeat(h))
        | Message::FlightHeartbeat(protocol::FlightHeartbeat(h)) => json!({
            "state": format!("{:?}", h.state), "faults": h.faults, "rejected": h.rejected,
            "tick": h.tick,
        }),
    };
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}

/// The frames of bus.log as raw and decoded messages, in file order.
struct BusItems {
    reader: formats::Reader<BufReader<File>>,
    path: PathBuf,
    pending: Option<Item>,
}

impl BusItems {
    fn next_item(&mut self, report: &mut ExportReport) -> Option<Item> {
        if let Some(p) = self.pending.take() {
            return Some(p);
        }
        loop {
            let rec = match self.reader.next()? {
                Ok(r) => r,
                Err(e) => {
                    report.skip(format!("{}: {e}", self.path.display()));
                    continue;
                }
            };
            let Some(frame) = report.frames_not_exported.usable(&rec, None) else {
                continue;
            };
            let f = &frame;
            let id = f.raw_id();
            let time_ns = rec.time.as_nanos().min(u64::MAX as u128) as u64;
            let name = f.standard_id().and_then(protocol::name_of).unwrap_or("?");
            let mut raw = Map::new();
            raw.insert("id".into(), json!(id));
            raw.insert("name".into(), json!(name));
            raw.insert("extended".into(), json!(f.is_extended()));
            raw.insert("dlc".into(), json!(f.dlc()));
            raw.insert("data".into(), json!(f.data()));
            raw.insert("interface".into(), json!(rec.channel));
            let decoded = match protocol::decode(f) {
                Ok(d) => {
                    let mut m = Map::new();
                    m.insert("counter".into(), json!(d.counter));
                    m.extend(signals(&d.message));
                    Item {
                        time_ns,
                        topic: format!("/can/{}", d.message.name()),
                        fields: m,
                    }
                }
                Err(e) => {
                    let mut m = Map::new();
                    m.insert("id".into(), json!(id));
                    m.insert("data".into(), json!(f.data()));
                    m.insert("error".into(), json!(e.to_string()));
                    Item {
                        time_ns,
                        topic: "/can/undecoded".into(),
                        fields: m,
                    }
                }
            };
            self.pending = Some(decoded);
            return Some(Item {
                time_ns,
                topic: "/can/frames".into(),
                fields: raw,
            });
        }
    }
}

/// The rows of a CSV log (truth.csv, flight_status.csv): numbers where they parse, text else.
struct CsvItems {
    lines: std::io::Lines<BufReader<File>>,
    header: Vec<String>,
    path: PathBuf,
    line_no: u64,
    topic: &'static str,
    offset_s: f64,
}

impl CsvItems {
    fn open(path: &Path, topic: &'static str, offset_s: f64) -> Result<Option<Self>, String> {
        let f = match File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot open {}: {e}", path.display())),
        };
        let mut lines = BufReader::new(f).lines();
        let header: Vec<String> = match lines.next() {
            Some(Ok(h)) => h.split(',').map(|c| c.trim().to_string()).collect(),
            Some(Err(e)) => return Err(format!("{}: {e}", path.display())),
            None => return Ok(None),
        };
        if !header.iter().any(|c| c == "t_s") {
            return Err(format!("{}: no t_s column in its header", path.display()));
        }
        Ok(Some(Self {
            lines,
            header,
            path: path.to_path_buf(),
            line_no: 1,
            topic,
            offset_s,
        }))
    }

    fn next_item(&mut self, report: &mut ExportReport) -> Option<Item> {
        loop {
            let line = match self.lines.next()? {
                Ok(l) => l,
                Err(e) => {
                    report.skip(format!("{}:{}: {e}", self.path.display(), self.line_no + 1));
                    return None;
                }
            };
            self.line_no += 1;
            if line.trim().is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != self.header.len() {
                report.skip(format!(
                    "{}:{}: {} fields, the header has {}",
                    self.path.display(),
                    self.line_no,
                    cells.len(),
                    self.header.len()
                ));
                continue;
            }
            let mut m = Map::new();
            let mut t = None;
            for (k, c) in self.header.iter().zip(cells) {
                let v = match c.trim().parse::<f64>() {
                    Ok(x) if k == "t_s" => {
                        t = Some(x);
                        json!(x)
                    }
                    // JSON has no NaN or infinity: such a value becomes null.
                    Ok(x) => serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number),
                    Err(_) => json!(c.trim()),
                };
                m.insert(k.clone(), v);
            }
            let Some(t) = t.filter(|t| t.is_finite()) else {
                report.skip(format!(
                    "{}:{}: t_s is not a number",
                    self.path.display(),
                    self.line_no
                ));
                continue;
            };
            return Some(Item {
                time_ns: ns(t + self.offset_s),
                topic: self.topic.to_string(),
                fields: m,
            });
        }
    }
}

/// bus.log's clock minus the simulated time: the first Sync's stamp minus its `time_s`.
fn clock_offset_s(bus_log: &Path, format: Format) -> Result<f64, String> {
    let f = match File::open(bus_log) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0.0),
        Err(e) => return Err(format!("cannot open {}: {e}", bus_log.display())),
    };
    // The first step's Sync is among the first frames; a bounded look.
    for rec in formats::Reader::new(format, BufReader::new(f))
        .take(10_000)
        .flatten()
    {
        let formats::Kind::Data(frame) = rec.kind else {
            continue;
        };
        if let Ok(protocol::Decoded {
            message: Message::Sync(s),
            ..
        }) = protocol::decode(&frame)
        {
            return Ok(rec.time.as_secs_f64() - s.time_s);
        }
    }
    Ok(0.0)
}

/// A JSON schema for messages shaped like `sample` (types from its values).
fn schema_of(title: &str, sample: &Map<String, Value>) -> Vec<u8> {
    fn ty(v: &Value) -> Value {
        match v {
            Value::Bool(_) => json!({"type": "boolean"}),
            Value::Number(n) if n.is_f64() => json!({"type": "number"}),
            Value::Number(_) => json!({"type": "integer"}),
            Value::String(_) => json!({"type": "string"}),
            Value::Array(a) => {
                json!({"type": "array", "items": a.first().map(ty).unwrap_or(json!({}))})
            }
            // A number that was not finite (null), or anything else: either.
            _ => json!({"type": ["number", "null"]}),
        }
    }
    let props: Map<String, Value> = sample.iter().map(|(k, v)| (k.clone(), ty(v))).collect();
    let s = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
    });
    s.to_string().into_bytes()
}

/// The bus logs a run folder may hold, in the order looked for: `bus.log` (candump), then
/// `bus.asc`, `bus.blf`, `bus.trc`, `bus.csv` (`hil run --bus-log-format`).
pub const BUS_LOGS: [(&str, Format); 5] = [
    ("bus.log", Format::Candump),
    ("bus.asc", Format::Asc),
    ("bus.blf", Format::Blf),
    ("bus.trc", Format::Trc),
    ("bus.csv", Format::Csv),
];

/// The bus log of run folder `dir`: the first of [`BUS_LOGS`] there (`bus.log` if none is).
pub fn bus_log_of(dir: &Path) -> (PathBuf, Format) {
    BUS_LOGS
        .iter()
        .map(|(n, f)| (dir.join(n), *f))
        .find(|(p, _)| p.exists())
        .unwrap_or_else(|| (dir.join("bus.log"), Format::Candump))
}

/// Writes the MCAP file of run folder `dir` (its `truth.csv`, bus log ([`bus_log_of`]) and
/// `flight_status.csv`, whichever exist) to `out`. On an error no file is left at `out`
/// (rather than one cut short).
pub fn export(dir: &Path, out: &Path) -> Result<ExportReport, String> {
    export_with(dir, bus_log_of(dir), out)
}

/// As [`export`], with the bus log and its format named.
pub fn export_with(
    dir: &Path,
    bus_log: (PathBuf, Format),
    out: &Path,
) -> Result<ExportReport, String> {
    // Written under a temporary name beside `out` and renamed into place when whole, so an
    // interrupted or failed export never leaves a half file under the real name.
    let name = out
        .file_name()
        .map_or("run.mcap".into(), |n| n.to_string_lossy().into_owned());
    let tmp = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let r = write_file(dir, &bus_log, &tmp).and_then(|rep| {
        std::fs::rename(&tmp, out)
            .map(|()| rep)
            .map_err(|e| format!("cannot rename {} to {}: {e}", tmp.display(), out.display()))
    });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// The attitude error, truth vs the flight software's estimate, of a run with the estimator
/// (`/estimator/attitude_error`, one message per truth row with an estimate at the same time):
/// joined here from truth.csv and flight_status.csv, because the estimate is not on the bus
/// and the plant never sees it. Empty for a run without the estimator.
fn attitude_error_items(dir: &Path, offset_s: f64, report: &mut ExportReport) -> Vec<Item> {
    let data = match plot::load_estimator(dir) {
        Ok(Some(d)) => d,
        Ok(None) => return Vec::new(),
        Err(e) => {
            report.skip(format!("the attitude error: {e}"));
            return Vec::new();
        }
    };
    data.attitude_error_deg
        .iter()
        .filter_map(|&(t, deg)| {
            let mut m = Map::new();
            m.insert("t_s".into(), json!(t));
            m.insert(
                "attitude_error_deg".into(),
                serde_json::Number::from_f64(deg)?.into(),
            );
            Some(Item {
                time_ns: ns(t + offset_s),
                topic: "/estimator/attitude_error".into(),
                fields: m,
            })
        })
        .collect()
}

// Long: the MCAP file's schema, channel and message writes in file order (a merge of four
// sorted sources).
fn write_file(dir: &Path, bus_log: &(PathBuf, Format), out: &Path) -> Result<ExportReport, String> {
    let (bus_path, format) = (bus_log.0.clone(), bus_log.1);
    let offset = clock_offset_s(&bus_path, format)?;
    let mut bus = match File::open(&bus_path) {
        Ok(f) => Some(BusItems {
            reader: formats::Reader::new(format, BufReader::new(f)),
            path: bus_path.clone(),
            pending: None,
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(format!("cannot open {}: {e}", bus_path.display())),
    };
    let mut truth = CsvItems::open(&dir.join("truth.csv"), "/truth", offset)?;
    let mut status = CsvItems::open(&dir.join("flight_status.csv"), "/flight_status", offset)?;
    if bus.is_none() && truth.is_none() && status.is_none() {
        return Err(format!(
            "{}: no bus.log, truth.csv or flight_status.csv: not a run folder",
            dir.display()
        ));
    }
    let file = File::create(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let werr = |e: mcap::McapError| format!("writing {}: {e}", out.display());
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(format!("hil {}", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(werr)?;
    let mut report = ExportReport::default();
    let mut errors = attitude_error_items(dir, offset, &mut report).into_iter();
    let mut channels: BTreeMap<String, (u16, u32)> = BTreeMap::new();
    // Sources, each in time order; the next message is the earliest of their heads.
    let mut heads: [Option<Item>; 4] = [None, None, None, None];
    let mut fill = |k: usize, heads: &mut [Option<Item>; 4], report: &mut ExportReport| {
        if heads[k].is_none() {
            heads[k] = match k {
                0 => bus.as_mut().and_then(|b| b.next_item(report)),
                1 => truth.as_mut().and_then(|t| t.next_item(report)),
                2 => status.as_mut().and_then(|s| s.next_item(report)),
                _ => errors.next(),
            };
        }
    };
    loop {
        for k in 0..4 {
            fill(k, &mut heads, &mut report);
        }
        let Some(k) = (0..4)
            .filter(|&k| heads[k].is_some())
            .min_by_key(|&k| heads[k].as_ref().map(|i| i.time_ns))
        else {
            break;
        };
        let Some(item) = heads[k].take() else { break };
        let (channel, seq) = match channels.get_mut(&item.topic) {
            Some(c) => c,
            None => {
                let title = item.topic.trim_start_matches('/').replace('/', ".");
                let schema = w
                    .add_schema(&title, "jsonschema", &schema_of(&title, &item.fields))
                    .map_err(werr)?;
                let id = w
                    .add_channel(schema, &item.topic, "json", &BTreeMap::new())
                    .map_err(werr)?;
                channels.entry(item.topic.clone()).or_insert((id, 0))
            }
        };
        let data = serde_json::to_vec(&item.fields).map_err(|e| e.to_string())?;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: *channel,
                sequence: *seq,
                log_time: item.time_ns,
                publish_time: item.time_ns,
            },
            &data,
        )
        .map_err(werr)?;
        *seq = seq.wrapping_add(1);
        *report.messages.entry(item.topic).or_insert(0) += 1;
    }
    w.finish().map_err(werr)?;
    w.into_inner()
        .flush()
        .map_err(|e| format!("writing {}: {e}", out.display()))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hil-mcap-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A run with the estimator gets the attitude error, truth vs estimate, at the truth
    /// rows that have an estimate at the same time (not where the filter did not run).
    #[test]
    fn the_attitude_error_is_joined_from_both_logs() {
        let d = folder("atterr");
        let h = 0.5_f64.to_radians(); // a 1 deg rotation about z
        std::fs::write(
            d.join("truth.csv"),
            format!(
                "t_s,qw,qx,qy,qz\n0,1,0,0,0\n1,1,0,0,0\n2,{},0,0,{}\n",
                h.cos(),
                h.sin()
            ),
        )
        .unwrap();
        std::fs::write(
            d.join("flight_status.csv"),
            "t_s,est_running,bias_x_deg_s,bias_y_deg_s,bias_z_deg_s,est_qw,est_qx,est_qy,est_qz\n\
             0,0,0,0,0,1,0,0,0\n1,1,0,0,0,1,0,0,0\n2,1,0,0,0,1,0,0,0\n",
        )
        .unwrap();
        let out = d.join("run.mcap");
        let r = export(&d, &out).unwrap();
        assert_eq!(r.messages["/estimator/attitude_error"], 2, "{r:?}");
        let bytes = std::fs::read(&out).unwrap();
        let errs: Vec<Value> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == "/estimator/attitude_error")
            .map(|m| serde_json::from_slice(&m.data).unwrap())
            .collect();
        assert_eq!(errs[0]["t_s"], 1.0);
        assert!(errs[0]["attitude_error_deg"].as_f64().unwrap().abs() < 1e-6);
        assert!((errs[1]["attitude_error_deg"].as_f64().unwrap() - 1.0).abs() < 1e-9);
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Unreadable lines are skipped and counted; a frame that does not decode goes to
    /// `/can/undecoded` with the error; the rest is written in time order.
    #[test]
    fn bad_lines_are_counted_and_bad_frames_kept_undecoded() {
        let d = folder("bad");
        let sync = protocol::encode_bytes(
            &Message::Sync(protocol::Sync {
                tick: 0,
                time_s: 0.0,
                gyro_follows: true,
                mag_follows: true,
                last: false,
            }),
            0,
        )
        .unwrap();
        let hex: String = sync.iter().map(|b| format!("{b:02X}")).collect();
        let mut bad = sync;
        bad[0] ^= 0xFF; // the CRC
        let bad_hex: String = bad.iter().map(|b| format!("{b:02X}")).collect();
        std::fs::write(
            d.join("bus.log"),
            format!(
                "(100.000000) vcan0 020#{hex}\nnot a candump line\n(100.100000) vcan0 020#{bad_hex}\n"
            ),
        )
        .unwrap();
        std::fs::write(
            d.join("truth.csv"),
            "t_s,wx_rad_s\n0,0.1\n0.05,0.2,9\nx,1\n0.1,0.3\n",
        )
        .unwrap();
        let out = d.join("run.mcap");
        let r = export(&d, &out).unwrap();
        assert_eq!(r.skipped, 3, "{r:?}");
        assert!(
            r.skipped_examples.iter().any(|e| e.contains("truth.csv:3")),
            "{r:?}"
        );
        assert_eq!(r.messages["/can/frames"], 2);
        assert_eq!(r.messages["/can/Sync"], 1);
        assert_eq!(r.messages["/can/undecoded"], 1);
        assert_eq!(r.messages["/truth"], 2);
        let bytes = std::fs::read(&out).unwrap();
        let msgs: Vec<(String, u64, Value)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let v: Value = serde_json::from_slice(&m.data).unwrap();
                (m.channel.topic.clone(), m.log_time, v)
            })
            .collect();
        assert_eq!(msgs.len(), 6);
        assert!(msgs.windows(2).all(|w| w[0].1 <= w[1].1), "time order");
        // The first Sync (t = 0 at 100 s) puts the truth rows on bus.log's clock.
        let truth: Vec<_> = msgs.iter().filter(|m| m.0 == "/truth").collect();
        assert_eq!(truth[0].1, 100_000_000_000);
        assert_eq!(truth[1].1, 100_100_000_000);
        assert_eq!(truth[1].2["wx_rad_s"], 0.3);
        let und = msgs.iter().find(|m| m.0 == "/can/undecoded").unwrap();
        assert!(
            und.2["error"]
                .as_str()
                .unwrap()
                .to_lowercase()
                .contains("crc"),
            "{}",
            und.2
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_folder_without_logs_is_an_error_and_leaves_no_file() {
        let d = folder("empty");
        let out = d.join("run.mcap");
        let e = export(&d, &out).unwrap_err();
        assert!(e.contains("not a run folder"), "{e}");
        assert!(!out.exists());
        std::fs::write(d.join("truth.csv"), "a,b\n1,2\n").unwrap();
        let e = export(&d, &out).unwrap_err();
        assert!(e.contains("t_s"), "{e}");
        assert!(!out.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
