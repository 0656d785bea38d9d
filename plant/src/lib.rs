//! Physics of the single-magnetorquer detumbling HIL emulator (Kondo et al., Q-Li 3U).
//!
//! [`Simulation`] is the plant the HIL process drives once per control step; [`Scenario`]
//! holds every setting (default = the paper's case). One concern per module:
//!
//! - [`time`]: UTC dates as Unix seconds; [`earth_rotation`]: GMST, ECI <-> ECEF;
//! - [`orbit`]: Kepler propagation (+ J2 secular); [`igrf`]: IGRF-14 and centred dipole;
//!   [`field`]: the field along the orbit in ECI, interpolated between coarse evaluations;
//! - [`attitude`]: quaternion + Euler equations, RK4; [`disturbances`]: optional torques;
//! - [`actuator`]: the x-axis magnetorquer (with an optional PWM drive); [`gyro`],
//!   [`magnetometer`] with [`quantise`], [`sample_clock`] and [`sensor_errors`]: the sensors;
//! - [`scenario`]: settings; [`truth_log`]: truth CSV; [`simulation`]: the whole plant;
//! - [`end`]: how a run ends (stop requests, divergence); [`output`]: output folders and files.

#![deny(missing_docs)]

pub mod actuator;
pub mod attitude;
pub mod disturbances;
pub mod earth_rotation;
pub mod end;
pub mod error;
pub mod faults;
pub mod field;
pub mod gyro;
pub mod igrf;
pub mod magnetometer;
pub mod node;
pub mod orbit;
pub mod output;
pub mod pacing;
pub mod quantise;
pub mod sample_clock;
pub mod scenario;
pub mod sensor_errors;
pub mod simulation;
pub mod time;
pub mod truth_log;

pub use error::Error;
pub use gyro::GyroSample;
pub use magnetometer::MagSample;
pub use scenario::Scenario;
pub use simulation::Simulation;
pub use truth_log::{TruthLog, TruthRow};
