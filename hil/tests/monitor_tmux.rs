//! `hil run --monitor` in a real terminal (tmux): the dashboard shows the run's numbers, and
//! `q` stops the run the way Ctrl-C does (summary "interrupted", exit status 130).
//!
//! Needs tmux (scripts/setup installs it). Without it the test fails, saying so, unless
//! MONITOR_TESTS=0, which skips it by name.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// A tmux server of this test's own (its own socket), killed at the end however the test ends.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn cmd(&self, args: &[&str]) -> std::process::Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux runs")
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.cmd(&["capture-pane", "-p", "-t", "mon"]).stdout).into_owned()
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd(&["kill-server"]);
    }
}

fn wait_for(what: &str, limit: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(start.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-monitor-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `hil run --monitor ARGS --out OUT --no-plots` in a detached tmux session (110 x 34), its
/// exit status written to `exit`; `None` when MONITOR_TESTS=0 (said on stderr). Fails when
/// tmux is missing.
struct Session {
    tmux: Tmux,
    dir: PathBuf,
    out: PathBuf,
    exit: PathBuf,
}

fn start(name: &str, args: &str) -> Option<Session> {
    if std::env::var("MONITOR_TESTS").as_deref() == Ok("0") {
        eprintln!("SKIPPED: the monitor's terminal test {name} (MONITOR_TESTS=0)");
        return None;
    }
    let have_tmux = Command::new("tmux")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        have_tmux,
        "tmux is not installed: run scripts/setup (or skip this test with MONITOR_TESTS=0)"
    );
    let dir = tmp(name);
    let (out, exit) = (dir.join("out"), dir.join("exit"));
    let shell = format!(
        "{} run --monitor {args} --out {} --no-plots; echo $? > {}",
        Path::new(env!("CARGO_BIN_EXE_hil")).display(),
        out.display(),
        exit.display()
    );
    let tmux = Tmux {
        socket: format!("hil-monitor-{name}-{}", std::process::id()),
    };
    let r = tmux.cmd(&[
        "new-session",
        "-d",
        "-s",
        "mon",
        "-x",
        "110",
        "-y",
        "34",
        &shell,
    ]);
    assert!(
        r.status.success(),
        "tmux: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    Some(Session {
        tmux,
        dir,
        out,
        exit,
    })
}

impl Session {
    /// Presses q and waits for the run's exit status, which SIGINT's (130) must be.
    fn quit(&self) {
        self.tmux.cmd(&["send-keys", "-t", "mon", "q"]);
        wait_for("the run's end after q", Duration::from_secs(20), || {
            std::fs::read_to_string(&self.exit).is_ok_and(|e| e.ends_with('\n'))
        });
        assert_eq!(
            std::fs::read_to_string(&self.exit).unwrap().trim(),
            "130",
            "SIGINT's exit status"
        );
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn the_dashboard_shows_the_run_and_q_stops_it() {
    // Real time at 20x: 1 simulated minute is 3 s, long enough to look and to press q.
    let Some(r) = start("run", "--realtime --speed 20 --minutes 1") else {
        return;
    };
    let t = &r.tmux;
    // Once a simulated second has passed, every per-step frame shows 10 per second.
    wait_for(
        "the dashboard with a second of frames",
        Duration::from_secs(20),
        || {
            let s = t.screen();
            s.contains("hil monitor: in-process run")
                && s.contains("0x020 Sync                10 /s")
        },
    );
    let s = t.screen();
    for want in [
        "rates (gyro)",
        "m_x",
        "mode          Mpc",
        "||F||",
        "0x010 DipoleCommand",
        "0x030 Gyro",
        "0x101 MpcStatus",
        "bus load",
        "crc error 0",
        "commands missing at the next Sync",
    ] {
        assert!(s.contains(want), "{want:?} not on the screen:\n{s}");
    }
    r.quit();
    let summary: String = std::fs::read_to_string(r.out.join("summary.json")).unwrap();
    assert!(summary.contains("\"status\": \"interrupted\""), "{summary}");
}

/// Under `--transport csp2` the wire carries 29-bit CFP frames; the monitor decodes them back
/// to the native frames, so the dashboard shows the protocol's ids and numbers, not CFP's.
#[test]
fn under_csp_the_dashboard_shows_the_native_frames() {
    let Some(r) = start("csp", "--transport csp2 --realtime --speed 20 --minutes 1") else {
        return;
    };
    wait_for(
        "the dashboard with a second of decoded frames",
        Duration::from_secs(20),
        || r.tmux.screen().contains("0x020 Sync                10 /s"),
    );
    let s = r.tmux.screen();
    for want in [
        "0x010 DipoleCommand",
        "0x030 Gyro",
        "mode          Mpc",
        "crc error 0",
    ] {
        assert!(s.contains(want), "{want:?} not on the screen:\n{s}");
    }
    r.quit();
}
