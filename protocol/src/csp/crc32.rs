//! CSP's optional CRC-32 trailer (`CSP_O_CRC32`, libcsp `csp_crc32.c`).
//!
//! CRC-32C (Castagnoli, the `crc` crate's `CRC_32_ISCSI`), big-endian, appended to the payload
//! before fragmentation; CFP carries it as ordinary payload bytes. The sender covers the
//! payload only; the receiver, like libcsp, accepts a CRC over header + payload as well (CSP 2.1
//! senders include the header).

use super::{Packet, Version, FLAG_CRC32, MTU};
use crc::{Crc, CRC_32_ISCSI};

const CASTAGNOLI: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// Why a CRC-32 could not be appended or did not verify.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CrcError {
    /// The payload plus 4 CRC bytes would exceed [`MTU`] (so 252 bytes is the largest).
    NoRoom {
        /// The payload length.
        len: usize,
    },
    /// The packet is shorter than the 4 CRC bytes.
    Short {
        /// The payload length.
        len: usize,
    },
    /// Neither CRC (over the payload, or over header and payload) matches the trailer.
    Mismatch,
}

impl core::fmt::Display for CrcError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CrcError::NoRoom { len } => {
                write!(
                    f,
                    "no room for a CRC-32 after {len} bytes (max {})",
                    MTU - 4
                )
            }
            CrcError::Short { len } => write!(f, "{len} bytes cannot hold a CRC-32"),
            CrcError::Mismatch => write!(f, "CRC-32 mismatch"),
        }
    }
}

/// CRC-32C of `data` (of nothing: 0).
pub fn crc32c(data: &[u8]) -> u32 {
    CASTAGNOLI.checksum(data)
}

/// Sets [`FLAG_CRC32`] and appends the CRC of the payload, as libcsp's `csp_send` does with
/// `CSP_O_CRC32`. On error the packet is unchanged.
pub fn append(packet: &mut Packet) -> Result<(), CrcError> {
    let len = packet.len();
    if len + 4 > MTU {
        return Err(CrcError::NoRoom { len });
    }
    let crc = crc32c(packet.payload());
    packet
        .extend(&crc.to_be_bytes())
        .map_err(|_| CrcError::NoRoom { len })?;
    packet.id.flags |= FLAG_CRC32;
    Ok(())
}

/// Checks and strips the trailer, as libcsp's `csp_crc32_verify` (it does not look at the flag;
/// the caller does). On error the packet is unchanged.
pub fn verify(packet: &mut Packet, version: Version) -> Result<(), CrcError> {
    let len = packet.len();
    if len < 4 {
        return Err(CrcError::Short { len });
    }
    let (body, trailer) = packet.payload().split_at(len - 4);
    let got = u32::from_be_bytes([trailer[0], trailer[1], trailer[2], trailer[3]]);
    let mut header = [0u8; 6];
    let header = match packet.id.emit(version, &mut header) {
        Ok(()) => &header[..version.header_len()],
        Err(_) => &[][..], // a header that cannot be emitted cannot have been covered
    };
    let mut digest = CASTAGNOLI.digest();
    digest.update(header);
    digest.update(body);
    let with_header = !header.is_empty() && digest.finalize() == got;
    if !with_header && crc32c(body) != got {
        return Err(CrcError::Mismatch);
    }
    packet.truncate(len - 4);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_check_value_and_empty_input() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn append_then_verify_round_trips_and_a_flip_is_caught() {
        let mut p = Packet::new(super::super::CspId::default(), &[1, 2, 3]).unwrap();
        append(&mut p).unwrap();
        assert_eq!(p.len(), 7);
        assert_eq!(p.id.flags, FLAG_CRC32);
        let mut bad = p;
        bad.data[0] ^= 1;
        assert_eq!(verify(&mut bad, Version::V2), Err(CrcError::Mismatch));
        verify(&mut p, Version::V2).unwrap();
        assert_eq!(p.payload(), &[1, 2, 3]);
    }

    #[test]
    fn no_room_after_252_bytes() {
        let mut p = Packet::new(super::super::CspId::default(), &[0; 253]).unwrap();
        assert_eq!(append(&mut p), Err(CrcError::NoRoom { len: 253 }));
        assert_eq!(p.len(), 253);
        assert_eq!(p.id.flags, 0);
    }
}
