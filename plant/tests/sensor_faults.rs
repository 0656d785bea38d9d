//! Sensor faults on the bus: a spike or bias step that drives a sample past the sensor's range
//! is clipped there and flagged saturated on that axis, exactly as the sensor model flags a
//! true value past its range, so the flight software's invalid-sample path sees it; a stuck
//! window holds the flags with the values.
use bus::virtual_bus::VirtualBus;
use bus::CanBus;
use plant::node::{Outputs, PlantNode, Timing};
use plant::quantise::quantise3;
use plant::{Scenario, Simulation};
use protocol::scale::{FIELD_LSB_T, RATE_LSB_RAD_S};
use protocol::{decode, encode, DipoleCommand, Message, NodeState};
use std::time::Duration;

/// The (value, saturated) pairs of one step's Gyro and Mag frames.
#[derive(Debug, Clone, Copy, Default)]
struct Step {
    gyro: Option<([f64; 3], [bool; 3])>,
    mag: Option<([f64; 3], [bool; 3])>,
}

/// Answers every Sync with a zero dipole and records each step's samples as decoded.
async fn board(mut b: impl CanBus) -> Vec<Step> {
    let mut steps: Vec<Step> = Vec::new();
    loop {
        let Ok(f) = b.recv().await else { break };
        let Ok(d) = decode(&f) else { continue };
        match d.message {
            Message::Sync(s) => {
                steps.push(Step::default());
                let cmd = Message::DipoleCommand(DipoleCommand {
                    tick: s.tick,
                    m_x_am2: 0.0,
                    enable: true,
                    saturated: false,
                });
                b.send(&encode(&cmd, (s.tick & 0x0F) as u8).unwrap())
                    .await
                    .unwrap();
            }
            Message::Gyro(g) => {
                if let Some(s) = steps.last_mut() {
                    s.gyro = Some((g.rate_rad_s, g.saturated));
                }
            }
            Message::Mag(m) => {
                if let Some(s) = steps.last_mut() {
                    s.mag = Some((m.field_t, m.saturated));
                }
            }
            Message::PlantHeartbeat(h) if h.0.state == NodeState::Finished => break,
            _ => {}
        }
    }
    steps
}

fn run(sc: &Scenario) -> Vec<Step> {
    let mut plant = PlantNode::new(
        Simulation::new(sc).unwrap(),
        Timing::Lockstep {
            command_timeout: Duration::from_secs(2),
        },
        Outputs::default(),
    )
    .quiet(true);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let bus = VirtualBus::with_virtual_time();
        let mut pb = bus.connect();
        let (p, steps) = tokio::join!(plant.run(&mut pb), board(bus.connect()));
        p.unwrap();
        steps
    })
}

/// The paper's case with small sensor ranges: 0.2 rad/s (the true rates are ~0.1 rad/s) and
/// 80 uT (the field is ~20-50 uT), so that no true value saturates.
fn narrow_ranges() -> Scenario {
    let mut sc = Scenario::default();
    sc.sim.duration_s = 3.0;
    sc.gyro.range_rad_s = 0.2;
    sc.magnetometer.range_t = 80e-6;
    sc
}

#[test]
fn a_bias_step_past_the_gyro_range_is_clipped_and_flagged_saturated() {
    let mut sc = narrow_ranges();
    // From 1 s on, +0.5 rad/s on x (past the range), -0.05 on y (within it).
    sc.faults.gyro.bias_step_at_s = Some(1.0);
    sc.faults.gyro.bias_step = [0.5, -0.05, 0.0];
    let clean = run(&narrow_ranges());
    let steps = run(&sc);
    assert_eq!((steps.len(), clean.len()), (30, 30));
    let range = quantise3([0.2, 0.0, 0.0], 0.2, RATE_LSB_RAD_S).0[0];
    for (k, (s, c)) in steps.iter().zip(&clean).enumerate() {
        let ((v, sat), (cv, csat)) = (s.gyro.unwrap(), c.gyro.unwrap());
        assert_eq!(
            csat, [false; 3],
            "step {k}: the clean run saturates nowhere"
        );
        if k < 10 {
            assert_eq!((v, sat), (cv, csat), "step {k}: before the step");
            continue;
        }
        // What the sensor model makes of the shifted value, axis by axis.
        let want = quantise3([cv[0] + 0.5, cv[1] - 0.05, cv[2]], 0.2, RATE_LSB_RAD_S);
        assert_eq!((v, sat), want, "step {k}");
        assert_eq!(v[0], range, "step {k}: x held at the range");
        assert_eq!(sat, [true, false, false], "step {k}");
        // The magnetometer is untouched.
        assert_eq!(s.mag, c.mag, "step {k}");
    }
}

#[test]
fn a_spike_past_the_magnetometer_range_is_flagged_on_its_own_sample_only() {
    let mut sc = narrow_ranges();
    // One sample a second, -200 uT on z: far past the 80 uT range, negative side.
    sc.faults.magnetometer.spike_every_s = 1.0;
    sc.faults.magnetometer.spike = [0.0, 0.0, -200e-6];
    let clean = run(&narrow_ranges());
    let steps = run(&sc);
    let mut spiked = Vec::new();
    for (k, (s, c)) in steps.iter().zip(&clean).enumerate() {
        let ((v, sat), (cv, _)) = (s.mag.unwrap(), c.mag.unwrap());
        if sat == [false; 3] {
            assert_eq!(v, cv, "step {k}: unspiked samples unchanged");
        } else {
            assert_eq!(sat, [false, false, true], "step {k}");
            assert_eq!(v[..2], cv[..2], "step {k}");
            assert_eq!(v[2], quantise3([0.0, 0.0, -1.0], 80e-6, FIELD_LSB_T).0[2]);
            spiked.push(k);
        }
    }
    assert_eq!(spiked, [10, 20], "one spike a second after t = 0");
}

#[test]
fn a_stuck_sensor_holds_its_saturated_flags_with_its_values() {
    // The body turns at ~10 deg/s, so the field's body components change within a second:
    // pick an axis whose |B| falls between 1.0 s and a later step, and a range between the
    // two, so that the live sample is saturated at 1.0 s and not any more later.
    let mut sc = Scenario::default();
    sc.sim.duration_s = 3.0;
    let wide = run(&sc);
    let b = |k: usize, i: usize| wide[k].mag.unwrap().0[i].abs();
    let (i, j) = (0..3)
        .flat_map(|i| (11..20).map(move |j| (i, j)))
        .max_by(|&(i, j), &(i2, j2)| (b(10, i) - b(j, i)).total_cmp(&(b(10, i2) - b(j2, i2))))
        .unwrap();
    assert!(b(10, i) - b(j, i) > 1e-6, "the field turns: {:?}", (i, j));
    sc.magnetometer.range_t = (b(10, i) + b(j, i)) / 2.0;
    let live = run(&sc);
    let (at_start, later) = (live[10].mag.unwrap(), live[j].mag.unwrap());
    assert!(
        at_start.1[i] && !later.1[i],
        "axis {i}: {at_start:?} then {later:?}"
    );
    sc.faults.magnetometer.stuck_s = Some([1.0, 2.0]);
    let stuck = run(&sc);
    for (k, s) in stuck.iter().enumerate() {
        let want = if (10..20).contains(&k) {
            live[10].mag
        } else {
            live[k].mag
        };
        assert_eq!(s.mag, want, "step {k}");
    }
}
