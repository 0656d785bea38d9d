//! The `hil` binary's command line (issue 8): bad configuration or CLI input gives one clear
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
