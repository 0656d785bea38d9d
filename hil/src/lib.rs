//! The closed loop as one command: the plant and the flight software on one bus.
//!
//! A thin layer over the `plant` and `flight` libraries that wires both to a bus (in-process
//! by default, or two processes on SocketCAN), collects their reports and writes the output
//! folder (truth log, bus log, flight status, summary.json, figures; an MCAP file on request)
//! and, with `--monitor`, shows a live dashboard of the bus. Its own crate (library +
//! the `hil` binary); the workspace's integration tests in `tests/` drive this library.
#![deny(missing_docs)]

pub mod campaign;
pub mod cli;
pub mod compare;
pub mod csp_decode;
pub mod ensemble;
pub mod mcap_export;
pub mod mcu;
pub mod monitor;
mod processes;
pub mod replay;
pub mod run;

pub use run::{run_in_process, RunOptions, Summary};
