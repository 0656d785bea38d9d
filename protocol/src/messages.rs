//! The typed messages (smoltcp-style `Repr`s): physical values in, exact bytes out.
//!
//! Each message writes and reads only bytes 1 (the flag nibble) to 7 of the frame; the CRC
//! and the counter are the frame layer's business ([`crate::encode`], [`crate::decode`]).

use crate::scale::{self, NotFinite};
use crate::{DecodeError, EncodeError};

/// Frame identifiers (11-bit). A lower id wins arbitration, so the list is in priority order:
/// the actuator command first, then the step's timing and sensor data, then status.
pub mod id {
    /// [`super::DipoleCommand`], flight -> plant.
    pub const DIPOLE_COMMAND: u16 = 0x010;
    /// [`super::Sync`], plant -> all: opens a control step.
    pub const SYNC: u16 = 0x020;
    /// [`super::Gyro`], plant -> flight.
    pub const GYRO: u16 = 0x030;
    /// [`super::Mag`], plant -> flight.
    pub const MAG: u16 = 0x031;
    /// [`super::FlightStatus`], flight -> all.
    pub const FLIGHT_STATUS: u16 = 0x100;
    /// [`super::MpcStatus`], flight -> all.
    pub const MPC_STATUS: u16 = 0x101;
    /// [`super::PlantHeartbeat`], plant -> all.
    pub const PLANT_HEARTBEAT: u16 = 0x700;
    /// [`super::FlightHeartbeat`], flight -> all.
    pub const FLIGHT_HEARTBEAT: u16 = 0x701;
    /// Every id of the protocol, in priority order.
    pub const ALL: [u16; 8] = [
        DIPOLE_COMMAND,
        SYNC,
        GYRO,
        MAG,
        FLIGHT_STATUS,
        MPC_STATUS,
        PLANT_HEARTBEAT,
        FLIGHT_HEARTBEAT,
    ];
}

const FLAG0: u8 = 0x10;
const FLAG1: u8 = 0x20;
const FLAG2: u8 = 0x40;
const FLAG3: u8 = 0x80;

fn q16(x: f64, lsb: f64, field: &'static str) -> Result<(i16, bool), EncodeError> {
    scale::quantize_i16(x, lsb).map_err(|NotFinite| EncodeError::NotFinite { field })
}

fn get_i16(d: &[u8; 8], at: usize) -> i16 {
    i16::from_le_bytes([d[at], d[at + 1]])
}

fn get_u16(d: &[u8; 8], at: usize) -> u16 {
    u16::from_le_bytes([d[at], d[at + 1]])
}

fn put16(d: &mut [u8; 8], at: usize, v: [u8; 2]) {
    d[at..at + 2].copy_from_slice(&v);
}

/// Dipole command for the x-axis magnetorquer (flight -> plant). Answers the sync of `tick`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleCommand {
    /// The tick of the sync frame this command answers (lockstep matching).
    pub tick: u16,
    /// Commanded dipole along body x, A m^2.
    pub m_x_am2: f64,
    /// `false`: the flight software asks for the torquer off (safe mode); `m_x_am2` is then 0.
    pub enable: bool,
    /// The sender clipped the value (the controller wanted more than it could send).
    pub saturated: bool,
}

impl DipoleCommand {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        let (code, sat) = scale::quantize_i32(self.m_x_am2, scale::DIPOLE_LSB_AM2)
            .map_err(|NotFinite| EncodeError::NotFinite { field: "m_x_am2" })?;
        let code = if self.enable { code } else { 0 };
        d[1] |= if sat || self.saturated { FLAG0 } else { 0 } | if self.enable { FLAG1 } else { 0 };
        put16(d, 2, self.tick.to_le_bytes());
        d[4..8].copy_from_slice(&code.to_le_bytes());
        Ok(())
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        let code = i32::from_le_bytes([d[4], d[5], d[6], d[7]]);
        let enable = d[1] & FLAG1 != 0;
        if !enable && code != 0 {
            return Err(DecodeError::InvalidValue {
                id: id::DIPOLE_COMMAND,
                field: "m_x_am2",
            });
        }
        Ok(Self {
            tick: get_u16(d, 2),
            m_x_am2: code as f64 * scale::DIPOLE_LSB_AM2,
            enable,
            saturated: d[1] & FLAG0 != 0,
        })
    }
}

/// Opens control step `tick` (plant -> all): the simulated time and what follows in this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sync {
    /// Step number, modulo 2^16. Its low nibble is the counter of every frame of the step.
    pub tick: u16,
    /// Simulated time since the start of the run, s (sent in 100 us steps, up to ~119 h).
    pub time_s: f64,
    /// A gyro frame of this step follows.
    pub gyro_follows: bool,
    /// A magnetometer frame of this step follows.
    pub mag_follows: bool,
    /// The plant ends the run after this step.
    pub last: bool,
}

impl Sync {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        let (code, sat) = scale::quantize_unsigned(self.time_s, scale::TIME_LSB_S, u32::MAX as f64)
            .map_err(|NotFinite| EncodeError::NotFinite { field: "time_s" })?;
        if sat {
            return Err(EncodeError::OutOfRange { field: "time_s" });
        }
        d[1] |=
            flag(self.gyro_follows, FLAG0) | flag(self.mag_follows, FLAG1) | flag(self.last, FLAG2);
        put16(d, 2, self.tick.to_le_bytes());
        d[4..8].copy_from_slice(&(code as u32).to_le_bytes());
        Ok(())
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        Ok(Self {
            tick: get_u16(d, 2),
            time_s: u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as f64 * scale::TIME_LSB_S,
            gyro_follows: d[1] & FLAG0 != 0,
            mag_follows: d[1] & FLAG1 != 0,
            last: d[1] & FLAG2 != 0,
        })
    }
}

fn flag(on: bool, bit: u8) -> u8 {
    if on {
        bit
    } else {
        0
    }
}

/// A three-axis sample: shared layout of [`Gyro`] and [`Mag`].
fn emit_triple(
    v: &[f64; 3],
    lsb: f64,
    saturated: &[bool; 3],
    fresh: bool,
    d: &mut [u8; 8],
) -> Result<(), EncodeError> {
    const AXES: [&str; 3] = ["x", "y", "z"];
    for (i, x) in v.iter().enumerate() {
        let (code, sat) = q16(*x, lsb, AXES[i])?;
        d[1] |= flag(sat || saturated[i], FLAG0 << i);
        put16(d, 2 + 2 * i, code.to_le_bytes());
    }
    d[1] |= flag(fresh, FLAG3);
    Ok(())
}

fn parse_triple(d: &[u8; 8], lsb: f64) -> ([f64; 3], [bool; 3], bool) {
    let v = [0, 1, 2].map(|i| get_i16(d, 2 + 2 * i) as f64 * lsb);
    let sat = [0, 1, 2].map(|i| d[1] & (FLAG0 << i) != 0);
    (v, sat, d[1] & FLAG3 != 0)
}

/// Gyro body rates (plant -> flight), the sample of the step whose tick matches the counter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gyro {
    /// Body rates about x, y, z, rad/s (0.002 deg/s steps).
    pub rate_rad_s: [f64; 3],
    /// Per axis: the true value was outside the sensor's or the encoding's range.
    pub saturated: [bool; 3],
    /// A new sample since the previous gyro frame (sensors run at their own rates).
    pub fresh: bool,
}

impl Gyro {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        emit_triple(
            &self.rate_rad_s,
            scale::RATE_LSB_RAD_S,
            &self.saturated,
            self.fresh,
            d,
        )
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        let (rate_rad_s, saturated, fresh) = parse_triple(d, scale::RATE_LSB_RAD_S);
        Ok(Self {
            rate_rad_s,
            saturated,
            fresh,
        })
    }
}

/// Magnetometer field in body axes (plant -> flight).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mag {
    /// Field along body x, y, z, tesla (2 nT steps).
    pub field_t: [f64; 3],
    /// Per axis: the true value was outside the sensor's or the encoding's range.
    pub saturated: [bool; 3],
    /// A new sample since the previous magnetometer frame.
    pub fresh: bool,
}

impl Mag {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        emit_triple(
            &self.field_t,
            scale::FIELD_LSB_T,
            &self.saturated,
            self.fresh,
            d,
        )
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        let (field_t, saturated, fresh) = parse_triple(d, scale::FIELD_LSB_T);
        Ok(Self {
            field_t,
            saturated,
            fresh,
        })
    }
}

/// What the flight software is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FlightMode {
    /// Started, no valid step seen yet.
    Init = 0,
    /// Torquer off: sensor data stale or invalid.
    Safe = 1,
    /// Detumbling with the controller.
    Detumble = 2,
    /// MPC with the condition-1 weights (|w_x| above the switch threshold).
    MpcCondition1 = 3,
    /// MPC with the condition-2 weights (|w_x| below the switch threshold).
    MpcCondition2 = 4,
}

impl FlightMode {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Init,
            1 => Self::Safe,
            2 => Self::Detumble,
            3 => Self::MpcCondition1,
            4 => Self::MpcCondition2,
            _ => return None,
        })
    }
}

/// Which control law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ControllerKind {
    /// None selected.
    None = 0,
    /// Single-axis B-dot.
    Bdot = 1,
    /// C/GMRES nonlinear MPC.
    Mpc = 2,
    /// Another node's own law (a real OBC).
    Other = 15,
}

impl ControllerKind {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::None,
            1 => Self::Bdot,
            2 => Self::Mpc,
            15 => Self::Other,
            _ => return None,
        })
    }
}

/// Flight status of one step (flight -> all).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightStatus {
    /// The tick this status belongs to.
    pub tick: u16,
    /// Current mode.
    pub mode: FlightMode,
    /// Current control law.
    pub controller: ControllerKind,
    /// Fault bits, see [`fault`].
    pub faults: u8,
    /// Computation time of the step, s (1 us steps, saturates at 65.535 ms).
    pub compute_time_s: f64,
    /// The sender clipped the compute time (it was longer than 65.535 ms).
    pub compute_time_saturated: bool,
    /// The sender's measure/actuate schedule is in a measure phase (torquer held off while
    /// the magnetometer samples); always false without a schedule.
    pub measuring: bool,
    /// The sender's own detumble decision: the rates it uses (bias-corrected, with an
    /// estimator) have stayed below its threshold on every axis for its dwell time.
    /// Telemetry: no node acts on it (protocol version 4; 0 from older senders).
    pub detumbled: bool,
}

/// Fault bits of [`FlightStatus::faults`] and the heartbeats.
pub mod fault {
    /// Gyro data stale (missing or old).
    pub const GYRO_STALE: u8 = 0x01;
    /// Magnetometer data stale.
    pub const MAG_STALE: u8 = 0x02;
    /// Sensor data invalid (saturated, non-finite, absurd).
    pub const SENSOR_INVALID: u8 = 0x04;
    /// Frames were rejected (CRC, counter, length) since the last report.
    pub const FRAMES_REJECTED: u8 = 0x08;
    /// Plant: no valid dipole command within the timeout, torquer forced off.
    pub const COMMAND_TIMEOUT: u8 = 0x10;
    /// Controller recovered from a bad solution (MPC re-solve).
    pub const SOLVER_RECOVERED: u8 = 0x20;
    /// The peer's heartbeat is missing.
    pub const PEER_LOST: u8 = 0x40;
    /// The bus reported an error (error frame, interface down).
    pub const BUS_ERROR: u8 = 0x80;
}

impl FlightStatus {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        let (us, sat) = scale::quantize_unsigned(self.compute_time_s, 1e-6, u16::MAX as f64)
            .map_err(|NotFinite| EncodeError::NotFinite {
                field: "compute_time_s",
            })?;
        d[1] |= flag(sat || self.compute_time_saturated, FLAG0)
            | flag(self.measuring, FLAG1)
            | flag(self.detumbled, FLAG2);
        d[2] = (self.mode as u8) | ((self.controller as u8) << 4);
        d[3] = self.faults;
        put16(d, 4, self.tick.to_le_bytes());
        put16(d, 6, (us as u16).to_le_bytes());
        Ok(())
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        let bad = |field| DecodeError::InvalidValue {
            id: id::FLIGHT_STATUS,
            field,
        };
        Ok(Self {
            mode: FlightMode::from_u8(d[2] & 0x0F).ok_or(bad("mode"))?,
            controller: ControllerKind::from_u8(d[2] >> 4).ok_or(bad("controller"))?,
            faults: d[3],
            tick: get_u16(d, 4),
            compute_time_s: get_u16(d, 6) as f64 * 1e-6,
            compute_time_saturated: d[1] & FLAG0 != 0,
            measuring: d[1] & FLAG1 != 0,
            detumbled: d[1] & FLAG2 != 0,
        })
    }
}

/// MPC solver status of one step (flight -> all).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcStatus {
    /// Optimality residual ||F|| (IEEE-754 single: it spans many decades).
    pub f_norm: f32,
    /// Dummy input v of the first horizon step, A m^2 (1e-3 steps).
    pub v_am2: f64,
    /// The weights switched at this step (||F|| spikes are expected here).
    pub switched: bool,
    /// The solver was re-initialised at this step (recovery).
    pub recovered: bool,
    /// `v_am2` was clipped to the encoding's range.
    pub v_saturated: bool,
}

impl MpcStatus {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        if !self.f_norm.is_finite() || self.f_norm < 0.0 {
            return Err(EncodeError::NotFinite { field: "f_norm" });
        }
        let (v, sat) = q16(self.v_am2, scale::DUMMY_LSB_AM2, "v_am2")?;
        d[1] |= flag(self.switched, FLAG0)
            | flag(self.recovered, FLAG1)
            | flag(sat || self.v_saturated, FLAG2);
        d[2..6].copy_from_slice(&self.f_norm.to_le_bytes());
        put16(d, 6, v.to_le_bytes());
        Ok(())
    }

    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        let f_norm = f32::from_le_bytes([d[2], d[3], d[4], d[5]]);
        if !f_norm.is_finite() || f_norm < 0.0 {
            return Err(DecodeError::InvalidValue {
                id: id::MPC_STATUS,
                field: "f_norm",
            });
        }
        Ok(Self {
            f_norm,
            v_am2: get_i16(d, 6) as f64 * scale::DUMMY_LSB_AM2,
            switched: d[1] & FLAG0 != 0,
            recovered: d[1] & FLAG1 != 0,
            v_saturated: d[1] & FLAG2 != 0,
        })
    }
}

/// Run state of a node, carried by the heartbeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum NodeState {
    /// Starting up.
    Init = 0,
    /// Running normally.
    Running = 1,
    /// Waiting for the peer (lockstep: for a command; flight: for sensor data).
    Waiting = 2,
    /// Run finished.
    Finished = 3,
    /// Stopped on a fault.
    Fault = 4,
    /// Flight: in safe mode.
    Safe = 5,
}

impl NodeState {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Init,
            1 => Self::Running,
            2 => Self::Waiting,
            3 => Self::Finished,
            4 => Self::Fault,
            5 => Self::Safe,
            _ => return None,
        })
    }
}

/// The protocol version this crate speaks (PROTOCOL.md's changelog, the DBC's `VERSION`). Both
/// heartbeats carry it in bits 4-7 of byte 5, bits that senders before version 3 left 0 (their
/// rejected count stayed far below 4096) and that their decoders read as part of the count,
/// which no node acts on.
pub const PROTOCOL_VERSION: u8 = 4;

/// The largest rejected count a heartbeat carries (12 bits, bytes 4-5 bits 0-11): a higher
/// count is sent as this.
pub const HEARTBEAT_REJECTED_MAX: u16 = 0x0FFF;

/// Heartbeat contents shared by both nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    /// Run state.
    pub state: NodeState,
    /// Fault bits, see [`fault`].
    pub faults: u8,
    /// Frames this node rejected since it started (sent saturated at [`HEARTBEAT_REJECTED_MAX`]).
    pub rejected: u16,
    /// The last tick this node handled.
    pub tick: u16,
    /// The sender's protocol version, 0..=15 ([`PROTOCOL_VERSION`] from this crate; 0 from a
    /// sender older than version 3).
    pub version: u8,
}

impl Heartbeat {
    fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        if self.version > 0x0F {
            return Err(EncodeError::OutOfRange { field: "version" });
        }
        d[2] = self.state as u8;
        d[3] = self.faults;
        let word = self.rejected.min(HEARTBEAT_REJECTED_MAX) | u16::from(self.version) << 12;
        put16(d, 4, word.to_le_bytes());
        put16(d, 6, self.tick.to_le_bytes());
        Ok(())
    }

    fn parse(d: &[u8; 8], id: u16) -> Result<Self, DecodeError> {
        let word = get_u16(d, 4);
        Ok(Self {
            state: NodeState::from_u8(d[2])
                .ok_or(DecodeError::InvalidValue { id, field: "state" })?,
            faults: d[3],
            rejected: word & HEARTBEAT_REJECTED_MAX,
            tick: get_u16(d, 6),
            version: (word >> 12) as u8,
        })
    }
}

/// The plant's status and heartbeat (plant -> all), 1 Hz of simulated time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantHeartbeat(pub Heartbeat);

impl PlantHeartbeat {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        self.0.emit(d)
    }
    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        Heartbeat::parse(d, id::PLANT_HEARTBEAT).map(Self)
    }
}

/// The flight software's heartbeat (flight -> all), 1 Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightHeartbeat(pub Heartbeat);

impl FlightHeartbeat {
    pub(crate) fn emit(&self, d: &mut [u8; 8]) -> Result<(), EncodeError> {
        self.0.emit(d)
    }
    pub(crate) fn parse(d: &[u8; 8]) -> Result<Self, DecodeError> {
        Heartbeat::parse(d, id::FLIGHT_HEARTBEAT).map(Self)
    }
}
