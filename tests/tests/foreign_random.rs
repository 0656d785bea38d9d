//! A foreign node floods DipoleCommand's id (0x010) with random payloads: the plant must apply
//! none of them, in lockstep and in real time.
//!
//! The CRC is public and the counter window is +-4, so the E2E checker is no protection against
//! a node that computes the CRC: most of the forged commands here are well-formed, with a
//! correct CRC and a random counter (about 5 in 16 pass the checker), a random dipole and a
//! random tick echo; the rest are 8 random bytes. Only the tick rule (current or previous tick)
//! keeps them out. The random ticks are drawn outside the run's ticks: a forged command echoing
//! the current tick is indistinguishable from the flight node's, which the rule does not claim
//! to stop.
//!
//! No flight node runs, so with nothing applied the plant tumbles freely and its truth log is
//! the clean run's bit for bit, whatever the timing; a single applied forged dipole changes it.
//! (Without the tick rule, the real-time plant applied every command that passed the checker.)
//! With a flight node on the bus too, the forged frames must not cost it a single command: a
//! refused one does not move the checker's counter reference (`Checker::check_then`).
mod common;
use bus::virtual_bus::VirtualBus;
use bus::{CanBus, CanFrame};
use embedded_can::Frame;
use flight::ControllerChoice;
use plant::node::{PlantReport, Timing};
use plant::Scenario;
use protocol::{DipoleCommand, Message};
use std::time::Duration;

/// Simulated run: 30 s, 300 steps (ticks 0..300).
const DURATION_S: f64 = 30.0;
/// Forged frames per Sync heard (300 steps: 51k frames).
const PER_STEP: u32 = 170;

/// xorshift64*: deterministic, and no dependency for a test.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// A forged frame on 0x010: 3 in 4 a well-formed DipoleCommand with the right CRC (random
/// counter, tick outside 0..=1000, dipole), else 8 random bytes (random CRC, counter, tick).
fn forged(r: &mut Rng) -> CanFrame {
    let x = r.next();
    let bytes = if !x.is_multiple_of(4) {
        let cmd = DipoleCommand {
            tick: 1001 + (x >> 8) as u16 % (u16::MAX - 1001),
            m_x_am2: ((x >> 32) % 20_001) as f64 * 1e-3 - 10.0,
            enable: true,
            saturated: false,
        };
        protocol::encode_bytes(&Message::DipoleCommand(cmd), ((x >> 4) & 0x0F) as u8).unwrap()
    } else {
        r.next().to_le_bytes()
    };
    CanFrame::standard(protocol::id::DIPOLE_COMMAND, &bytes).unwrap()
}

struct Outcome {
    truth: Vec<u8>,
    report: PlantReport,
    sent: u64,
}

fn run(timing: Timing, inject: bool) -> Outcome {
    let mut sc = Scenario::default();
    sc.sim.duration_s = DURATION_S;
    let (mut plant, truth) = common::plant_with_truth_timed(&sc, 0.1, timing);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (report, sent) = rt.block_on(async {
        let bus = VirtualBus::new();
        let (mut pb, mut xb) = (bus.connect(), bus.connect());
        let injector = async {
            let mut r = Rng(0x9E37_79B9_7F4A_7C15);
            let mut sent = 0u64;
            while inject && sent < u64::MAX {
                let Ok(Ok(frame)) =
                    tokio::time::timeout(Duration::from_millis(500), xb.recv()).await
                else {
                    break;
                };
                match frame.standard_id() {
                    Some(protocol::id::SYNC) => {
                        for _ in 0..PER_STEP {
                            xb.send(&forged(&mut r)).await.unwrap();
                            sent += 1;
                        }
                    }
                    Some(protocol::id::PLANT_HEARTBEAT)
                        if frame.data()[2] == protocol::NodeState::Finished as u8 =>
                    {
                        break
                    }
                    _ => {}
                }
            }
            sent
        };
        let (p, sent) = tokio::join!(plant.run(&mut pb), injector);
        (p.unwrap(), sent)
    });
    drop(plant);
    Outcome {
        truth: truth.bytes(),
        report,
        sent,
    }
}

fn check(timing: Timing) {
    let clean = run(timing, false);
    let dirty = run(timing, true);
    let (c, d) = (&clean.report, &dirty.report);
    assert_eq!(c.steps, 300);
    assert_eq!(d.steps, 300);
    assert!(
        dirty.sent >= 50_000,
        "only {} forged frames sent",
        dirty.sent
    );
    // The flood was a real test: thousands of forged commands passed the CRC and the counter
    // check, and every one of them was turned away by its tick alone.
    // (Those the plant reads after its last step, while draining the bus, are not classified.)
    let accepted = d.checker.ok as u64;
    assert!(
        accepted > 5_000,
        "only {accepted} forged frames passed the checker"
    );
    assert_eq!(
        (d.commands_on_time, d.commands_late),
        (0, 0),
        "{timing:?}: {d:?}"
    );
    assert!(
        d.commands_foreign_tick <= accepted
            && d.commands_foreign_tick + PER_STEP as u64 >= accepted,
        "{timing:?}: {} foreign-tick commands of {accepted} accepted",
        d.commands_foreign_tick
    );
    assert!(clean.truth.len() > 10_000);
    assert!(
        clean.truth == dirty.truth,
        "{timing:?}: a forged command was applied (truth log differs from the clean run)"
    );
}

#[test]
fn random_commands_are_not_applied_in_lockstep() {
    // No flight node: each step waits this long for a command that never comes.
    check(Timing::Lockstep {
        command_timeout: Duration::from_millis(5),
    });
}

#[test]
fn random_commands_are_not_applied_in_real_time() {
    check(Timing::Realtime { speed: 50.0 });
}

/// B-dot flight node and the flood together, lockstep: the node's command of every step is
/// applied on time (none of its frames rejected as out of sequence after a forged one), and
/// the truth log is the clean run's with the same node, bit for bit.
#[test]
fn a_flood_of_forged_commands_costs_the_flight_node_no_command() {
    let run_with_node = |inject: bool| {
        let mut sc = Scenario::default();
        sc.sim.duration_s = DURATION_S;
        let (mut plant, truth) = common::plant_with_truth(&sc, 0.1);
        let mut flight = common::quiet_flight(ControllerChoice::Bdot);
        let report = common::runtime().block_on(async {
            let bus = VirtualBus::new();
            let (mut pb, mut fb, mut xb) = (bus.connect(), bus.connect(), bus.connect());
            let injector = async {
                let mut r = Rng(0x0123_4567_89AB_CDEF);
                // Without the flood the injector listens only until the run ends.
                loop {
                    let Ok(Ok(frame)) =
                        tokio::time::timeout(Duration::from_millis(500), xb.recv()).await
                    else {
                        break;
                    };
                    match frame.standard_id() {
                        // Right after the flight node's command of a step (the virtual bus
                        // does not echo this port's own frames): the forged frames sit
                        // between it and the next one, where a moved counter reference would
                        // get the next genuine command rejected.
                        Some(protocol::id::DIPOLE_COMMAND) if inject => {
                            for _ in 0..20 {
                                xb.send(&forged(&mut r)).await.unwrap();
                            }
                        }
                        Some(protocol::id::PLANT_HEARTBEAT)
                            if frame.data()[2] == protocol::NodeState::Finished as u8 =>
                        {
                            break
                        }
                        _ => {}
                    }
                }
            };
            let (p, f, ()) = tokio::join!(plant.run(&mut pb), flight.run(&mut fb), injector);
            f.unwrap();
            p.unwrap()
        });
        drop(plant);
        (truth.bytes(), report)
    };
    let (clean_truth, clean) = run_with_node(false);
    let (dirty_truth, dirty) = run_with_node(true);
    assert_eq!(clean.commands_on_time, 300, "{clean:?}");
    // Forged commands that passed CRC and counter and were turned away by their tick alone.
    assert!(
        dirty.commands_foreign_tick > 500,
        "the flood must pass the checker: {dirty:?}"
    );
    assert_eq!(dirty.commands_on_time, 300, "{dirty:?}");
    assert!(dirty_truth == clean_truth, "the flood changed the run");
}
