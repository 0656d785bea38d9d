//! `hil csp-decode`: a recorded CSP run's wire frames (29-bit CFP, as `candump` saw them) back
//! into the native frames the packets carry, with [`bus::csp::CspSniffer`]. The VM test
//! `t08_csp.sh` checks that a two-process CSP run on vcan0 decodes into the frames the plant
//! logged.

use bus::candump::{Reader, Writer};
use bus::csp::{CspAddrs, CspSniffer};
use protocol::csp::Version;
use std::io::{BufRead, Write};

/// What [`decode`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeCounts {
    /// Frames read.
    pub frames: u64,
    /// Packets decoded into native frames (written).
    pub packets: u64,
    /// Completed packets from one node to the other that carry no native message.
    pub packets_rejected: u64,
    /// Frames the reassembly refused (out of sequence, no BEGIN, ...), both sides.
    pub frames_refused: u64,
}

impl std::fmt::Display for DecodeCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "csp-decode: {} frames, {} packets decoded, {} packets rejected, {} frames refused by the reassembly",
            self.frames, self.packets, self.packets_rejected, self.frames_refused
        )
    }
}

/// Reads the candump log `input`, writes the decoded native frames to `out` as a candump log
/// (interface `csp`). A malformed or truncated line is an error naming its line.
pub fn decode(
    input: impl BufRead,
    out: impl Write,
    version: Version,
    addrs: CspAddrs,
) -> Result<DecodeCounts, String> {
    let mut sniffer = CspSniffer::new(version, addrs)?;
    let mut writer = Writer::new(out, "csp");
    for record in Reader::new(input) {
        let r = record.map_err(|e| e.to_string())?;
        // The reassembly's clock: wrapping milliseconds of the log's time stamps.
        let now_ms = r.time.as_millis() as u32;
        for frame in sniffer.take(now_ms, &r.frame).into_iter().flatten() {
            writer
                .write(r.time, &frame)
                .map_err(|e| format!("cannot write the decoded log: {e}"))?;
        }
    }
    writer
        .flush()
        .map_err(|e| format!("cannot write the decoded log: {e}"))?;
    let (p, f) = sniffer.counters();
    Ok(DecodeCounts {
        frames: sniffer.frames,
        packets: sniffer.packets,
        packets_rejected: sniffer.packets_rejected,
        frames_refused: refused(p) + refused(f),
    })
}

fn refused(c: &protocol::csp::Counters) -> u64 {
    u64::from(c.frame) + u64::from(c.rx_error)
}
