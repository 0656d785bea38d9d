//! The fixed CAN message protocol shared by the plant simulator and the flight software.
//!
//! `no_std`, no allocation, generic over [`embedded_can::Frame`], so the same crate runs in
//! an on-board computer's firmware (bxcan, mcp2515 and socketcan all implement that trait).
//!
//! * [`messages`]: the typed messages, one `Repr`-style struct each, and their ids.
//! * [`encode`] / [`decode`]: a message to a frame and back, with the E2E fields ([`e2e`]).
//! * [`checker`]: the receiver side: classifies every frame (ok, repeated, wrong sequence,
//!   CRC error, wrong length, unknown id) and counts.
//! * [`scale`]: the scaled-integer encodings and the reasons for them.
//! * [`csp`]: CSP packets over CAN (libcsp's CFP v1 and v2 on 29-bit ids), bit-exact with
//!   libcsp: headers, fragmentation, reassembly, the CRC-32 option.
//! * [`slcan`]: the serial-line CAN (LAWICEL ASCII) lines of USB-CAN adapters and `slcand`.
//! * [`CanFrame`]: a small concrete frame type (the bus's, the tests' and the fuzz targets').
//!
//! `PROTOCOL.md` beside this crate has the frame table and the timing; `qli_adcs.dbc` describes
//! every frame for cantools, SavvyCAN or CANoe.
#![no_std]
#![deny(missing_docs)]

pub mod checker;
pub mod csp;
pub mod e2e;
mod frame;
pub mod messages;
pub mod scale;
pub mod slcan;

use embedded_can::{Frame, Id, StandardId};
pub use frame::CanFrame;
pub use messages::*;

/// Every frame of the protocol is a classic CAN frame of exactly this many bytes.
pub const FRAME_LEN: usize = 8;

/// Any message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// See [`DipoleCommand`].
    DipoleCommand(DipoleCommand),
    /// See [`Sync`].
    Sync(Sync),
    /// See [`Gyro`].
    Gyro(Gyro),
    /// See [`Mag`].
    Mag(Mag),
    /// See [`FlightStatus`].
    FlightStatus(FlightStatus),
    /// See [`MpcStatus`].
    MpcStatus(MpcStatus),
    /// See [`PlantHeartbeat`].
    PlantHeartbeat(PlantHeartbeat),
    /// See [`FlightHeartbeat`].
    FlightHeartbeat(FlightHeartbeat),
}

impl Message {
    /// The 11-bit identifier this message is sent under.
    pub fn id(&self) -> u16 {
        match self {
            Message::DipoleCommand(_) => id::DIPOLE_COMMAND,
            Message::Sync(_) => id::SYNC,
            Message::Gyro(_) => id::GYRO,
            Message::Mag(_) => id::MAG,
            Message::FlightStatus(_) => id::FLIGHT_STATUS,
            Message::MpcStatus(_) => id::MPC_STATUS,
            Message::PlantHeartbeat(_) => id::PLANT_HEARTBEAT,
            Message::FlightHeartbeat(_) => id::FLIGHT_HEARTBEAT,
        }
    }

    /// A short name, as in the DBC file.
    pub fn name(&self) -> &'static str {
        name_of(self.id()).unwrap_or("?")
    }

    /// Writes bytes 1..8 (flag nibble and payload) of the frame.
    pub fn emit_payload(&self, d: &mut [u8; FRAME_LEN]) -> Result<(), EncodeError> {
        match self {
            Message::DipoleCommand(m) => m.emit(d),
            Message::Sync(m) => m.emit(d),
            Message::Gyro(m) => m.emit(d),
            Message::Mag(m) => m.emit(d),
            Message::FlightStatus(m) => m.emit(d),
            Message::MpcStatus(m) => m.emit(d),
            Message::PlantHeartbeat(m) => m.emit(d),
            Message::FlightHeartbeat(m) => m.emit(d),
        }
    }

    /// Reads a message of id `id` from bytes 1..8 (the CRC must have been checked already).
    pub fn parse_payload(id: u16, d: &[u8; FRAME_LEN]) -> Result<Self, DecodeError> {
        if d[1] & reserved_flags(id)? != 0 {
            return Err(DecodeError::InvalidValue {
                id,
                field: "reserved flag",
            });
        }
        Ok(match id {
            id::DIPOLE_COMMAND => Message::DipoleCommand(DipoleCommand::parse(d)?),
            id::SYNC => Message::Sync(Sync::parse(d)?),
            id::GYRO => Message::Gyro(Gyro::parse(d)?),
            id::MAG => Message::Mag(Mag::parse(d)?),
            id::FLIGHT_STATUS => Message::FlightStatus(FlightStatus::parse(d)?),
            id::MPC_STATUS => Message::MpcStatus(MpcStatus::parse(d)?),
            id::PLANT_HEARTBEAT => Message::PlantHeartbeat(PlantHeartbeat::parse(d)?),
            id::FLIGHT_HEARTBEAT => Message::FlightHeartbeat(FlightHeartbeat::parse(d)?),
            other => return Err(DecodeError::UnknownId(other)),
        })
    }
}

/// The DBC name of a protocol id.
pub fn name_of(id: u16) -> Option<&'static str> {
    Some(match id {
        id::DIPOLE_COMMAND => "DipoleCommand",
        id::SYNC => "Sync",
        id::GYRO => "Gyro",
        id::MAG => "Mag",
        id::FLIGHT_STATUS => "FlightStatus",
        id::MPC_STATUS => "MpcStatus",
        id::PLANT_HEARTBEAT => "PlantHeartbeat",
        id::FLIGHT_HEARTBEAT => "FlightHeartbeat",
        _ => return None,
    })
}

/// Flag bits (of byte 1's high nibble) that a message does not use and must be zero.
fn reserved_flags(id: u16) -> Result<u8, DecodeError> {
    Ok(match id {
        id::DIPOLE_COMMAND => 0xC0,
        id::SYNC => 0x80,
        id::GYRO | id::MAG => 0x00,
        id::FLIGHT_STATUS => 0x80,
        id::MPC_STATUS => 0x80,
        id::PLANT_HEARTBEAT | id::FLIGHT_HEARTBEAT => 0xF0,
        other => return Err(DecodeError::UnknownId(other)),
    })
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// A value was NaN or infinite.
    NotFinite {
        /// The offending field.
        field: &'static str,
    },
    /// A value cannot be represented and clipping it would be wrong (e.g. time).
    OutOfRange {
        /// The offending field.
        field: &'static str,
    },
    /// The counter was above [`e2e::COUNTER_MAX`].
    BadCounter(u8),
    /// The frame type refused the id or data (never for a conforming `Frame`).
    Frame,
}

/// Why a frame is not a valid frame of this protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// An 11-bit id the protocol does not define.
    UnknownId(u16),
    /// A 29-bit id: the protocol uses only standard ids.
    ExtendedId(u32),
    /// A remote (RTR) frame: the protocol never requests data.
    Remote(u16),
    /// A known id with a DLC other than 8.
    WrongLength {
        /// The frame's id.
        id: u16,
        /// Its DLC.
        len: usize,
    },
    /// The CRC byte does not match the data id and payload.
    Crc {
        /// The frame's id.
        id: u16,
        /// The CRC the payload should have.
        expected: u8,
        /// The CRC byte received.
        got: u8,
    },
    /// The CRC holds but a field has a value the protocol does not define.
    InvalidValue {
        /// The frame's id.
        id: u16,
        /// The offending field.
        field: &'static str,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::UnknownId(id) => write!(f, "unknown id 0x{id:03X}"),
            DecodeError::ExtendedId(id) => {
                write!(f, "extended id 0x{id:08X} (protocol uses 11-bit ids)")
            }
            DecodeError::Remote(id) => write!(f, "remote frame on id 0x{id:03X}"),
            DecodeError::WrongLength { id, len } => {
                write!(f, "id 0x{id:03X}: DLC {len}, expected {FRAME_LEN}")
            }
            DecodeError::Crc { id, expected, got } => {
                write!(
                    f,
                    "id 0x{id:03X}: CRC 0x{got:02X}, expected 0x{expected:02X}"
                )
            }
            DecodeError::InvalidValue { id, field } => write!(f, "id 0x{id:03X}: invalid {field}"),
        }
    }
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::NotFinite { field } => write!(f, "{field} is not finite"),
            EncodeError::OutOfRange { field } => write!(f, "{field} is out of range"),
            EncodeError::BadCounter(c) => write!(f, "counter {c} above {}", e2e::COUNTER_MAX),
            EncodeError::Frame => write!(f, "frame type refused the id or data"),
        }
    }
}

/// The eight bytes of `msg` with alive counter `counter` (0..=15) and its CRC.
pub fn encode_bytes(msg: &Message, counter: u8) -> Result<[u8; FRAME_LEN], EncodeError> {
    if counter > e2e::COUNTER_MAX {
        return Err(EncodeError::BadCounter(counter));
    }
    let mut d = [0u8; FRAME_LEN];
    d[1] = counter;
    msg.emit_payload(&mut d)?;
    d[0] = e2e::crc(msg.id(), &d);
    Ok(d)
}

/// `msg` as a frame of any [`embedded_can::Frame`] type, with alive counter `counter`.
pub fn encode<F: Frame>(msg: &Message, counter: u8) -> Result<F, EncodeError> {
    let d = encode_bytes(msg, counter)?;
    let id = StandardId::new(msg.id()).ok_or(EncodeError::Frame)?;
    F::new(id, &d).ok_or(EncodeError::Frame)
}

/// A frame decoded and its CRC verified (sequence checks are the [`checker`]'s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The message.
    pub message: Message,
    /// Its alive counter.
    pub counter: u8,
}

/// Decodes raw id and data; see [`decode`].
pub fn decode_raw(id: u16, data: &[u8]) -> Result<Decoded, DecodeError> {
    let _ = reserved_flags(id)?;
    let d: &[u8; FRAME_LEN] = data.try_into().map_err(|_| DecodeError::WrongLength {
        id,
        len: data.len(),
    })?;
    let expected = e2e::crc(id, d);
    if expected != d[0] {
        return Err(DecodeError::Crc {
            id,
            expected,
            got: d[0],
        });
    }
    Ok(Decoded {
        message: Message::parse_payload(id, d)?,
        counter: d[1] & 0x0F,
    })
}

/// Decodes any frame: every id, length and content either gives a valid message or an error.
pub fn decode<F: Frame>(frame: &F) -> Result<Decoded, DecodeError> {
    let id = match frame.id() {
        Id::Standard(s) => s.as_raw(),
        Id::Extended(e) => return Err(DecodeError::ExtendedId(e.as_raw())),
    };
    if frame.is_remote_frame() {
        return Err(DecodeError::Remote(id));
    }
    decode_raw(id, frame.data())
}
