//! CubeSat Space Protocol (CSP) over CAN, bit-exact with libcsp.
//!
//! CSP packets travel on 29-bit CAN identifiers, cut into frames by libcsp's CAN
//! Fragmentation Protocol (CFP), version 1 or 2. `no_std`, no allocation: every buffer has a
//! fixed capacity of [`MTU`] payload bytes, as libcsp's default `CSP_BUFFER_SIZE`.
//!
//! * [`header`]: the CSP header, v1 (4 bytes) and v2 (6 bytes), as a typed `Repr`.
//! * [`cfp`]: the CFP identifier layouts and the transmit side (fragmentation, the packet
//!   counter, the loopback rule).
//! * [`reassembly`]: the receive side, libcsp's reassembly rules on a fixed number of buffers.
//! * [`crc32`]: the optional CRC-32C trailer (`CSP_O_CRC32`).
//!
//! Checked against libcsp's own output (commit 19b7394f) in `protocol/tests/csp_vectors.rs`.
//! For CFP v1 receive this follows libcsp's *intended* behaviour: at that commit libcsp drops
//! every multi-frame v1 packet (upstream issue libcsp#708); see [`reassembly`].

pub mod cfp;
pub mod crc32;
pub mod header;
pub mod reassembly;

pub use cfp::{CfpFrame, Transmit, Transmitter, TxError};
pub use header::{CspId, HeaderError};
pub use reassembly::{Counters, DbgErrno, Reassembler, RxReject};

/// The largest CSP payload, CRC-32 trailer included (libcsp's default `CSP_BUFFER_SIZE`).
pub const MTU: usize = 256;

/// Header flag: the payload ends in a CRC-32C ([`crc32`]).
pub const FLAG_CRC32: u8 = 0x01;

/// The highest CSP port, in both versions: libcsp's `CSP_ID1_PORT_SIZE` and `CSP_ID2_PORT_SIZE`
/// are 6 bits. (A stock libcsp build delivers only ports up to its `CSP_PORT_MAX_BIND`, 16.)
pub const MAX_PORT: u8 = 63;

/// CSP (and with it CFP) version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Version {
    /// CSP 1: 5-bit addresses, 4-byte header, CFP 1 (length field in the first frame).
    V1,
    /// CSP 2: 14-bit addresses, 6-byte header, CFP 2 (BEGIN/END bits, fragment counter).
    V2,
}

impl Version {
    /// The highest address, which is also the broadcast address (31 or 16383).
    pub fn max_address(self) -> u16 {
        match self {
            Version::V1 => 0x1F,
            Version::V2 => 0x3FFF,
        }
    }

    /// Bytes of the CSP header (4 or 6).
    pub fn header_len(self) -> usize {
        match self {
            Version::V1 => 4,
            Version::V2 => 6,
        }
    }
}

/// A CSP packet: header fields and up to [`MTU`] payload bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet {
    /// The header.
    pub id: CspId,
    len: u16,
    data: [u8; MTU],
}

/// The payload does not fit a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooLong {
    /// The payload length asked for.
    pub len: usize,
}

impl core::fmt::Display for TooLong {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "CSP payload of {} bytes, at most {MTU}", self.len)
    }
}

impl Packet {
    /// A packet with header `id` and a copy of `payload`.
    pub fn new(id: CspId, payload: &[u8]) -> Result<Self, TooLong> {
        let mut p = Self::empty(id);
        p.extend(payload)?;
        Ok(p)
    }

    /// A packet with header `id` and no payload.
    pub const fn empty(id: CspId) -> Self {
        Self {
            id,
            len: 0,
            data: [0; MTU],
        }
    }

    /// The payload.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Payload length in bytes.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends `bytes` to the payload.
    pub fn extend(&mut self, bytes: &[u8]) -> Result<(), TooLong> {
        let start = self.len();
        let end = start + bytes.len();
        if end > MTU {
            return Err(TooLong { len: end });
        }
        self.data[start..end].copy_from_slice(bytes);
        self.len = end as u16;
        Ok(())
    }

    /// Shortens the payload to `len` bytes (no effect if it is shorter already).
    pub fn truncate(&mut self, len: usize) {
        if len < self.len() {
            self.len = len as u16;
        }
    }
}
