//! The `plant` binary's output folder (issue 14): a bus that does not open leaves --out as it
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
