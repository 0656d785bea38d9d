//! A bridge between a serial line speaking slcan (LAWICEL ASCII, see [`protocol::slcan`]) and
//! any [`CanBus`]: what a USB-CAN adapter does in hardware, here for a node whose CAN is a
//! UART, such as the flight firmware in QEMU (`hil run --flight mcu`).
//!
//! The serial line is any byte stream (a TCP socket to QEMU's `-serial tcp:` chardev, a pty, a
//! pipe). Frames from the bus go out as `t`/`T` lines; lines from the line are parsed, frames
//! put on the bus, and everything else counted: adapter replies (`\r`, BEL), the firmware's
//! `X` step reports (kept, in order, for the harness's timing), and bad input (garbage,
//! overlong lines, frames cut mid-line), which is counted by reason and skipped.
//!
//! Frames from the line are held until the step report that ends their step and then put on
//! the bus together (or, with [`BridgeOptions::hold_until_report`] off, at the end of each
//! read), so that a lockstep peer sees a step's whole answer at once, as from the host node.

use crate::{BusError, CanBus, CanFrame};
use protocol::slcan::{self, Bitrate, Command, LineReader, StepReport};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// How the bridge runs.
#[derive(Debug, Clone, Copy)]
pub struct BridgeOptions {
    /// Sent at the start (`C`, `Sn`, `O`): the line's CAN bitrate.
    pub bitrate: Bitrate,
    /// Hold frames from the line until the next step report (lockstep with the firmware).
    pub hold_until_report: bool,
    /// At most this many frames held; more are put on the bus at once (a peer that never
    /// reports cannot grow the buffer).
    pub max_held: usize,
}

impl Default for BridgeOptions {
    fn default() -> Self {
        Self {
            bitrate: Bitrate::M1,
            hold_until_report: true,
            max_held: 64,
        }
    }
}

/// What the bridge counted.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    /// Frames from the bus written to the line.
    pub frames_to_line: u64,
    /// Frames from the line put on the bus.
    pub frames_to_bus: u64,
    /// Lines from the line, parsed and refused by reason.
    pub lines: slcan::Counts,
    /// Error replies (BEL) from the line's end.
    pub error_replies: u64,
    /// Commands from the line that a bus node does not send (`O`, `S6`, ...): ignored.
    pub ignored_commands: u64,
    /// The step reports, in order.
    pub steps: Vec<StepReport>,
}

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The bus failed for good.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// The serial line failed.
    #[error("serial line: {0}")]
    Serial(#[from] std::io::Error),
}

/// Bridges `line` and `bus` until the line closes (`Ok`, with the counts) or either fails.
/// `report` is updated as it goes, so a caller that drops this future still has the counts.
pub async fn bridge<S, B>(
    line: &mut S,
    bus: &mut B,
    opts: BridgeOptions,
    report: &mut BridgeReport,
) -> Result<(), BridgeError>
where
    S: AsyncRead + AsyncWrite + Unpin + Send,
    B: CanBus,
{
    let mut start = Vec::new();
    for c in [
        Command::Close,
        Command::Bitrate(opts.bitrate),
        Command::Open,
    ] {
        start.extend_from_slice(slcan::emit(&c).as_bytes());
    }
    line.write_all(&start).await?;
    let mut reader = LineReader::new();
    let mut held: Vec<CanFrame> = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        tokio::select! {
            n = line.read(&mut buf) => {
                let n = n?;
                if n == 0 {
                    reader.discard_partial();
                    report.lines = *reader.counts();
                    flush(bus, &mut held, report).await?;
                    return Ok(());
                }
                for &b in &buf[..n] {
                    match reader.push(b) {
                        None | Some(Err(_)) => {}
                        Some(Ok(Command::Frame(f))) => {
                            held.push(f);
                            if held.len() >= opts.max_held {
                                flush(bus, &mut held, report).await?;
                            }
                        }
                        Some(Ok(Command::StepReport(r))) => {
                            report.steps.push(r);
                            flush(bus, &mut held, report).await?;
                        }
                        Some(Ok(Command::ErrorReply)) => report.error_replies += 1,
                        Some(Ok(_)) => report.ignored_commands += 1,
                    }
                }
                report.lines = *reader.counts();
                if !opts.hold_until_report {
                    flush(bus, &mut held, report).await?;
                }
            }
            f = bus.recv() => {
                let f = match f {
                    Ok(f) => f,
                    Err(e) if e.is_transient() => continue,
                    Err(e) => return Err(e.into()),
                };
                line.write_all(slcan::emit_frame(&f).as_bytes()).await?;
                report.frames_to_line += 1;
            }
        }
    }
}

/// Puts the held frames on the bus, in order, without yielding between them on a bus whose
/// send does not wait (the in-process bus).
async fn flush<B: CanBus>(
    bus: &mut B,
    held: &mut Vec<CanFrame>,
    report: &mut BridgeReport,
) -> Result<(), BusError> {
    for f in held.drain(..) {
        match bus.send(&f).await {
            Ok(()) => report.frames_to_bus += 1,
            Err(e) if e.is_transient() => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::virtual_bus::VirtualBus;
    use std::time::Duration;

    #[test]
    fn frames_cross_both_ways_and_bad_lines_are_counted_and_skipped() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let vbus = VirtualBus::new();
            let mut bridge_node = vbus.connect();
            let mut peer = vbus.connect();
            let (mut ours, mut theirs) = tokio::io::duplex(4096);
            let mut report = BridgeReport::default();
            let line_end = async {
                // The start-up commands come first.
                let mut got = [0u8; 7];
                theirs.read_exact(&mut got).await.unwrap();
                assert_eq!(&got, b"C\rS8\rO\r");
                // Garbage, an overlong line, a frame cut mid-line, then good frames and a
                // report; BEL and an `O` are counted, not put on the bus.
                let mut input = Vec::new();
                input.extend_from_slice(b"\x07zzz\r");
                input.extend_from_slice(&[b'1'; 100]);
                input.extend_from_slice(b"\rt12\r");
                input.extend_from_slice(b"t1232ABCD\rO\rt7FF0\rX0001000000400000\r");
                theirs.write_all(&input).await.unwrap();
                // A frame from the bus reaches the line.
                let mut out = [0u8; 8];
                theirs.read_exact(&mut out).await.unwrap();
                assert_eq!(&out, b"t3211EE\r");
                // A final partial line at the close is counted too.
                theirs.write_all(b"t5").await.unwrap();
                drop(theirs);
            };
            let peer_end = async {
                let a = peer.recv_timeout(Duration::from_secs(5)).await.unwrap();
                let b = peer.recv_timeout(Duration::from_secs(5)).await.unwrap();
                peer.send(&CanFrame::standard(0x321, &[0xEE]).unwrap())
                    .await
                    .unwrap();
                (a, b, peer)
            };
            let (r, _, (a, b, _peer)) = tokio::join!(
                bridge(
                    &mut ours,
                    &mut bridge_node,
                    BridgeOptions::default(),
                    &mut report
                ),
                line_end,
                peer_end
            );
            r.unwrap();
            assert_eq!(a, Some(CanFrame::standard(0x123, &[0xAB, 0xCD]).unwrap()));
            assert_eq!(b, Some(CanFrame::standard(0x7FF, &[]).unwrap()));
            assert_eq!(report.frames_to_bus, 2);
            assert_eq!(report.frames_to_line, 1);
            assert_eq!(report.error_replies, 1);
            assert_eq!(report.ignored_commands, 1);
            assert_eq!(
                report.steps,
                vec![StepReport {
                    tick: 1,
                    ticks: 0x40,
                    line_errors: 0
                }]
            );
            // zzz, the overlong line, the cut "t12", "t5" at the close.
            assert_eq!(report.lines.rejected(), 4, "{:?}", report.lines);
        });
    }
}
