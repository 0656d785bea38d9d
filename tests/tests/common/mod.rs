//! Helpers shared by the integration tests.
#![allow(dead_code)]
use plant::node::{Outputs, PlantNode, Timing};
use plant::{Scenario, Simulation, TruthLog};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// An in-memory log file that the test can read after the node that wrote it is gone.
#[derive(Clone, Default)]
pub struct Shared(pub Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Shared {
    /// Everything written so far.
    pub fn bytes(&self) -> Vec<u8> {
        self.0.lock().unwrap().clone()
    }
}

/// A quiet lockstep plant for `sc` whose truth log (every `interval_s`) goes to the returned
/// buffer.
pub fn plant_with_truth(sc: &Scenario, interval_s: f64) -> (PlantNode, Shared) {
    plant_with_truth_timed(
        sc,
        interval_s,
        Timing::Lockstep {
            command_timeout: Duration::from_secs(2),
        },
    )
}

/// The same, paced as `timing`.
pub fn plant_with_truth_timed(
    sc: &Scenario,
    interval_s: f64,
    timing: Timing,
) -> (PlantNode, Shared) {
    let truth = Shared::default();
    let log = TruthLog::new(
        Box::new(truth.clone()) as Box<dyn std::io::Write + Send>,
        interval_s,
    )
    .unwrap();
    let outputs = Outputs {
        truth: Some(log),
        bus_log: None,
    };
    let plant = PlantNode::new(Simulation::new(sc).unwrap(), timing, outputs).quiet(true);
    (plant, truth)
}

/// A quiet flight node running `controller` with the default settings otherwise.
pub fn quiet_flight(controller: flight::ControllerChoice) -> flight::FlightNode {
    flight::FlightNode::new(flight::FlightConfig {
        controller,
        ..flight::FlightConfig::default()
    })
    .quiet(true)
}

/// A current-thread tokio runtime with time and IO (virtual time on the in-process bus).
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}
