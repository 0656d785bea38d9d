//! The CAN Fragmentation Protocol (CFP): the 29-bit identifier layouts of v1 and v2 and the
//! transmit side, as libcsp's `csp_can1_tx` / `csp_can2_tx` (`csp_if_can.c`).
//!
//! CFP v1 identifier: src 28-24, dst 23-19 (the next hop), type 18 (0 BEGIN, 1 MORE), remain
//! 17-10 (frames still to follow), identifier 9-0 (packet counter mod 1024). The BEGIN frame
//! carries the 4-byte CSP header, a big-endian length and up to 2 payload bytes; every other
//! frame up to 8 payload bytes.
//!
//! CFP v2 identifier: prio 28-27, dst 26-13, sender 12-7 (low 6 bits of the *interface's*
//! address), packet counter 6-5 (mod 4), fragment counter 4-2 (mod 8), BEGIN 1, END 0. The
//! BEGIN frame carries the rest of the CSP header (src, ports, flags: 4 bytes) and up to 4
//! payload bytes; there is no length field. No frame of either version is padded.

use super::{HeaderError, Packet, Version};
use embedded_can::{ExtendedId, Frame};

/// The bits of a CFP v1 identifier that key a reassembly: src, dst and identifier.
pub const V1_KEY_MASK: u32 = 0x1FF8_03FF;
/// The bits of a CFP v2 identifier that key a reassembly: prio, dst, sender, packet counter.
pub const V2_KEY_MASK: u32 = 0x1FFF_FFE0;

/// The fields of a CFP v1 identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct V1Id {
    /// CSP source (5 bits).
    pub src: u8,
    /// Link destination (5 bits).
    pub dst: u8,
    /// False for the BEGIN frame, true for MORE frames.
    pub more: bool,
    /// Frames that still follow this one.
    pub remain: u8,
    /// Packet counter mod 1024, the same on every frame of a packet.
    pub ident: u16,
}

impl V1Id {
    /// Splits a 29-bit identifier (bits above 28 are ignored).
    pub fn from_raw(id: u32) -> Self {
        Self {
            src: (id >> 24) as u8 & 0x1F,
            dst: (id >> 19) as u8 & 0x1F,
            more: (id >> 18) & 1 == 1,
            remain: (id >> 10) as u8,
            ident: id as u16 & 0x3FF,
        }
    }

    /// The 29-bit identifier (fields are masked to their widths, as libcsp's `CFP_MAKE_*`).
    pub fn to_raw(&self) -> u32 {
        (u32::from(self.src & 0x1F) << 24)
            | (u32::from(self.dst & 0x1F) << 19)
            | (u32::from(self.more) << 18)
            | (u32::from(self.remain) << 10)
            | u32::from(self.ident & 0x3FF)
    }
}

/// The fields of a CFP v2 identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct V2Id {
    /// CSP priority (2 bits).
    pub prio: u8,
    /// CSP destination (14 bits).
    pub dst: u16,
    /// Low 6 bits of the sending interface's address.
    pub sender: u8,
    /// Packet counter mod 4.
    pub packet_counter: u8,
    /// Fragment counter mod 8 (0 on the BEGIN frame).
    pub fragment_counter: u8,
    /// First frame of a packet.
    pub begin: bool,
    /// Last frame of a packet.
    pub end: bool,
}

impl V2Id {
    /// Splits a 29-bit identifier (bits above 28 are ignored).
    pub fn from_raw(id: u32) -> Self {
        Self {
            prio: (id >> 27) as u8 & 0x3,
            dst: (id >> 13) as u16 & 0x3FFF,
            sender: (id >> 7) as u8 & 0x3F,
            packet_counter: (id >> 5) as u8 & 0x3,
            fragment_counter: (id >> 2) as u8 & 0x7,
            begin: (id >> 1) & 1 == 1,
            end: id & 1 == 1,
        }
    }

    /// The 29-bit identifier (fields are masked to their widths).
    pub fn to_raw(&self) -> u32 {
        (u32::from(self.prio & 0x3) << 27)
            | (u32::from(self.dst & 0x3FFF) << 13)
            | (u32::from(self.sender & 0x3F) << 7)
            | (u32::from(self.packet_counter & 0x3) << 5)
            | (u32::from(self.fragment_counter & 0x7) << 2)
            | (u32::from(self.begin) << 1)
            | u32::from(self.end)
    }
}

/// One CFP frame: a 29-bit identifier and 0..=8 data bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CfpFrame {
    /// The 29-bit identifier (no EFF flag).
    pub id: u32,
    len: u8,
    data: [u8; 8],
}

impl CfpFrame {
    fn new(id: u32, data: &[u8]) -> Self {
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Self {
            id,
            len: data.len() as u8,
            data: d,
        }
    }

    /// The data bytes (DLC = their number).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// This frame as an extended data frame of any [`embedded_can::Frame`] type.
    pub fn to_frame<F: Frame>(&self) -> Option<F> {
        F::new(ExtendedId::new(self.id)?, self.data())
    }
}

/// Why a packet could not be sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxError {
    /// A header field (or the via address) does not fit the version.
    Header(HeaderError),
}

impl core::fmt::Display for TxError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TxError::Header(e) => write!(f, "cannot send: {e}"),
        }
    }
}

/// What [`Transmitter::send`] does with a packet.
#[derive(Debug, Clone)]
pub enum Transmit<'a> {
    /// Addressed to the interface itself: libcsp hands it back to its own router, emits no
    /// frame and leaves the packet counter alone.
    Loopback,
    /// The frames to put on the bus, in order.
    Frames(Fragments<'a>),
}

/// A CFP interface's transmit side: its version, address and packet counter.
#[derive(Debug, Clone)]
pub struct Transmitter {
    version: Version,
    addr: u16,
    counter: u32,
}

impl Transmitter {
    /// An interface with address `addr` (v2 puts its low 6 bits in the sender field); the
    /// counter starts at 0 as in libcsp's `csp_can_add_interface`.
    pub fn new(version: Version, addr: u16) -> Self {
        Self {
            version,
            addr,
            counter: 0,
        }
    }

    /// The version.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The interface's address.
    pub fn addr(&self) -> u16 {
        self.addr
    }

    /// The packet counter the next packet will use.
    pub fn counter(&self) -> u32 {
        self.counter
    }

    /// Sets the packet counter (to resume a sequence, or for tests).
    pub fn set_counter(&mut self, counter: u32) {
        self.counter = counter;
    }

    /// Fragments `packet` (its payload already holds any CRC-32). `via` is the next hop for
    /// v1's destination field (v2 ignores it, as libcsp). Takes one packet counter value unless
    /// the packet is looped back; on error nothing is taken.
    pub fn send<'a>(
        &mut self,
        packet: &'a Packet,
        via: Option<u16>,
    ) -> Result<Transmit<'a>, TxError> {
        packet.id.check(self.version).map_err(TxError::Header)?;
        let link_dst = via.unwrap_or(packet.id.dst);
        if link_dst > self.version.max_address() {
            return Err(TxError::Header(HeaderError::FieldRange {
                field: "via",
                value: link_dst,
                max: self.version.max_address(),
            }));
        }
        if packet.id.dst == self.addr {
            return Ok(Transmit::Loopback);
        }
        let counter = self.counter;
        self.counter = self.counter.wrapping_add(1);
        Ok(Transmit::Frames(Fragments {
            version: self.version,
            packet,
            link_dst,
            sender: self.addr,
            counter,
            sent: 0,
            index: 0,
        }))
    }
}

/// The frames of one packet, in transmit order (at most 33 for [`super::MTU`] bytes).
#[derive(Debug, Clone)]
pub struct Fragments<'a> {
    version: Version,
    packet: &'a Packet,
    link_dst: u16,
    sender: u16,
    counter: u32,
    /// Payload bytes already emitted.
    sent: usize,
    /// Frames already emitted.
    index: usize,
}

impl Fragments<'_> {
    fn next_v1(&mut self) -> CfpFrame {
        let p = self.packet;
        let len = p.len();
        let mut id = V1Id {
            src: p.id.src as u8,
            dst: self.link_dst as u8,
            more: self.index > 0,
            remain: 0,
            ident: self.counter as u16 & 0x3FF,
        };
        if self.index == 0 {
            let mut d = [0u8; 8];
            // Cannot fail: `send` checked the fields.
            let _ = p.id.emit_v1(&mut d);
            d[4..6].copy_from_slice(&(len as u16).to_be_bytes());
            let n = len.min(2);
            d[6..6 + n].copy_from_slice(&p.payload()[..n]);
            id.remain = ((len + 5) / 8) as u8;
            self.sent = n;
            CfpFrame::new(id.to_raw(), &d[..6 + n])
        } else {
            let n = (len - self.sent).min(8);
            id.remain = ((len - self.sent - n).div_ceil(8)) as u8;
            let f = CfpFrame::new(id.to_raw(), &p.payload()[self.sent..self.sent + n]);
            self.sent += n;
            f
        }
    }

    fn next_v2(&mut self) -> CfpFrame {
        let p = self.packet;
        let len = p.len();
        let mut id = V2Id {
            prio: p.id.prio,
            dst: p.id.dst,
            sender: self.sender as u8 & 0x3F,
            packet_counter: self.counter as u8 & 0x3,
            fragment_counter: self.index as u8 & 0x7,
            begin: self.index == 0,
            end: false,
        };
        if self.index == 0 {
            let mut h = [0u8; 6];
            let _ = p.id.emit_v2(&mut h); // cannot fail: `send` checked the fields
            let mut d = [0u8; 8];
            d[..4].copy_from_slice(&h[2..]);
            let n = len.min(4);
            d[4..4 + n].copy_from_slice(&p.payload()[..n]);
            self.sent = n;
            id.end = self.sent == len;
            CfpFrame::new(id.to_raw(), &d[..4 + n])
        } else {
            let n = (len - self.sent).min(8);
            let f = &p.payload()[self.sent..self.sent + n];
            self.sent += n;
            id.end = self.sent == len;
            CfpFrame::new(id.to_raw(), f)
        }
    }
}

impl Iterator for Fragments<'_> {
    type Item = CfpFrame;

    fn next(&mut self) -> Option<CfpFrame> {
        if self.index > 0 && self.sent >= self.packet.len() {
            return None;
        }
        let f = match self.version {
            Version::V1 => self.next_v1(),
            Version::V2 => self.next_v2(),
        };
        self.index += 1;
        Some(f)
    }
}

/// Frames needed for a payload of `len` bytes (v1: 1 + ceil((len - 2) / 8), v2: 1 +
/// ceil((len - 4) / 8), each at least 1).
pub fn frame_count(version: Version, len: usize) -> usize {
    let first = match version {
        Version::V1 => 2,
        Version::V2 => 4,
    };
    1 + len.saturating_sub(first).div_ceil(8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_layouts_round_trip() {
        let v1 = V1Id {
            src: 31,
            dst: 17,
            more: true,
            remain: 200,
            ident: 1023,
        };
        assert_eq!(V1Id::from_raw(v1.to_raw()), v1);
        let v2 = V2Id {
            prio: 3,
            dst: 16383,
            sender: 63,
            packet_counter: 2,
            fragment_counter: 5,
            begin: false,
            end: true,
        };
        assert_eq!(V2Id::from_raw(v2.to_raw()), v2);
        assert!(v2.to_raw() <= 0x1FFF_FFFF && v1.to_raw() <= 0x1FFF_FFFF);
    }

    #[test]
    fn readme_examples() {
        let id = crate::csp::header::README_ID;
        let p = Packet::new(id, &[0x03, 0x0A, 0x11]).unwrap();
        let mut t = Transmitter::new(Version::V1, 1);
        t.set_counter(3);
        let Ok(Transmit::Frames(f)) = t.send(&p, None) else {
            panic!("not sent")
        };
        let f: [CfpFrame; 2] = core::array::from_fn({
            let mut f = f;
            move |_| f.next().unwrap()
        });
        assert_eq!(f[0].id, 0x0110_0403);
        assert_eq!(
            f[0].data(),
            &[0x82, 0x25, 0x0A, 0x00, 0x00, 0x03, 0x03, 0x0A]
        );
        assert_eq!(f[1].id, 0x0114_0003);
        assert_eq!(f[1].data(), &[0x11]);
        let mut t = Transmitter::new(Version::V2, 1);
        let Ok(Transmit::Frames(mut f)) = t.send(&p, None) else {
            panic!("not sent")
        };
        let one = f.next().unwrap();
        assert_eq!(one.id, 0x1000_4083);
        assert_eq!(one.data(), &[0x00, 0x05, 0x42, 0x80, 0x03, 0x0A, 0x11]);
        assert!(f.next().is_none());
        assert_eq!(t.counter(), 1);
    }

    #[test]
    fn frame_counts() {
        assert_eq!(frame_count(Version::V1, 0), 1);
        assert_eq!(frame_count(Version::V1, 3), 2);
        assert_eq!(frame_count(Version::V1, 256), 33);
        assert_eq!(frame_count(Version::V2, 4), 1);
        assert_eq!(frame_count(Version::V2, 5), 2);
        assert_eq!(frame_count(Version::V2, 256), 33);
    }
}
