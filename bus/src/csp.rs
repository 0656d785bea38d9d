//! The bench's messages as CSP packets (issue 19): [`CspBus`] wraps any [`CanBus`] and carries
//! every native protocol frame as one CSP packet over CFP (libcsp's CAN transport, v1 or v2,
//! from [`protocol::csp`]), so that a libcsp node can talk to the bench.
//!
//! * One CSP port per message kind ([`PORTS`]); the packet's payload is the native frame's 8
//!   bytes unchanged, E2E CRC-8 and alive counter included, so the receiver's
//!   [`protocol::checker`] still applies end to end.
//! * Node addresses are configurable ([`CspConfig`]); messages meant for one node go to its
//!   address, messages "to all" (Sync, the statuses, the heartbeats) to the broadcast address.
//! * Priorities: commands (DipoleCommand, Sync) above telemetry ([`PORTS`]).
//! * Native 11-bit traffic may share the bus: the CSP side ignores standard frames (counted in
//!   [`CspStats::native_ignored`]), and frames of no protocol id are sent natively.
//!
//! Above the adapter a node sees native frames only, so the plant and flight nodes are the same
//! code for every transport; their bus logs show native frames. Below it, the bus carries
//! 29-bit CFP frames.

use crate::{BusError, CanBus, CanFrame};
use embedded_can::{Frame, Id};
use protocol::csp::{
    crc32, Counters, CspId, Packet, Reassembler, Transmit, Transmitter, Version, FLAG_CRC32,
};
use protocol::id;
use std::time::Duration;

/// Which transport a node speaks: the native 11-bit frames, or CSP over CFP v1 / v2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Transport {
    /// Native frames (the default).
    #[default]
    Native,
    /// CSP packets over CFP of this version.
    Csp(Version),
}

impl std::str::FromStr for Transport {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "native" => Ok(Transport::Native),
            "csp1" => Ok(Transport::Csp(Version::V1)),
            "csp2" => Ok(Transport::Csp(Version::V2)),
            other => Err(format!(
                "unknown transport '{other}': native, csp1 (CSP 1 / CFP 1) or csp2 (CSP 2 / CFP 2)"
            )),
        }
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Transport::Native => "native",
            Transport::Csp(Version::V1) => "csp1",
            Transport::Csp(Version::V2) => "csp2",
        })
    }
}

/// Who a message goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// The peer node's address.
    Peer,
    /// The broadcast address (31 in v1, 16383 in v2).
    Broadcast,
}

/// How one native message kind travels as CSP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortMap {
    /// The native 11-bit id.
    pub id: u16,
    /// The CSP port (destination and source port alike).
    pub port: u8,
    /// The CSP priority (0 critical .. 3 low).
    pub prio: u8,
    /// Its destination.
    pub route: Route,
}

/// Port, priority and destination of every message. Ports 16..=23 (CSP's services use 0..=6);
/// commands priority 1 (high), sensor data and heartbeats 2 (normal), statuses 3 (low).
pub const PORTS: [PortMap; 8] = [
    PortMap {
        id: id::DIPOLE_COMMAND,
        port: 16,
        prio: 1,
        route: Route::Peer,
    },
    PortMap {
        id: id::SYNC,
        port: 17,
        prio: 1,
        route: Route::Broadcast,
    },
    PortMap {
        id: id::GYRO,
        port: 18,
        prio: 2,
        route: Route::Peer,
    },
    PortMap {
        id: id::MAG,
        port: 19,
        prio: 2,
        route: Route::Peer,
    },
    PortMap {
        id: id::FLIGHT_STATUS,
        port: 20,
        prio: 3,
        route: Route::Broadcast,
    },
    PortMap {
        id: id::MPC_STATUS,
        port: 21,
        prio: 3,
        route: Route::Broadcast,
    },
    PortMap {
        id: id::PLANT_HEARTBEAT,
        port: 22,
        prio: 2,
        route: Route::Broadcast,
    },
    PortMap {
        id: id::FLIGHT_HEARTBEAT,
        port: 23,
        prio: 2,
        route: Route::Broadcast,
    },
];

/// The default CSP address of the flight computer (the OBC).
pub const FLIGHT_ADDR: u16 = 1;
/// The default CSP address of the plant (the simulated ADCS hardware).
pub const PLANT_ADDR: u16 = 2;

/// The CSP addresses of the two nodes of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CspAddrs {
    /// The plant's address.
    pub plant: u16,
    /// The flight computer's address.
    pub flight: u16,
}

impl Default for CspAddrs {
    fn default() -> Self {
        Self {
            plant: PLANT_ADDR,
            flight: FLIGHT_ADDR,
        }
    }
}

impl CspAddrs {
    /// The plant's side.
    pub fn plant(&self, version: Version) -> CspConfig {
        CspConfig {
            version,
            local: self.plant,
            peer: self.flight,
        }
    }

    /// The flight node's side.
    pub fn flight(&self, version: Version) -> CspConfig {
        CspConfig {
            version,
            local: self.flight,
            peer: self.plant,
        }
    }
}

/// One node's CSP settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CspConfig {
    /// CSP / CFP version.
    pub version: Version,
    /// This node's address.
    pub local: u16,
    /// The other node's address.
    pub peer: u16,
}

impl CspConfig {
    /// The plant's side with the default addresses.
    pub fn plant(version: Version) -> Self {
        Self {
            version,
            local: PLANT_ADDR,
            peer: FLIGHT_ADDR,
        }
    }

    /// The flight node's side with the default addresses.
    pub fn flight(version: Version) -> Self {
        Self {
            version,
            local: FLIGHT_ADDR,
            peer: PLANT_ADDR,
        }
    }

    /// Checks the addresses: within the version's range, not broadcast, and different.
    pub fn validate(&self) -> Result<(), String> {
        let max = self.version.max_address();
        for (what, a) in [("local", self.local), ("peer", self.peer)] {
            if a >= max {
                return Err(format!(
                    "CSP {what} address {a}: must be below {max} (the broadcast address) in CSP {}",
                    if self.version == Version::V1 { 1 } else { 2 }
                ));
            }
        }
        if self.local == self.peer {
            return Err(format!(
                "CSP addresses of the two nodes are both {}: they must differ",
                self.local
            ));
        }
        Ok(())
    }
}

/// What the adapter counted (besides the reassembly's own [`Counters`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CspStats {
    /// Native messages sent as CSP packets.
    pub packets_sent: u64,
    /// CFP frames those took.
    pub frames_sent: u64,
    /// Packets received and handed up as native frames.
    pub packets_received: u64,
    /// Standard-id frames seen on the bus and ignored.
    pub native_ignored: u64,
    /// Frames sent natively because their id has no port.
    pub native_passed: u64,
    /// Complete packets refused: addressed to another node, an unknown port, more than 8
    /// bytes, or a failed CRC-32.
    pub packets_rejected: u64,
    /// Native messages the transmitter refused (never with a validated [`CspConfig`]).
    pub send_refused: u64,
}

/// Reassembly buffers per node (libcsp's default pool is 15). Each peer has at most one packet
/// in progress at a time; the rest only ever hold stale partial packets (lost frames).
pub const POOL: usize = 8;

/// A [`CanBus`] that carries native frames as CSP packets over `B`.
pub struct CspBus<B> {
    inner: B,
    cfg: CspConfig,
    tx: Transmitter,
    rx: Box<Reassembler<POOL>>,
    start: tokio::time::Instant,
    stats: CspStats,
}

impl<B: CanBus> CspBus<B> {
    /// Wraps `inner`; `cfg` must pass [`CspConfig::validate`].
    pub fn new(inner: B, cfg: CspConfig) -> Result<Self, String> {
        cfg.validate()?;
        Ok(Self {
            inner,
            cfg,
            tx: Transmitter::new(cfg.version, cfg.local),
            rx: Box::new(Reassembler::new(cfg.version, cfg.local)),
            start: tokio::time::Instant::now(),
            stats: CspStats::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &CspConfig {
        &self.cfg
    }

    /// What the adapter counted.
    pub fn stats(&self) -> &CspStats {
        &self.stats
    }

    /// The reassembly's counters (libcsp's `rx_error` and `frame`, evictions ...).
    pub fn rx_counters(&self) -> &Counters {
        self.rx.counters()
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The native frame `frame` as a CSP packet, if its id has a port.
    fn packet_of(&self, frame: &CanFrame) -> Option<Packet> {
        let sid = frame.standard_id()?;
        if frame.is_remote_frame() {
            return None;
        }
        let map = PORTS.iter().find(|m| m.id == sid)?;
        let dst = match map.route {
            Route::Peer => self.cfg.peer,
            Route::Broadcast => self.cfg.version.max_address(),
        };
        let id = CspId {
            prio: map.prio,
            src: self.cfg.local,
            dst,
            dport: map.port,
            sport: map.port,
            flags: 0,
        };
        // At most 8 bytes: always fits.
        Packet::new(id, frame.data()).ok()
    }

    /// The native frame a received packet carries, or `None` (counted) if it is not ours.
    fn frame_of(&mut self, packet: &Packet) -> Option<CanFrame> {
        let mut p = *packet;
        let ours = p.id.dst == self.cfg.local
            && (p.id.flags & FLAG_CRC32 == 0 || crc32::verify(&mut p, self.cfg.version).is_ok());
        let frame = PORTS
            .iter()
            .find(|m| m.port == p.id.dport)
            .filter(|_| ours)
            .and_then(|m| CanFrame::standard(m.id, p.payload()));
        match frame {
            Some(_) => self.stats.packets_received += 1,
            None => self.stats.packets_rejected += 1,
        }
        frame
    }

    fn now_ms(&self) -> u32 {
        // Wraps after 49 days; the reassembly compares times with wrapping arithmetic.
        self.start.elapsed().as_millis() as u32
    }

    /// One frame from below: `Some` native frame if it completed a packet of ours.
    fn take(&mut self, frame: CanFrame) -> Option<CanFrame> {
        if let Id::Standard(_) = frame.id() {
            self.stats.native_ignored += 1;
            return None;
        }
        let now = self.now_ms();
        // Rejections are counted in the reassembly's counters.
        let packet = *self.rx.receive_frame(now, &frame).ok()??;
        self.frame_of(&packet)
    }
}

impl<B: CanBus> CanBus for CspBus<B> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let Some(packet) = self.packet_of(frame) else {
            self.stats.native_passed += 1;
            return self.inner.send(frame).await;
        };
        // `validate` keeps the peer and broadcast addresses apart from our own, so this never
        // loops back, and the fields fit the version.
        let frames = match self.tx.send(&packet, None) {
            Ok(Transmit::Frames(f)) => f,
            Ok(Transmit::Loopback) | Err(_) => {
                self.stats.send_refused += 1;
                return Ok(());
            }
        };
        self.stats.packets_sent += 1;
        for f in frames {
            let Some(can) = f.to_frame::<CanFrame>() else {
                continue; // never: CFP ids are 29-bit and frames at most 8 bytes
            };
            self.stats.frames_sent += 1;
            self.inner.send(&can).await?;
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            let f = self.inner.recv().await?;
            if let Some(native) = self.take(f) {
                return Ok(native);
            }
        }
    }

    async fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            // The inner bus's timeout is ours: under the virtual bus's virtual time it fires
            // early on purpose, and waiting on for the wall clock would defeat that.
            let Some(f) = self.inner.recv_timeout(left).await? else {
                return Ok(None);
            };
            if let Some(native) = self.take(f) {
                return Ok(Some(native));
            }
        }
    }

    fn interface(&self) -> &str {
        self.inner.interface()
    }
}

/// A bus of either transport, chosen at run time: the same type for `--transport native` and
/// `csp1`/`csp2`, so a caller's code does not fork. Native passes every call straight through.
pub enum TransportBus<B> {
    /// Native frames, unchanged.
    Native(B),
    /// CSP packets over CFP.
    Csp(CspBus<B>),
}

impl<B: CanBus> TransportBus<B> {
    /// `inner` speaking `transport`; `cfg` gives the node's CSP settings for a version (e.g.
    /// [`CspConfig::plant`]) and is not called for native.
    pub fn new(
        inner: B,
        transport: Transport,
        cfg: impl FnOnce(Version) -> CspConfig,
    ) -> Result<Self, String> {
        Ok(match transport {
            Transport::Native => TransportBus::Native(inner),
            Transport::Csp(v) => TransportBus::Csp(CspBus::new(inner, cfg(v))?),
        })
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        match self {
            TransportBus::Native(b) => b,
            TransportBus::Csp(c) => c.inner(),
        }
    }

    /// The CSP adapter's counts and the reassembly's counters; `None` for native.
    pub fn csp_counts(&self) -> Option<(CspStats, Counters)> {
        match self {
            TransportBus::Native(_) => None,
            TransportBus::Csp(c) => Some((*c.stats(), *c.rx_counters())),
        }
    }
}

impl<B: CanBus> CanBus for TransportBus<B> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        match self {
            TransportBus::Native(b) => b.send(frame).await,
            TransportBus::Csp(c) => c.send(frame).await,
        }
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        match self {
            TransportBus::Native(b) => b.recv().await,
            TransportBus::Csp(c) => c.recv().await,
        }
    }

    async fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        match self {
            TransportBus::Native(b) => b.recv_timeout(timeout).await,
            TransportBus::Csp(c) => c.recv_timeout(timeout).await,
        }
    }

    fn interface(&self) -> &str {
        match self {
            TransportBus::Native(b) => b.interface(),
            TransportBus::Csp(c) => c.interface(),
        }
    }
}

/// A passive listener that decodes a recorded CSP run: it sees every CFP frame on the bus (as
/// candump does) and returns the native frame each completed packet between the plant and the
/// flight node carries, once, whichever node it was for (`hil csp-decode`, the VM's CSP test).
///
/// It keeps one reassembler per node, as each node's own interface would, and takes from each
/// only the packets that node would accept from the other one (broadcasts included, its own
/// echoes not), so a broadcast is decoded once.
pub struct CspSniffer {
    addrs: CspAddrs,
    to_plant: Reassembler<POOL>,
    to_flight: Reassembler<POOL>,
    /// Frames seen.
    pub frames: u64,
    /// Packets decoded into native frames.
    pub packets: u64,
    /// Completed packets with no native message (unknown port, bad CRC32, other nodes).
    pub packets_rejected: u64,
}

impl CspSniffer {
    /// A listener for a run of `version` between the nodes at `addrs`.
    pub fn new(version: Version, addrs: CspAddrs) -> Result<Self, String> {
        addrs.plant(version).validate()?;
        Ok(Self {
            addrs,
            to_plant: Reassembler::new(version, addrs.plant),
            to_flight: Reassembler::new(version, addrs.flight),
            frames: 0,
            packets: 0,
            packets_rejected: 0,
        })
    }

    /// The reassembly counters of the plant's and the flight node's side.
    pub fn counters(&self) -> (&Counters, &Counters) {
        (self.to_plant.counters(), self.to_flight.counters())
    }

    /// One frame seen on the bus at `now_ms` (a wrapping millisecond clock, for the
    /// reassembly timeout): the native frames of the packets it completed (at most one per
    /// direction), in the order plant-bound, flight-bound.
    pub fn take(&mut self, now_ms: u32, frame: &CanFrame) -> [Option<CanFrame>; 2] {
        let sides = [
            (&mut self.to_plant, self.addrs.plant, self.addrs.flight),
            (&mut self.to_flight, self.addrs.flight, self.addrs.plant),
        ];
        let mut out = [None, None];
        let mut rejected = 0;
        for (slot, (rx, local, peer)) in out.iter_mut().zip(sides) {
            let version = rx.version();
            let Ok(Some(p)) = rx.receive_frame(now_ms, frame) else {
                continue;
            };
            let mut p = *p;
            let ok = p.id.dst == local
                && p.id.src == peer
                && (p.id.flags & FLAG_CRC32 == 0 || crc32::verify(&mut p, version).is_ok());
            *slot = PORTS
                .iter()
                .find(|m| m.port == p.id.dport)
                .filter(|_| ok)
                .and_then(|m| CanFrame::standard(m.id, p.payload()));
            if slot.is_none() && p.id.src == peer {
                rejected += 1;
            }
        }
        self.frames += 1;
        self.packets += out.iter().flatten().count() as u64;
        self.packets_rejected += rejected;
        out
    }
}
