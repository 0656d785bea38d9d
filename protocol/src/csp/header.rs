//! The CSP packet header, version 1 (4 bytes) and version 2 (6 bytes), as a typed `Repr`.
//!
//! Both are big-endian bit fields (libcsp `csp_id.c`):
//!
//! * v1, 32 bits: prio 31-30, src 29-25, dst 24-20, dport 19-14, sport 13-8, flags 7-0.
//! * v2, 48 bits: prio 47-46, dst 45-32, src 31-18, dport 17-12, sport 11-6, flags 5-0.

use super::Version;

/// The fields of a CSP header, independent of the version that carries them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CspId {
    /// Priority, 0 (critical) to 3 (low).
    pub prio: u8,
    /// Source address (v1: 0..=31, v2: 0..=16383).
    pub src: u16,
    /// Destination address (same ranges as `src`; the highest is broadcast).
    pub dst: u16,
    /// Destination port, 0..=63.
    pub dport: u8,
    /// Source port, 0..=63.
    pub sport: u8,
    /// Header flags (v1: all 8 bits, v2: the low 6 bits; bit 0 is [`super::FLAG_CRC32`]).
    pub flags: u8,
}

/// Why a header could not be parsed or emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeaderError {
    /// The buffer is shorter than the header.
    Truncated {
        /// Bytes the header needs.
        need: usize,
        /// Bytes there were.
        got: usize,
    },
    /// A field does not fit its bits in this version.
    FieldRange {
        /// The field's name.
        field: &'static str,
        /// Its value.
        value: u16,
        /// The largest value the version allows.
        max: u16,
    },
}

impl core::fmt::Display for HeaderError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            HeaderError::Truncated { need, got } => {
                write!(f, "CSP header needs {need} bytes, got {got}")
            }
            HeaderError::FieldRange { field, value, max } => {
                write!(f, "CSP {field} {value} above {max}")
            }
        }
    }
}

fn in_range(field: &'static str, value: u16, max: u16) -> Result<(), HeaderError> {
    if value > max {
        Err(HeaderError::FieldRange { field, value, max })
    } else {
        Ok(())
    }
}

fn need(buf_len: usize, need: usize) -> Result<(), HeaderError> {
    if buf_len < need {
        Err(HeaderError::Truncated { need, got: buf_len })
    } else {
        Ok(())
    }
}

impl CspId {
    /// Checks that every field fits `version`'s header. v2 flags above 6 bits are not an
    /// error: libcsp drops them on the wire (flags 0xF6 arrive as 0x36), and so does
    /// [`CspId::emit_v2`].
    pub fn check(&self, version: Version) -> Result<(), HeaderError> {
        let max_addr = version.max_address();
        in_range("prio", self.prio.into(), 3)?;
        in_range("src", self.src, max_addr)?;
        in_range("dst", self.dst, max_addr)?;
        in_range("dport", self.dport.into(), super::MAX_PORT.into())?;
        in_range("sport", self.sport.into(), super::MAX_PORT.into())
    }

    /// Parses the 4-byte v1 header at the start of `buf`.
    pub fn parse_v1(buf: &[u8]) -> Result<Self, HeaderError> {
        need(buf.len(), Version::V1.header_len())?;
        let w = u32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]);
        Ok(Self {
            prio: (w >> 30) as u8 & 0x3,
            src: (w >> 25) as u16 & 0x1F,
            dst: (w >> 20) as u16 & 0x1F,
            dport: (w >> 14) as u8 & 0x3F,
            sport: (w >> 8) as u8 & 0x3F,
            flags: w as u8,
        })
    }

    /// Writes the 4-byte v1 header to the start of `buf`.
    pub fn emit_v1(&self, buf: &mut [u8]) -> Result<(), HeaderError> {
        self.check(Version::V1)?;
        need(buf.len(), Version::V1.header_len())?;
        let w = (u32::from(self.prio) << 30)
            | (u32::from(self.src) << 25)
            | (u32::from(self.dst) << 20)
            | (u32::from(self.dport) << 14)
            | (u32::from(self.sport) << 8)
            | u32::from(self.flags);
        buf[..4].copy_from_slice(&w.to_be_bytes());
        Ok(())
    }

    /// Parses the 6-byte v2 header at the start of `buf`.
    pub fn parse_v2(buf: &[u8]) -> Result<Self, HeaderError> {
        need(buf.len(), Version::V2.header_len())?;
        let mut b = [0u8; 8];
        b[2..].copy_from_slice(&buf[..6]);
        let w = u64::from_be_bytes(b);
        Ok(Self {
            prio: (w >> 46) as u8 & 0x3,
            dst: (w >> 32) as u16 & 0x3FFF,
            src: (w >> 18) as u16 & 0x3FFF,
            dport: (w >> 12) as u8 & 0x3F,
            sport: (w >> 6) as u8 & 0x3F,
            flags: w as u8 & 0x3F,
        })
    }

    /// Writes the 6-byte v2 header to the start of `buf` (only the low 6 flag bits).
    pub fn emit_v2(&self, buf: &mut [u8]) -> Result<(), HeaderError> {
        self.check(Version::V2)?;
        need(buf.len(), Version::V2.header_len())?;
        let w = (u64::from(self.prio) << 46)
            | (u64::from(self.dst) << 32)
            | (u64::from(self.src) << 18)
            | (u64::from(self.dport) << 12)
            | (u64::from(self.sport) << 6)
            | u64::from(self.flags & 0x3F);
        buf[..6].copy_from_slice(&w.to_be_bytes()[2..]);
        Ok(())
    }

    /// Parses `version`'s header at the start of `buf`.
    pub fn parse(version: Version, buf: &[u8]) -> Result<Self, HeaderError> {
        match version {
            Version::V1 => Self::parse_v1(buf),
            Version::V2 => Self::parse_v2(buf),
        }
    }

    /// Writes `version`'s header to the start of `buf`.
    pub fn emit(&self, version: Version, buf: &mut [u8]) -> Result<(), HeaderError> {
        match version {
            Version::V1 => self.emit_v1(buf),
            Version::V2 => self.emit_v2(buf),
        }
    }
}

/// The identifier of the libcsp README's examples (1 -> 2, prio 2, sport 10, dport 20), shared
/// by the unit tests of the CSP modules.
#[cfg(test)]
pub(crate) const README_ID: CspId = CspId {
    prio: 2,
    src: 1,
    dst: 2,
    dport: 20,
    sport: 10,
    flags: 0,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v1_matches_the_readme_example() {
        // 1 -> 2, prio 2, sport 10, dport 20: BEGIN data starts 82 25 0A 00.
        let id = crate::csp::header::README_ID;
        let mut b = [0u8; 4];
        id.emit_v1(&mut b).unwrap();
        assert_eq!(b, [0x82, 0x25, 0x0A, 0x00]);
        assert_eq!(CspId::parse_v1(&b).unwrap(), id);
    }

    #[test]
    fn v2_round_trips_the_widest_fields_and_masks_flags() {
        let id = CspId {
            prio: 3,
            src: 16383,
            dst: 12345,
            dport: 63,
            sport: 62,
            flags: 0xF6,
        };
        let mut b = [0u8; 6];
        id.emit_v2(&mut b).unwrap();
        let back = CspId::parse_v2(&b).unwrap();
        assert_eq!(back, CspId { flags: 0x36, ..id });
    }

    #[test]
    fn out_of_range_fields_and_short_buffers_are_errors() {
        let id = CspId {
            src: 32,
            ..CspId::default()
        };
        assert!(matches!(
            id.emit_v1(&mut [0; 4]),
            Err(HeaderError::FieldRange { field: "src", .. })
        ));
        assert!(id.emit_v2(&mut [0; 6]).is_ok());
        assert_eq!(
            CspId::parse_v2(&[0; 5]),
            Err(HeaderError::Truncated { need: 6, got: 5 })
        );
        let port = CspId {
            dport: 64,
            ..CspId::default()
        };
        assert!(port.emit_v2(&mut [0; 6]).is_err());
    }
}
