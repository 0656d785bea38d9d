//! Round trips within one LSB, saturation flags, and `decode` never panicking on any input.
use embedded_can::{ExtendedId, Frame, StandardId};
use proptest::prelude::*;
use protocol::checker::{Checker, Verdict};
use protocol::scale::*;
use protocol::*;

fn roundtrip(m: Message, counter: u8) -> Message {
    let f: CanFrame = encode(&m, counter).unwrap();
    let d = decode(&f).unwrap();
    assert_eq!(d.counter, counter);
    d.message
}

fn tick() -> impl Strategy<Value = u16> {
    any::<u16>()
}

proptest! {
    #[test]
    fn gyro_within_one_lsb(x in -1.1f64..1.1, y in -1.1f64..1.1, z in -1.1f64..1.1, c in 0u8..16, fresh: bool) {
        let g = Gyro { rate_rad_s: [x, y, z], saturated: [false; 3], fresh };
        let Message::Gyro(back) = roundtrip(Message::Gyro(g), c) else { panic!() };
        for i in 0..3 {
            prop_assert!((back.rate_rad_s[i] - g.rate_rad_s[i]).abs() <= RATE_LSB_RAD_S / 2.0 + 1e-15);
            prop_assert!(!back.saturated[i]);
        }
        prop_assert_eq!(back.fresh, fresh);
    }

    #[test]
    fn mag_within_one_lsb(x in -6.5e-5f64..6.5e-5, y in -6.5e-5f64..6.5e-5, z in -6.5e-5f64..6.5e-5, c in 0u8..16) {
        let m = Mag { field_t: [x, y, z], saturated: [false; 3], fresh: true };
        let Message::Mag(back) = roundtrip(Message::Mag(m), c) else { panic!() };
        for i in 0..3 {
            prop_assert!((back.field_t[i] - m.field_t[i]).abs() <= FIELD_LSB_T / 2.0 + 1e-18);
        }
    }

    #[test]
    fn dipole_within_one_lsb(m in -2000.0f64..2000.0, t in tick(), c in 0u8..16) {
        let cmd = DipoleCommand { tick: t, m_x_am2: m, enable: true, saturated: false };
        let Message::DipoleCommand(back) = roundtrip(Message::DipoleCommand(cmd), c) else { panic!() };
        prop_assert!((back.m_x_am2 - m).abs() <= DIPOLE_LSB_AM2 / 2.0 + 1e-12);
        prop_assert_eq!(back.tick, t);
        prop_assert!(back.enable && !back.saturated);
    }

    #[test]
    fn sync_within_one_lsb(time in 0.0f64..400_000.0, t in tick(), g: bool, m: bool, last: bool) {
        let s = Sync { tick: t, time_s: time, gyro_follows: g, mag_follows: m, last };
        let Message::Sync(back) = roundtrip(Message::Sync(s), (t & 15) as u8) else { panic!() };
        prop_assert!((back.time_s - time).abs() <= TIME_LSB_S / 2.0 + 1e-9);
        prop_assert_eq!((back.tick, back.gyro_follows, back.mag_follows, back.last), (t, g, m, last));
    }

    #[test]
    fn status_roundtrip(f in 0.0f32..1e6, v in -30.0f64..30.0, us in 0.0f64..0.065, t in tick(), faults: u8) {
        let s = MpcStatus { f_norm: f, v_am2: v, switched: true, recovered: false, v_saturated: false };
        let Message::MpcStatus(back) = roundtrip(Message::MpcStatus(s), 3) else { panic!() };
        prop_assert_eq!(back.f_norm, f);
        prop_assert!((back.v_am2 - v).abs() <= DUMMY_LSB_AM2 / 2.0 + 1e-12);
        let fs = FlightStatus { tick: t, mode: FlightMode::MpcCondition2, controller: ControllerKind::Mpc, faults, compute_time_s: us, compute_time_saturated: false, measuring: t & 1 == 1, detumbled: t & 2 == 2 };
        let Message::FlightStatus(back) = roundtrip(Message::FlightStatus(fs), 9) else { panic!() };
        prop_assert!((back.compute_time_s - us).abs() <= 0.5e-6 + 1e-12);
        prop_assert_eq!((back.tick, back.mode, back.controller, back.faults), (t, fs.mode, fs.controller, faults));
    }

    /// Any id, length and bytes: `decode` returns, never panics, and whatever it accepts
    /// re-encodes to the very same bytes (so nothing invalid is ever accepted as valid).
    #[test]
    fn decode_never_panics(raw_id in 0u16..0x800, len in 0usize..=8, bytes: [u8; 8], ext: bool, eid in 0u32..0x2000_0000) {
        let id: embedded_can::Id = if ext { ExtendedId::new(eid).unwrap().into() } else { StandardId::new(raw_id).unwrap().into() };
        let f = CanFrame::new(id, &bytes[..len]).unwrap();
        if let Ok(d) = decode(&f) {
            prop_assert!(!ext);
            prop_assert_eq!(len, 8);
            prop_assert_eq!(encode_bytes(&d.message, d.counter).unwrap(), bytes);
        }
        let mut c = Checker::default();
        let _ = c.check(&f);
        prop_assert_eq!(c.counts().ok + c.counts().rejected(), 1);
    }

    /// A single flipped bit in any valid frame is caught (CRC-8 detects every 1-bit error).
    #[test]
    fn single_bit_flip_is_caught(x in -1.0f64..1.0, bit in 0usize..64) {
        let g = Gyro { rate_rad_s: [x, -x, x / 2.0], saturated: [false; 3], fresh: true };
        let mut b = encode_bytes(&Message::Gyro(g), 7).unwrap();
        b[bit / 8] ^= 1 << (bit % 8);
        let caught = matches!(decode_raw(id::GYRO, &b), Err(DecodeError::Crc { .. }));
        prop_assert!(caught);
    }
}

#[test]
fn out_of_range_sets_the_saturation_flag() {
    let g = Gyro {
        rate_rad_s: [2.0, -2.0, 0.0],
        saturated: [false; 3],
        fresh: true,
    };
    let Message::Gyro(back) = roundtrip(Message::Gyro(g), 0) else {
        panic!()
    };
    assert_eq!(back.saturated, [true, true, false]);
    assert_eq!(back.rate_rad_s[0], i16::MAX as f64 * RATE_LSB_RAD_S);
    // A sender's own saturation (the sensor's range) is carried too.
    let g = Gyro {
        rate_rad_s: [0.0; 3],
        saturated: [false, false, true],
        fresh: false,
    };
    let Message::Gyro(back) = roundtrip(Message::Gyro(g), 0) else {
        panic!()
    };
    assert_eq!(back.saturated, [false, false, true]);
}

#[test]
fn non_finite_values_are_refused_at_the_sender() {
    let g = Gyro {
        rate_rad_s: [f64::NAN, 0.0, 0.0],
        saturated: [false; 3],
        fresh: true,
    };
    assert_eq!(
        encode_bytes(&Message::Gyro(g), 0),
        Err(EncodeError::NotFinite { field: "x" })
    );
    let c = DipoleCommand {
        tick: 0,
        m_x_am2: f64::INFINITY,
        enable: true,
        saturated: false,
    };
    assert!(encode_bytes(&Message::DipoleCommand(c), 0).is_err());
    let s = MpcStatus {
        f_norm: f32::NAN,
        v_am2: 0.0,
        switched: false,
        recovered: false,
        v_saturated: false,
    };
    assert!(encode_bytes(&Message::MpcStatus(s), 0).is_err());
    assert_eq!(
        encode_bytes(&Message::MpcStatus(MpcStatus { f_norm: 1.0, ..s }), 16),
        Err(EncodeError::BadCounter(16))
    );
}

#[test]
fn disabled_dipole_is_zero_and_nonzero_disabled_is_invalid() {
    let c = DipoleCommand {
        tick: 1,
        m_x_am2: 5.0,
        enable: false,
        saturated: false,
    };
    let Message::DipoleCommand(back) = roundtrip(Message::DipoleCommand(c), 0) else {
        panic!()
    };
    assert_eq!(back.m_x_am2, 0.0);
    let mut b = encode_bytes(&Message::DipoleCommand(c), 0).unwrap();
    b[4] = 1;
    b[0] = protocol::e2e::crc(id::DIPOLE_COMMAND, &b);
    assert!(matches!(
        decode_raw(id::DIPOLE_COMMAND, &b),
        Err(DecodeError::InvalidValue { .. })
    ));
}

#[test]
fn errors_for_every_kind_of_bad_frame() {
    let good = encode_bytes(
        &Message::Gyro(Gyro {
            rate_rad_s: [0.0; 3],
            saturated: [false; 3],
            fresh: true,
        }),
        0,
    )
    .unwrap();
    assert_eq!(decode_raw(0x555, &good), Err(DecodeError::UnknownId(0x555)));
    assert_eq!(
        decode_raw(id::GYRO, &good[..7]),
        Err(DecodeError::WrongLength {
            id: id::GYRO,
            len: 7
        })
    );
    // Intact bytes under another id fail the CRC: the data id is in the CRC.
    assert!(matches!(
        decode_raw(id::MAG, &good),
        Err(DecodeError::Crc { .. })
    ));
    let ext = CanFrame::new(ExtendedId::new(0x30).unwrap(), &good).unwrap();
    assert_eq!(decode(&ext), Err(DecodeError::ExtendedId(0x30)));
    let rtr = CanFrame::new_remote(StandardId::new(0x30).unwrap(), 8).unwrap();
    assert_eq!(decode(&rtr), Err(DecodeError::Remote(0x30)));
    // A reserved flag bit with a valid CRC is still refused.
    let hb = Heartbeat {
        state: NodeState::Running,
        faults: 0,
        rejected: 0,
        tick: 0,
        version: PROTOCOL_VERSION,
    };
    let mut b = encode_bytes(&Message::PlantHeartbeat(PlantHeartbeat(hb)), 0).unwrap();
    b[1] |= 0x10;
    b[0] = protocol::e2e::crc(id::PLANT_HEARTBEAT, &b);
    assert!(matches!(
        decode_raw(id::PLANT_HEARTBEAT, &b),
        Err(DecodeError::InvalidValue { .. })
    ));
    // FlightStatus: bit 5 is the measure-phase flag, bit 6 the detumble declaration, bit 7
    // stays reserved.
    let fs = FlightStatus {
        tick: 3,
        mode: FlightMode::Detumble,
        controller: ControllerKind::Bdot,
        faults: 0,
        compute_time_s: 0.0,
        compute_time_saturated: false,
        measuring: true,
        detumbled: false,
    };
    let b = encode_bytes(&Message::FlightStatus(fs), 3).unwrap();
    assert_eq!(b[1] & 0xF0, 0x20);
    assert_eq!(
        decode_raw(id::FLIGHT_STATUS, &b).map(|d| d.message),
        Ok(Message::FlightStatus(fs))
    );
    let declared = FlightStatus {
        detumbled: true,
        ..fs
    };
    let mut b = encode_bytes(&Message::FlightStatus(declared), 3).unwrap();
    assert_eq!(b[1] & 0xF0, 0x60);
    assert_eq!(
        decode_raw(id::FLIGHT_STATUS, &b).map(|d| d.message),
        Ok(Message::FlightStatus(declared))
    );
    b[1] |= 0x80;
    b[0] = protocol::e2e::crc(id::FLIGHT_STATUS, &b);
    assert!(matches!(
        decode_raw(id::FLIGHT_STATUS, &b),
        Err(DecodeError::InvalidValue { .. })
    ));
    // Error messages name the id.
    assert_eq!(
        format!("{}", DecodeError::WrongLength { id: 0x30, len: 7 }),
        "id 0x030: DLC 7, expected 8"
    );
}

fn gyro_frame(counter: u8) -> CanFrame {
    encode(
        &Message::Gyro(Gyro {
            rate_rad_s: [0.0; 3],
            saturated: [false; 3],
            fresh: true,
        }),
        counter,
    )
    .unwrap()
}

#[test]
fn checker_classifies_sequence() {
    let mut c = Checker::new(3);
    let v: Vec<Verdict> = [0u8, 1, 1, 2, 4, 9, 10, 15, 0]
        .iter()
        .map(|&k| c.check(&gyro_frame(k)).verdict)
        .collect();
    assert_eq!(
        v,
        [
            Verdict::Ok,
            Verdict::Ok,
            Verdict::Repeated,
            Verdict::Ok,
            Verdict::OkSomeLost { lost: 1 },
            Verdict::WrongSequence,
            Verdict::Ok, // re-synchronised on the frame after the jump
            Verdict::WrongSequence,
            Verdict::Ok, // 15 -> 0 wraps
        ]
    );
    let n = c.counts();
    assert_eq!((n.ok, n.lost, n.repeated, n.wrong_sequence), (6, 1, 1, 2));
    // Sequence state is per id: a Mag frame with counter 0 is the first of its id.
    let mag: CanFrame = encode(
        &Message::Mag(Mag {
            field_t: [0.0; 3],
            saturated: [false; 3],
            fresh: true,
        }),
        7,
    )
    .unwrap();
    assert_eq!(c.check(&mag).verdict, Verdict::Ok);
    c.resync();
    assert_eq!(c.check(&gyro_frame(5)).verdict, Verdict::Ok);
}

/// A frame the receiver's own check refuses (`check_then` with `keep` false) does not move the
/// sequence: neither an in-window counter nor a `WrongSequence` re-synchronisation, so the
/// genuine sender's next frame is still in sequence. Verdicts and counts stay `check`'s.
#[test]
fn a_frame_the_receiver_refuses_does_not_move_the_sequence() {
    let mut c = Checker::new(4);
    assert_eq!(c.check(&gyro_frame(3)).verdict, Verdict::Ok);
    // Forged: in the window (counter 5) and far off (counter 12), both refused by the receiver.
    let forged = c.check_then(&gyro_frame(5), |_| false);
    assert_eq!(forged.verdict, Verdict::OkSomeLost { lost: 1 });
    assert_eq!(
        c.check_then(&gyro_frame(12), |_| false).verdict,
        Verdict::WrongSequence
    );
    // The genuine next frame follows 3, not 5 or 12.
    assert_eq!(c.check(&gyro_frame(4)).verdict, Verdict::Ok);
    let n = c.counts();
    assert_eq!((n.ok, n.lost, n.wrong_sequence), (3, 1, 1));
    // With `keep` true it behaves as `check`: 9 re-synchronises, 10 follows it.
    assert_eq!(
        c.check_then(&gyro_frame(9), |_| true).verdict,
        Verdict::WrongSequence
    );
    assert_eq!(c.check(&gyro_frame(10)).verdict, Verdict::Ok);
}

#[test]
fn checker_counts_every_rejection_kind() {
    let mut c = Checker::default();
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(gyro_frame(0).data());
    bytes[3] ^= 0x40;
    let bad_crc = CanFrame::new(StandardId::new(id::GYRO).unwrap(), &bytes).unwrap();
    let short = CanFrame::new(StandardId::new(id::GYRO).unwrap(), &[0; 4]).unwrap();
    let unknown = CanFrame::new(StandardId::new(0x7FF).unwrap(), &[0; 8]).unwrap();
    let rtr = CanFrame::new_remote(StandardId::new(id::SYNC).unwrap(), 8).unwrap();
    for f in [&bad_crc, &short, &unknown, &rtr] {
        assert!(!c.check(f).verdict.accepted());
    }
    let n = *c.counts();
    assert_eq!(
        (n.crc_error, n.wrong_length, n.unknown_id, n.invalid, n.ok),
        (1, 1, 1, 1, 0)
    );
    assert_eq!(n.rejected(), 4);
}

#[test]
fn own_ids_from_the_bus_are_rejected() {
    let mut c = Checker::default().with_own_ids(&[id::GYRO]);
    assert_eq!(c.check(&gyro_frame(0)).verdict, Verdict::Invalid);
    let mag: CanFrame = encode(
        &Message::Mag(Mag {
            field_t: [0.0; 3],
            saturated: [false; 3],
            fresh: true,
        }),
        0,
    )
    .unwrap();
    assert_eq!(c.check(&mag).verdict, Verdict::Ok);
    assert_eq!(c.counts().invalid, 1);
}
