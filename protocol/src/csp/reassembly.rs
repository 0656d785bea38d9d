//! CFP reassembly with libcsp's rules (`csp_can1_rx`, `csp_can2_rx`, `csp_if_can_pbuf.c`), on
//! a fixed number `N` of buffers of [`MTU`] bytes each.
//!
//! The rules, as libcsp at commit 19b7394f (and its golden vectors) have them:
//!
//! * A frame belongs to the in-progress packet whose key it shares (v1: src, dst, identifier;
//!   v2: prio, dst, sender, packet counter). A frame with no such packet opens one if it is a
//!   BEGIN, and is otherwise rejected ([`RxReject::NoBuffer`], counted in `frame`).
//! * A BEGIN always restarts the packet of its key (so a duplicate BEGIN still delivers).
//! * v1: every frame's `remain` must be one less than the previous one's; the packet is complete
//!   when the bytes received equal the BEGIN's length field (not when `remain` reaches 0); bytes
//!   beyond that length (padding) drop the packet; a length above [`MTU`] is an `rx_error`.
//! * v2: every later frame must carry the next fragment counter (mod 8); the packet is complete
//!   on END, padding included; more than [`MTU`] payload bytes is an `rx_error`.
//! * Any mismatch drops the whole packet; its later frames then find no buffer.
//! * A completed packet to the broadcast address (31 / 16383) is delivered to the receiving
//!   interface's own address. Other destinations are delivered as they are (no filtering).
//! * Each buffer remembers when a frame last matched it. Buffers idle for more than
//!   [`TIMEOUT_MS`] are freed, but only when a BEGIN needs a new buffer; without one an old
//!   buffer still completes however late its frames come.
//!
//! CFP v1 follows libcsp's *intended* behaviour: at 19b7394f libcsp's `csp_id_strip()` zeroes the
//! reassembly key while the BEGIN is handled (the key shares a union with `timestamp_rx`, libcsp
//! commit 7b6190b8, upstream issue libcsp#708), so every multi-frame v1 packet is lost there. The
//! vectors' `*_7b6190b8_reverted` results, which this matches, are that code with 7b6190b8
//! reverted.
//!
//! Where libcsp panics (its "always" allocator running out of buffers) this reuses the least
//! recently used buffer instead (counted in [`Counters::evicted`]): new traffic is never locked
//! out by stale partial packets. "Least recently" is by frame order, not by the clock, so which
//! buffer goes does not depend on how fast the frames came.

use super::cfp::{V1Id, V2Id, V1_KEY_MASK, V2_KEY_MASK};
use super::{CspId, Packet, Version, MTU};
use embedded_can::{Frame, Id};

/// A buffer idle for more than this many milliseconds is freed when a new one is needed.
pub const TIMEOUT_MS: u32 = 1000;

/// Why a frame was not taken into a packet. Every rejection is also counted in [`Counters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxReject {
    /// Not a BEGIN, and no packet in progress has its key (`frame` +1).
    NoBuffer,
    /// A BEGIN too short for its header (v1: 6 bytes, v2: 4) (`frame` +1).
    ShortBegin,
    /// v1 BEGIN whose length field exceeds [`MTU`] (`rx_error` +1).
    LengthTooLarge(u16),
    /// Wrong `remain` (v1) or fragment counter (v2): a frame was lost or reordered (`frame` +1).
    FrameLost,
    /// More bytes than the packet can hold (v1: its length field, v2: [`MTU`])
    /// (v1: `frame` +1, v2: `rx_error` +1).
    Overflow,
    /// Not a CFP frame: a standard id, a remote frame or more than 8 bytes (`not_cfp` +1).
    NotCfp,
}

impl core::fmt::Display for RxReject {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RxReject::NoBuffer => write!(f, "no packet in progress for this frame"),
            RxReject::ShortBegin => write!(f, "BEGIN frame too short"),
            RxReject::LengthTooLarge(n) => write!(f, "length field {n} above {MTU}"),
            RxReject::FrameLost => write!(f, "frame lost or out of order; packet dropped"),
            RxReject::Overflow => write!(f, "packet longer than its buffer; dropped"),
            RxReject::NotCfp => write!(f, "not a CFP frame"),
        }
    }
}

impl RxReject {
    /// What libcsp's `csp_can_rx` returns for this rejection: -2 (`CSP_ERR_INVAL`) or 0 (v1
    /// only counts most errors). `NotCfp` has no libcsp counterpart; -2.
    pub fn libcsp_return(self, version: Version) -> i32 {
        match (self, version) {
            (RxReject::NoBuffer | RxReject::NotCfp, _) => -2,
            (_, Version::V1) => 0,
            (RxReject::LengthTooLarge(_), Version::V2) => 0, // v2 has no length field
            (_, Version::V2) => -2,
        }
    }
}

/// libcsp's `csp_dbg_can_errno`: the last reassembly error of a kind it records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DbgErrno {
    /// None recorded.
    #[default]
    None,
    /// `CSP_DBG_CAN_ERR_FRAME_LOST` (1).
    FrameLost,
    /// `CSP_DBG_CAN_ERR_RX_OVF` (2).
    RxOverflow,
    /// `CSP_DBG_CAN_ERR_SHORT_BEGIN` (4).
    ShortBegin,
}

impl DbgErrno {
    /// libcsp's numeric value.
    pub fn code(self) -> u8 {
        match self {
            DbgErrno::None => 0,
            DbgErrno::FrameLost => 1,
            DbgErrno::RxOverflow => 2,
            DbgErrno::ShortBegin => 4,
        }
    }
}

/// Receive counters: libcsp's interface counters plus what it has none for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Counters {
    /// libcsp `iface->rx_error`.
    pub rx_error: u32,
    /// libcsp `iface->frame`.
    pub frame: u32,
    /// Packets in progress dropped because a BEGIN needed their buffer (libcsp would panic).
    pub evicted: u32,
    /// Frames that were not CFP frames at all.
    pub not_cfp: u32,
    /// Packets delivered.
    pub delivered: u32,
    /// libcsp `csp_dbg_can_errno` (last recorded error).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub last_errno: DbgErrno,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    in_use: bool,
    /// The identifier of the BEGIN that opened it (compared under the version's key mask).
    cfpid: u32,
    last_used: u32,
    /// Frame number of the last frame that matched (for least-recently-used eviction).
    seq: u64,
    /// v1: the header parsed from the BEGIN. v2: unused (the header is parsed on END).
    id: CspId,
    /// v2: the 6 header bytes gathered from the BEGIN's identifier and data.
    header: [u8; 6],
    /// v1: the BEGIN's length field.
    length: u16,
    /// Payload bytes received.
    count: u16,
    /// v1: frames still expected plus one (libcsp `remain`). v2: next fragment counter.
    expect: u16,
    data: [u8; MTU],
}

const FREE: Slot = Slot {
    in_use: false,
    cfpid: 0,
    last_used: 0,
    seq: 0,
    id: CspId {
        prio: 0,
        src: 0,
        dst: 0,
        dport: 0,
        sport: 0,
        flags: 0,
    },
    header: [0; 6],
    length: 0,
    count: 0,
    expect: 0,
    data: [0; MTU],
};

/// A CFP interface's receive side with `N` reassembly buffers (libcsp's default pool: 15).
#[derive(Debug, Clone)]
pub struct Reassembler<const N: usize> {
    version: Version,
    addr: u16,
    slots: [Slot; N],
    counters: Counters,
    /// Frames taken so far (the clock of least-recently-used eviction).
    seq: u64,
    out: Packet,
}

impl<const N: usize> Reassembler<N> {
    /// The receive side of an interface with address `addr` (broadcasts are delivered to it).
    pub fn new(version: Version, addr: u16) -> Self {
        const { assert!(N > 0, "a reassembler needs at least one buffer") };
        Self {
            version,
            addr,
            slots: [FREE; N],
            counters: Counters::default(),
            seq: 0,
            out: Packet::empty(CspId::default()),
        }
    }

    /// The version.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The counters so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Packets in progress (buffers in use).
    pub fn pending(&self) -> usize {
        self.slots.iter().filter(|s| s.in_use).count()
    }

    /// Frees every buffer idle for more than [`TIMEOUT_MS`] at `now_ms` (libcsp does this only
    /// when a BEGIN needs a buffer; [`Reassembler::receive`] does the same).
    pub fn expire(&mut self, now_ms: u32) {
        for s in self.slots.iter_mut() {
            if s.in_use && now_ms.wrapping_sub(s.last_used) > TIMEOUT_MS {
                s.in_use = false;
            }
        }
    }

    /// Takes any frame: extended data frames go to [`Reassembler::receive`], anything else is
    /// rejected as [`RxReject::NotCfp`].
    pub fn receive_frame<F: Frame>(
        &mut self,
        now_ms: u32,
        frame: &F,
    ) -> Result<Option<&Packet>, RxReject> {
        match frame.id() {
            Id::Extended(e) if !frame.is_remote_frame() => {
                self.receive(now_ms, e.as_raw(), frame.data())
            }
            _ => {
                self.counters.not_cfp += 1;
                Err(RxReject::NotCfp)
            }
        }
    }

    /// Takes one frame (29-bit identifier `id`, its data) received at `now_ms` (a wrapping
    /// millisecond clock). `Ok(Some(packet))` when it completes a packet, `Ok(None)` when it was
    /// taken into one still in progress.
    pub fn receive(
        &mut self,
        now_ms: u32,
        id: u32,
        data: &[u8],
    ) -> Result<Option<&Packet>, RxReject> {
        if data.len() > 8 || id > 0x1FFF_FFFF {
            self.counters.not_cfp += 1;
            return Err(RxReject::NotCfp);
        }
        let (mask, begin) = match self.version {
            Version::V1 => (V1_KEY_MASK, !V1Id::from_raw(id).more),
            Version::V2 => (V2_KEY_MASK, V2Id::from_raw(id).begin),
        };
        let slot = match self.find(id, mask, now_ms) {
            Some(i) => i,
            None if begin => self.open(id, now_ms),
            None => {
                self.counters.frame += 1;
                return Err(RxReject::NoBuffer);
            }
        };
        let done = match self.version {
            Version::V1 => self.take_v1(slot, id, data, begin),
            Version::V2 => self.take_v2(slot, id, data, begin),
        };
        match done {
            Err(e) => {
                self.slots[slot].in_use = false;
                Err(e)
            }
            Ok(false) => Ok(None),
            Ok(true) => {
                let s = &mut self.slots[slot];
                s.in_use = false;
                let mut id = s.id;
                if id.dst == self.version.max_address() {
                    id.dst = self.addr;
                }
                self.out = Packet::empty(id);
                // Cannot fail: `count` never exceeds MTU.
                let _ = self.out.extend(&s.data[..usize::from(s.count)]);
                self.counters.delivered += 1;
                Ok(Some(&self.out))
            }
        }
    }

    fn find(&mut self, id: u32, mask: u32, now_ms: u32) -> Option<usize> {
        let i = self
            .slots
            .iter()
            .position(|s| s.in_use && s.cfpid & mask == id & mask)?;
        self.seq += 1;
        self.slots[i].last_used = now_ms;
        self.slots[i].seq = self.seq;
        Some(i)
    }

    fn open(&mut self, id: u32, now_ms: u32) -> usize {
        self.expire(now_ms);
        let i = match self.slots.iter().position(|s| !s.in_use) {
            Some(i) => i,
            None => {
                self.counters.evicted += 1;
                // N > 0 (checked at compile time in `new`), so there is a minimum.
                (0..N).min_by_key(|&i| self.slots[i].seq).unwrap_or(0)
            }
        };
        self.seq += 1;
        let s = &mut self.slots[i];
        s.in_use = true;
        s.cfpid = id;
        s.last_used = now_ms;
        s.seq = self.seq;
        s.count = 0;
        s.expect = 0;
        i
    }

    /// One v1 frame into slot `i`: `Ok(true)` when the packet is complete; on `Err` the caller
    /// frees the slot.
    fn take_v1(&mut self, i: usize, id: u32, data: &[u8], begin: bool) -> Result<bool, RxReject> {
        let c = &mut self.counters;
        let s = &mut self.slots[i];
        let cfp = V1Id::from_raw(id);
        let mut payload = data;
        if begin {
            if data.len() < 6 {
                c.last_errno = DbgErrno::ShortBegin;
                c.frame += 1;
                return Err(RxReject::ShortBegin);
            }
            s.id = CspId::parse_v1(data).map_err(|_| RxReject::ShortBegin)?;
            s.length = u16::from_be_bytes([data[4], data[5]]);
            if usize::from(s.length) > MTU {
                c.rx_error += 1;
                return Err(RxReject::LengthTooLarge(s.length));
            }
            s.count = 0;
            s.expect = u16::from(cfp.remain) + 1;
            payload = &data[6..];
        }
        // libcsp compares in int: `expect` 0 (a BEGIN that announced no more frames) matches
        // nothing.
        if i32::from(cfp.remain) != i32::from(s.expect) - 1 {
            c.last_errno = DbgErrno::FrameLost;
            c.frame += 1;
            return Err(RxReject::FrameLost);
        }
        s.expect -= 1;
        let end = usize::from(s.count) + payload.len();
        if end > usize::from(s.length) {
            c.last_errno = DbgErrno::RxOverflow;
            c.frame += 1;
            return Err(RxReject::Overflow);
        }
        s.data[usize::from(s.count)..end].copy_from_slice(payload);
        s.count = end as u16;
        Ok(s.count == s.length)
    }

    /// One v2 frame into slot `i`, as [`Self::take_v1`].
    fn take_v2(&mut self, i: usize, id: u32, data: &[u8], begin: bool) -> Result<bool, RxReject> {
        let c = &mut self.counters;
        let s = &mut self.slots[i];
        let cfp = V2Id::from_raw(id);
        let mut payload = data;
        if begin {
            if data.len() < 4 {
                c.last_errno = DbgErrno::ShortBegin;
                c.frame += 1;
                return Err(RxReject::ShortBegin);
            }
            // The 6-byte header is identifier bits 28..13 (prio, dst) then data bytes 0..4.
            s.header[..2].copy_from_slice(&((id >> 13) as u16).to_be_bytes());
            s.header[2..].copy_from_slice(&data[..4]);
            s.count = 0;
            s.expect = 1;
            payload = &data[4..];
        } else {
            if u16::from(cfp.fragment_counter) != s.expect {
                c.last_errno = DbgErrno::FrameLost;
                c.frame += 1;
                return Err(RxReject::FrameLost);
            }
            s.expect = (s.expect + 1) & 0x7;
        }
        let end = usize::from(s.count) + payload.len();
        if end > MTU {
            c.last_errno = DbgErrno::RxOverflow;
            c.rx_error += 1;
            return Err(RxReject::Overflow);
        }
        s.data[usize::from(s.count)..end].copy_from_slice(payload);
        s.count = end as u16;
        if !cfp.end {
            return Ok(false);
        }
        s.id = CspId::parse_v2(&s.header).map_err(|_| RxReject::ShortBegin)?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::super::{Transmit, Transmitter};
    use super::*;
    use std::vec::Vec;

    fn packet(len: usize) -> Packet {
        let id = crate::csp::header::README_ID;
        let payload: [u8; MTU] = core::array::from_fn(|i| (i * 7 + 3) as u8);
        Packet::new(id, &payload[..len]).unwrap()
    }

    #[test]
    fn every_length_round_trips_in_both_versions() {
        for version in [Version::V1, Version::V2] {
            let mut tx = Transmitter::new(version, 1);
            let mut rx = Reassembler::<2>::new(version, 2);
            for len in 0..=MTU {
                let p = packet(len);
                let Ok(Transmit::Frames(frames)) = tx.send(&p, None) else {
                    panic!("not sent")
                };
                let mut got = None;
                for f in frames {
                    got = rx.receive(0, f.id, f.data()).unwrap().copied();
                }
                assert_eq!(got, Some(p), "{version:?} len {len}");
                assert_eq!(rx.pending(), 0);
            }
        }
    }

    #[test]
    fn a_full_pool_evicts_the_least_recently_used_packet() {
        let mut tx = Transmitter::new(Version::V2, 1);
        let mut rx = Reassembler::<2>::new(Version::V2, 2);
        let p = packet(30);
        let mut sent = Vec::new();
        for _ in 0..3 {
            let Ok(Transmit::Frames(f)) = tx.send(&p, None) else {
                panic!()
            };
            sent.push(f.collect::<Vec<_>>());
        }
        // BEGINs of packets 0 and 1, a frame of 0 (now 1 is the least recently used), then
        // packet 2 whole: it takes 1's buffer.
        for f in [sent[0][0], sent[1][0], sent[0][1]] {
            assert_eq!(rx.receive(0, f.id, f.data()), Ok(None));
        }
        let mut last = Ok(None);
        for f in &sent[2] {
            last = rx.receive(0, f.id, f.data()).map(|p| p.copied());
        }
        assert_eq!(last, Ok(Some(p)));
        assert_eq!(rx.counters().evicted, 1);
        assert_eq!(
            rx.receive(0, sent[1][1].id, sent[1][1].data()),
            Err(RxReject::NoBuffer)
        );
        let mut last = Ok(None);
        for f in &sent[0][2..] {
            last = rx.receive(0, f.id, f.data()).map(|p| p.copied());
        }
        assert_eq!(last, Ok(Some(p)), "packet 0 survived");
    }

    #[test]
    fn non_cfp_frames_are_counted_not_taken() {
        let mut rx = Reassembler::<1>::new(Version::V1, 2);
        assert_eq!(rx.receive(0, 0x2000_0000, &[]), Err(RxReject::NotCfp));
        assert_eq!(rx.receive(0, 0, &[0; 9]), Err(RxReject::NotCfp));
        let std = crate::CanFrame::standard(0x10, &[0; 8]).unwrap();
        assert_eq!(rx.receive_frame(0, &std), Err(RxReject::NotCfp));
        assert_eq!(rx.counters().not_cfp, 3);
    }
}
