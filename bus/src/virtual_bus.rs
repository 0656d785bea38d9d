//! The in-process virtual bus: every frame a node sends reaches every other node, in order.
//!
//! Delivery is through unbounded channels, so a send never blocks and never drops (a real bus
//! would arbitrate; here frames keep the order they were sent in, which keeps lockstep runs
//! deterministic). Nodes may join at any time; a dropped node leaves the bus.

use crate::{BusError, CanBus, CanFrame};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;

struct Member {
    id: u64,
    tx: mpsc::UnboundedSender<CanFrame>,
}

/// The shared medium. Cheap to clone; clones are the same bus.
#[derive(Clone, Default)]
pub struct VirtualBus {
    members: Arc<Mutex<(u64, Vec<Member>)>>,
}

impl VirtualBus {
    /// A new, empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    /// Connects a new node.
    pub fn connect(&self) -> Node {
        let (tx, rx) = mpsc::unbounded_channel();
        let mut m = self.members.lock().unwrap_or_else(|p| p.into_inner());
        m.0 += 1;
        let id = m.0;
        m.1.push(Member { id, tx });
        Node {
            id,
            bus: self.clone(),
            rx,
        }
    }

    /// Number of connected nodes.
    pub fn nodes(&self) -> usize {
        self.members
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .1
            .len()
    }

    fn broadcast(&self, from: u64, frame: &CanFrame) -> Result<(), BusError> {
        let mut m = self.members.lock().unwrap_or_else(|p| p.into_inner());
        // Forget members whose node was dropped.
        m.1.retain(|x| !x.tx.is_closed());
        for x in m.1.iter().filter(|x| x.id != from) {
            let _ = x.tx.send(*frame);
        }
        Ok(())
    }

    fn leave(&self, id: u64) {
        self.members
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .1
            .retain(|x| x.id != id);
    }
}

/// One node's connection to a [`VirtualBus`].
pub struct Node {
    id: u64,
    bus: VirtualBus,
    rx: mpsc::UnboundedReceiver<CanFrame>,
}

impl Node {
    /// A frame already waiting, without blocking.
    pub fn try_recv(&mut self) -> Option<CanFrame> {
        self.rx.try_recv().ok()
    }

    /// The bus this node is on (to connect more nodes).
    pub fn bus(&self) -> &VirtualBus {
        &self.bus
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        self.bus.leave(self.id);
    }
}

impl CanBus for Node {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.bus.broadcast(self.id, frame)
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        // Every sender handle lives in the bus, which this node keeps alive: the channel never
        // closes while the node exists, so `None` cannot happen; map it anyway.
        self.rx.recv().await.ok_or(BusError::Closed)
    }

    fn interface(&self) -> &str {
        "virtual"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn broadcasts_to_every_other_node_in_order() {
        let bus = VirtualBus::new();
        let mut a = bus.connect();
        let mut b = bus.connect();
        let mut c = bus.connect();
        for i in 0..100u16 {
            a.send(&CanFrame::standard(i, &[i as u8]).unwrap())
                .await
                .unwrap();
        }
        for n in [&mut b, &mut c] {
            for i in 0..100u16 {
                assert_eq!(n.recv().await.unwrap().standard_id(), Some(i));
            }
            assert!(n.try_recv().is_none());
        }
        assert!(a.try_recv().is_none(), "a node does not hear itself");
        drop(c);
        assert_eq!(bus.nodes(), 2);
        b.send(&CanFrame::standard(1, &[]).unwrap()).await.unwrap();
        assert_eq!(a.recv().await.unwrap().standard_id(), Some(1));
    }
}
