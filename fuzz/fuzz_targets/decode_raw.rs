//! `protocol::decode_raw(id, data)` over any 16-bit id (also above 0x7FF) and any data length.
//!
//! Input: `[id_lo, id_hi, data...]`.
//! Properties: never panics; whatever it accepts is 8 bytes under a protocol id, and re-encodes
//! (`encode_bytes` with the decoded counter) to exactly the same bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use protocol::{decode_raw, encode_bytes, name_of, DecodeError, FRAME_LEN};

fuzz_target!(|input: &[u8]| {
    if input.len() < 2 {
        return;
    }
    let id = u16::from_le_bytes([input[0], input[1]]);
    let data = &input[2..];
    match decode_raw(id, data) {
        Ok(d) => {
            assert_eq!(data.len(), FRAME_LEN);
            assert!(name_of(id).is_some(), "accepted unknown id {id:#x}");
            assert_eq!(d.message.id(), id);
            assert!(d.counter <= protocol::e2e::COUNTER_MAX);
            let again = encode_bytes(&d.message, d.counter).unwrap_or_else(|e| {
                panic!("accepted {id:03X}#{data:02X?} does not re-encode: {e}")
            });
            assert_eq!(
                &again[..],
                data,
                "re-encode of {id:03X}#{data:02X?} ({d:?})"
            );
        }
        Err(e) => {
            // The error names the frame it is about.
            let _ = format!("{e}");
            match e {
                DecodeError::UnknownId(i) => assert!(i == id && name_of(id).is_none()),
                DecodeError::WrongLength { id: i, len } => {
                    assert!(i == id && len == data.len() && len != FRAME_LEN)
                }
                DecodeError::Crc {
                    id: i,
                    expected,
                    got,
                } => {
                    assert!(i == id && expected != got && got == data[0])
                }
                DecodeError::InvalidValue { id: i, .. } => assert_eq!(i, id),
                DecodeError::ExtendedId(_) | DecodeError::Remote(_) => {
                    panic!("decode_raw cannot see extended or remote frames: {e:?}")
                }
            }
        }
    }
});
