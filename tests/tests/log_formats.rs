//! `hil replay` and `hil mcap` of a recorded run's bus.log written in every format of
//! `bus::formats`: the same report as of the candump original, the frames a replay cannot use
//! counted by kind, the time base named, and `--timing original` following it.
use bus::formats::{self, Format, Kind, Record};
use flight::ControllerChoice;
use hil::replay::{replay, ReplayOptions, ReplayReport, Target, Timing};
use hil::run::{run_in_process, RunOptions};
use std::path::{Path, PathBuf};

fn record(tag: &str, minutes: f64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hil-formats-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(ControllerChoice::Bdot);
    o.scenario.sim.duration_s = minutes * 60.0;
    o.out_dir = Some(dir.clone());
    run_in_process(&o).expect("closed-loop run");
    dir
}

fn records(log: &Path) -> Vec<Record> {
    let f = std::io::BufReader::new(std::fs::File::open(log).unwrap());
    let (recs, errors, _) = formats::read_all(Format::Candump, f);
    assert!(errors.is_empty());
    recs
}

fn write(path: &Path, format: Format, recs: &[Record]) {
    let mut w = formats::Writer::new(format, std::fs::File::create(path).unwrap());
    for r in recs {
        w.write(r).unwrap();
    }
    w.finish().unwrap();
}

/// The fields that must not depend on the log's format.
fn key(r: &ReplayReport) -> String {
    format!(
        "steps {} compared {} identical {} matched {} mismatched {} late {} missing {} played {} not played {} undecodable {}/{} issues {:?} pass {}",
        r.steps, r.compared, r.identical, r.matched, r.mismatched, r.late, r.missing,
        r.frames_played, r.records_not_played, r.undecodable_played, r.undecodable_logged,
        r.issue_counts, r.pass
    )
}

#[test]
fn every_format_replays_as_the_candump_original() {
    let dir = record("all", 1.0);
    let log = dir.join("bus.log");
    let recs = records(&log);
    let original = replay(&log, &ReplayOptions::new(Target::Direct)).unwrap();
    assert!(
        original.pass && original.compared >= 590,
        "{}",
        original.table()
    );
    assert_eq!(original.format, "candump");
    for f in [Format::Asc, Format::Blf, Format::Trc, Format::Csv] {
        let path = dir.join(format!("bus.{}", f.name()));
        write(&path, f, &recs);
        let r = replay(&path, &ReplayOptions::new(Target::Direct)).unwrap();
        assert_eq!(key(&r), key(&original), "{f}\n{}", r.table());
        assert_eq!(r.format, f.name());
        assert_eq!(r.skipped.total(), 0);
        // The run's epoch is 2025-01-01: the files that record a start name it.
        if f != Format::Csv {
            assert!(
                r.time_base.starts_with("relative to 2025-01-01 00:00:00"),
                "{f}: {}",
                r.time_base
            );
        }
        // --timing original follows the stamps: 2 s of the log at 5x take >= 0.4 s.
        let mut o = ReplayOptions::new(Target::Virtual);
        o.timing = Timing::Original { speed: 5.0 };
        o.to_s = 2.0;
        let r = replay(&path, &o).unwrap();
        assert!(r.pass && r.steps == 20, "{f}\n{}", r.table());
        assert!(r.wall_time_s >= 0.38, "{f}: {} s", r.wall_time_s);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn frames_a_replay_cannot_use_are_counted_by_kind() {
    let dir = record("kinds", 0.5);
    let recs = records(&dir.join("bus.log"));
    let original = replay(&dir.join("bus.log"), &ReplayOptions::new(Target::Direct)).unwrap();
    // Channel 1 as recorded, plus on channel 2 a copy of every sync with other bytes, and
    // CAN FD and error frames on channel 1.
    let mut mixed = Vec::new();
    let (mut fd, mut err, mut other) = (0, 0, 0);
    for r in &recs {
        let mut r1 = r.clone();
        r1.channel = "1".into();
        mixed.push(r1);
        if let Kind::Data(f) = &r.kind {
            if embedded_can::Frame::id(f)
                == embedded_can::Id::Standard(embedded_can::StandardId::new(0x020).unwrap())
            {
                let mut r2 = r.clone();
                r2.channel = "2".into();
                r2.kind = formats::frame_kind(0x020, false, &[0xAA; 8]).unwrap();
                mixed.push(r2);
                other += 1;
                mixed.push(Record {
                    time: r.time,
                    channel: "1".into(),
                    kind: Kind::Error,
                });
                err += 1;
                mixed.push(Record {
                    time: r.time,
                    channel: "1".into(),
                    kind: Kind::Fd {
                        id: 0x020,
                        extended: false,
                        data: vec![0; 12],
                    },
                });
                fd += 1;
            }
        }
    }
    let path = dir.join("mixed.asc");
    write(&path, Format::Asc, &mixed);
    let mut o = ReplayOptions::new(Target::Direct);
    o.channel = Some("1".into());
    let r = replay(&path, &o).unwrap();
    assert_eq!(key(&r), key(&original), "{}", r.table());
    assert_eq!(
        (
            r.skipped.fd,
            r.skipped.error,
            r.skipped.other_channel,
            r.skipped.remote
        ),
        (fd, err, other, 0)
    );
    assert!(
        r.table().contains(&format!(
            "not played       CAN FD {fd}, remote 0, error {err}, other channel {other}"
        )),
        "{}",
        r.table()
    );
    // Without --channel the copies are played (and, their CRC wrong, counted as undecodable).
    let r = replay(&path, &ReplayOptions::new(Target::Direct)).unwrap();
    assert_eq!(r.skipped.other_channel, 0);
    assert_eq!(
        r.undecodable_played,
        original.undecodable_played + other,
        "{}",
        r.table()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mcap_reads_a_blf_bus_log() {
    let dir = record("mcap", 0.5);
    let recs = records(&dir.join("bus.log"));
    let expect = hil::mcap_export::export(&dir, &dir.join("a.mcap")).unwrap();
    write(&dir.join("bus.blf"), Format::Blf, &recs);
    std::fs::remove_file(dir.join("bus.log")).unwrap();
    let got = hil::mcap_export::export(&dir, &dir.join("b.mcap")).unwrap();
    assert_eq!(got.messages, expect.messages);
    assert_eq!(got.messages["/can/frames"], recs.len() as u64);
    let _ = std::fs::remove_dir_all(&dir);
}
