//! `protocol::csp` against libcsp's own output: every vector of
//! `tests/data/csp/cfp_v1.json` and `cfp_v2.json` (libcsp commit 19b7394f, see
//! `tests/data/csp/PROVENANCE.md`).
//!
//! * Transmit: every vector's frames bit for bit (id, DLC, data), its CRC-32 trailer, the
//!   packet counter it takes (none on loopback or a refused CRC), then the same frames fed back
//!   into a fresh receiver give what libcsp delivered and counted.
//! * Receive: every scenario, event by event: libcsp's return code for each frame, the packets
//!   delivered (with the CRC-32 verify result), the counters and the buffers left pending.
//!
//! CFP v1 receive is checked against the `*_7b6190b8_reverted` results, libcsp's *intended*
//! behaviour; at the pinned commit libcsp itself loses every multi-frame v1 packet (upstream
//! issue libcsp#708). For v2 both result sets are identical and both are checked.

use protocol::csp::{crc32, CspId, Packet, Reassembler, Transmit, Transmitter, Version};
use serde_json::Value;

/// libcsp's default buffer pool (`CSP_BUFFER_COUNT`) in the build that made the vectors.
const POOL: usize = 15;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/data/csp/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn u(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("field {key} missing or not a number in {v}"))
}

fn hex(s: &str) -> Vec<u8> {
    assert!(s.len().is_multiple_of(2), "odd hex {s}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn version_of(doc: &Value) -> Version {
    match u(&doc["config"], "csp_version") {
        1 => Version::V1,
        2 => Version::V2,
        v => panic!("csp_version {v}"),
    }
}

/// A frame of the JSON: (id, data), with the DLC checked against the data.
fn frame(f: &Value) -> (u32, Vec<u8>) {
    let id = u32::from_str_radix(f["id"].as_str().unwrap(), 16).unwrap();
    let data = hex(f["data"].as_str().unwrap());
    if let Some(dlc) = f.get("dlc") {
        assert_eq!(dlc.as_u64().unwrap() as usize, data.len(), "dlc of {f}");
    }
    (id, data)
}

/// A delivered packet of the JSON against ours, CRC-32 verify result included.
fn check_delivered(want: &Value, got: &Packet, version: Version, ctx: &str) {
    let id = got.id;
    let fields = [
        ("prio", u64::from(id.prio)),
        ("src", u64::from(id.src)),
        ("dst", u64::from(id.dst)),
        ("sport", u64::from(id.sport)),
        ("dport", u64::from(id.dport)),
        ("flags", u64::from(id.flags)),
        ("length", got.len() as u64),
    ];
    for (k, v) in fields {
        assert_eq!(u(want, k), v, "{ctx}: delivered {k}");
    }
    assert_eq!(
        hex(want["data_hex"].as_str().unwrap()),
        got.payload(),
        "{ctx}: delivered data"
    );
    if let Some(result) = want.get("crc32_verify_result") {
        let mut p = *got;
        let ours = match crc32::verify(&mut p, version) {
            Ok(()) => 0,
            Err(_) => -102, // CSP_ERR_CRC32
        };
        assert_eq!(result.as_i64().unwrap(), ours, "{ctx}: crc32 verify");
        assert_eq!(
            u(want, "length_after_crc32_strip") as usize,
            p.len(),
            "{ctx}: length after CRC strip"
        );
    }
}

/// What one document's checks covered.
#[derive(Default, Debug)]
struct Tally {
    tx_vectors: usize,
    tx_frames: usize,
    roundtrips: usize,
    rx_cases: usize,
    rx_frames: usize,
}

fn check_tx(doc: &Value, roundtrip_key: &str, tally: &mut Tally) {
    let version = version_of(doc);
    for v in doc["tx_vectors"].as_array().unwrap() {
        let name = v["name"].as_str().unwrap();
        assert_eq!(u(v, "version"), if version == Version::V1 { 1 } else { 2 });
        let opts: Vec<&str> = v["send_opts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o.as_str().unwrap())
            .collect();
        let crc = opts.contains(&"CSP_O_CRC32");
        let flags = u(v, "flags") as u8;
        let id = CspId {
            prio: u(v, "prio") as u8,
            src: u(v, "src") as u16,
            dst: u(v, "dst") as u16,
            dport: u(v, "dport") as u8,
            sport: u(v, "sport") as u8,
            // `flags` is the header at send time, CRC flag included: the CRC step must set it.
            flags: if crc {
                flags & !protocol::csp::FLAG_CRC32
            } else {
                flags
            },
        };
        let payload = hex(v["payload_hex"].as_str().unwrap());
        assert_eq!(payload.len() as u64, u(v, "payload_len"), "{name}");
        let mut packet = Packet::new(id, &payload).unwrap();
        let want_frames = v["frames"].as_array().unwrap();
        let tx_ok = v["tx_ok"].as_bool().unwrap();
        let before = u(v, "cfp_packet_counter_before") as u32;
        let mut tx = Transmitter::new(version, u(v, "iface_addr") as u16);
        tx.set_counter(before);
        tally.tx_vectors += 1;

        if crc {
            match crc32::append(&mut packet) {
                Ok(()) => {
                    assert!(tx_ok, "{name}: libcsp refused, we appended");
                    assert_eq!(packet.id.flags, flags, "{name}: CRC flag");
                    let wire = hex(v["wire_payload_hex"].as_str().unwrap());
                    assert_eq!(packet.payload(), &wire[..], "{name}: wire payload");
                    let trailer = hex(v["crc32_appended_hex"].as_str().unwrap());
                    assert_eq!(&packet.payload()[payload.len()..], &trailer[..], "{name}");
                }
                Err(_) => {
                    // libcsp: tx_error +1, no frame, counter untouched.
                    assert!(!tx_ok && want_frames.is_empty(), "{name}: we refused");
                    assert_eq!(u(v, "iface_tx_error"), 1, "{name}");
                    continue;
                }
            }
        }
        assert!(
            tx_ok,
            "{name}: libcsp failed a send we have no reason to fail"
        );
        let ours = match tx.send(&packet, None).unwrap() {
            Transmit::Loopback => {
                let looped = v["looped_back_locally"].as_array().unwrap();
                assert!(want_frames.is_empty(), "{name}: libcsp sent frames");
                assert_eq!(looped.len(), 1, "{name}");
                check_delivered(&looped[0], &packet, version, name);
                assert_eq!(tx.counter(), before, "{name}: loopback takes no counter");
                continue;
            }
            Transmit::Frames(f) => f.collect::<Vec<_>>(),
        };
        assert_eq!(tx.counter(), before.wrapping_add(1), "{name}: counter");
        assert_eq!(ours.len(), want_frames.len(), "{name}: frame count");
        assert_eq!(
            ours.len(),
            protocol::csp::cfp::frame_count(version, packet.len()),
            "{name}: frame_count()"
        );
        for (k, (o, w)) in ours.iter().zip(want_frames).enumerate() {
            let (id, data) = frame(w);
            assert_eq!(o.id, id, "{name}: frame {k} id {:08X} vs {id:08X}", o.id);
            assert_eq!(o.data(), &data[..], "{name}: frame {k} data");
        }
        tally.tx_frames += ours.len();

        // The same frames into a fresh receiver.
        let rt = &v[roundtrip_key];
        let mut rx = Reassembler::<POOL>::new(version, u(rt, "receiver_iface_addr") as u16);
        let mut delivered = Vec::new();
        for f in &ours {
            if let Ok(Some(p)) = rx.receive(0, f.id, f.data()) {
                delivered.push(*p);
            }
        }
        let want = rt["delivered"].as_array().unwrap();
        assert_eq!(delivered.len(), want.len(), "{name}: roundtrip deliveries");
        for (w, g) in want.iter().zip(&delivered) {
            check_delivered(w, g, version, name);
        }
        assert_eq!(
            u(rt, "rx_error"),
            u64::from(rx.counters().rx_error),
            "{name}"
        );
        assert_eq!(u(rt, "frame"), u64::from(rx.counters().frame), "{name}");
        assert_eq!(
            u(rt, "pending_reassembly_buffers"),
            rx.pending() as u64,
            "{name}: pending"
        );
        tally.roundtrips += 1;
    }
}

fn check_rx(doc: &Value, cases_key: &str, tally: &mut Tally) {
    let version = version_of(doc);
    for case in doc[cases_key].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let mut rx = Reassembler::<POOL>::new(version, u(case, "iface_addr") as u16);
        let mut now: u32 = 0;
        let mut delivered = Vec::new();
        for (k, e) in case["events"].as_array().unwrap().iter().enumerate() {
            if let Some(ms) = e.get("advance_ms") {
                now = now.wrapping_add(ms.as_u64().unwrap() as u32);
                continue;
            }
            let (id, data) = frame(&e["frame"]);
            let ret = match rx.receive(now, id, &data) {
                Ok(Some(p)) => {
                    delivered.push(*p);
                    0
                }
                Ok(None) => 0,
                Err(r) => r.libcsp_return(version),
            };
            let want = e["csp_can_rx_return"].as_i64().unwrap();
            assert_eq!(ret, want as i32, "{name}: event {k} return code");
            tally.rx_frames += 1;
        }
        let want = case["delivered"].as_array().unwrap();
        assert_eq!(delivered.len(), want.len(), "{name}: deliveries");
        for (w, g) in want.iter().zip(&delivered) {
            check_delivered(w, g, version, name);
        }
        let c = &case["counters_after"];
        let ours = rx.counters();
        assert_eq!(
            u(c, "rx_error"),
            u64::from(ours.rx_error),
            "{name}: rx_error"
        );
        assert_eq!(u(c, "frame"), u64::from(ours.frame), "{name}: frame");
        assert_eq!(u(c, "drop"), 0, "{name}: drop (CFP never drops)");
        assert_eq!(
            u(c, "csp_dbg_can_errno_last"),
            u64::from(ours.last_errno.code()),
            "{name}: errno"
        );
        assert_eq!(ours.evicted + ours.not_cfp, 0, "{name}");
        assert_eq!(
            u(case, "pending_reassembly_buffers_after"),
            rx.pending() as u64,
            "{name}: pending"
        );
        tally.rx_cases += 1;
    }
}

/// Vector counts the vectors' README states, so a truncated file fails here.
const V1_TX: usize = 180;
const V1_TX_FRAMES: usize = 1638;
const V1_RX: usize = 37;
const V2_TX: usize = 236;
const V2_TX_FRAMES: usize = 2159;
const V2_RX: usize = 40;

fn len(doc: &Value, key: &str) -> usize {
    doc[key].as_array().unwrap().len()
}

#[test]
fn cfp_v1_every_vector_intended_behaviour() {
    let doc = load("cfp_v1.json");
    assert_eq!(version_of(&doc), Version::V1);
    let mut t = Tally::default();
    check_tx(&doc, "rx_roundtrip_7b6190b8_reverted", &mut t);
    check_rx(&doc, "rx_cases_7b6190b8_reverted", &mut t);
    eprintln!("cfp_v1.json: checked {t:?}");
    assert_eq!(t.tx_vectors, len(&doc, "tx_vectors"));
    assert_eq!(t.tx_vectors, V1_TX);
    assert_eq!(t.tx_frames, V1_TX_FRAMES);
    // Every vector with frames was fed back in (2 have none: a refused CRC, a loopback).
    assert_eq!(t.roundtrips, V1_TX - 2);
    assert_eq!(t.rx_cases, len(&doc, "rx_cases_7b6190b8_reverted"));
    assert_eq!(t.rx_cases, V1_RX);
}

#[test]
fn cfp_v2_every_vector_both_result_sets() {
    let doc = load("cfp_v2.json");
    assert_eq!(version_of(&doc), Version::V2);
    assert_eq!(
        doc["rx_cases"], doc["rx_cases_7b6190b8_reverted"],
        "v2 is not affected by the v1 bug: both sets must agree"
    );
    for (rt, cases) in [
        ("rx_roundtrip", "rx_cases"),
        (
            "rx_roundtrip_7b6190b8_reverted",
            "rx_cases_7b6190b8_reverted",
        ),
    ] {
        let mut t = Tally::default();
        check_tx(&doc, rt, &mut t);
        check_rx(&doc, cases, &mut t);
        eprintln!("cfp_v2.json ({cases}): checked {t:?}");
        assert_eq!(t.tx_vectors, len(&doc, "tx_vectors"));
        assert_eq!(t.tx_vectors, V2_TX);
        assert_eq!(t.tx_frames, V2_TX_FRAMES);
        assert_eq!(t.roundtrips, V2_TX - 2);
        assert_eq!(t.rx_cases, len(&doc, cases));
        assert_eq!(t.rx_cases, V2_RX);
    }
}

/// The pinned v1 results (libcsp's bug) differ from ours only by losing packets: every packet
/// pinned libcsp delivers, we deliver too, and every case we fail to deliver fails there too.
#[test]
fn cfp_v1_pinned_bug_only_loses_multi_frame_packets() {
    let doc = load("cfp_v1.json");
    let pinned = doc["rx_cases"].as_array().unwrap();
    let intended = doc["rx_cases_7b6190b8_reverted"].as_array().unwrap();
    assert_eq!(pinned.len(), intended.len());
    let mut differ = 0;
    for (p, i) in pinned.iter().zip(intended) {
        assert_eq!(p["name"], i["name"]);
        let (pd, id) = (
            p["delivered"].as_array().unwrap(),
            i["delivered"].as_array().unwrap(),
        );
        for d in pd {
            assert!(id.contains(d), "{}: pinned delivers more", p["name"]);
            assert!(
                u(d, "length") <= 2,
                "{}: pinned delivered a long packet",
                p["name"]
            );
        }
        differ += usize::from(pd != id);
    }
    eprintln!(
        "cfp_v1.json: {differ} of {} receive cases differ pinned vs intended",
        pinned.len()
    );
    assert!(
        differ > 0,
        "the pinned bug should be visible in the vectors"
    );
}
