//! SocketCAN backend (Linux): vcan for tests, can0 and friends for real hardware.

use crate::{BusError, CanBus, CanFrame};
use socketcan::{tokio::CanSocket, CanFilter, EmbeddedFrame, SocketOptions};
use std::io;
use std::time::Duration;

/// How often a receive that is waiting checks that its interface still exists.
const VANISH_CHECK: Duration = Duration::from_millis(500);

/// Requested socket receive buffer, bytes (about 4000 frames).
const RECV_BUFFER_BYTES: usize = 4 << 20;

/// A raw CAN socket on one interface.
pub struct SocketCanBus {
    socket: CanSocket,
    name: String,
    /// The interface's index at open (from sysfs; `None` without sysfs).
    ifindex: Option<String>,
}

fn sysfs_ifindex(name: &str) -> Option<String> {
    std::fs::read_to_string(format!("/sys/class/net/{name}/ifindex"))
        .ok()
        .map(|s| s.trim().to_string())
}

/// Maps an OS error on `name` to a message that says what to do.
fn classify(name: &str, e: io::Error) -> BusError {
    match e.raw_os_error() {
        // ENODEV at open; ENXIO when the interface is deleted under an open socket (a USB
        // adapter unplugged): the socket's ifindex no longer resolves.
        Some(19) | Some(6) => BusError::NoSuchInterface(name.to_string()),
        Some(97) => BusError::NoKernelSupport(name.to_string()), // EAFNOSUPPORT
        Some(100) => BusError::InterfaceDown(name.to_string()),  // ENETDOWN
        Some(105) => BusError::TxQueueFull(name.to_string()),    // ENOBUFS
        Some(1) | Some(13) => BusError::PermissionDenied(name.to_string()),
        _ if e.kind() == io::ErrorKind::NotFound => BusError::NoSuchInterface(name.to_string()),
        _ => BusError::Io {
            interface: name.to_string(),
            source: e,
        },
    }
}

impl SocketCanBus {
    /// Opens `name`, receiving only standard frames with an id in `ids` (all frames when empty)
    /// and every error frame.
    pub fn open(name: &str, ids: &[u16]) -> Result<Self, BusError> {
        let socket = CanSocket::open(name).map_err(|e| match classify(name, e) {
            // socketcan looks the name up before it makes the socket: check that the kernel
            // has AF_CAN at all, so the message says the right thing.
            BusError::NoSuchInterface(n) => {
                match <socketcan::CanSocket as socketcan::Socket>::open_iface(0) {
                    Err(e2) if e2.raw_os_error() == Some(97) => BusError::NoKernelSupport(n),
                    _ => BusError::NoSuchInterface(n),
                }
            }
            other => other,
        })?;
        if !ids.is_empty() {
            let filters: Vec<CanFilter> = ids
                .iter()
                .map(|&id| CanFilter::new(id as u32, 0x7FF | 0x4000_0000 | 0x8000_0000))
                .collect();
            socket
                .set_filters(&filters)
                .map_err(|e| classify(name, e))?;
        }
        socket
            .set_error_filter_accept_all()
            .map_err(|e| classify(name, e))?;
        // A deeper receive queue (the kernel's default holds a few hundred frames): a flood from
        // a foreign node, or a pause of this process, otherwise makes the kernel drop frames
        // silently. SOL_SOCKET = 1; SO_RCVBUFFORCE = 33 (root: past rmem_max), else SO_RCVBUF = 8
        // (capped at rmem_max). Failure is harmless: the default queue stays.
        let size = RECV_BUFFER_BYTES as i32;
        if socket.set_socket_option(1, 33, &size).is_err() {
            let _ = socket.set_socket_option(1, 8, &size);
        }
        Ok(Self {
            socket,
            name: name.to_string(),
            ifindex: sysfs_ifindex(name),
        })
    }

    /// Whether the interface was deleted (or deleted and made again) since the socket opened.
    /// The kernel then unbinds the socket: it would wait forever without an error.
    fn vanished(&self) -> bool {
        match &self.ifindex {
            Some(i) => sysfs_ifindex(&self.name).as_ref() != Some(i),
            None => false,
        }
    }

    fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
        if frame.is_remote_frame() {
            socketcan::CanFrame::new_remote(frame.id(), frame.dlc())
        } else {
            socketcan::CanFrame::new(frame.id(), frame.data())
        }
    }
}

impl CanBus for SocketCanBus {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let f = Self::to_socketcan(frame).ok_or_else(|| BusError::Io {
            interface: self.name.clone(),
            source: io::Error::new(io::ErrorKind::InvalidInput, "frame not representable"),
        })?;
        self.socket
            .write_frame(f)
            .await
            .map_err(|e| classify(&self.name, e))
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        let f = loop {
            match tokio::time::timeout(VANISH_CHECK, self.socket.read_frame()).await {
                Ok(r) => break r.map_err(|e| classify(&self.name, e))?,
                Err(_) if self.vanished() => {
                    return Err(BusError::NoSuchInterface(self.name.clone()))
                }
                Err(_) => continue,
            }
        };
        match f {
            socketcan::CanFrame::Data(d) => CanFrame::new(d.id(), d.data()),
            socketcan::CanFrame::Remote(r) => CanFrame::new_remote(r.id(), r.dlc()),
            socketcan::CanFrame::Error(e) => {
                return Err(BusError::ErrorFrame {
                    interface: self.name.clone(),
                    description: format!("{}", e.into_error()),
                })
            }
        }
        .ok_or_else(|| BusError::Io {
            interface: self.name.clone(),
            source: io::Error::new(io::ErrorKind::InvalidData, "bad frame from kernel"),
        })
    }

    fn interface(&self) -> &str {
        &self.name
    }
}
