//! The `plant` binary's output folder: a bus that does not open leaves --out as it
//! was; a folder of an earlier run is refused without --force.

fn plant(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_bus_that_does_not_open_leaves_the_folder_alone() {
    let dir = std::env::temp_dir().join(format!("plant-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("truth.csv"), "old run\n").unwrap();
    std::fs::write(dir.join("bus.log"), "old log\n").unwrap();
    let d = dir.to_str().unwrap();
    let (rc, err) = plant(&["--bus", "nosuch0", "--minutes", "0.1", "--out", d]);
    assert_ne!(rc, 0, "{err}");
    assert!(err.contains("nosuch0"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("truth.csv")).unwrap(),
        "old run\n"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("bus.log")).unwrap(),
        "old log\n"
    );
    assert!(!dir.join(".hil.lock").exists() && !dir.join(".hil-run").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run shorter than one control period would run no step and report a complete run: it is
/// refused naming the key, before anything is opened or written.
#[test]
fn a_run_shorter_than_one_control_period_is_refused() {
    let dir = std::env::temp_dir().join(format!("plant-cli-short-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (rc, err) = plant(&["--minutes", "1e-9", "--out", dir.to_str().unwrap()]);
    assert_eq!(rc, 1, "{err}");
    assert!(
        err.contains("sim.duration_s: must be at least one control period"),
        "{err}"
    );
    assert!(!dir.exists(), "nothing written");
}

/// A bad --board-silence-s is refused naming the flag.
#[test]
fn a_bad_board_silence_is_refused() {
    let (rc, err) = plant(&["--board-silence-s=-1", "--out", "/nonexistent/x"]);
    assert_ne!(rc, 0, "{err}");
    assert!(
        err.contains("--board-silence-s must be in 0..=3600"),
        "{err}"
    );
}
