//! A board whose DipoleCommand frames the plant's checker drops: plant_report.json splits the
//! rejections by the checker's verdict, and the log says which frame was dropped and why,
//! instead of asking whether the flight software runs (it does: its frame was refused).
use bus::virtual_bus::VirtualBus;
use bus::{CanBus, CanFrame};
use embedded_can::Frame;
use plant::node::{Outputs, PlantNode, Timing};
use plant::{Scenario, Simulation};
use protocol::{decode, encode, DipoleCommand, Message, NodeState};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Answers every Sync like a board would, except: tick 5's command has a bad CRC, tick 10's a
/// counter 8 ahead of tick mod 16 (and tick 11's, correct, then fails the re-synchronised
/// sequence once), tick 15 gets no answer at all.
async fn board(mut b: impl CanBus) {
    loop {
        let Ok(f) = b.recv().await else { return };
        let Ok(d) = decode(&f) else { continue };
        let tick = match d.message {
            Message::Sync(s) => s.tick,
            Message::PlantHeartbeat(h) if h.0.state == NodeState::Finished => return,
            _ => continue,
        };
        if tick == 15 {
            continue;
        }
        let counter = if tick == 10 {
            (tick + 8) & 0x0F
        } else {
            tick & 0x0F
        } as u8;
        let cmd = Message::DipoleCommand(DipoleCommand {
            tick,
            m_x_am2: -1.5,
            enable: true,
            saturated: false,
        });
        let mut frame: CanFrame = encode(&cmd, counter).unwrap();
        if tick == 5 {
            let mut data = frame.data().to_vec();
            data[0] ^= 0x5A;
            frame = CanFrame::standard(protocol::id::DIPOLE_COMMAND, &data).unwrap();
        }
        b.send(&frame).await.unwrap();
    }
}

#[test]
fn a_rejected_command_is_counted_by_reason_and_named_in_the_log() {
    let mut sc = Scenario::default();
    sc.sim.duration_s = 2.0;
    let lines = Arc::new(Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    let mut plant = PlantNode::new(
        Simulation::new(&sc).unwrap(),
        Timing::Lockstep {
            command_timeout: Duration::from_millis(50),
        },
        Outputs::default(),
    )
    .with_log(Box::new(move |m: &str| {
        sink.lock().unwrap().push(m.to_string())
    }));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let report = rt.block_on(async {
        let bus = VirtualBus::with_virtual_time();
        let mut pb = bus.connect();
        let fb = bus.connect();
        let (p, ()) = tokio::join!(plant.run(&mut pb), board(fb));
        p.unwrap()
    });
    let lines = lines.lock().unwrap().clone();
    let c = report.checker;
    assert_eq!(report.steps, 20);
    assert_eq!(
        (c.crc_error, c.wrong_sequence, c.rejected()),
        (1, 2, 3),
        "{c:?}"
    );
    assert_eq!(report.commands_rejected, 3);
    assert_eq!(report.commands_missed, 4, "ticks 5, 10, 11, 15");
    assert_eq!(report.commands_on_time, 16);

    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["frames_rejected"], 3);
    assert_eq!(json["commands_rejected"], 3);
    assert_eq!(json["commands_missed"], 4);
    let by = &json["frames_rejected_by_reason"];
    for (k, v) in [
        ("repeated", 0),
        ("wrong_sequence", 2),
        ("crc_error", 1),
        ("wrong_length", 0),
        ("unknown_id", 0),
        ("invalid", 0),
    ] {
        assert_eq!(by[k], v, "{k}: {json}");
    }
    for k in [
        "steps",
        "sim_time_s",
        "frames_sent",
        "frames_received",
        "wall_time_s",
    ] {
        assert!(json[k].is_number(), "{k}: {json}");
    }
    assert!(json["detumble_x_s"].is_null() || json["detumble_x_s"].is_number());

    let find = |needle: &str| {
        lines
            .iter()
            .find(|l| l.contains(needle))
            .unwrap_or_else(|| panic!("no log line with {needle:?} in {lines:#?}"))
            .clone()
    };
    let crc = find("tick echo 5, counter 5");
    assert!(
        crc.starts_with(
            "step 5: DipoleCommand (id 0x010, tick echo 5, counter 5) rejected: CrcError"
        ),
        "{crc}"
    );
    assert!(!crc.contains("is the flight software running"), "{crc}");
    let seq = find("tick echo 10, counter 2");
    assert!(seq.contains("rejected: WrongSequence"), "{seq}");
    assert!(seq.contains("counter = tick mod 16"), "{seq}");
    let silent = find("tick 15");
    assert_eq!(
        silent,
        "no DipoleCommand for tick 15 within 50 ms (1 in a row): is the flight software running?"
    );
    assert_eq!(
        lines
            .iter()
            .filter(|l| l.contains("is the flight software running"))
            .count(),
        1,
        "{lines:#?}"
    );
}
