//! The send path every node shares: encode a message, record the frame (the node's bus log),
//! put it on the bus, and tell a transient bus error (the frame is lost, the node goes on) from
//! a fatal one. What a node counts and logs for each outcome stays with the node.

use crate::{BusError, CanBus, CanFrame};
use protocol::{encode, EncodeError, Message};

/// What became of a message handed to [`send_message`] (fatal bus errors are `Err`).
#[derive(Debug)]
pub enum Sent {
    /// The frame is on the bus.
    Sent,
    /// The message could not be encoded (a non-finite value, say): nothing was recorded or
    /// sent, rather than garbage on the bus.
    NotEncoded(EncodeError),
    /// A transient bus error ([`BusError::is_transient`]): the frame is lost, the bus may work
    /// again.
    Dropped(BusError),
}

/// Encodes `m` with `counter`, hands the frame to `record` (before sending, as a bus log sees
/// it), then sends it on `bus`. A failing `record` or a fatal bus error is the `Err`.
pub async fn send_message<B, E>(
    bus: &mut B,
    m: &Message,
    counter: u8,
    record: impl FnOnce(&CanFrame) -> std::io::Result<()>,
) -> Result<Sent, E>
where
    B: CanBus,
    E: From<BusError> + From<std::io::Error>,
{
    let frame: CanFrame = match encode(m, counter) {
        Ok(f) => f,
        Err(e) => return Ok(Sent::NotEncoded(e)),
    };
    record(&frame)?;
    match bus.send(&frame).await {
        Ok(()) => Ok(Sent::Sent),
        Err(e) if e.is_transient() => Ok(Sent::Dropped(e)),
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{Heartbeat, NodeState, PlantHeartbeat};

    #[derive(Debug)]
    enum TestError {
        Bus(BusError),
        Io,
    }
    impl From<BusError> for TestError {
        fn from(e: BusError) -> Self {
            TestError::Bus(e)
        }
    }
    impl From<std::io::Error> for TestError {
        fn from(_: std::io::Error) -> Self {
            TestError::Io
        }
    }

    /// A bus whose sends fail with the queued errors, then succeed; it keeps what it sent.
    struct Scripted {
        errors: Vec<BusError>,
        sent: Vec<CanFrame>,
    }
    impl CanBus for Scripted {
        async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
            match self.errors.pop() {
                Some(e) => Err(e),
                None => {
                    self.sent.push(*frame);
                    Ok(())
                }
            }
        }
        async fn recv(&mut self) -> Result<CanFrame, BusError> {
            Err(BusError::Closed)
        }
        fn interface(&self) -> &str {
            "scripted"
        }
    }

    fn heartbeat() -> Message {
        Message::PlantHeartbeat(PlantHeartbeat(Heartbeat {
            state: NodeState::Running,
            faults: 0,
            rejected: 0,
            tick: 7,
            version: protocol::PROTOCOL_VERSION,
        }))
    }

    #[tokio::test]
    async fn records_then_sends_and_reports_each_outcome() {
        let mut bus = Scripted {
            errors: vec![BusError::Closed, BusError::TxQueueFull("x".into())],
            sent: Vec::new(),
        };
        let m = heartbeat();
        let mut logged = Vec::new();
        let mut rec = |f: &CanFrame| {
            logged.push(*f);
            Ok(())
        };
        // Transient: lost, not fatal, but recorded (the log shows what the node tried).
        let r: Result<Sent, TestError> = send_message(&mut bus, &m, 1, &mut rec).await;
        assert!(
            matches!(r, Ok(Sent::Dropped(BusError::TxQueueFull(_)))),
            "{r:?}"
        );
        // Fatal.
        let r: Result<Sent, TestError> = send_message(&mut bus, &m, 2, &mut rec).await;
        assert!(matches!(r, Err(TestError::Bus(BusError::Closed))), "{r:?}");
        // Sent, and the frame recorded is the frame sent.
        let r: Result<Sent, TestError> = send_message(&mut bus, &m, 3, &mut rec).await;
        assert!(matches!(r, Ok(Sent::Sent)), "{r:?}");
        assert_eq!(logged.len(), 3);
        assert_eq!(bus.sent, [logged[2]]);
        // A failing recorder stops the send.
        let r: Result<Sent, TestError> =
            send_message(&mut bus, &m, 4, |_| Err(std::io::Error::other("disk full"))).await;
        assert!(matches!(r, Err(TestError::Io)), "{r:?}");
        assert_eq!(bus.sent.len(), 1);
        // Not encodable: nothing recorded, nothing sent.
        let bad = Message::DipoleCommand(protocol::DipoleCommand {
            tick: 0,
            m_x_am2: f64::NAN,
            enable: true,
            saturated: false,
        });
        let r: Result<Sent, TestError> = send_message(&mut bus, &bad, 5, |_| panic!()).await;
        assert!(matches!(r, Ok(Sent::NotEncoded(_))), "{r:?}");
        assert_eq!(bus.sent.len(), 1);
    }
}
