//! The reference flight software: a bus node around the `flight-core` control laws.
//!
//! * [`config`]: the settings (TOML, every key optional, the paper's case by default).
//! * [`estimator_settings`]: `[flight.estimator]`, the attitude and gyro-bias estimator's.
//! * [`node`]: the node itself: E2E-checked frames in, dipole command and status out.
//!
//! The binary `flight` is a thin CLI over this library; the closed-loop harness runs the same
//! [`node::FlightNode`] in-process on the virtual bus.
#![deny(missing_docs)]

pub mod config;
pub mod estimator_settings;
pub mod node;

pub use config::{ControllerChoice, FlightConfig};
pub use node::{FlightNode, FlightReport};
