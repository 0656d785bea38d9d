//! Why a step's DipoleCommand did not count: the frames the checker rejected, read as far as
//! their bytes allow, so the log can name the frame and the reason instead of asking whether
//! the flight software runs.

use bus::CanFrame;
use protocol::checker::Verdict;
use protocol::{DecodeError, Message};

/// A DipoleCommand frame the checker rejected, as far as its bytes can be read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RejectedCommand {
    verdict: Verdict,
    /// Counter nibble of byte 1 (as received: unchecked when the CRC failed).
    counter: Option<u8>,
    /// Tick echo of bytes 2..3 (as received).
    tick: Option<u16>,
    error: Option<DecodeError>,
}

impl RejectedCommand {
    pub(super) fn read(frame: &CanFrame, checked: &protocol::checker::Checked) -> Self {
        use embedded_can::Frame;
        let d = frame.data();
        let (counter, tick) = match checked.decoded {
            Some(dec) => (
                Some(dec.counter),
                match dec.message {
                    Message::DipoleCommand(c) => Some(c.tick),
                    _ => None,
                },
            ),
            None => (
                d.get(1).map(|b| b & 0x0F),
                (d.len() >= 4).then(|| u16::from_le_bytes([d[2], d[3]])),
            ),
        };
        Self {
            verdict: checked.verdict,
            counter,
            tick,
            error: checked.error,
        }
    }

    /// "DipoleCommand (id 0x010, tick echo 7, counter 7) rejected: WrongSequence (...)".
    pub(super) fn describe(&self) -> String {
        let opt = |v: Option<String>| v.unwrap_or_else(|| "?".into());
        let why = match self.verdict {
            Verdict::Repeated => {
                "same counter as the last accepted DipoleCommand (a duplicate)".to_string()
            }
            Verdict::WrongSequence => "counter more than 4 ahead of the last accepted DipoleCommand's, or behind it: use counter = tick mod 16".to_string(),
            Verdict::CrcError => match self.error {
                Some(DecodeError::Crc { expected, got, .. }) => format!("byte 0 is 0x{got:02X}, the CRC-8 of the id and bytes 1..7 is 0x{expected:02X}"),
                _ => "CRC mismatch".to_string(),
            },
            Verdict::WrongLength => match self.error {
                Some(DecodeError::WrongLength { len, .. }) => format!("DLC {len}, must be 8"),
                _ => "DLC must be 8".to_string(),
            },
            _ => match self.error {
                Some(DecodeError::InvalidValue { field, .. }) => format!("field {field}: value the protocol does not define (enable = 0 needs m_x = 0; flag bits 6-7 must be 0)"),
                Some(e) => e.to_string(),
                None => "contents not valid".to_string(),
            },
        };
        format!(
            "DipoleCommand (id 0x{:03X}, tick echo {}, counter {}) rejected: {:?} ({why})",
            protocol::id::DIPOLE_COMMAND,
            opt(self.tick.map(|t| t.to_string())),
            opt(self.counter.map(|c| c.to_string())),
            self.verdict,
        )
    }
}

/// What arrived for the current step besides an accepted command of its own tick.
#[derive(Debug, Default)]
pub(super) struct StepAnswers {
    /// The last rejected DipoleCommand frame, and how many were rejected.
    pub(super) rejected: Option<RejectedCommand>,
    pub(super) rejected_n: u32,
    /// The tick echo of the last accepted command for another tick.
    pub(super) other_tick: Option<u16>,
}
