//! A board that goes away mid-run: the plant ends the run once the flight side has been silent
//! for the board-silence limit (status board_lost, exit code 4, logs whole lines), instead of
//! waiting out the command timeout of every remaining step; with the limit off, or before the
//! board has said anything, it waits as before.
use bus::virtual_bus::VirtualBus;
use bus::CanBus;
use plant::end::RunEnd;
use plant::node::{Outputs, PlantNode, PlantReport, Timing};
use plant::{Scenario, Simulation, TruthLog};
use protocol::{decode, encode, DipoleCommand, Message, NodeState};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// An in-memory log the test reads after the node is gone.
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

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
    fn text(&self) -> String {
        String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
    }
}

/// A board that answers the Syncs of the first `answers` ticks, then goes quiet but stays on
/// the bus (a hung board: the bus does not close) until the plant's Finished heartbeat.
async fn board(mut b: impl CanBus, answers: u16) {
    loop {
        let Ok(f) = b.recv().await else { return };
        let Ok(d) = decode(&f) else { continue };
        let tick = match d.message {
            Message::Sync(s) => s.tick,
            Message::PlantHeartbeat(h) if h.0.state == NodeState::Finished => return,
            _ => continue,
        };
        if tick < answers {
            let cmd = Message::DipoleCommand(DipoleCommand {
                tick,
                m_x_am2: 0.5,
                enable: true,
                saturated: false,
            });
            b.send(&encode(&cmd, (tick & 0x0F) as u8).unwrap())
                .await
                .unwrap();
        }
    }
}

struct Run {
    report: PlantReport,
    wall: Duration,
    truth: String,
    bus_log: String,
}

/// A plant of `duration_s` paced as `timing`, with `silence` as its limit, against a board
/// that answers `answers` steps (none: no board on the bus at all). The bus runs on the wall
/// clock, as SocketCAN does: a timeout costs its wall time.
fn run(duration_s: f64, timing: Timing, silence: Option<Duration>, answers: Option<u16>) -> Run {
    let mut sc = Scenario::default();
    sc.sim.duration_s = duration_s;
    let (truth, bus_log) = (Shared::default(), Shared::default());
    let outputs = Outputs {
        truth: Some(TruthLog::new(Box::new(truth.clone()) as Box<_>, 0.1).unwrap()),
        bus_log: Some(bus::candump::Writer::new(
            Box::new(bus_log.clone()) as Box<_>,
            "vcan0",
        )),
    };
    let mut plant = PlantNode::new(Simulation::new(&sc).unwrap(), timing, outputs)
        .quiet(true)
        .with_board_silence(silence);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let start = Instant::now();
    let report = rt.block_on(async {
        let bus = VirtualBus::new();
        let mut pb = bus.connect();
        match answers {
            Some(n) => tokio::join!(plant.run(&mut pb), board(bus.connect(), n)).0,
            None => plant.run(&mut pb).await,
        }
    });
    Run {
        report: report.unwrap(),
        wall: start.elapsed(),
        truth: truth.text(),
        bus_log: bus_log.text(),
    }
}

/// Every line whole: the header's 24 columns in each truth row, three fields in each bus-log
/// line, and both files ending in a newline. Returns the last truth row's time.
fn whole_lines(r: &Run) -> f64 {
    assert!(r.truth.ends_with('\n') && r.bus_log.ends_with('\n'));
    for l in r.truth.lines() {
        assert_eq!(l.split(',').count(), 24, "truth line {l:?}");
    }
    for l in r.bus_log.lines() {
        assert_eq!(l.split(' ').count(), 3, "bus.log line {l:?}");
    }
    let last = r.truth.lines().last().unwrap();
    last.split(',').next().unwrap().parse().unwrap()
}

#[test]
fn a_board_that_stops_answering_ends_a_lockstep_run_after_the_silence() {
    // 5 simulated minutes: waiting out a 100 ms timeout per step would take 5 minutes of wall
    // time.
    let r = run(
        300.0,
        Timing::Lockstep {
            command_timeout: Duration::from_millis(100),
        },
        Some(Duration::from_secs(1)),
        Some(20),
    );
    let p = &r.report;
    let RunEnd::BoardLost { t_s, silent_s } = p.end else {
        panic!("not board_lost: {p:?}");
    };
    // Judged when a step's wait runs out: within one command timeout past the limit.
    assert!((1.0..1.5).contains(&silent_s), "silent {silent_s} s");
    assert!(r.wall < Duration::from_secs(4), "took {:?}", r.wall);
    // 20 steps answered, then about 10 timeouts of 100 ms.
    assert_eq!(p.commands_on_time, 20, "{p:?}");
    assert!((8..=15).contains(&p.commands_missed), "{p:?}");
    assert_eq!(p.steps, p.commands_on_time + p.commands_missed);
    assert_eq!(t_s, p.sim_time_s);
    assert!(
        (t_s - p.steps as f64 * 0.1).abs() < 1e-9,
        "{t_s} after {} steps",
        p.steps
    );
    assert_eq!((p.end.status(), p.end.exit_code()), ("board_lost", 4));
    let json = p.to_json();
    assert!(json.contains("\"status\":\"board_lost\""), "{json}");
    assert!(
        json.contains("no frame from the flight software for 1.")
            && json.contains("the board is gone; ending at t = "),
        "{json}"
    );
    // The logs end where the run ended, in whole lines, with the Finished heartbeat sent (and
    // logged) so that whatever else listens ends too.
    assert_eq!(whole_lines(&r), t_s);
    let last_frame = r.bus_log.lines().last().unwrap();
    let id = format!("{:03X}#", protocol::id::PLANT_HEARTBEAT);
    assert!(
        last_frame.split(' ').nth(2).unwrap().starts_with(&id),
        "{last_frame}"
    );
}

#[test]
fn a_board_that_stops_answering_ends_a_real_time_run_too() {
    // 10x real time: a 10 ms period.
    let r = run(
        300.0,
        Timing::Realtime { speed: 10.0 },
        Some(Duration::from_millis(500)),
        Some(30),
    );
    let p = &r.report;
    let RunEnd::BoardLost { silent_s, .. } = p.end else {
        panic!("not board_lost: {p:?}");
    };
    assert!((0.5..1.0).contains(&silent_s), "silent {silent_s} s");
    assert!(r.wall < Duration::from_secs(4), "took {:?}", r.wall);
    assert!(p.commands_on_time >= 25, "{p:?}");
    assert!(p.steps < 200, "{p:?}");
    assert_eq!(whole_lines(&r), p.sim_time_s);
}

#[test]
fn with_the_limit_off_the_plant_waits_as_before() {
    // 3 s simulated, 10 answered steps, then 20 timeouts of 50 ms: 1 s of silence, twice a
    // limit that is not set.
    let r = run(
        3.0,
        Timing::Lockstep {
            command_timeout: Duration::from_millis(50),
        },
        None,
        Some(10),
    );
    let p = &r.report;
    assert_eq!(p.end, RunEnd::Complete, "{p:?}");
    assert_eq!(
        (p.steps, p.commands_on_time, p.commands_missed),
        (30, 10, 20)
    );
    assert_eq!(whole_lines(&r), 3.0);
}

#[test]
fn a_board_never_heard_from_is_waited_for() {
    // No board at all: 20 steps of 50 ms timeouts (1 s) with a 0.3 s limit. The limit counts
    // from the board's first frame, so that a plant started before its board does not give up.
    let r = run(
        2.0,
        Timing::Lockstep {
            command_timeout: Duration::from_millis(50),
        },
        Some(Duration::from_millis(300)),
        None,
    );
    let p = &r.report;
    assert_eq!(p.end, RunEnd::Complete, "{p:?}");
    assert_eq!((p.steps, p.commands_missed), (20, 20));
    assert!(r.wall >= Duration::from_millis(900), "{:?}", r.wall);
}

#[test]
fn a_board_that_answers_to_the_end_is_not_lost() {
    // A board that answers every step is never silent for long.
    let r = run(
        2.0,
        Timing::Lockstep {
            command_timeout: Duration::from_millis(50),
        },
        Some(Duration::from_millis(300)),
        Some(u16::MAX),
    );
    assert_eq!(r.report.end, RunEnd::Complete, "{:?}", r.report);
    assert_eq!(r.report.commands_on_time, 20);
}
