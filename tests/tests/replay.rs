//! Record and replay: a closed-loop run recorded to bus.log, replayed into the flight
//! software, must give the same commands bit for bit; edited logs must have their faults
//! reported with line numbers; the exit status must gate (a changed flight software fails).
use clap::Parser;
use flight::{ControllerChoice, FlightConfig};
use hil::replay::{
    replay, replay_str, IssueKind, OnError, ReplayArgs, ReplayError, ReplayOptions, Target, Timing,
};
use hil::run::{run_in_process, RunOptions};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Records a lockstep run of `minutes` into a fresh folder named `tag`; returns bus.log.
fn record(tag: &str, controller: ControllerChoice, minutes: f64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hil-replay-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(controller);
    o.scenario.sim.duration_s = minutes * 60.0;
    o.out_dir = Some(dir.clone());
    let s = run_in_process(&o).expect("closed-loop run");
    assert_eq!(s.commands_missed, 0);
    dir.join("bus.log")
}

/// Removes the folder `record` made.
fn cleanup(log: &Path) {
    if let Some(d) = log.parent() {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn opts(target: Target) -> ReplayOptions {
    ReplayOptions::new(target)
}

/// The command line, as `hil replay ARGS` parses it.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ReplayArgs,
}

fn cli(args: &[&str]) -> ReplayArgs {
    Cli::try_parse_from(std::iter::once("replay").chain(args.iter().copied()))
        .expect("arguments parse")
        .args
}

/// The flight software is deterministic and the log holds everything it saw: replaying a
/// 3-minute recording (1800 steps) into a node with the same controller gives every
/// DipoleCommand byte for byte, through the virtual bus in lockstep and through the pull bus.
#[test]
fn recorded_run_replays_bit_for_bit() {
    for (tag, c) in [
        ("mpc", ControllerChoice::Mpc),
        ("bdot", ControllerChoice::Bdot),
    ] {
        let log = record(tag, c, 3.0);
        for target in [Target::Virtual, Target::Direct] {
            let r = replay(&log, &opts(target.clone())).expect("replay");
            let ctx = format!("{tag} {target:?}\n{}", r.table());
            assert!(r.pass, "{ctx}");
            assert_eq!(r.steps, 1800, "{ctx}");
            assert_eq!(r.compared, 1800, "{ctx}");
            assert_eq!(r.identical, 1800, "not bit for bit: {ctx}");
            assert_eq!(r.max_abs_diff_am2, 0.0, "{ctx}");
            assert_eq!((r.missing, r.late, r.mismatched), (0, 0, 0), "{ctx}");
            assert_eq!(r.issue_counts.total(), 0, "{ctx}");
            assert_eq!(r.frames_played, 3 * 1800, "{ctx}");
            assert_eq!(r.flight_rejected, 0, "{ctx}");
            assert!(r.controller_from_log, "{ctx}");
            assert_eq!(r.controller.as_deref(), Some(tag), "{ctx}");
            assert_eq!(r.latency.count, 1800, "{ctx}");
        }
        cleanup(&log);
    }
}

/// The gate can fail: the wrong controller, a filtered-out gyro, or a tighter flight setting
/// all give mismatches, and `run_replay` (the CLI) then returns an error (exit status 1).
#[test]
fn a_different_flight_software_fails_the_gate() {
    let log = record("gate", ControllerChoice::Mpc, 1.0);
    let mut o = opts(Target::Direct);
    o.flight = Some(FlightConfig {
        controller: ControllerChoice::Bdot,
        ..FlightConfig::default()
    });
    let r = replay(&log, &o).unwrap();
    assert!(!r.pass && r.mismatched > 500, "{}", r.table());
    assert!(r.reason.contains("mismatched"), "{}", r.reason);
    assert!(!r.problems.is_empty() && r.problems.len() <= hil::replay::KEEP);
    // No gyro frames: the MPC node is in safe mode (torquer off) every step.
    let mut o = opts(Target::Direct);
    o.play_ids.retain(|&i| i != protocol::id::GYRO);
    let r = replay(&log, &o).unwrap();
    assert!(!r.pass && r.mismatched > 500, "{}", r.table());
    assert_eq!(r.missing, 0, "{}", r.table());
    // Through the CLI: exit status and JSON.
    let json = log.with_file_name("gate.json");
    let l = log.to_str().unwrap();
    let j = json.to_str().unwrap();
    let e = hil::replay::run_replay(cli(&[
        l,
        "--bus",
        "none",
        "--exclude",
        "030",
        "--json",
        j,
        "-q",
    ]))
    .unwrap_err();
    assert!(
        e.contains("replay failed") && e.contains("mismatched"),
        "{e}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["pass"], false);
    assert!(v["mismatched"].as_u64().unwrap() > 500);
    hil::replay::run_replay(cli(&[l, "--bus", "none", "--json", j, "--force", "-q"]))
        .expect("passes");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        (v["pass"].as_bool(), v["identical"].as_u64()),
        (Some(true), Some(600))
    );
    cleanup(&log);
}

/// Which lines the edits below put where (1-based, in the edited file).
struct Edited {
    text: String,
    malformed: u64,
    unknown: u64,
    gap: u64,
    truncated: u64,
}

/// A recorded log with four faults: a garbled gyro line, a frame of id 0x555, ten steps cut
/// out (a gap) and a last line cut in half without its newline.
fn edit(log: &Path) -> Edited {
    let text = std::fs::read_to_string(log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let is = |l: &str, id: &str| {
        l.split_whitespace()
            .nth(2)
            .is_some_and(|f| f.starts_with(id))
    };
    let syncs: Vec<usize> = (0..lines.len()).filter(|&i| is(lines[i], "020#")).collect();
    let gyro = (syncs[100]..syncs[101])
        .find(|&i| is(lines[i], "030#"))
        .unwrap();
    let cut = (syncs[300], syncs[310]); // lines [a, b) removed: ten steps
    let mut out: Vec<String> = Vec::new();
    let (mut malformed, mut unknown, mut gap) = (0, 0, 0);
    for (i, l) in lines.iter().enumerate() {
        if i == gyro {
            out.push("(1735689610.000000) vcan0 030#zz not a frame".into());
            malformed = out.len() as u64;
            continue;
        }
        if i == syncs[200] + 1 {
            let ts = l.split_whitespace().next().unwrap();
            out.push(format!("{ts} vcan0 555#0011223344556677"));
            unknown = out.len() as u64;
        }
        if i >= cut.0 && i < cut.1 {
            continue;
        }
        out.push(l.to_string());
        if i == cut.1 {
            gap = out.len() as u64;
        }
    }
    let last = out.pop().unwrap();
    let truncated = out.len() as u64 + 1;
    let mut text = out.join("\n");
    text.push('\n');
    text.push_str(&last[..last.len() / 2]);
    Edited {
        text,
        malformed,
        unknown,
        gap,
        truncated,
    }
}

/// Faults in a log are reported with their line numbers; `skip` goes on and counts them,
/// `stop` ends with an error naming the first one's line.
#[test]
fn faulty_log_reported_with_line_numbers() {
    let log = record("faults", ControllerChoice::Mpc, 1.0);
    let e = edit(&log);
    for target in [Target::Direct, Target::Virtual] {
        let mut o = opts(target.clone());
        o.timing = Timing::Lockstep {
            timeout: Duration::from_millis(500),
        };
        let r = replay_str(&e.text, &o).expect("skip goes on");
        let ctx = format!("{target:?}\n{}", r.table());
        let got: Vec<(IssueKind, u64)> = r.issues.iter().map(|i| (i.kind, i.line)).collect();
        assert_eq!(
            got,
            vec![
                (IssueKind::Malformed, e.malformed),
                (IssueKind::UnknownId, e.unknown),
                (IssueKind::Gap, e.gap),
                (IssueKind::Truncated, e.truncated),
            ],
            "{ctx}"
        );
        assert_eq!(r.issue_counts.total(), 4);
        assert!(
            r.issues[2].message.contains("follows tick 299"),
            "{}",
            r.issues[2]
        );
        // Every step still played: 600 - 10 cut out.
        assert_eq!(r.steps, 590, "{ctx}");
        // After the gap the alive counters jump by 11: the node's E2E checker drops that
        // step's sync, gyro and mag (wrong sequence) and re-synchronises: one step unanswered.
        assert_eq!((r.missing, r.flight_rejected), (1, 3), "{ctx}");
        let missing: Vec<u16> = r
            .problems
            .iter()
            .filter(|p| p.status == hil::replay::StepStatus::Missing)
            .map(|p| p.tick)
            .collect();
        assert_eq!(missing, vec![310], "{ctx}");
        // Up to the garbled gyro line (step 100), the commands are the recorded ones.
        assert!(
            r.problems.iter().all(|p| p.tick >= 100),
            "{ctx}\n{:?}",
            r.problems.first()
        );
        assert!(r
            .table()
            .contains(&format!("line {}: malformed line", e.malformed)));
    }
    let mut o = opts(Target::Direct);
    o.on_error = OnError::Stop;
    match replay_str(&e.text, &o) {
        Err(ReplayError::Log(i)) => {
            assert_eq!((i.kind, i.line), (IssueKind::Malformed, e.malformed));
            let msg = ReplayError::Log(i).to_string();
            assert!(msg.contains(&format!("line {}", e.malformed)), "{msg}");
        }
        other => panic!("expected a stop at line {}: {other:?}", e.malformed),
    }
    // Stop on the others too: each named by its line.
    let only = |keep: &str| -> String {
        let mut t = std::fs::read_to_string(&log).unwrap();
        t.push_str(keep);
        t
    };
    let mut o = opts(Target::Direct);
    o.on_error = OnError::Stop;
    let n = std::fs::read_to_string(&log).unwrap().lines().count() as u64;
    let err = replay_str(&only("(1735689999.000000) vcan0 03"), &o).unwrap_err();
    assert_eq!(
        err,
        ReplayError::Log(hil::replay::Issue {
            line: n + 1,
            kind: IssueKind::Truncated,
            message: "the file ends in the middle of a record (truncated log?)".into()
        })
    );
    let err = replay_str(&only("(1735689999.000000) vcan0 1ABCDEF0#00\n"), &o).unwrap_err();
    assert!(
        err.to_string()
            .contains(&format!("line {}: unknown id", n + 1)),
        "{err}"
    );
    // An id named by --only is played, not reported.
    let mut o = opts(Target::Direct);
    o.play_ids.push(0x555);
    o.explicit_ids.push(0x555);
    let r = replay_str(&e.text, &o).unwrap();
    assert_eq!(r.issue_counts.unknown_id, 0);
    cleanup(&log);
}

/// The window selects whole steps by their sync's time; loops replay from the start with a
/// fresh node (so every iteration matches); interface mapping plays only the mapped interface.
#[test]
fn window_loop_and_interface_map() {
    let log = record("window", ControllerChoice::Bdot, 2.0);
    let mut o = opts(Target::Direct);
    o.from_s = 30.0;
    o.to_s = 60.0;
    let r = replay(&log, &o).unwrap();
    assert_eq!(r.steps, 300, "{}", r.table());
    assert!(r.problems.iter().all(|p| p.t_s >= 30.0 && p.t_s < 60.0));
    let mut o = opts(Target::Direct);
    o.loops = 3;
    let r = replay(&log, &o).unwrap();
    assert!(r.pass, "{}", r.table());
    assert_eq!((r.iterations, r.steps, r.identical), (3, 3600, 3600));
    assert_eq!(r.flight_starts, 3);
    // Two interfaces in one log: the sensor frames on can0, a copy of them on can1.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut both = String::new();
    for l in text.lines() {
        both += &l.replace("vcan0", "can0");
        both.push('\n');
        if l.contains(" 030#") {
            both += &l.replace("vcan0", "can1");
            both.push('\n');
        }
    }
    let a = cli(&["x.log", "--map", "can0=none"]);
    let o = ReplayOptions::from_args(&a).unwrap();
    assert_eq!(o.target, Target::Direct);
    let r = replay_str(&both, &o).unwrap();
    assert!(r.pass, "{}", r.table());
    assert_eq!(r.identical, 1200);
    // Without the map the duplicated gyro frames reach the node (rejected as repeats).
    let r = replay_str(&both, &opts(Target::Direct)).unwrap();
    assert_eq!(r.flight_rejected, 1200, "{}", r.table());
    assert!(ReplayOptions::from_args(&cli(&["x", "--map", "a=b", "--map", "c=d"])).is_err());
    assert!(ReplayOptions::from_args(&cli(&["x", "--only", "010"])).is_err());
    assert!(Cli::try_parse_from(["replay", "x", "--only", "zz"]).is_err());
    cleanup(&log);
}

/// With the log's timing (here 10x faster) the replay takes the recorded time / speed of wall
/// time, and the in-process node answers each step before the next sync.
#[test]
fn original_timing_paces_the_frames() {
    let log = record("timed", ControllerChoice::Mpc, 0.5);
    let mut o = opts(Target::Virtual);
    o.timing = Timing::Original { speed: 10.0 };
    o.to_s = 5.0;
    let t = std::time::Instant::now();
    let r = replay(&log, &o).unwrap();
    let wall = t.elapsed();
    assert_eq!(r.steps, 50, "{}", r.table());
    assert!(wall >= Duration::from_millis(480), "{wall:?}");
    assert_eq!((r.mismatched, r.missing), (0, 0), "{}", r.table());
    // A loaded machine may deliver a rare answer after the next sync (late, not wrong).
    assert!(r.late <= 5, "{}", r.table());
    cleanup(&log);
}

/// A SocketCAN target that does not exist is a clean error naming it.
#[test]
fn missing_interface_is_a_clean_error() {
    let log = record("nocan", ControllerChoice::Bdot, 0.1);
    let e = replay(&log, &opts(Target::SocketCan("hilnone7".into()))).unwrap_err();
    assert!(matches!(e, ReplayError::Bus(_)), "{e}");
    assert!(e.to_string().contains("hilnone7"), "{e}");
    cleanup(&log);
}
