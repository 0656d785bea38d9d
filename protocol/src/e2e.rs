//! End-to-end protection in the style of AUTOSAR E2E profile 1.
//!
//! Every frame of this protocol is laid out as
//!
//! | byte | content |
//! |---|---|
//! | 0 | CRC-8/SAE-J1850 over the data id (low byte, high byte) then bytes 1..8 |
//! | 1 | bits 0-3: alive counter; bits 4-7: message flags |
//! | 2..8 | payload |
//!
//! The data id is the frame's 11-bit CAN identifier, included in the CRC in both bytes (profile 1
//! "both" mode), so a frame that arrives under the wrong id fails the CRC even when its bytes are
//! intact. Unlike profile 1, the counter uses all 16 values 0..=15: per-step frames set it to the
//! low nibble of the step's tick, which also ties each sample to the sync frame of its step.

use crc::{Crc, CRC_8_SAE_J1850};

/// The CRC-8/SAE-J1850 engine (poly 0x1D, init 0xFF, xorout 0xFF; check value 0x4B).
pub const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// CRC of a frame with data id `id` over `data[1..8]` (byte 0 is where the CRC goes).
pub fn crc(id: u16, data: &[u8; 8]) -> u8 {
    let mut d = CRC8.digest();
    d.update(&id.to_le_bytes());
    d.update(&data[1..]);
    d.finalize()
}

/// Largest counter value before it wraps to 0.
pub const COUNTER_MAX: u8 = 15;

/// Counter distance from `prev` to `now`, modulo 16 (0 = repeated).
pub fn counter_delta(prev: u8, now: u8) -> u8 {
    now.wrapping_sub(prev) & 0x0F
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_published_check_value() {
        // CRC-8/SAE-J1850 check value over ASCII "123456789" (catalogue of parametrised CRCs).
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
    }

    #[test]
    fn crc_covers_the_id() {
        let data = [0u8, 1, 2, 3, 4, 5, 6, 7];
        assert_ne!(crc(0x030, &data), crc(0x031, &data));
    }

    #[test]
    fn counter_delta_wraps() {
        assert_eq!(counter_delta(15, 0), 1);
        assert_eq!(counter_delta(3, 3), 0);
        assert_eq!(counter_delta(3, 5), 2);
        assert_eq!(counter_delta(5, 3), 14);
    }
}
