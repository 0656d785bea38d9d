//! The bus layer: one small async interface for sending and receiving CAN frames, with
//!
//! * [`virtual_bus`]: an in-process bus that broadcasts every frame to every other node, like a
//!   real bus. The default: the whole loop runs on any machine, no root, no kernel CAN.
//! * [`socketcan_bus`] (Linux): SocketCAN for vcan and real interfaces (can0), through the
//!   `socketcan` crate's tokio support, with id filters and error frames surfaced as errors.
//! * [`candump`]: writing and reading `candump -l` logs, so any node can record what it sees.
//! * [`faults`]: seeded fault injection on a node's transmit path ([`faults::FaultyBus`]).
//! * [`csp`]: the native messages carried as CSP packets over CFP (libcsp's CAN transport),
//!   a wrapper around any bus ([`csp::CspBus`]).
//! * [`slcan`]: a bridge from a serial line speaking slcan (LAWICEL ASCII) to any bus.
//! * [`BusChoice`]: the bus a command line names (`virtual` or an interface).
//! * [`send_message`]: a node's send path (encode, record, send, transient errors survived).
//!
//! Dependencies: `embedded-can` (the frame trait), `protocol` (the frame type, and the
//! messages [`send_message`] encodes), `tokio` (async I/O and channels), `thiserror` (error
//! types), `rand` + `rand_chacha` (the seeded fault generator), `socketcan` on Linux only.
#![deny(missing_docs)]

pub mod candump;
mod choice;
pub mod csp;
pub mod faults;
pub mod formats;
mod send;
pub mod slcan;
#[cfg(target_os = "linux")]
pub mod socketcan_bus;
pub mod virtual_bus;

/// The frame type every backend carries (defined in `protocol`, so that the protocol's tests
/// and the fuzz targets use the same one).
pub use choice::BusChoice;
pub use protocol::CanFrame;
pub use send::{send_message, Sent};
use std::future::Future;

/// Everything that can go wrong on a bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Every other node is gone (in-process bus) or the socket was closed.
    #[error("bus closed: no other node is connected")]
    Closed,
    /// The interface does not exist.
    #[error("CAN interface '{0}' does not exist. Create a virtual one with `sudo scripts/vcan-setup {0}` (ip link add dev {0} type vcan && ip link set up {0}), or bring up a real one with `sudo ip link set {0} type can bitrate 1000000 && sudo ip link set up {0}`; or run on the in-process bus (`--bus virtual`)")]
    NoSuchInterface(String),
    /// The interface exists but is down.
    #[error("CAN interface '{0}' is down: bring it up with `sudo ip link set up {0}`")]
    InterfaceDown(String),
    /// The kernel has no SocketCAN support.
    #[error("this kernel has no SocketCAN (AF_CAN) support, so '{0}' cannot be opened: use the in-process bus (`--bus virtual`), or run inside the VM (scripts/vm-run)")]
    NoKernelSupport(String),
    /// Opening the interface needs privileges.
    #[error("permission denied opening CAN interface '{0}'")]
    PermissionDenied(String),
    /// The controller reported an error frame (bus-off, error passive, lost arbitration ...).
    #[error("CAN error frame on '{interface}': {description}")]
    ErrorFrame {
        /// Interface name.
        interface: String,
        /// The kernel's decoding of the error.
        description: String,
    },
    /// The transmit queue is full (the bus is flooded or nobody acknowledges).
    #[error("transmit queue of '{0}' full: bus flooded or no other node acknowledging")]
    TxQueueFull(String),
    /// Any other I/O error.
    #[error("I/O error on CAN interface '{interface}': {source}")]
    Io {
        /// Interface name.
        interface: String,
        /// The error.
        source: std::io::Error,
    },
}

impl BusError {
    /// Errors after which the bus may work again (interface down, error frame, full queue).
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            BusError::InterfaceDown(_) | BusError::ErrorFrame { .. } | BusError::TxQueueFull(_)
        )
    }
}

/// The seam every node talks through: send a frame to all others, receive the next frame.
///
/// A node never receives its own frames (as with SocketCAN's default of no own-message echo).
pub trait CanBus: Send {
    /// Puts `frame` on the bus.
    fn send(&mut self, frame: &CanFrame) -> impl Future<Output = Result<(), BusError>> + Send;
    /// Waits for the next frame from another node.
    fn recv(&mut self) -> impl Future<Output = Result<CanFrame, BusError>> + Send;
    /// Waits for the next frame at most `timeout`; `Ok(None)` when it ran out.
    fn recv_timeout(
        &mut self,
        timeout: std::time::Duration,
    ) -> impl Future<Output = Result<Option<CanFrame>, BusError>> + Send {
        async move {
            match tokio::time::timeout(timeout, self.recv()).await {
                Ok(r) => r.map(Some),
                Err(_) => Ok(None),
            }
        }
    }
    /// Waits for the next frame until `deadline`; `Ok(None)` when it passed. A frame already
    /// received is returned whatever the time: a caller holding a deadline reads no clock
    /// while frames are waiting (the in-process bus's lockstep, where a clock read per frame
    /// was a tenth of the loop).
    fn recv_until(
        &mut self,
        deadline: std::time::Instant,
    ) -> impl Future<Output = Result<Option<CanFrame>, BusError>> + Send {
        async move {
            self.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
                .await
        }
    }
    /// The interface name, for logs ("virtual" for the in-process bus).
    fn interface(&self) -> &str;
}

/// Any backend, chosen at run time (`--bus virtual`, `--bus vcan0`, `--bus can0`).
pub enum AnyBus {
    /// A node of the in-process bus.
    Virtual(virtual_bus::Node),
    /// A SocketCAN socket.
    #[cfg(target_os = "linux")]
    SocketCan(socketcan_bus::SocketCanBus),
}

impl AnyBus {
    /// Opens a SocketCAN interface by name, accepting only `ids` (plus error frames); empty
    /// `ids` accepts everything.
    pub fn open_socketcan(name: &str, ids: &[u16]) -> Result<Self, BusError> {
        #[cfg(target_os = "linux")]
        {
            socketcan_bus::SocketCanBus::open(name, ids).map(AnyBus::SocketCan)
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = ids;
            Err(BusError::NoKernelSupport(name.to_string()))
        }
    }
}

impl CanBus for AnyBus {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        match self {
            AnyBus::Virtual(n) => n.send(frame).await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(s) => s.send(frame).await,
        }
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        match self {
            AnyBus::Virtual(n) => n.recv().await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(s) => s.recv().await,
        }
    }

    async fn recv_timeout(
        &mut self,
        timeout: std::time::Duration,
    ) -> Result<Option<CanFrame>, BusError> {
        match self {
            AnyBus::Virtual(n) => n.recv_timeout(timeout).await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(s) => s.recv_timeout(timeout).await,
        }
    }

    async fn recv_until(
        &mut self,
        deadline: std::time::Instant,
    ) -> Result<Option<CanFrame>, BusError> {
        match self {
            AnyBus::Virtual(n) => n.recv_until(deadline).await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(s) => s.recv_until(deadline).await,
        }
    }

    fn interface(&self) -> &str {
        match self {
            AnyBus::Virtual(n) => n.interface(),
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(s) => s.interface(),
        }
    }
}
