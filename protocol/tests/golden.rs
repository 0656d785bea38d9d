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
