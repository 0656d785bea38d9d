//! One concrete classic CAN frame: the type the `bus` crate's backends carry (re-exported as
//! `bus::CanFrame`), and the one the tests and fuzz targets encode into. The protocol itself
//! stays generic over [`embedded_can::Frame`]; this is only a small, `no_std` implementation of
//! it for whoever has no driver's frame type at hand.

use embedded_can::{ExtendedId, Frame, Id, StandardId};

/// A classic CAN frame (0-8 bytes, standard or extended id, data or remote).
///
/// Implements [`embedded_can::Frame`], so [`crate::encode`] encodes into it directly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: Id,
    remote: bool,
    dlc: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// The raw identifier (11 or 29 bits).
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(s) => s.as_raw() as u32,
            Id::Extended(e) => e.as_raw(),
        }
    }

    /// The 11-bit id, if it is a standard frame.
    pub fn standard_id(&self) -> Option<u16> {
        match self.id {
            Id::Standard(s) => Some(s.as_raw()),
            Id::Extended(_) => None,
        }
    }

    /// A data frame with a standard id; `None` if `id > 0x7FF` or `data` is longer than 8.
    pub fn standard(id: u16, data: &[u8]) -> Option<Self> {
        Self::new(StandardId::new(id)?, data)
    }

    /// A data frame with an extended id; `None` if `id > 0x1FFF_FFFF` or `data` is too long.
    pub fn extended(id: u32, data: &[u8]) -> Option<Self> {
        Self::new(ExtendedId::new(id)?, data)
    }

    /// The same frame with one bit of its data flipped (for fault injection).
    pub fn with_bit_flipped(mut self, bit: usize) -> Self {
        if self.dlc > 0 {
            let bit = bit % (self.dlc as usize * 8);
            self.data[bit / 8] ^= 1 << (bit % 8);
        }
        self
    }
}

impl Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            remote: false,
            dlc: data.len() as u8,
            data: d,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        (dlc <= 8).then(|| Self {
            id: id.into(),
            remote: true,
            dlc: dlc as u8,
            data: [0; 8],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        self.dlc as usize
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.dlc as usize]
        }
    }
}
