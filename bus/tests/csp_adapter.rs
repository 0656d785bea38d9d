//! `bus::csp::CspBus`: native messages across the virtual bus as CSP packets, for
//! both CFP versions; the port plan (`PortMap`: default, legacy, text form, validation); what the wire carries; the E2E checker still applying through CSP;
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
        let port = bus::csp::PortMap::default()
            .by_id(protocol::id::GYRO)
            .unwrap()
            .port;
        let id = protocol::csp::CspId {
            prio: 2,
            src: 2,
            dst: 1,
            dport: port,
            sport: port,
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
                // and its heartbeat to all, on the default plan's port
                ports: "plant_heartbeat=14:broadcast".parse().unwrap(),
                ..CspConfig::plant(Version::V1)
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
        ..CspConfig::plant(Version::V2)
    };
    assert!(CspBus::new(VirtualBus::new().connect(), same).is_err());
    let broadcast = CspConfig {
        version: Version::V1,
        local: 31,
        peer: 1,
        ..CspConfig::flight(Version::V1)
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
/// to flight, prio 2), a DipoleCommand (flight to plant, prio 1) and a Sync (plant, prio 1),
/// payload 11 22 .. 88, each the node's first packet; on the default plan (ports 10, 8, 9, all
/// to the peer) and on the legacy plan given explicitly (ports 18, 16, 17, the Sync broadcast).
/// The legacy frames are those the section had when libcsp's vectors were made; the default
/// plan's were derived from the section's bit layout by a separate script (scripts/vm-tests/
/// t10_libcsp.sh also has libcsp itself send them).
#[test]
fn protocol_md_worked_examples() {
    use bus::csp::{CspAddrs, PortMap};
    let payload = [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88];
    type Case = (u16, bool, Version, [&'static str; 2]);
    let default: [Case; 6] = [
        (
            protocol::id::GYRO,
            true,
            Version::V1,
            ["02080400#84128A0000081122", "020C0000#334455667788"],
        ),
        (
            protocol::id::GYRO,
            true,
            Version::V2,
            ["10002102#0008A28011223344", "10002105#55667788"],
        ),
        (
            protocol::id::DIPOLE_COMMAND,
            false,
            Version::V1,
            ["01100400#4222080000081122", "01140000#334455667788"],
        ),
        (
            protocol::id::DIPOLE_COMMAND,
            false,
            Version::V2,
            ["08004082#0004820011223344", "08004085#55667788"],
        ),
        (
            protocol::id::SYNC,
            true,
            Version::V1,
            ["02080400#4412490000081122", "020C0000#334455667788"],
        ),
        (
            protocol::id::SYNC,
            true,
            Version::V2,
            ["08002102#0008924011223344", "08002105#55667788"],
        ),
    ];
    let legacy: [Case; 6] = [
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
    let md = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../protocol/PROTOCOL.md"
    ))
    .unwrap();
    for (ports, cases) in [(PortMap::default(), default), (PortMap::legacy(), legacy)] {
        let addrs = CspAddrs {
            ports,
            ..CspAddrs::default()
        };
        for (id, from_plant, version, want) in cases {
            rt().block_on(async {
                let bus = VirtualBus::new();
                let cfg = if from_plant {
                    addrs.plant(version)
                } else {
                    addrs.flight(version)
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
                        "{id:03X} {version:?} {ports}"
                    );
                    assert!(md.contains(&format!("`{w}`")), "PROTOCOL.md lacks `{w}`");
                }
                assert!(wire.try_recv().is_none());
            });
        }
    }
}

/// The port plan: the default delivers on a stock libcsp (ports 8..=15, to the peer), the
/// legacy plan is the old one, the text form round-trips, and bad plans are refused with a
/// message naming the item.
#[test]
fn port_maps_parse_print_and_validate() {
    use bus::csp::{PortMap, Route, Side, LEGACY_PORTS, PORTS};
    let d = PortMap::default();
    assert!(d
        .entries()
        .iter()
        .all(|e| (8..=15).contains(&e.port) && e.route == Route::Peer));
    assert_eq!(
        d.to_string(),
        "dipole=8,sync=9,gyro=10,mag=11,flight_status=12,mpc_status=13,plant_heartbeat=14,flight_heartbeat=15"
    );
    assert_eq!(PortMap::legacy().entries(), LEGACY_PORTS);
    let legacy = PortMap::legacy().to_string();
    assert_eq!(
        legacy,
        "dipole=16,sync=17:broadcast,gyro=18,mag=19,flight_status=20:broadcast,mpc_status=21:broadcast,plant_heartbeat=22:broadcast,flight_heartbeat=23:broadcast"
    );
    for m in [d, PortMap::legacy()] {
        assert_eq!(m.to_string().parse::<PortMap>(), Ok(m));
    }
    assert_eq!("legacy".parse::<PortMap>(), Ok(PortMap::legacy()));
    assert_eq!("default".parse::<PortMap>(), Ok(d));
    let m: PortMap = "sync=9:broadcast, mag=40".parse().unwrap();
    assert_eq!(m.by_id(protocol::id::SYNC).unwrap().route, Route::Broadcast);
    assert_eq!(m.by_id(protocol::id::MAG).unwrap().port, 40);
    assert_eq!(m.by_id(protocol::id::GYRO), Some(PORTS[2]));
    // The two directions may share a port: each side decodes the other's message.
    let shared: PortMap = "dipole=9".parse().unwrap();
    assert_eq!(
        shared.received(Side::Plant, 9).unwrap().id,
        protocol::id::SYNC
    );
    assert_eq!(
        shared.received(Side::Flight, 9).unwrap().id,
        protocol::id::DIPOLE_COMMAND
    );
    for (bad, says) in [
        ("gyro=9", "sync and gyro are both on port 9"),
        ("mag=64", "mag=64: a CSP port is 0..=63"),
        ("mag=300", "'mag=300': port '300'"),
        ("spin=3", "unknown message 'spin'"),
        ("sync", "'sync': expected name=PORT"),
        ("sync=9:everyone", "route 'everyone'"),
        ("gyro=12,legacy", "'legacy': expected"),
    ] {
        let e = bad.parse::<PortMap>().unwrap_err();
        assert!(e.contains(says), "{bad}: {e}");
    }
}

/// With the default plan nothing is broadcast: a node of a third address hears nothing of a
/// run, while with a message set to broadcast it does.
#[test]
fn the_default_plan_sends_everything_point_to_point() {
    use bus::csp::CspAddrs;
    for version in [Version::V1, Version::V2] {
        rt().block_on(async {
            let bus = VirtualBus::new();
            let mut plant = CspBus::new(bus.connect(), CspConfig::plant(version)).unwrap();
            let third = CspAddrs {
                plant: 2,
                flight: 7,
                ..CspAddrs::default()
            };
            let mut other = CspBus::new(bus.connect(), third.flight(version)).unwrap();
            let mut wire = bus.connect();
            for f in natives() {
                plant.send(&f).await.unwrap();
            }
            assert_eq!(
                other.recv_timeout(Duration::from_millis(20)).await.unwrap(),
                None
            );
            assert_eq!(other.stats().packets_received, 0);
            let mut n = 0;
            while let Some(w) = wire.try_recv() {
                let dst = match version {
                    Version::V1 => (w.raw_id() >> 19) & 0x1F,
                    Version::V2 => (w.raw_id() >> 13) & 0x3FFF,
                };
                assert_eq!(dst, 1, "{version:?}: {w:?} not to the flight node");
                n += 1;
            }
            assert_eq!(n, natives().len() * cfp::frame_count(version, 8));
            let bc = CspAddrs {
                ports: "sync=9:broadcast".parse().unwrap(),
                ..CspAddrs::default()
            };
            let mut plant = CspBus::new(bus.connect(), bc.plant(version)).unwrap();
            plant.send(&natives()[1]).await.unwrap();
            assert_eq!(other.recv().await.unwrap(), natives()[1]);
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
        ..CspAddrs::default()
    };
    assert!(CspSniffer::new(Version::V2, same).is_err());
}

/// The libcsp board example (docs/examples/libcsp_obc/bdot_obc.c) and the VM test's Python
/// board (scripts/vm-tests/relay_bdot.py) use the default plan's ports and this protocol
/// version: they are built and run only in the VM, so a change of the plan must fail here.
#[test]
fn the_libcsp_examples_follow_the_default_plan() {
    use bus::csp::PortMap;
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let read = |rel: &str| {
        let p = format!("{root}/{rel}");
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
    };
    let c = read("docs/examples/libcsp_obc/bdot_obc.c");
    let define = |name: &str| -> u8 {
        let key = format!("#define {name} ");
        let line = c
            .lines()
            .find(|l| l.starts_with(&key))
            .unwrap_or_else(|| panic!("bdot_obc.c: no {key}"));
        line[key.len()..].trim().parse().unwrap()
    };
    let py = read("scripts/vm-tests/relay_bdot.py");
    let py_line = py
        .lines()
        .find(|l| l.starts_with("P_DIPOLE, "))
        .expect("relay_bdot.py: no port line");
    let py_ports: Vec<u8> = py_line
        .split('=')
        .nth(1)
        .unwrap()
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let d = PortMap::default();
    let port = |id| d.by_id(id).unwrap().port;
    use protocol::id;
    let want = [
        ("PORT_DIPOLE", id::DIPOLE_COMMAND),
        ("PORT_SYNC", id::SYNC),
        ("PORT_GYRO", id::GYRO),
        ("PORT_MAG", id::MAG),
        ("PORT_FLIGHT_STATUS", id::FLIGHT_STATUS),
        ("PORT_PLANT_HEARTBEAT", id::PLANT_HEARTBEAT),
        ("PORT_FLIGHT_HEARTBEAT", id::FLIGHT_HEARTBEAT),
    ];
    for (k, (name, id)) in want.iter().enumerate() {
        assert_eq!(define(name), port(*id), "bdot_obc.c {name}");
        assert_eq!(
            py_ports[k],
            port(*id),
            "relay_bdot.py, item {k} of {py_line:?}"
        );
    }
    assert_eq!(
        define("PROTOCOL_VERSION"),
        protocol::PROTOCOL_VERSION,
        "bdot_obc.c"
    );
    let v = format!("\nPROTOCOL_VERSION = {}\n", protocol::PROTOCOL_VERSION);
    assert!(py.contains(&v), "relay_bdot.py: no line {v:?}");
}
