//! One protocol version everywhere: the code's `PROTOCOL_VERSION`, the DBC's `VERSION` string,
//! the last entry of PROTOCOL.md's changelog, the golden-vector script's constant, and what a
//! heartbeat carries on the bus (its `ProtocolVersion` signal where the DBC says it is).

use protocol::*;

fn read(rel: &str) -> String {
    let path = format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The number after `prefix` on the first line that starts with it.
fn number_after(text: &str, prefix: &str, file: &str) -> u8 {
    let line = text
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("{file}: no line starting with {prefix:?}"));
    let digits: String = line[prefix.len()..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("{file}: no number in {line:?}"))
}

#[test]
fn dbc_changelog_vectors_and_code_name_the_same_version() {
    let dbc = read("qli_adcs.dbc");
    assert_eq!(
        number_after(&dbc, "VERSION \"qli-adcs-hil ", "qli_adcs.dbc"),
        PROTOCOL_VERSION,
        "the DBC's VERSION"
    );
    let py = read("../scripts/golden_vectors.py");
    assert_eq!(
        number_after(&py, "PROTOCOL_VERSION = ", "scripts/golden_vectors.py"),
        PROTOCOL_VERSION,
        "golden_vectors.py"
    );
    // The changelog: entries 1, 2, ... in order, each saying what it breaks, the last one ours.
    let md = read("PROTOCOL.md");
    let log = md
        .split_once("\n## Versions and changelog\n")
        .expect("PROTOCOL.md: no '## Versions and changelog' section")
        .1;
    let log = log.split("\n## ").next().unwrap();
    let entries: Vec<&str> = log.split("\n### Version ").skip(1).collect();
    assert!(
        !entries.is_empty(),
        "PROTOCOL.md: the changelog has no entries"
    );
    for (k, e) in entries.iter().enumerate() {
        let n = number_after(e, "", "PROTOCOL.md changelog");
        assert_eq!(
            n as usize,
            k + 1,
            "PROTOCOL.md changelog: entry {k} is version {n}"
        );
        assert!(
            e.contains("Compatibility:"),
            "PROTOCOL.md changelog: version {n} does not say its compatibility"
        );
    }
    assert_eq!(
        entries.len(),
        PROTOCOL_VERSION as usize,
        "PROTOCOL.md's last changelog entry"
    );
}

#[test]
fn heartbeats_put_the_version_where_the_dbc_says() {
    let dbc = read("qli_adcs.dbc");
    for (msg, id) in [
        ("PlantHeartbeat", id::PLANT_HEARTBEAT),
        ("FlightHeartbeat", id::FLIGHT_HEARTBEAT),
    ] {
        let block = dbc
            .split(&format!(" {msg}: 8 "))
            .nth(1)
            .unwrap_or_else(|| panic!("qli_adcs.dbc: no {msg}"));
        let block = block.split("\n\n").next().unwrap();
        assert!(
            block.contains(" SG_ Rejected : 32|12@1+ "),
            "{msg}: {block}"
        );
        assert!(
            block.contains(" SG_ ProtocolVersion : 44|4@1+ "),
            "{msg}: {block}"
        );
        let hb = Heartbeat {
            state: NodeState::Running,
            faults: 0,
            rejected: 0x0ABC,
            tick: 0,
            version: PROTOCOL_VERSION,
        };
        let m = if id == id::PLANT_HEARTBEAT {
            Message::PlantHeartbeat(PlantHeartbeat(hb))
        } else {
            Message::FlightHeartbeat(FlightHeartbeat(hb))
        };
        let b = encode_bytes(&m, 0).unwrap();
        // Little-endian bits 32..=43 the count, 44..=47 the version.
        let word = u16::from_le_bytes([b[4], b[5]]);
        assert_eq!(word & 0x0FFF, 0x0ABC, "{msg}");
        assert_eq!(word >> 12, u16::from(PROTOCOL_VERSION), "{msg}");
    }
}
