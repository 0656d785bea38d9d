//! Golden vectors: exact bytes for known values, derived independently by
//! `scripts/golden_vectors.py` (its own bitwise CRC, its own reading of PROTOCOL.md).
use protocol::*;

/// Parses "030#0011..." (candump's compact form) into id and bytes.
fn hex_frame(s: &str) -> (u16, Vec<u8>) {
    let (id, data) = s.split_once('#').unwrap();
    let bytes = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
        .collect();
    (u16::from_str_radix(id, 16).unwrap(), bytes)
}

fn check(msg: Message, counter: u8, golden: &str) {
    let (id, bytes) = hex_frame(golden);
    let f: CanFrame = encode(&msg, counter).unwrap();
    assert_eq!(msg.id(), id, "{golden}");
    assert_eq!(f.data(), &bytes[..], "encode {golden}");
    let d = decode_raw(id, &bytes).unwrap();
    assert_eq!(d.counter, counter);
    // Decoding the golden bytes gives the message back to within one LSB (exact for the flags).
    assert_eq!(
        encode_bytes(&d.message, d.counter).unwrap().to_vec(),
        bytes,
        "re-encode {golden}"
    );
}

use embedded_can::Frame;

#[test]
fn gyro() {
    let g = Gyro {
        rate_rad_s: [0.1, -0.1, 0.0],
        saturated: [false; 3],
        fresh: true,
    };
    check(Message::Gyro(g), 5, "030#3F85310BCFF40000");
}

#[test]
fn mag() {
    let m = Mag {
        field_t: [20_000e-9, -35_000e-9, 41_000e-9],
        saturated: [false; 3],
        fresh: true,
    };
    check(Message::Mag(m), 0, "031#5A801027A4BB1450");
}

#[test]
fn dipole() {
    let c = DipoleCommand {
        tick: 0x1234,
        m_x_am2: 7.25,
        enable: true,
        saturated: false,
    };
    check(Message::DipoleCommand(c), 4, "010#5624341250A06E00");
}

/// `scripts/golden_vectors.py`'s `DIPOLE_CASES` (also what docs/examples/encode_dipole.py, the
/// OBC guide's cantools example, must produce): negative m_x, +-m_max, rounding, safe mode,
/// saturation of the i32 code, several counters.
#[test]
fn dipole_cases() {
    for (tick, m_x_am2, enable, counter, golden) in [
        (0x1234, 7.25, true, 4, "010#5624341250A06E00"),
        (17, -3.5, true, 1, "010#B92111002098CAFF"),
        (16, 10.0, true, 0, "010#D620100080969800"),
        (31, -10.0, true, 15, "010#C42F1F00806967FF"),
        (42, 1.2345674, true, 10, "010#9B2A2A0087D61200"),
        (43, -0.0000026, true, 11, "010#DA2B2B00FDFFFFFF"),
        (9, 0.0, false, 9, "010#A109090000000000"),
        (65535, 3000.0, true, 15, "010#053FFFFFFFFFFF7F"),
        (100, -1.0e4, true, 4, "010#8634640000000080"),
    ] {
        let c = DipoleCommand {
            tick,
            m_x_am2,
            enable,
            saturated: false,
        };
        check(Message::DipoleCommand(c), counter, golden);
    }
}

#[test]
fn sync() {
    let s = Sync {
        tick: 300,
        time_s: 30.0,
        gyro_follows: true,
        mag_follows: true,
        last: false,
    };
    check(Message::Sync(s), 12, "020#F23C2C01E0930400");
}

#[test]
fn flight_status_with_its_flags() {
    let s = FlightStatus {
        tick: 700,
        mode: FlightMode::MpcCondition2,
        controller: ControllerKind::Mpc,
        faults: fault::SOLVER_RECOVERED,
        compute_time_s: 1234e-6,
        compute_time_saturated: false,
        measuring: true,
        detumbled: true,
    };
    check(Message::FlightStatus(s), 12, "100#356C2420BC02D204");
}

#[test]
fn mpc_status() {
    let s = MpcStatus {
        f_norm: 0.5,
        v_am2: 3.125,
        switched: true,
        recovered: false,
        v_saturated: false,
    };
    check(Message::MpcStatus(s), 1, "101#30110000003F350C");
}

#[test]
fn heartbeats_carry_the_protocol_version() {
    let hb = |state, faults, rejected, tick, version| Heartbeat {
        state,
        faults,
        rejected,
        tick,
        version,
    };
    let p = hb(NodeState::Running, 0x08, 5, 10, PROTOCOL_VERSION);
    check(
        Message::PlantHeartbeat(PlantHeartbeat(p)),
        1,
        "700#E101010805400A00",
    );
    // A count beyond 12 bits is sent saturated; the version stays in its nibble.
    let f = hb(NodeState::Safe, 0x03, 5000, 65535, PROTOCOL_VERSION);
    let bytes = encode_bytes(&Message::FlightHeartbeat(FlightHeartbeat(f)), 15).unwrap();
    assert_eq!(hex_frame("701#FD0F0503FF4FFFFF").1, bytes.to_vec());
    let back = decode_raw(id::FLIGHT_HEARTBEAT, &bytes).unwrap().message;
    let saturated = hb(
        NodeState::Safe,
        0x03,
        HEARTBEAT_REJECTED_MAX,
        65535,
        PROTOCOL_VERSION,
    );
    assert_eq!(back, Message::FlightHeartbeat(FlightHeartbeat(saturated)));
    // A sender from before version 3 (those bits 0) decodes as version 0, its count intact.
    let old = hb(NodeState::Finished, 0, 5, 600, 0);
    check(
        Message::PlantHeartbeat(PlantHeartbeat(old)),
        2,
        "700#6102030005005802",
    );
    // A version that does not fit the nibble is refused, not wrapped.
    let bad = hb(NodeState::Running, 0, 0, 0, 16);
    assert_eq!(
        encode_bytes(&Message::PlantHeartbeat(PlantHeartbeat(bad)), 0),
        Err(EncodeError::OutOfRange { field: "version" })
    );
}
