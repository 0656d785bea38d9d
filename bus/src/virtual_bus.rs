//! The in-process virtual bus: every frame a node sends reaches every other node, in order.
//!
//! Delivery is through unbounded channels, so a send never blocks and never drops (a real bus
//! would arbitrate; here frames keep the order they were sent in, which keeps lockstep runs
//! deterministic). Nodes may join at any time; a dropped node leaves the bus.
//!
//! **Virtual time** (opt-in, for lockstep runs): when every node is waiting to receive and no
//! frame is in flight, nothing can happen until a timeout fires, so the bus fires the earliest
//! pending timeout at once instead of letting the wall clock run it out. A lost frame then
//! costs no wall time, and the order of events does not depend on how fast the machine is.

use crate::{BusError, CanBus, CanFrame};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, Notify};

struct Member {
    id: u64,
    tx: mpsc::UnboundedSender<CanFrame>,
    queued: usize,
    /// `Some(None)`: waiting without a timeout; `Some(Some(d))`: waiting until d.
    waiting: Option<Option<Instant>>,
}

#[derive(Default)]
struct State {
    next_id: u64,
    members: Vec<Member>,
    virtual_time: bool,
    /// The node whose timeout the bus fired (it returns `None` from `recv_timeout`).
    fired: Option<u64>,
}

impl State {
    /// Under virtual time and with everything quiet, the waiter with the earliest deadline.
    fn due(&self) -> Option<u64> {
        if !self.virtual_time
            || self
                .members
                .iter()
                .any(|m| m.queued > 0 || m.waiting.is_none())
        {
            return None;
        }
        self.members
            .iter()
            .filter_map(|m| m.waiting.flatten().map(|d| (d, m.id)))
            .min()
            .map(|(_, id)| id)
    }
}

/// The shared medium. Cheap to clone; clones are the same bus.
#[derive(Clone, Default)]
pub struct VirtualBus {
    state: Arc<Mutex<State>>,
    wake: Arc<Notify>,
}

impl VirtualBus {
    /// A new, empty bus (wall-clock timeouts).
    pub fn new() -> Self {
        Self::default()
    }

    /// A new bus with virtual time (see the module docs): for lockstep runs.
    pub fn with_virtual_time() -> Self {
        let b = Self::default();
        b.lock().virtual_time = true;
        b
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Connects a new node.
    pub fn connect(&self) -> Node {
        let (tx, rx) = mpsc::unbounded_channel();
        let mut s = self.lock();
        s.next_id += 1;
        let id = s.next_id;
        s.members.push(Member {
            id,
            tx,
            queued: 0,
            waiting: None,
        });
        Node {
            id,
            bus: self.clone(),
            rx,
        }
    }

    /// Number of connected nodes.
    pub fn nodes(&self) -> usize {
        self.lock().members.len()
    }

    fn broadcast(&self, from: u64, frame: &CanFrame) -> Result<(), BusError> {
        let mut s = self.lock();
        for m in s.members.iter_mut().filter(|m| m.id != from) {
            if m.tx.send(*frame).is_ok() {
                m.queued += 1;
            }
        }
        drop(s);
        self.wake.notify_waiters();
        Ok(())
    }

    fn leave(&self, id: u64) {
        self.lock().members.retain(|m| m.id != id);
        self.wake.notify_waiters();
    }

    fn set_waiting(&self, id: u64, w: Option<Option<Instant>>) {
        let mut s = self.lock();
        if let Some(m) = s.members.iter_mut().find(|m| m.id == id) {
            m.waiting = w;
        }
        if w.is_some() {
            if let Some(due) = s.due() {
                s.fired = Some(due);
                drop(s);
                self.wake.notify_waiters();
            }
        }
    }

    fn take_fired(&self, id: u64) -> bool {
        let mut s = self.lock();
        if s.fired == Some(id) {
            s.fired = None;
            true
        } else {
            false
        }
    }

    fn received(&self, id: u64) {
        let mut s = self.lock();
        if let Some(m) = s.members.iter_mut().find(|m| m.id == id) {
            m.queued = m.queued.saturating_sub(1);
            m.waiting = None;
        }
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
        let f = self.rx.try_recv().ok();
        if f.is_some() {
            self.bus.received(self.id);
        }
        f
    }

    /// The bus this node is on (to connect more nodes).
    pub fn bus(&self) -> &VirtualBus {
        &self.bus
    }

    async fn wait(&mut self, deadline: Option<Instant>) -> Result<Option<CanFrame>, BusError> {
        if let Some(f) = self.try_recv() {
            return Ok(Some(f));
        }
        self.bus.set_waiting(self.id, Some(deadline));
        // Cleared however the wait ends, also when the future is dropped (a cancelled recv
        // must not leave the node counted as waiting, or virtual time could fire too early).
        struct Unwait(VirtualBus, u64);
        impl Drop for Unwait {
            fn drop(&mut self) {
                self.0.set_waiting(self.1, None);
                self.0.take_fired(self.1);
            }
        }
        let _unwait = Unwait(self.bus.clone(), self.id);
        let wake = self.bus.wake.clone();
        let result = loop {
            let notified = wake.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            if self.bus.take_fired(self.id) {
                break Ok(None);
            }
            if let Some(f) = self.try_recv() {
                break Ok(Some(f));
            }
            let sleep = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d.into()).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                biased;
                f = self.rx.recv() => {
                    break match f {
                        Some(f) => {
                            self.bus.received(self.id);
                            Ok(Some(f))
                        }
                        None => Err(BusError::Closed),
                    };
                }
                _ = &mut notified => {}
                _ = sleep => break Ok(None),
            }
        };
        // `_unwait` clears the waiting mark; a fire aimed at this node that raced with a frame
        // is void.
        result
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
        match self.wait(None).await? {
            Some(f) => Ok(f),
            None => Err(BusError::Closed),
        }
    }

    async fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        // A waiting frame needs no deadline, so no clock read.
        if let Some(f) = self.try_recv() {
            return Ok(Some(f));
        }
        self.wait(Some(Instant::now() + timeout)).await
    }

    async fn recv_until(&mut self, deadline: Instant) -> Result<Option<CanFrame>, BusError> {
        self.wait(Some(deadline)).await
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

    #[tokio::test]
    async fn virtual_time_fires_the_earliest_timeout_without_waiting() {
        let bus = VirtualBus::with_virtual_time();
        let mut a = bus.connect();
        let mut b = bus.connect();
        let start = Instant::now();
        // Both wait, a for 10 s and b for 20 s, nothing in flight: a's timeout (the earliest)
        // fires at once; then a sends, which is what b gets.
        let (ra, rb) = tokio::join!(
            async {
                let r = a.recv_timeout(Duration::from_secs(10)).await;
                a.send(&CanFrame::standard(3, &[]).unwrap()).await.unwrap();
                r
            },
            b.recv_timeout(Duration::from_secs(20))
        );
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "virtual time must not wait"
        );
        assert_eq!(ra.unwrap(), None);
        assert_eq!(rb.unwrap().and_then(|f| f.standard_id()), Some(3));
        // With a frame in flight nothing fires: it is delivered.
        a.send(&CanFrame::standard(7, &[]).unwrap()).await.unwrap();
        assert_eq!(
            b.recv_timeout(Duration::from_secs(10))
                .await
                .unwrap()
                .map(|f| f.standard_id()),
            Some(Some(7))
        );
    }

    #[tokio::test]
    async fn a_cancelled_wait_does_not_count_as_waiting() {
        let bus = VirtualBus::with_virtual_time();
        let mut a = bus.connect();
        let mut b = bus.connect();
        // a's recv is cancelled by an outer timeout; a is then busy, not waiting ...
        let _ = tokio::time::timeout(Duration::from_millis(10), a.recv()).await;
        // ... so b's timeout must run on the wall clock, not fire at once.
        let start = Instant::now();
        assert_eq!(
            b.recv_timeout(Duration::from_millis(100)).await.unwrap(),
            None
        );
        assert!(start.elapsed() >= Duration::from_millis(100));
    }

    #[tokio::test]
    async fn wall_time_without_virtual_time() {
        let bus = VirtualBus::new();
        let mut a = bus.connect();
        let _b = bus.connect();
        let start = Instant::now();
        assert_eq!(
            a.recv_timeout(Duration::from_millis(50)).await.unwrap(),
            None
        );
        assert!(start.elapsed() >= Duration::from_millis(50));
    }
}
