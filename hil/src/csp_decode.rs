//! `hil csp-decode`: a recorded CSP run's wire frames (29-bit CFP, as `candump` saw them) back
//! into the native frames the packets carry, with [`bus::csp::CspSniffer`]. The VM test
//! `t08_csp.sh` checks that a two-process CSP run on vcan0 decodes into the frames the plant
//! logged.

use bus::candump::Writer;
use bus::csp::{CspAddrs, CspSniffer};
use bus::formats::{Format, Reader, Skipped};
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
    /// Frames the reassembly refused (out of sequence, no BEGIN, ...), each counted once
    /// (never more than `frames`).
    pub frames_refused: u64,
    /// Frames that are no classic data frame of the chosen channel (CAN FD, remote, error,
    /// other channel): not CFP, counted here.
    pub skipped: Skipped,
}

impl std::fmt::Display for DecodeCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "csp-decode: {} frames, {} packets decoded, {} packets rejected, {} frames refused by the reassembly",
            self.frames, self.packets, self.packets_rejected, self.frames_refused
        )?;
        if self.skipped.total() > 0 {
            write!(f, "; not CFP frames: {}", self.skipped.describe())?;
        }
        Ok(())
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
    decode_log(input, Format::Candump, None, out, version, addrs)
}

/// As [`decode`], for a log of any `format`, only its `channel` if named.
pub fn decode_log(
    input: impl BufRead,
    format: Format,
    channel: Option<&str>,
    out: impl Write,
    version: Version,
    addrs: CspAddrs,
) -> Result<DecodeCounts, String> {
    let mut sniffer = CspSniffer::new(version, addrs)?;
    let mut writer = Writer::new(out, "csp");
    let mut clock = std::time::Duration::ZERO;
    let mut frames_refused = 0;
    let refused_now = |s: &CspSniffer| {
        let (p, f) = s.counters();
        refused(p) + refused(f)
    };
    let mut skipped = Skipped::default();
    for record in Reader::new(format, input) {
        let rec = record.map_err(|e| e.to_string())?;
        let Some(frame) = skipped.usable(&rec, channel) else {
            continue;
        };
        let r = bus::candump::Record {
            time: rec.time,
            interface: rec.channel,
            frame,
        };
        // The reassembly's clock: the log's time stamps, never going back. candump's stamps
        // are not monotonic (frames of two senders arrive up to ~1 ms out of order), and a
        // stamp before a packet's BEGIN would make its buffer look 49 days old and expire it.
        clock = clock.max(r.time);
        let now_ms = clock.as_millis() as u32;
        let before = refused_now(&sniffer);
        let taken = sniffer.take(now_ms, &r.frame);
        // Both directions' reassemblies may refuse the same frame: it counts once.
        if refused_now(&sniffer) > before {
            frames_refused += 1;
        }
        for frame in taken.into_iter().flatten() {
            writer
                .write(r.time, &frame)
                .map_err(|e| format!("cannot write the decoded log: {e}"))?;
        }
    }
    writer
        .flush()
        .map_err(|e| format!("cannot write the decoded log: {e}"))?;
    Ok(DecodeCounts {
        frames: sniffer.frames,
        packets: sniffer.packets,
        packets_rejected: sniffer.packets_rejected,
        frames_refused,
        skipped,
    })
}

fn refused(c: &protocol::csp::Counters) -> u64 {
    u64::from(c.frame) + u64::from(c.rx_error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::candump::format_record;
    use bus::csp::{CspConfig, PORTS};
    use bus::CanFrame;
    use protocol::csp::{CspId, Packet, Transmit, Transmitter};
    use std::time::Duration;

    /// The CFP frames of one native frame sent by the flight node to the plant.
    fn wire(tx: &mut Transmitter, native: &CanFrame) -> Vec<CanFrame> {
        let cfg = CspConfig::flight(tx.version());
        let map = PORTS
            .iter()
            .find(|m| Some(m.id) == native.standard_id())
            .unwrap();
        let id = CspId {
            prio: map.prio,
            src: cfg.local,
            dst: cfg.peer,
            dport: map.port,
            sport: map.port,
            flags: 0,
        };
        let packet = Packet::new(id, embedded_can::Frame::data(native)).unwrap();
        match tx.send(&packet, None).unwrap() {
            Transmit::Frames(f) => f.map(|c| c.to_frame::<CanFrame>().unwrap()).collect(),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_time_stamp_going_back_mid_packet_does_not_lose_it() {
        for version in [Version::V1, Version::V2] {
            let mut d = [0u8; 8];
            d[0] = protocol::e2e::crc(protocol::id::DIPOLE_COMMAND, &d);
            let native = CanFrame::standard(protocol::id::DIPOLE_COMMAND, &d).unwrap();
            let mut tx = Transmitter::new(version, CspConfig::flight(version).local);
            let frames = wire(&mut tx, &native);
            assert!(frames.len() >= 2, "{version:?}: a two-frame packet");
            // A second packet's BEGIN stamped 1 ms before the first one's BEGIN, in between.
            let other = wire(&mut tx, &native);
            let t = Duration::from_secs(1_797_347_393);
            let mut log = String::new();
            log += &format_record(t, "vcan0", &frames[0]);
            log += "\n";
            log += &format_record(t - Duration::from_millis(1), "vcan0", &other[0]);
            log += "\n";
            for f in &frames[1..] {
                log += &format_record(t + Duration::from_millis(1), "vcan0", f);
                log += "\n";
            }
            let mut out = Vec::new();
            let c = decode(log.as_bytes(), &mut out, version, CspAddrs::default()).unwrap();
            assert_eq!(c.packets, 1, "{version:?}: {c}");
            let text = String::from_utf8(out).unwrap();
            assert!(text.contains("010#"), "{version:?}: {text}");
        }
    }
}
