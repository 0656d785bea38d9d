//! `bus::csp::CspBus` (issue 19): native messages across the virtual bus as CSP packets, for
//! both CFP versions; what the wire carries; the E2E checker still applying through CSP;
//! native traffic on the same bus ignored; and 29-bit candump logs (libcsp's own, from
//! `protocol/tests/data/csp/raw/`) read and written back unchanged.

use bus::candump::{self, Reader};
use bus::csp::{CspBus, CspConfig, Transport, PORTS};
use bus::virtual_bus::VirtualBus;
use bus::{CanBus, CanFrame};
use embedded_can::Frame;
use protocol::csp::{cfp, Version};
use protocol::{decode, DecodeError};
use std::time::Duration;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// One native frame of every protocol id, patterned bytes with the right E2E CRC-8.
fn natives() -> Vec<CanFrame> {
    PORTS
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mut d = [0u8; 8];
            for (i, b) in d.iter_mut().enumerate() {
                *b = (k * 31 + i * 7) as u8;
            }
            d[0] = protocol::e2e::crc(m.id, &d);
            CanFrame::standard(m.id, &d).unwrap()
        })
        .collect()
}

#[test]
fn every_message_crosses_as_csp_and_arrives_unchanged() {
    for version in [Version::V1, Version::V2] {
        rt().block_on(async {
            let bus = VirtualBus::new();
            let mut plant = CspBus::new(bus.connect(), CspConfig::plant(version)).unwrap();
            let mut flight = CspBus::new(bus.connect(), CspConfig::flight(version)).unwrap();
            let mut wire = bus.connect();
            for f in natives() {
                plant.send(&f).await.unwrap();
                let got = flight.recv_timeout(Duration::from_secs(1)).await.unwrap();
                assert_eq!(got, Some(f), "{version:?}");
                // The wire: only 29-bit CFP frames, as many as CFP needs for 8 bytes.
                let n = cfp::frame_count(version, 8);
                for _ in 0..n {
                    let w = wire.try_recv().expect("a CFP frame on the wire");
                    assert!(w.is_extended(), "{w:?}");
                }
                assert!(wire.try_recv().is_none(), "{version:?}: extra frames");
            }
            let sent = plant.stats();
            assert_eq!(sent.packets_sent, natives().len() as u64);
            assert_eq!(flight.stats().packets_received, natives().len() as u64);
            assert_eq!(flight.stats().packets_rejected, 0);
            // And back the other way.
            let f = natives()[0];
            flight.send(&f).await.unwrap();
            assert_eq!(plant.recv().await.unwrap(), f);
        });
    }
}

#[test]
fn the_e2e_checker_still_applies_inside_csp() {
    rt().block_on(async {
        let bus = VirtualBus::new();
        let mut raw = bus.connect();
        let mut flight = CspBus::new(bus.connect(), CspConfig::flight(Version::V2)).unwrap();
        // The plant's Gyro frame as CSP, one payload bit flipped on the wire: CFP has no
        // checksum, so it reassembles, and the native CRC-8 inside catches it.
        let native = natives()[2];
        assert_eq!(native.standard_id(), Some(protocol::id::GYRO));
        assert!(decode(&native).is_ok());
        let mut tx = protocol::csp::Transmitter::new(Version::V2, 2);
        let id = protocol::csp::CspId {
            prio: 2,
            src: 2,
            dst: 1,
            dport: 18,
            sport: 18,
            flags: 0,
        };
        let p = protocol::csp::Packet::new(id, native.data()).unwrap();
        let protocol::csp::Transmit::Frames(frames) = tx.send(&p, None).unwrap() else {
            panic!()
        };
        for (k, f) in frames.enumerate() {
            let mut can: CanFrame = f.to_frame().unwrap();
            if k == 1 {
                can = can.with_bit_flipped(3);
            }
            raw.send(&can).await.unwrap();
        }
        let got = flight.recv().await.unwrap();
        assert_eq!(got.standard_id(), native.standard_id());
        assert_ne!(got, native);
        assert!(
            matches!(decode(&got), Err(DecodeError::Crc { .. })),
            "{got:?}"
        );
    });
}

#[test]
fn native_frames_on_the_bus_are_ignored_and_foreign_packets_refused() {
    rt().block_on(async {
        let bus = VirtualBus::new();
        let mut raw = bus.connect();
        let mut flight = CspBus::new(bus.connect(), CspConfig::flight(Version::V1)).unwrap();
        let mut other = CspBus::new(
            bus.connect(),
            CspConfig {
                version: Version::V1,
                local: 5,
                peer: 9, // Gyro goes to node 9, not to the flight node (1)
            },
        )
        .unwrap();
        raw.send(&natives()[0]).await.unwrap(); // a native 11-bit frame
        other.send(&natives()[2]).await.unwrap(); // Gyro to node 9
        assert_eq!(
            flight
                .recv_timeout(Duration::from_millis(50))
                .await
                .unwrap(),
            None
        );
        assert_eq!(flight.stats().native_ignored, 1);
        assert_eq!(flight.stats().packets_rejected, 1);
        assert_eq!(flight.stats().packets_received, 0);
        // A heartbeat is broadcast: node 5's reaches the flight node.
        let hb = natives()[6];
        assert_eq!(hb.standard_id(), Some(protocol::id::PLANT_HEARTBEAT));
        other.send(&hb).await.unwrap();
        assert_eq!(flight.recv().await.unwrap(), hb);
    });
}

#[test]
fn bad_settings_are_refused_and_transports_parse() {
    let same = CspConfig {
        version: Version::V2,
        local: 3,
        peer: 3,
    };
    assert!(CspBus::new(VirtualBus::new().connect(), same).is_err());
    let broadcast = CspConfig {
        version: Version::V1,
        local: 31,
        peer: 1,
    };
    assert!(broadcast.validate().unwrap_err().contains("broadcast"));
    assert_eq!("csp1".parse::<Transport>(), Ok(Transport::Csp(Version::V1)));
    assert_eq!("csp2".parse::<Transport>(), Ok(Transport::Csp(Version::V2)));
    assert_eq!("native".parse::<Transport>(), Ok(Transport::Native));
    assert!("csp3".parse::<Transport>().is_err());
    assert_eq!(Transport::Csp(Version::V2).to_string(), "csp2");
}

/// libcsp's transmit logs (`candump -L` lines, 29-bit ids) read as extended frames, and the
/// writer gives each frame back as the same `IIIIIIII#DATA` text (libcsp's harness pads the
/// seconds to 10 digits, candump does not, so only the time's value is compared).
#[test]
fn libcsp_candump_logs_round_trip_with_29_bit_ids() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../protocol/tests/data/csp/raw"
    );
    let mut total = 0;
    for name in [
        "v1_tx_tx.candump",
        "v2_tx_tx.candump",
        "v1_rxsrc_tx.candump",
        "v2_rxsrc_tx.candump",
    ] {
        let path = format!("{dir}/{name}");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let records: Vec<_> = Reader::new(text.as_bytes())
            .map(|r| r.unwrap_or_else(|e| panic!("{name}: {e}")))
            .collect();
        assert_eq!(records.len(), text.lines().count(), "{name}");
        let mut out = Vec::new();
        let mut w = candump::Writer::new(&mut out, "vcan0");
        for rec in &records {
            assert!(rec.frame.is_extended(), "{name}: {:?}", rec.frame);
            w.write(rec.time, &rec.frame).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let out = String::from_utf8(out).unwrap();
        for ((line, back), rec) in text.lines().zip(out.lines()).zip(&records) {
            let frame_text = |l: &str| l.split_whitespace().nth(2).unwrap().to_string();
            assert_eq!(frame_text(line), frame_text(back), "{name}");
            assert_eq!(frame_text(back).split('#').next().unwrap().len(), 8);
            let again = candump::parse_line(back, 0).unwrap();
            assert_eq!((again.time, again.frame), (rec.time, rec.frame), "{name}");
        }
        total += records.len();
    }
    // At least the README's transmit frames (1,638 + 2,159), plus the receive sources.
    assert!(total > 1638 + 2159, "{total}");
}

/// The worked examples of protocol/PROTOCOL.md's CSP section, frame for frame: a Gyro (plant
/// to flight, prio 2, port 18), a DipoleCommand (flight to plant, prio 1, port 16) and a Sync
/// (plant to broadcast, prio 1, port 17), payload 11 22 .. 88, each the node's first packet.
#[test]
fn protocol_md_worked_examples() {
    let payload = [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88];
    let cases: [(u16, bool, Version, [&str; 2]); 6] = [
        (
            protocol::id::GYRO,
            true,
            Version::V1,
            ["02080400#8414920000081122", "020C0000#334455667788"],
        ),
        (
            protocol::id::GYRO,
            true,
            Version::V2,
            ["10002102#0009248011223344", "10002105#55667788"],
        ),
        (
            protocol::id::DIPOLE_COMMAND,
            false,
            Version::V1,
            ["01100400#4224100000081122", "01140000#334455667788"],
        ),
        (
            protocol::id::DIPOLE_COMMAND,
            false,
            Version::V2,
            ["08004082#0005040011223344", "08004085#55667788"],
        ),
        (
            protocol::id::SYNC,
            true,
            Version::V1,
            ["02F80400#45F4510000081122", "02FC0000#334455667788"],
        ),
        (
            protocol::id::SYNC,
            true,
            Version::V2,
            ["0FFFE102#0009144011223344", "0FFFE105#55667788"],
        ),
    ];
    for (id, from_plant, version, want) in cases {
        rt().block_on(async {
            let bus = VirtualBus::new();
            let cfg = if from_plant {
                CspConfig::plant(version)
            } else {
                CspConfig::flight(version)
            };
            let mut node = CspBus::new(bus.connect(), cfg).unwrap();
            let mut wire = bus.connect();
            node.send(&CanFrame::standard(id, &payload).unwrap())
                .await
                .unwrap();
            for w in want {
                let f = wire.try_recv().unwrap();
                let hex: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
                assert_eq!(
                    format!("{:08X}#{hex}", f.raw_id()),
                    w,
                    "{id:03X} {version:?}"
                );
            }
            assert!(wire.try_recv().is_none());
        });
    }
}

/// Faults on the CFP frames (lost, repeated, late, cut short): whole messages go missing, but
/// nothing wrong gets through unnoticed: every frame handed up is one that was sent, or fails
/// the native E2E check (a cut frame arrives short). The losses are counted.
#[test]
fn wire_faults_lose_messages_but_never_pass_a_wrong_one() {
    use bus::faults::{FaultSpec, FaultyBus};
    for version in [Version::V1, Version::V2] {
        rt().block_on(async {
            let bus = VirtualBus::new();
            let spec = FaultSpec {
                drop: 0.05,
                duplicate: 0.05,
                truncate: 0.05,
                delay: 0.05,
                delay_frames: 3,
                seed: 7,
                ..FaultSpec::default()
            };
            let faulty = FaultyBus::new(bus.connect(), spec);
            let mut plant = CspBus::new(faulty, CspConfig::plant(version)).unwrap();
            let mut flight = CspBus::new(bus.connect(), CspConfig::flight(version)).unwrap();
            let sent: Vec<CanFrame> = natives().into_iter().cycle().take(800).collect();
            for f in &sent {
                plant.send(f).await.unwrap();
            }
            let (mut good, mut bad) = (0, 0);
            while let Some(f) = flight
                .recv_timeout(Duration::from_millis(20))
                .await
                .unwrap()
            {
                if sent.contains(&f) {
                    good += 1;
                } else {
                    assert!(
                        decode(&f).is_err(),
                        "{version:?}: a wrong frame passed: {f:?}"
                    );
                    bad += 1;
                }
            }
            let rx = flight.rx_counters();
            eprintln!("{version:?}: {good} good, {bad} caught by E2E, of 800; {rx:?}");
            assert!(good > 500 && good < 800, "{version:?}: {good}");
            assert!(rx.frame > 0, "{version:?}: losses not counted");
        });
    }
}

#[test]
fn a_sniffer_decodes_both_directions_once_each() {
    use bus::csp::{CspAddrs, CspSniffer};
    for version in [Version::V1, Version::V2] {
        rt().block_on(async {
            let bus = VirtualBus::new();
            let mut plant = CspBus::new(bus.connect(), CspConfig::plant(version)).unwrap();
            let mut flight = CspBus::new(bus.connect(), CspConfig::flight(version)).unwrap();
            let mut wire = bus.connect();
            let mut sniffer = CspSniffer::new(version, CspAddrs::default()).unwrap();
            // Every message kind from each side (peer-addressed and broadcast alike), with a
            // native frame the CSP side must ignore in between.
            let mut sent = Vec::new();
            for f in natives() {
                plant.send(&f).await.unwrap();
                flight.send(&f).await.unwrap();
                sent.extend([f, f]);
            }
            wire.send(&natives()[0]).await.unwrap();
            let mut got = Vec::new();
            let mut t = 0u32;
            while let Some(w) = wire.try_recv() {
                t += 1;
                got.extend(sniffer.take(t, &w).into_iter().flatten());
            }
            assert_eq!(got, sent, "{version:?}: each packet decoded once, in order");
            assert_eq!(sniffer.packets, sent.len() as u64);
            assert_eq!(sniffer.packets_rejected, 0);
        });
    }
}

#[test]
fn a_sniffer_refuses_clashing_addresses() {
    use bus::csp::{CspAddrs, CspSniffer};
    let same = CspAddrs {
        plant: 3,
        flight: 3,
    };
    assert!(CspSniffer::new(Version::V2, same).is_err());
}
