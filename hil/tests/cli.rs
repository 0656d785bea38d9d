//! The `hil` binary's command line: bad configuration or CLI input gives one clear
//! message and a non-zero exit code, never a panic. Here, not in the workspace's tests/,
//! because only the package's own tests see the binary (`CARGO_BIN_EXE_hil`).

fn hil(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    (out.status.code().unwrap_or(-1), text)
}

/// Bad configuration or CLI input: one clear message and a non-zero exit code, never a panic.
#[test]
fn bad_input_gives_one_clear_message() {
    let dir = std::env::temp_dir().join(format!("hil-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_key = dir.join("bad_key.toml");
    std::fs::write(
        &bad_key,
        "[spacecraft]\ninertia_kg_m2 = [1.0, 1.0, 1.0]\nmass_kg = 4\n",
    )
    .unwrap();
    let bad_value = dir.join("bad_value.toml");
    std::fs::write(&bad_value, "[actuator]\nm_max_am2 = -1\n").unwrap();
    let bad_fault = dir.join("bad_fault.toml");
    std::fs::write(&bad_fault, "[faults.bus]\ndrop = 1.5\n").unwrap();
    let fast = dir.join("fast.toml");
    std::fs::write(&fast, "[initial]\nomega0_rad_s = [1e6, 1e6, 1e6]\n").unwrap();
    let broken = dir.join("broken.toml");
    std::fs::write(&broken, "[sim\nduration_s = 1").unwrap();
    let out = dir.join("o").display().to_string();
    for (args, needle) in [
        (
            vec!["run", "--scenario", "/nonexistent/s.toml", "--out", &out],
            "/nonexistent/s.toml",
        ),
        (
            vec![
                "run",
                "--scenario",
                bad_key.to_str().unwrap(),
                "--out",
                &out,
            ],
            "mass_kg",
        ),
        (
            vec![
                "run",
                "--scenario",
                bad_value.to_str().unwrap(),
                "--out",
                &out,
            ],
            "actuator.m_max_am2",
        ),
        (
            vec![
                "run",
                "--scenario",
                bad_fault.to_str().unwrap(),
                "--out",
                &out,
            ],
            "faults.bus.drop",
        ),
        (
            vec!["run", "--scenario", broken.to_str().unwrap(), "--out", &out],
            "line",
        ),
        (vec!["run", "--minutes=-3", "--out", &out], "--minutes"),
        (
            vec!["run", "--scenario", fast.to_str().unwrap(), "--out", &out],
            "initial.omega0_rad_s",
        ),
        (
            vec!["ensemble", "--sigma-rad-s", "1e6", "--runs", "1"],
            "--sigma-rad-s",
        ),
        (
            vec!["run", "--flight", "external", "--out", &out],
            "external",
        ),
        (
            vec![
                "run",
                "--flight",
                "external",
                "--bus",
                "vcan0",
                "--flight-bus-log",
                "--out",
                &out,
            ],
            "--flight-bus-log",
        ),
        (vec!["ensemble", "--shard", "3/2", "--runs", "1"], "--shard"),
        (
            vec!["merge", "/nonexistent/a.jsonl"],
            "/nonexistent/a.jsonl",
        ),
        (vec!["run", "--out", "/proc/forbidden/x"], "/proc/forbidden"),
    ] {
        let (code, text) = hil(&args);
        assert_ne!(code, 0, "{args:?} must fail");
        assert!(
            text.contains(needle),
            "{args:?}: message should name {needle:?}: {text}"
        );
        assert!(
            !text.contains("panicked") && !text.contains("RUST_BACKTRACE"),
            "{args:?} panicked: {text}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hil-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).unwrap()
}

/// The time of the last row of a CSV file whose first column is a time.
fn last_time(path: &std::path::Path) -> f64 {
    last_column(path, 0)
}

/// Column `k` of the last row of a CSV file, which must end with a whole line.
fn last_column(path: &std::path::Path, k: usize) -> f64 {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.ends_with('\n'),
        "{} ends inside a line",
        path.display()
    );
    let last = text.lines().last().unwrap();
    last.split(',').nth(k).unwrap().parse().unwrap()
}

/// SIGTERM (and SIGINT) end an in-process run like its normal end: exit 128 + signal, the logs
/// flushed in whole lines up to one common time, summary.json says "interrupted" and when.
#[test]
fn a_signal_ends_the_run_cleanly() {
    for (sig, code) in [(libc::SIGTERM, 143), (libc::SIGINT, 130)] {
        let dir = tmp(&format!("sig{sig}"));
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
            .args(["run", "--realtime", "--speed", "50", "--minutes", "5"])
            .args(["--no-plots", "--quiet", "--out", dir.to_str().unwrap()])
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        // SAFETY: a signal to our own child.
        assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0);
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(code), "signal {sig}");
        let s = summary(&dir);
        assert_eq!(s["status"], "interrupted", "{s}");
        let t = s["duration_s"].as_f64().unwrap();
        assert!(t > 0.0 && t < 300.0, "time reached {t}");
        assert_eq!(
            last_time(&dir.join("truth.csv")),
            t,
            "truth.csv ends at the time reached"
        );
        // The flight node's last step is the plant's last one (the state logged at t is the one
        // after the step that started at t - 0.1 s).
        let f = last_column(&dir.join("flight_status.csv"), 1);
        assert!(
            (t - f - 0.1).abs() < 1e-6,
            "flight_status.csv ends at {f}, truth at {t}"
        );
        assert!(std::fs::read_to_string(dir.join("bus.log"))
            .unwrap()
            .ends_with('\n'));
        assert!(!dir.join(".hil.lock").exists(), "the lock is removed");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// An output folder is never silently mixed: an earlier run's folder, or any other non-empty
/// one, is refused without --force; --force clears it; a live lock refuses even --force; two
/// runs at once: one of them is refused.
#[test]
fn output_folders_are_never_silently_mixed() {
    let dir = tmp("mixed");
    let d = dir.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec![
            "run",
            "--minutes",
            "0.2",
            "--no-plots",
            "--quiet",
            "--out",
            d,
        ];
        a.extend_from_slice(extra);
        hil(&a)
    };
    let (code, text) = run(&[]);
    assert_eq!(code, 0, "{text}");
    std::fs::write(dir.join("residual.png"), "of an older MPC run").unwrap();
    let (code, text) = run(&[]);
    assert_ne!(code, 0);
    assert!(
        text.contains("earlier run") && text.contains("--force"),
        "{text}"
    );
    assert!(
        dir.join("residual.png").exists(),
        "a refused run deletes nothing"
    );
    let (code, text) = run(&["--force"]);
    assert_eq!(code, 0, "{text}");
    assert!(
        !dir.join("residual.png").exists(),
        "--force clears the folder first"
    );
    assert_eq!(summary(&dir)["status"], "complete");
    // A live lock (of a running process that is not hil's parent): refused, --force or not.
    let mut holder = std::process::Command::new("sleep")
        .arg("60")
        .spawn()
        .unwrap();
    std::fs::write(dir.join(".hil.lock"), format!("{} test\n", holder.id())).unwrap();
    let (code, text) = run(&["--force"]);
    let _ = holder.kill();
    let _ = holder.wait();
    assert_ne!(code, 0);
    assert!(text.contains("another run"), "{text}");
    assert!(
        dir.join(".hil.lock").exists(),
        "another run's lock is left alone"
    );
    // Once that process is gone, its lock is stale and taken over.
    let (code, text) = run(&["--force"]);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("stale lock"), "{text}");
    // Not a run folder.
    let other = tmp("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let (code, text) = hil(&["run", "--minutes", "0.1", "--out", other.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(text.contains("not written by a run"), "{text}");
    assert!(other.join("notes.txt").exists());
    // Files: ensemble --out and compare's figures are not overwritten without --force.
    let jsonl = other.join("notes.txt");
    let (code, text) = hil(&["ensemble", "--runs", "1", "--out", jsonl.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(text.contains("--force"), "{text}");
    std::fs::write(other.join("comparison.png"), "old").unwrap();
    let (code, text) = hil(&["compare", d, d, "--out", other.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(
        text.contains("comparison.png") && text.contains("--force"),
        "{text}"
    );
    // Two runs at once into one folder: one is refused by the lock (--force does not override
    // it).
    let spawn = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
            .args([
                "run",
                "--minutes",
                "2",
                "--no-plots",
                "--quiet",
                "--force",
                "--out",
                d,
            ])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let ok = [&a, &b].iter().filter(|o| o.status.success()).count();
    assert_eq!(ok, 1, "{a:?} {b:?}");
    let refused = if a.status.success() { &b } else { &a };
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("another run"),
        "{refused:?}"
    );
    assert_eq!(summary(&dir)["status"], "complete");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&other);
}

/// A state that goes non-finite ends the run at once: exit 1, status "diverged", the time and
/// the quantity named, and no NaN in truth.csv.
#[test]
fn a_diverging_run_says_so() {
    let dir = tmp("diverge");
    std::fs::create_dir_all(&dir).unwrap();
    // RK4 with a 2 s step at 19 rad/s is unstable: the rates blow up within seconds.
    let paper = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper.toml"
    ))
    .unwrap();
    let sc: String = paper
        .lines()
        .map(|l| {
            let key = l.split('=').next().unwrap_or("").trim();
            match key {
                "omega0_rad_s" => "omega0_rad_s = [19.0, 5.0, 3.0]".to_string(),
                "control_period_s" | "integrator_step_s" | "sample_period_s" => {
                    format!("{key} = 2.0")
                }
                _ => l.to_string(),
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let file = dir.join("unstable.toml");
    std::fs::write(&file, sc).unwrap();
    let out = dir.join("run");
    let (code, text) = hil(&[
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--minutes",
        "5",
        "--no-plots",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("diverged") && text.contains("omega") && text.contains("t = "),
        "{text}"
    );
    let s = summary(&out);
    assert_eq!(s["status"], "diverged", "{s}");
    assert!(
        s["status_detail"].as_str().unwrap().contains("omega"),
        "{s}"
    );
    let truth = std::fs::read_to_string(out.join("truth.csv")).unwrap();
    assert!(
        !truth.contains("NaN") && !truth.contains("inf"),
        "truth.csv holds only finite states"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `hil run --drop 1`: the flight node hears nothing, so it gives up after flight.wait_start_s
/// and the run ends with a message and a non-zero exit code (it used to hang for good).
#[test]
fn hil_run_with_every_frame_lost_ends() {
    let dir = std::env::temp_dir().join(format!("hil-restart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let settings = dir.join("flight.toml");
    std::fs::write(&settings, "wait_start_s = 1\npeer_timeout_s = 1\n").unwrap();
    let out = dir.join("o").display().to_string();
    let start = std::time::Instant::now();
    let (code, text) = hil(&[
        "run",
        "--drop",
        "1",
        "--minutes",
        "0.02",
        "--flight-settings",
        settings.to_str().unwrap(),
        "--no-plots",
        "--out",
        &out,
    ]);
    let took = start.elapsed();
    eprintln!("{text}");
    assert_ne!(code, 0, "{text}");
    assert_ne!(code, -1, "killed by a signal: {text}");
    assert!(text.contains("flight.wait_start_s"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    assert!(took < std::time::Duration::from_secs(30), "{took:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The steps' wall-clock timing is measured and reported: in real time the lateness of every
/// Sync against its schedule and the answer latency of every step, in lockstep the answer
/// latency only (lockstep has no schedule). Values are not judged here (that is the bench's
/// job, `scripts/bench-realtime`): that each step is counted once and the figures are ordered.
#[test]
fn step_timing_is_in_the_summary() {
    for realtime in [true, false] {
        let dir = tmp(&format!("timing{realtime}"));
        let mut args = vec!["run", "--minutes", "0.05", "--no-plots", "--quiet", "--out"];
        args.push(dir.to_str().unwrap());
        if realtime {
            args.extend(["--realtime", "--speed", "5"]);
        }
        let (code, text) = hil(&args);
        assert_eq!(code, 0, "{text}");
        let s = summary(&dir);
        let steps = 30;
        let answer = &s["answer_latency_us"];
        assert_eq!(answer["n"], steps, "{s}");
        let (m, p, x) = (&answer["median_us"], &answer["p99_us"], &answer["max_us"]);
        assert!(
            m.as_u64() <= p.as_u64() && p.as_u64() <= x.as_u64(),
            "{answer}"
        );
        let late = &s["sync_lateness_us"];
        if realtime {
            assert_eq!(late["n"], steps, "{s}");
            assert!(
                late["median_us"].as_u64() <= late["max_us"].as_u64(),
                "{late}"
            );
        } else {
            assert!(late.is_null(), "lockstep has no schedule: {late}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    // The OS options belong to real time.
    let (code, text) = hil(&["run", "--rt-priority", "10", "--out", "/nonexistent/x"]);
    assert_eq!(code, 2, "{text}");
    assert!(text.contains("--realtime"), "{text}");
}

/// `--bus-log-format` adds a copy of bus.log in another format, frame for frame, recorded in
/// the folder's manifest (a later `--force` run deletes it); candump is refused (bus.log is).
#[test]
fn bus_log_format_writes_a_copy() {
    let dir = tmp("buslogfmt");
    let out = dir.to_str().unwrap();
    let base = [
        "run",
        "--minutes",
        "0.05",
        "--no-plots",
        "--quiet",
        "--out",
        out,
    ];
    let (code, text) = hil(&[&base[..], &["--bus-log-format", "blf"]].concat());
    assert_eq!(code, 0, "{text}");
    let read = |name: &str, format| {
        let f = std::fs::File::open(dir.join(name)).unwrap();
        bus::formats::Reader::new(format, std::io::BufReader::new(f))
            .map(|r| r.unwrap().kind)
            .collect::<Vec<_>>()
    };
    let original = read("bus.log", bus::formats::Format::Candump);
    assert!(original.len() > 100, "{}", original.len());
    assert_eq!(read("bus.blf", bus::formats::Format::Blf), original);
    let (code, text) = hil(&[&base[..], &["--force"]].concat());
    assert_eq!(code, 0, "{text}");
    assert!(
        !dir.join("bus.blf").exists(),
        "--force deletes the copy it recorded"
    );
    let (code, text) = hil(&[&base[..], &["--force", "--bus-log-format", "candump"]].concat());
    assert_eq!(code, 1, "{text}");
    assert!(text.contains("candump's format already"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
