//! The progress callback follows wall time: in real time (a simulated minute a wall minute) it
//! is still called several times a second, not once per simulated minute.

mod common;

use bus::virtual_bus::VirtualBus;
use plant::node::{Timing, PROGRESS_WALL_INTERVAL};
use plant::Scenario;
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[test]
fn real_time_progress_moves_with_the_wall_clock() {
    let mut sc = Scenario::default();
    // 1.5 s at real-time speed: 15 steps, all within the first simulated minute.
    sc.sim.duration_s = 1.5;
    let (plant, _truth) = common::plant_with_truth_timed(&sc, 1.0, Timing::Realtime { speed: 1.0 });
    let calls = Arc::new(Mutex::new(Vec::new()));
    let c = calls.clone();
    let mut plant = plant.with_progress(Box::new(move |t, _| c.lock().unwrap().push(t)));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // Nobody answers: the plant runs its steps on its clock all the same.
    rt.block_on(async {
        let bus = VirtualBus::new();
        let mut b = bus.connect();
        tokio::time::timeout(Duration::from_secs(20), plant.run(&mut b))
            .await
            .expect("the run ends")
            .expect("the plant runs");
    });
    let t = calls.lock().unwrap().clone();
    // Once per simulated minute alone would be one call (t = 0).
    let expected = (1.5 / PROGRESS_WALL_INTERVAL.as_secs_f64()) as usize / 2;
    assert!(
        t.len() >= expected.max(3),
        "{} progress calls in 1.5 s of wall time: {t:?}",
        t.len()
    );
    assert!(t.windows(2).all(|w| w[1] > w[0]), "time moves on: {t:?}");
    assert!(t.last().copied().unwrap_or(0.0) > 0.5, "{t:?}");
}
