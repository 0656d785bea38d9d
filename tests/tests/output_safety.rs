//! Outputs: a write error (a full disk) ends the run with the file and the error
//! named, never a hang, and leaves whole lines; a stop request ends a run like its normal end;
//! ensembles count diverged members.

use flight::ControllerChoice;
use hil::ensemble::{self, Perturbation};
use hil::run::{run_in_process, RunOptions};
use plant::end::StopFlag;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-outsafe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `run_in_process` on another thread, failing the test if it does not end within `limit`.
fn run_with_limit(o: RunOptions, limit: Duration) -> Result<hil::Summary, String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(run_in_process(&o));
    });
    rx.recv_timeout(limit).expect("the run hung")
}

fn whole_lines(p: &Path) -> String {
    let t = std::fs::read_to_string(p).unwrap();
    assert!(
        t.is_empty() || t.ends_with('\n'),
        "{} ends inside a line",
        p.display()
    );
    t
}

/// A log on a full disk (/dev/full: every write fails with ENOSPC): the run ends with an error
/// naming the file and the cause, within seconds; the other logs end with whole lines and
/// summary.json says "failed".
#[test]
#[cfg(target_os = "linux")]
fn a_full_disk_ends_the_run_with_the_file_named() {
    for (name, node) in [("bus.log", "plant"), ("flight_status.csv", "flight")] {
        let dir = tmp(&format!("full-{name}"));
        std::os::unix::fs::symlink("/dev/full", dir.join(name)).unwrap();
        let mut o = RunOptions::paper(ControllerChoice::Bdot);
        o.scenario.sim.duration_s = 1200.0;
        o.out_dir = Some(dir.clone());
        let e = run_with_limit(o, Duration::from_secs(120)).expect_err("a write error");
        assert!(e.contains(name) && e.contains("No space left"), "{e}");
        assert!(e.contains(node), "names the node: {e}");
        let truth = whole_lines(&dir.join("truth.csv"));
        assert!(
            truth.lines().count() > 1,
            "the rows written so far are kept"
        );
        for f in ["bus.log", "flight_status.csv"] {
            if f != name {
                whole_lines(&dir.join(f));
            }
        }
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(s["status"], "failed");
        assert!(s["error"].as_str().unwrap().contains(name), "{s}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// A stop request mid-run: the summary says "interrupted" at the time reached, and truth.csv
/// and bus.log end there, in whole lines.
#[test]
fn a_stop_request_ends_the_run_like_its_end() {
    let dir = tmp("stop");
    let mut o = RunOptions::paper(ControllerChoice::Bdot);
    o.scenario.sim.duration_s = 250.0 * 60.0;
    o.out_dir = Some(dir.clone());
    let stop = StopFlag::new();
    o.stop = Some(stop.clone());
    let s2 = stop.clone();
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(800));
        s2.request(plant::end::SIGTERM);
    });
    let s = run_with_limit(o, Duration::from_secs(300)).unwrap();
    assert_eq!(s.status, "interrupted");
    assert!(
        s.duration_s > 0.0 && s.duration_s < 250.0 * 60.0,
        "{}",
        s.duration_s
    );
    assert_eq!(s.end.exit_code(), 143);
    let truth = whole_lines(&dir.join("truth.csv"));
    let last: f64 = truth
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(last, s.duration_s);
    // bus.log (stamped with simulated time) ends at the time reached too.
    let bus = whole_lines(&dir.join("bus.log"));
    let stamp: f64 = bus.lines().last().unwrap()[1..]
        .split(')')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let epoch = plant::Scenario::default().epoch_unix_s().unwrap();
    assert!(
        (stamp - epoch - s.duration_s).abs() < 1e-5,
        "bus.log ends at {stamp}"
    );
    whole_lines(&dir.join("flight_status.csv"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Members whose state goes non-finite end at once and are counted as diverged, never as
/// detumbled.
#[test]
fn ensembles_count_diverged_members() {
    let mut base = RunOptions::paper(ControllerChoice::Bdot);
    let sc = &mut base.scenario;
    // RK4 with a 2 s step at 19 rad/s is unstable: the rates blow up within seconds.
    sc.initial.omega0_rad_s = [19.0, 5.0, 3.0];
    sc.sim.control_period_s = 2.0;
    sc.sim.integrator_step_s = 2.0;
    sc.gyro.sample_period_s = 2.0;
    sc.magnetometer.sample_period_s = 2.0;
    sc.sim.duration_s = 600.0;
    let p = Perturbation {
        omega_sigma_rad_s: 1e-3,
        vary_seed: false,
    };
    let r = ensemble::run_members(&base, &p, &[0, 1], 2, |_| {}).unwrap();
    assert!(r.iter().all(|m| m.diverged), "{r:?}");
    let st = ensemble::stats(&r);
    assert_eq!((st.runs, st.diverged, st.detumbled), (2, 2, 0));
}
