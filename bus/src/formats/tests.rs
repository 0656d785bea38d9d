//! Each format's reader on hand-written files of its tools' layouts, each writer read back,
//! and the edges: CAN FD lines, error frames, two channels, a BLF object across two
//! containers, malformed and over-long lines, BLF sizes over their caps.

use super::*;
use std::io::Cursor;

fn data(id: u32, ext: bool, d: &[u8]) -> Kind {
    frame(id, ext, false, d.len(), d).unwrap()
}

fn rec(t_us: u64, ch: &str, kind: Kind) -> Record {
    Record {
        time: Duration::from_micros(t_us),
        channel: ch.into(),
        kind,
    }
}

/// Some records of every kind, two channels, at Unix times of today.
fn sample() -> Vec<Record> {
    let t0 = 1_797_568_454_123_000;
    vec![
        rec(t0, "1", data(0x020, false, &[1, 2, 3, 4, 5, 6, 7, 8])),
        rec(t0 + 1_234, "1", data(0x1ABC_DEF0, true, &[0xFF])),
        rec(t0 + 2_000, "2", data(0x7FF, false, &[])),
        rec(
            t0 + 100_000_001,
            "1",
            frame(0x55, false, true, 3, &[]).unwrap(),
        ),
        rec(t0 + 100_500_000, "1", Kind::Error),
        rec(
            t0 + 250_000_000,
            "2",
            Kind::Fd {
                id: 0x123,
                extended: false,
                data: (0..12).collect(),
            },
        ),
    ]
}

fn write(format: Format, recs: &[Record]) -> (Vec<u8>, Vec<usize>) {
    let mut w = Writer::new(format, Cursor::new(Vec::new()));
    let mut refused = Vec::new();
    for (i, r) in recs.iter().enumerate() {
        match w.write(r) {
            Ok(()) => {}
            Err(WriteError::Unsupported { .. }) => refused.push(i),
            Err(e) => panic!("{e}"),
        }
    }
    (w.finish().unwrap().into_inner(), refused)
}

#[test]
fn every_writer_is_read_back_to_the_microsecond() {
    let recs = sample();
    // What each format cannot hold: candump (as written here) no error or FD frames, TRC
    // no error frames, BLF (as written here) and CSV no FD frames.
    let expect_refused: [(Format, &[usize]); 5] = [
        (Format::Candump, &[4, 5]),
        (Format::Asc, &[]),
        (Format::Blf, &[5]),
        (Format::Trc, &[4]),
        (Format::Csv, &[5]),
    ];
    for (format, refused_want) in expect_refused {
        let (bytes, refused) = write(format, &recs);
        assert_eq!(refused, refused_want, "{format}");
        let (got, errors, base) = read_all(format, &bytes[..]);
        assert!(errors.is_empty(), "{format}: {errors:?}");
        assert!(base.absolute, "{format}: {base:?}");
        let want: Vec<&Record> = recs
            .iter()
            .enumerate()
            .filter(|(i, _)| !refused.contains(i))
            .map(|(_, r)| r)
            .collect();
        assert_eq!(got.len(), want.len(), "{format}: {got:?}");
        for (g, w) in got.iter().zip(want) {
            let dt = g.time.as_secs_f64() - w.time.as_secs_f64();
            assert!(dt.abs() < 1.5e-6, "{format}: {g:?} vs {w:?}");
            assert_eq!(g.kind, w.kind, "{format}");
            // CSV has no channel column; candump names interfaces.
            let ch = match format {
                Format::Csv => "1".to_string(),
                Format::Candump => format!("vcan{}", w.channel.parse::<u32>().unwrap() - 1),
                _ => w.channel.clone(),
            };
            assert_eq!(g.channel, ch, "{format}");
        }
    }
}

const ASC: &str = "date Fri Dec 18 04:34:14.123 am 2026
base hex  timestamps absolute
internal events logged
// version 9.0.0
Begin Triggerblock Fri Dec 18 04:34:14.123 am 2026
   0.000000 Start of measurement
   0.001000 1  20              Rx   d 8 00 11 22 33 44 55 66 77  Length = 0 BitCount = 0 ID = 32
   0.002000 2  1ABCDEFx        Tx   d 1 FF
   0.003000 1  ErrorFrame
   0.004000 CANFD   1 Rx      123  SomeName                 1 0 9 12 00 01 02 03 04 05 06 07 08 09 0A 0B        0    0     3000        0        0        0        0        0
   0.005000 1  55              Rx   r 3
   0.006000 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%
End TriggerBlock
";

#[test]
fn asc_as_canoe_writes_it() {
    let (got, errors, base) = read_all(Format::Asc, ASC.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    let start = Duration::new(1_797_568_454, 123_000_000);
    assert_eq!(base.start, Some(start));
    assert!(base.source.contains("Begin Triggerblock"), "{base:?}");
    assert_eq!(got.len(), 5);
    assert_eq!(
        got[0],
        Record {
            time: start + Duration::from_millis(1),
            channel: "1".into(),
            kind: data(0x20, false, &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77])
        }
    );
    assert_eq!(got[1].kind, data(0x1ABCDEF, true, &[0xFF]));
    assert_eq!(got[1].channel, "2");
    assert_eq!(got[2].kind, Kind::Error);
    assert_eq!(
        got[3].kind,
        Kind::Fd {
            id: 0x123,
            extended: false,
            data: (0..12).collect()
        }
    );
    assert!(matches!(got[4].kind, Kind::Remote(_)));
    let mut r = Reader::new(Format::Asc, ASC.as_bytes());
    r.by_ref().for_each(drop);
    assert_eq!(r.events(), 2, "Start of measurement, Statistic");
    // Two channels: picking channel 1 counts channel 2's frame; FD, remote, error by kind.
    let mut skip = Skipped::default();
    let used = got.iter().filter_map(|r| skip.usable(r, Some("1"))).count();
    assert_eq!(used, 1);
    assert_eq!(
        skip,
        Skipped {
            fd: 1,
            remote: 1,
            error: 1,
            other_channel: 1
        }
    );
    assert_eq!(
        skip.describe(),
        "CAN FD 1, remote 1, error 1, other channel 1"
    );
}

#[test]
fn asc_relative_and_decimal() {
    let text =
        "base dec timestamps relative\n 1.000000 1  32 Rx d 2 10 255\n 0.500000 1  32 Rx d 0\n";
    let (got, errors, base) = read_all(Format::Asc, text.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    assert!(!base.absolute && base.start.is_none());
    assert_eq!(got[0].kind, data(0x20, false, &[10, 255]));
    assert_eq!(got[1].time, Duration::from_millis(1500));
}

#[test]
fn malformed_lines_name_their_line_and_reason() {
    let cases: [(Format, &str, u64, &str); 8] = [
        (Format::Asc, "base hex timestamps absolute\n 0.1 1 20 Rx d 8 00 11\n", 2, "fewer data bytes than the DLC"),
        (Format::Asc, "\n\n 0.1 1 800 Rx d 0\n", 3, "bad identifier"),
        (Format::Asc, "Begin Triggerblock Fri Foo 99\n", 1, "bad Begin Triggerblock date"),
        (Format::Trc, ";$FILEVERSION=2.1\n;$STARTTIME=46009.19\n      1      1.000 DT  1      0020 Rx -  8    00 11\n", 3, "fewer data bytes than the DLC"),
        (Format::Trc, ";$FILEVERSION=1.1\n     1)  x  Rx  0300  8  00\n", 2, "bad time offset"),
        (Format::Csv, "timestamp,arbitration_id,extended,remote,error,dlc,data\n1.0,0x20,0,0,0,1,!!!!\n", 2, "data not base64"),
        (Format::Csv, "time,id\n", 1, "not python-can's CSV header"),
        (Format::Candump, "(1.000000) vcan0 020#0\n", 1, "bad data bytes"),
    ];
    for (format, text, line_want, what_want) in cases {
        let (_, errors, _) = read_all(format, text.as_bytes());
        match errors.first() {
            Some(ReadError::Parse(ParseError::Malformed { line, what, .. })) => {
                assert_eq!((*line, *what), (line_want, what_want), "{format}: {text:?}");
            }
            other => panic!("{format}: {text:?}: {other:?}"),
        }
    }
    // A last line cut short is a truncated file.
    let (_, errors, _) = read_all(Format::Asc, " 0.1 1 20 Rx d 8 00".as_bytes());
    assert_eq!(errors, vec![ReadError::Truncated { line: 1 }]);
}

#[test]
fn over_long_lines_end_every_text_format() {
    for format in [Format::Candump, Format::Asc, Format::Trc, Format::Csv] {
        let zero = std::io::BufReader::new(std::fs::File::open("/dev/zero").unwrap());
        let got: Vec<_> = Reader::new(format, zero).collect();
        assert_eq!(got.len(), 1, "{format}");
        let msg = got[0].as_ref().unwrap_err().to_string();
        assert!(msg.contains("longer than 4096 bytes"), "{format}: {msg}");
    }
}

const TRC11: &str = ";$FILEVERSION=1.1
;$STARTTIME=46374.1904412384
;
;   Message Number
;   |         Time Offset (ms)
;---+--   ----+----  --+--  ----+---  +  -+ -- -- -- -- -- -- --
     1)      1059.9  Rx         0300  8  00 01 02 03 04 05 06 07
     2)      1060.3  Warng  FFFFFFFF  4  00 00 00 04  BUSHEAVY
     3)      1061.0  Tx     1ABCDEF0  1  FF
     4)      1062.0  Rx         0100  2  RTR
";

#[test]
fn trc_1_1() {
    let (got, errors, base) = read_all(Format::Trc, TRC11.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    let start = base.start.unwrap();
    assert_eq!(time::iso(start)[..19], *"2026-12-18 04:34:14");
    assert_eq!(got.len(), 4);
    assert_eq!(got[0].kind, data(0x300, false, &[0, 1, 2, 3, 4, 5, 6, 7]));
    assert!((got[0].time.as_secs_f64() - start.as_secs_f64() - 1.0599).abs() < 1e-6);
    assert_eq!(got[1].kind, Kind::Error);
    assert_eq!(got[2].kind, data(0x1ABC_DEF0, true, &[0xFF]));
    assert!(matches!(got[3].kind, Kind::Remote(_)));
}

#[test]
fn trc_2_0_and_2_1() {
    let v20 = ";$FILEVERSION=2.0\n;$STARTTIME=46009.5\n      1      1059.900 DT     0300 Rx 2    00 01\n      2      1060.000 ST          Rx    00 00 00 08\n";
    let (got, errors, _) = read_all(Format::Trc, v20.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].kind, data(0x300, false, &[0, 1]));
    let v21 = ";$FILEVERSION=2.1\n;$STARTTIME=46009.5\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n      1      1.000 DT  2      0020 Rx -  1    AA\n      2      2.000 FD  1      0123 Rx -  12   00 01 02 03 04 05 06 07 08 09 0A 0B\n      3      3.000 ER  1      Rx    04 00 08 00 00\n      4      4.000 RR  1  1ABCDEF Rx -  2\n";
    let (got, errors, _) = read_all(Format::Trc, v21.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(got.len(), 4);
    assert_eq!(
        (got[0].channel.as_str(), &got[0].kind),
        ("2", &data(0x20, false, &[0xAA]))
    );
    assert_eq!(
        got[1].kind,
        Kind::Fd {
            id: 0x123,
            extended: false,
            data: (0..12).collect()
        }
    );
    assert_eq!(got[2].kind, Kind::Error);
    // python-can writes 29-bit ids with 7 digits: more than 4 digits is extended.
    assert_eq!(got[3].kind, frame(0x1ABCDEF, true, true, 2, &[]).unwrap());
}

#[test]
fn csv_as_python_can_writes_it() {
    let text = "timestamp,arbitration_id,extended,remote,error,dlc,data\n1797568454.123456,0x20,0,0,0,8,AAECAwQFBgc=\n1797568454.2,0x1abcdef,1,0,0,0,\n1797568454.3,0x0,0,0,1,0,\n";
    let (got, errors, _) = read_all(Format::Csv, text.as_bytes());
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(got[0].time, Duration::new(1_797_568_454, 123_456_000));
    assert_eq!(got[0].kind, data(0x20, false, &[0, 1, 2, 3, 4, 5, 6, 7]));
    assert_eq!(got[1].kind, data(0x1ABCDEF, true, &[]));
    assert_eq!(got[2].kind, Kind::Error);
}

/// A BLF file of `containers`, each a run of raw inner-object bytes.
fn blf_file(containers: &[&[u8]], unc_claim: Option<u32>) -> Vec<u8> {
    let mut f = vec![0u8; 144];
    f[..4].copy_from_slice(b"LOGG");
    f[4..8].copy_from_slice(&144u32.to_le_bytes());
    for c in containers {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut z, c).unwrap();
        let packed = z.finish().unwrap();
        let size = 32 + packed.len() as u32;
        f.extend_from_slice(b"LOBJ");
        f.extend_from_slice(&16u16.to_le_bytes());
        f.extend_from_slice(&1u16.to_le_bytes());
        f.extend_from_slice(&size.to_le_bytes());
        f.extend_from_slice(&10u32.to_le_bytes());
        f.extend_from_slice(&2u16.to_le_bytes());
        f.extend_from_slice(&[0; 6]);
        f.extend_from_slice(&unc_claim.unwrap_or(c.len() as u32).to_le_bytes());
        f.extend_from_slice(&[0; 4]);
        f.extend_from_slice(&packed);
        f.extend(std::iter::repeat_n(0, size as usize % 4));
    }
    f
}

fn can_message(ty: u32, ch: u16, id: u32, data: &[u8], ns: u64) -> Vec<u8> {
    let mut o = Vec::new();
    o.extend_from_slice(b"LOBJ");
    o.extend_from_slice(&32u16.to_le_bytes());
    o.extend_from_slice(&1u16.to_le_bytes());
    let body = if ty == 86 { 24 } else { 16 };
    o.extend_from_slice(&(32 + body as u32).to_le_bytes());
    o.extend_from_slice(&ty.to_le_bytes());
    o.extend_from_slice(&2u32.to_le_bytes());
    o.extend_from_slice(&[0; 4]);
    o.extend_from_slice(&ns.to_le_bytes());
    o.extend_from_slice(&ch.to_le_bytes());
    o.push(0);
    o.push(data.len() as u8);
    o.extend_from_slice(&id.to_le_bytes());
    let mut d = [0u8; 8];
    d[..data.len()].copy_from_slice(data);
    o.extend_from_slice(&d);
    o.resize(32 + body, 0);
    o
}

#[test]
fn blf_frame_straddling_two_containers() {
    let a = can_message(1, 1, 0x20, &[1, 2], 1_000);
    let b = can_message(86, 2, 0x8000_0123, &[3], 2_000);
    let mut all = a.clone();
    all.extend_from_slice(&b);
    // Cut in the middle of the second object's header, then of its data.
    for cut in [a.len() + 10, a.len() + 40] {
        let f = blf_file(&[&all[..cut], &all[cut..]], None);
        let (got, errors, base) = read_all(Format::Blf, &f[..]);
        assert!(errors.is_empty(), "{errors:?}");
        assert!(!base.absolute, "a zero SYSTEMTIME is no start");
        assert_eq!(got.len(), 2);
        assert_eq!(got[0], rec(1, "1", data(0x20, false, &[1, 2])));
        assert_eq!(got[1].kind, data(0x123, true, &[3]));
        assert_eq!(
            (got[1].time, got[1].channel.as_str()),
            (Duration::from_nanos(2_000), "2")
        );
    }
    // The writer splits at 128 KiB: 3000 frames of 48 bytes straddle a container boundary.
    let recs: Vec<Record> = (0..3000u64)
        .map(|i| {
            rec(
                1_797_568_454_000_000 + i * 100,
                "1",
                data(0x30, false, &(i as u32).to_le_bytes()),
            )
        })
        .collect();
    let (bytes, refused) = write(Format::Blf, &recs);
    assert!(refused.is_empty());
    let containers = bytes.windows(4).filter(|w| *w == b"LOBJ").count();
    assert_eq!(
        containers, 2,
        "two containers (inner objects are compressed)"
    );
    let (got, errors, _) = read_all(Format::Blf, &bytes[..]);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(got, recs);
}

#[test]
fn blf_sizes_over_their_caps_are_refused_unallocated() {
    let a = can_message(1, 1, 0x20, &[1, 2], 1_000);
    let f = blf_file(&[&a], Some(u32::MAX));
    let (_, errors, _) = read_all(Format::Blf, &f[..]);
    assert!(
        matches!(&errors[..], [ReadError::Io { message, .. }] if message.contains("container of 4294967295 bytes")),
        "{errors:?}"
    );
    // An outer object claiming 4 GiB.
    let mut f = blf_file(&[], None);
    f.extend_from_slice(b"LOBJ\x10\0\x01\0\xff\xff\xff\xff\x0a\0\0\0");
    let (_, errors, _) = read_all(Format::Blf, &f[..]);
    assert!(
        matches!(&errors[..], [ReadError::Io { message, .. }] if message.contains("outside")),
        "{errors:?}"
    );
    // An inner object claiming more than its container and the file: a cut object.
    let mut bad = a.clone();
    bad[8..12].copy_from_slice(&4000u32.to_le_bytes());
    let f = blf_file(&[&bad], None);
    let (got, errors, _) = read_all(Format::Blf, &f[..]);
    assert!(got.is_empty());
    assert_eq!(errors, vec![ReadError::Truncated { line: 2 }]);
    // Not a BLF file at all.
    let (_, errors, _) = read_all(Format::Blf, &b"(1.0) vcan0 020#00\n"[..]);
    assert!(
        matches!(&errors[..], [ReadError::Io { message, .. }] if message.contains("LOGG")),
        "{errors:?}"
    );
}

#[test]
fn formats_from_names_and_extensions() {
    assert_eq!(
        Format::from_path(Path::new("out/bus.log")),
        Ok(Format::Candump)
    );
    assert_eq!(Format::from_path(Path::new("a.BLF")), Ok(Format::Blf));
    assert!(Format::from_path(Path::new("a.txt"))
        .unwrap_err()
        .contains("--format"));
    for f in Format::ALL {
        assert_eq!(Format::from_name(f.name()), Ok(f));
    }
    assert_eq!(channel_number("vcan0"), 1);
    assert_eq!(channel_number("3"), 3);
    assert_eq!(channel_number("can"), 1);
}

/// What the fuzz targets found (fuzz/src/lib.rs `check_log_reader`): a BLF file ending inside
/// a header that claims more bytes than it has panicked on a slice; TRC offsets of a log whose
/// records jump from 0 to Unix times (13-digit milliseconds) were written but refused on
/// reading. Each input now reads without a panic, and what is read writes and reads back.
#[test]
fn fuzz_findings_read_and_round_trip() {
    let cases: [(Format, &[u8]); 2] = [
        (
            Format::Blf,
            include_bytes!("testdata/fuzz-blf-short-header.blf"),
        ),
        (
            Format::Trc,
            include_bytes!("testdata/fuzz-trc-far-offsets.trc"),
        ),
    ];
    for (format, input) in cases {
        let (records, _, _) = read_all(format, input);
        let mut w = Writer::new(format, Cursor::new(Vec::new()));
        let mut written = 0;
        for r in &records {
            match w.write(r) {
                Ok(()) => written += 1,
                Err(WriteError::Unsupported { .. }) => {}
                Err(e) => panic!("{format}: writing to memory failed: {e}"),
            }
        }
        let bytes = w.finish().unwrap().into_inner();
        let (back, errors, _) = read_all(format, &bytes[..]);
        assert!(errors.is_empty(), "{format}: {errors:?}");
        assert_eq!(back.len(), written, "{format}");
    }
    // The short header is an error naming it, not a panic.
    let (_, errors, _) = read_all(
        Format::Blf,
        &include_bytes!("testdata/fuzz-blf-short-header.blf")[..],
    );
    assert!(!errors.is_empty());
}
