//! The bench's messages as CSP packets: [`CspBus`] wraps any [`CanBus`] and carries every
//! native protocol frame as one CSP packet over CFP (libcsp's CAN transport, v1 or v2, from
//! [`protocol::csp`]), so that a libcsp node can talk to the bench.
//!
//! * One CSP port per message kind ([`PortMap`], default [`PORTS`]: 8..=15, which a stock
//!   libcsp delivers); the packet's payload is the native frame's 8 bytes unchanged, E2E CRC-8
//!   and alive counter included, so the receiver's [`protocol::checker`] still applies end to
//!   end.
//! * Node addresses are configurable ([`CspAddrs`], [`CspConfig`]); by default every message
//!   goes to the peer's address (a stock libcsp's SocketCAN filter drops broadcasts); a
//!   message's route can be set to broadcast ([`Route`]).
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
    MAX_PORT,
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
    /// The peer node's address: what a stock libcsp board receives.
    Peer,
    /// The broadcast address (31 in v1, 16383 in v2). A stock libcsp SocketCAN driver drops
    /// these in its kernel filter: the board must open the interface promiscuous, and then
    /// reassembles every other node's traffic too.
    Broadcast,
}

/// Which node sends a message: the direction a port belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The plant: Sync, Gyro, Mag, PlantHeartbeat.
    Plant,
    /// The flight computer: DipoleCommand, FlightStatus, MpcStatus, FlightHeartbeat.
    Flight,
}

impl Side {
    /// The other node.
    pub fn other(self) -> Side {
        match self {
            Side::Plant => Side::Flight,
            Side::Flight => Side::Plant,
        }
    }
}

/// How one native message kind travels as CSP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortEntry {
    /// The native 11-bit id.
    pub id: u16,
    /// Its name in the text form of [`PortMap`].
    pub name: &'static str,
    /// The node that sends it.
    pub sender: Side,
    /// The CSP port (destination and source port alike).
    pub port: u8,
    /// The CSP priority (0 critical .. 3 low).
    pub prio: u8,
    /// Its destination.
    pub route: Route,
}

const fn entry(id: u16, name: &'static str, sender: Side, port: u8, prio: u8) -> PortEntry {
    PortEntry {
        id,
        name,
        sender,
        port,
        prio,
        route: Route::Peer,
    }
}

/// The default plan: ports 8..=15, every message to the peer's address. A stock libcsp
/// (`CSP_PORT_MAX_BIND` 16, promiscuous filter off) delivers all of them; 0..=7 are left to
/// libcsp's services (0 CMP .. 6 uptime). Commands (DipoleCommand, Sync) priority 1 (high),
/// sensor data and heartbeats 2 (normal), statuses 3 (low).
pub const PORTS: [PortEntry; 8] = [
    entry(id::DIPOLE_COMMAND, "dipole", Side::Flight, 8, 1),
    entry(id::SYNC, "sync", Side::Plant, 9, 1),
    entry(id::GYRO, "gyro", Side::Plant, 10, 2),
    entry(id::MAG, "mag", Side::Plant, 11, 2),
    entry(id::FLIGHT_STATUS, "flight_status", Side::Flight, 12, 3),
    entry(id::MPC_STATUS, "mpc_status", Side::Flight, 13, 3),
    entry(id::PLANT_HEARTBEAT, "plant_heartbeat", Side::Plant, 14, 2),
    entry(
        id::FLIGHT_HEARTBEAT,
        "flight_heartbeat",
        Side::Flight,
        15,
        2,
    ),
];

/// The plan of protocol versions 1 and 2 (`legacy` in the text form): ports 16..=23, Sync,
/// the statuses and the heartbeats broadcast. A stock libcsp delivers none of it (ports above
/// 16 are never delivered; broadcasts are filtered): kept for nodes built against it.
pub const LEGACY_PORTS: [PortEntry; 8] = {
    let mut p = PORTS;
    let mut k = 0;
    while k < p.len() {
        p[k].port += 8;
        p[k].route = match p[k].id {
            id::DIPOLE_COMMAND | id::GYRO | id::MAG => Route::Peer,
            _ => Route::Broadcast,
        };
        k += 1;
    }
    p
};

/// The CSP port, priority and destination of each of the eight messages.
///
/// Text form (`--csp-ports`): comma-separated `name=PORT` or `name=PORT:broadcast` (or
/// `:peer`), names as in [`PORTS`] (`dipole`, `sync`, `gyro`, `mag`, `flight_status`,
/// `mpc_status`, `plant_heartbeat`, `flight_heartbeat`), each changing one message of the
/// default plan; a first item `default` or `legacy` picks the plan they change. [`Display`]
/// writes all eight, so its output parses back to the same map.
///
/// [`Display`]: std::fmt::Display
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortMap {
    /// Per message, in [`PORTS`]' order: what a plan may change (the rest is fixed).
    ports: [u8; 8],
    routes: [Route; 8],
}

impl Default for PortMap {
    fn default() -> Self {
        Self::of(&PORTS)
    }
}

impl PortMap {
    fn of(entries: &[PortEntry; 8]) -> Self {
        Self {
            ports: entries.map(|e| e.port),
            routes: entries.map(|e| e.route),
        }
    }

    /// The plan of protocol versions 1 and 2 ([`LEGACY_PORTS`]).
    pub fn legacy() -> Self {
        Self::of(&LEGACY_PORTS)
    }

    /// The eight entries, in the protocol's id order.
    pub fn entries(&self) -> [PortEntry; 8] {
        let mut e = PORTS;
        for (k, e) in e.iter_mut().enumerate() {
            e.port = self.ports[k];
            e.route = self.routes[k];
        }
        e
    }

    /// The entry of the native id `id`, if it is one of the eight.
    pub fn by_id(&self, id: u16) -> Option<PortEntry> {
        self.entries().into_iter().find(|e| e.id == id)
    }

    /// The message that a packet from `sender` to destination port `port` carries. A port of
    /// the sender's direction wins; failing that, one of the other direction's (a node
    /// impersonating the receiver, which the receiver's E2E checker then refuses by its own id).
    pub fn received(&self, sender: Side, port: u8) -> Option<PortEntry> {
        let entries = self.entries();
        let of = |side: Side| {
            entries
                .into_iter()
                .find(|e| e.sender == side && e.port == port)
        };
        of(sender).or_else(|| of(sender.other()))
    }

    /// Sets the port and route of the message named `name`.
    pub fn set(&mut self, name: &str, port: u8, route: Route) -> Result<(), String> {
        let k = PORTS.iter().position(|e| e.name == name).ok_or_else(|| {
            let names: Vec<_> = PORTS.iter().map(|e| e.name).collect();
            format!(
                "CSP port map: unknown message '{name}' (one of: {})",
                names.join(", ")
            )
        })?;
        self.ports[k] = port;
        self.routes[k] = route;
        Ok(())
    }

    /// Checks the plan: every port within 0..=[`MAX_PORT`] (6 bits in CSP 1 and 2), and the
    /// ports of one sender distinct (the port is all that tells its messages apart; the two
    /// directions may share numbers, each node listening only to the other's).
    pub fn validate(&self) -> Result<(), String> {
        let entries = self.entries();
        for (k, e) in entries.iter().enumerate() {
            if e.port > MAX_PORT {
                return Err(format!(
                    "CSP port map: {}={}: a CSP port is 0..={MAX_PORT}",
                    e.name, e.port
                ));
            }
            if let Some(o) = entries[..k]
                .iter()
                .find(|o| o.sender == e.sender && o.port == e.port)
            {
                return Err(format!(
                    "CSP port map: {} and {} are both on port {} and both sent by the {}: the ports of one sender must differ",
                    o.name,
                    e.name,
                    e.port,
                    if e.sender == Side::Plant { "plant" } else { "flight node" }
                ));
            }
        }
        Ok(())
    }
}

impl std::str::FromStr for PortMap {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let mut map = PortMap::default();
        for (k, item) in s.split(',').map(str::trim).enumerate() {
            match item {
                "default" if k == 0 => continue,
                "legacy" if k == 0 => {
                    map = PortMap::legacy();
                    continue;
                }
                _ => {}
            }
            let bad = |why: &str| format!("CSP port map: '{item}': {why}");
            let (name, value) = item.split_once('=').ok_or_else(|| {
                bad("expected name=PORT[:broadcast], or default/legacy as the first item")
            })?;
            let (port, route) = match value.split_once(':') {
                None => (value, Route::Peer),
                Some((p, "peer")) => (p, Route::Peer),
                Some((p, "broadcast")) => (p, Route::Broadcast),
                Some((_, r)) => return Err(bad(&format!("route '{r}' is not peer or broadcast"))),
            };
            let port = port
                .trim()
                .parse::<u8>()
                .map_err(|_| bad(&format!("port '{port}' is not a number 0..={MAX_PORT}")))?;
            map.set(name.trim(), port, route)?;
        }
        map.validate()?;
        Ok(map)
    }
}

impl std::fmt::Display for PortMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (k, e) in self.entries().iter().enumerate() {
            let sep = if k == 0 { "" } else { "," };
            let route = match e.route {
                Route::Peer => "",
                Route::Broadcast => ":broadcast",
            };
            write!(f, "{sep}{}={}{route}", e.name, e.port)?;
        }
        Ok(())
    }
}

/// The default CSP address of the flight computer (the OBC).
pub const FLIGHT_ADDR: u16 = 1;
/// The default CSP address of the plant (the simulated ADCS hardware).
pub const PLANT_ADDR: u16 = 2;

/// The CSP settings of a run: the two nodes' addresses and the port plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CspAddrs {
    /// The plant's address.
    pub plant: u16,
    /// The flight computer's address.
    pub flight: u16,
    /// The port plan both nodes use.
    pub ports: PortMap,
}

impl Default for CspAddrs {
    fn default() -> Self {
        Self {
            plant: PLANT_ADDR,
            flight: FLIGHT_ADDR,
            ports: PortMap::default(),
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
            side: Side::Plant,
            ports: self.ports,
        }
    }

    /// The flight node's side.
    pub fn flight(&self, version: Version) -> CspConfig {
        CspConfig {
            version,
            local: self.flight,
            peer: self.plant,
            side: Side::Flight,
            ports: self.ports,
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
    /// Which node this is: it sends that side's messages and takes the other side's.
    pub side: Side,
    /// The port plan.
    pub ports: PortMap,
}

impl CspConfig {
    /// The plant's side with the default addresses and ports.
    pub fn plant(version: Version) -> Self {
        CspAddrs::default().plant(version)
    }

    /// The flight node's side with the default addresses and ports.
    pub fn flight(version: Version) -> Self {
        CspAddrs::default().flight(version)
    }

    /// Checks the addresses (within the version's range, not broadcast, and different) and
    /// the port plan ([`PortMap::validate`]).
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
        self.ports.validate()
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
        let map = self.cfg.ports.by_id(sid)?;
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
        let frame = (self.cfg.ports)
            .received(self.cfg.side.other(), p.id.dport)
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
        self.recv_until(std::time::Instant::now() + timeout).await
    }

    async fn recv_until(
        &mut self,
        deadline: std::time::Instant,
    ) -> Result<Option<CanFrame>, BusError> {
        loop {
            // The inner bus's deadline is ours: under the virtual bus's virtual time it fires
            // early on purpose, and waiting on for the wall clock would defeat that.
            let Some(f) = self.inner.recv_until(deadline).await? else {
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

    async fn recv_until(
        &mut self,
        deadline: std::time::Instant,
    ) -> Result<Option<CanFrame>, BusError> {
        match self {
            TransportBus::Native(b) => b.recv_until(deadline).await,
            TransportBus::Csp(c) => c.recv_until(deadline).await,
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
        let ports = self.addrs.ports;
        let sides = [
            (
                &mut self.to_plant,
                self.addrs.plant,
                self.addrs.flight,
                Side::Flight,
            ),
            (
                &mut self.to_flight,
                self.addrs.flight,
                self.addrs.plant,
                Side::Plant,
            ),
        ];
        let mut out = [None, None];
        let mut rejected = 0;
        for (slot, (rx, local, peer, sender)) in out.iter_mut().zip(sides) {
            let version = rx.version();
            let Ok(Some(p)) = rx.receive_frame(now_ms, frame) else {
                continue;
            };
            let mut p = *p;
            let ok = p.id.dst == local
                && p.id.src == peer
                && (p.id.flags & FLAG_CRC32 == 0 || crc32::verify(&mut p, version).is_ok());
            *slot = ports
                .received(sender, p.id.dport)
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
