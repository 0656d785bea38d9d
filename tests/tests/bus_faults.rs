//! A foreign node on the bus during a closed-loop run: bit flips, duplicates (replays), unknown
//! ids, wrong lengths, extended ids and remote frames. Every injected frame must be rejected
//! and counted by both receivers (100 %, exactly), never acted on: the run's truth log is then
//! bit-identical to the clean run's.
mod common;
use bus::virtual_bus::VirtualBus;
use bus::{CanBus, CanFrame};
use embedded_can::Frame;
use flight::ControllerChoice;
use plant::Scenario;
use std::time::Duration;

/// The foreign node's mischief for the n-th frame it hears: `None` = leave it alone.
fn mischief(n: u64, f: &CanFrame) -> Option<CanFrame> {
    match n % 9 {
        1 => Some(f.with_bit_flipped((n * 7) as usize)),
        3 => Some(*f), // replay: same id, same counter
        5 => CanFrame::standard(0x555, f.data()),
        6 => CanFrame::standard(f.standard_id().unwrap_or(0x10), &f.data()[..4]),
        7 => CanFrame::extended(0x18DA_F110, f.data()),
        8 => CanFrame::new_remote(f.id(), 8),
        _ => None,
    }
}

struct Outcome {
    truth: Vec<u8>,
    plant: protocol::checker::Counts,
    flight: protocol::checker::Counts,
    /// Injected frames per kind of mischief (index = n % 9).
    injected: [u32; 9],
    missed: u64,
}

fn run(inject: bool) -> Outcome {
    let mut sc = Scenario::default();
    sc.sim.duration_s = 60.0;
    let (mut plant, truth) = common::plant_with_truth(&sc, 1.0);
    let mut flight = common::quiet_flight(ControllerChoice::Mpc);
    let (p, f, injected) = common::runtime().block_on(async {
        let bus = VirtualBus::new();
        let (mut pb, mut fb, mut xb) = (bus.connect(), bus.connect(), bus.connect());
        let injector = async {
            let mut n = 0u64;
            let mut injected = [0u32; 9];
            while inject && n < u64::MAX {
                let Ok(Ok(frame)) =
                    tokio::time::timeout(Duration::from_millis(300), xb.recv()).await
                else {
                    break;
                };
                n += 1;
                // Stop at the plant's final heartbeat: after it nobody listens any more.
                if frame.standard_id() == Some(protocol::id::PLANT_HEARTBEAT)
                    && frame.data()[2] == protocol::NodeState::Finished as u8
                {
                    break;
                }
                if let Some(bad) = mischief(n, &frame) {
                    xb.send(&bad).await.unwrap();
                    injected[(n % 9) as usize] += 1;
                }
            }
            injected
        };
        let (p, f, i) = tokio::join!(plant.run(&mut pb), flight.run(&mut fb), injector);
        (p.unwrap(), f.unwrap(), i)
    });
    drop(plant);
    let truth_bytes = truth.bytes();
    Outcome {
        truth: truth_bytes,
        plant: p.checker,
        flight: f.checker,
        injected,
        missed: p.commands_missed,
    }
}

#[test]
fn every_injected_frame_is_rejected_and_none_is_acted_on() {
    let clean = run(false);
    let dirty = run(true);
    assert_eq!((clean.plant.rejected(), clean.flight.rejected()), (0, 0));
    let i = dirty.injected;
    assert!(i.iter().sum::<u32>() > 1000, "only {i:?} injected");
    // Each kind reaches both receivers and lands in its own count: exactly for the plant, which
    // reads the bus to the end; the flight node stops after the last step, so the mischief the
    // injector sends after that (at most one step's worth, 3 frames) it never reads.
    for (who, c, slack) in [("plant", &dirty.plant, 0), ("flight", &dirty.flight, 3)] {
        let close = |got: u32, want: u32| got <= want && want - got <= slack;
        assert!(
            close(c.crc_error, i[1]),
            "{who}: bit flips -> CRC errors: {} of {}",
            c.crc_error,
            i[1]
        );
        assert!(
            close(c.unknown_id, i[5] + i[7]),
            "{who}: unknown and 29-bit ids: {} of {}",
            c.unknown_id,
            i[5] + i[7]
        );
        assert!(
            close(c.wrong_length, i[6]),
            "{who}: short frames: {} of {}",
            c.wrong_length,
            i[6]
        );
        // Remote frames, plus replays of the receiver's own ids (impersonation).
        assert!(c.invalid + slack >= i[8], "{who}: remote frames");
        // Replays of the other node's frames: repeated or out of sequence. A replay that lags
        // 12+ frames can look in sequence (4-bit counter), so it is not counted here, but the
        // truth comparison below proves no replay was ever acted on.
        assert!(c.repeated + c.wrong_sequence > 0, "{who}: replays not seen");
    }
    assert_eq!(dirty.missed, 0);
    assert!(clean.truth.len() > 1000);
    assert!(
        clean.truth == dirty.truth,
        "an injected frame changed the run"
    );
}
