//! Nothing a command did not write is deleted, no output lands on an input or on another
//! output, and a failed or impossible request is refused before anything is written: each
//! case a user met, through the `hil` binary.

use std::path::{Path, PathBuf};
use std::process::Command;

fn hil_in(args: &[&str], env: &[(&str, &Path)]) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hil"));
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    (out.status.code().unwrap_or(-1), text)
}

fn hil(args: &[&str]) -> (i32, String) {
    hil_in(args, &[])
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-safety-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short B-dot run into `out` (12 s simulated).
fn short_run(out: &Path, extra: &[&str]) -> (i32, String) {
    let mut a = vec![
        "run",
        "--controller",
        "bdot",
        "--minutes",
        "0.2",
        "--no-plots",
        "-q",
    ];
    a.extend_from_slice(&["--out", s(out)]);
    a.extend_from_slice(extra);
    hil(&a)
}

fn files_in(d: &Path) -> usize {
    std::fs::read_dir(d).map_or(0, |r| r.count())
}

#[test]
fn force_never_deletes_what_a_run_did_not_write() {
    // A home folder holding the user's files, HOME below it.
    let root = tmp("home");
    let home = root.join("home");
    std::fs::create_dir_all(home.join("user")).unwrap();
    std::fs::write(home.join("thesis.tex"), "mine").unwrap();
    let (code, text) = hil_in(
        &[
            "run",
            "--minutes",
            "0.2",
            "--no-plots",
            "-q",
            "--out",
            s(&home),
            "--force",
        ],
        &[("HOME", &home.join("user"))],
    );
    assert_ne!(code, 0, "{text}");
    assert!(
        home.join("thesis.tex").exists(),
        "the user's file is kept: {text}"
    );
    assert!(home.join("user").exists());
    // A git repository with 500 files.
    let repo = tmp("git");
    std::fs::create_dir_all(repo.join(".git")).unwrap();
    for k in 0..500 {
        std::fs::write(repo.join(format!("f{k}.txt")), "x").unwrap();
    }
    let (code, text) = short_run(&repo, &["--force"]);
    assert_ne!(code, 0);
    assert!(
        text.contains(".git") || text.contains("not written by"),
        "{text}"
    );
    assert_eq!(files_in(&repo), 501, "nothing deleted");
    // The scenario given is inside the folder.
    let d = tmp("scenario-inside");
    let sc = d.join("my.toml");
    std::fs::write(&sc, "[sim]\nduration_s = 12.0\n").unwrap();
    let (code, text) = short_run(&d, &["--scenario", s(&sc), "--force"]);
    assert_ne!(code, 0, "{text}");
    assert!(sc.exists(), "the input is kept: {text}");
    // Another run's live lock below the folder.
    let nest = tmp("nest");
    std::fs::create_dir_all(nest.join("a")).unwrap();
    std::fs::write(
        nest.join("a/.hil.lock"),
        format!("{} hil run\n", std::process::id()),
    )
    .unwrap();
    std::fs::write(nest.join("a/truth.csv"), "t_s\n").unwrap();
    let (code, text) = short_run(&nest, &["--force"]);
    assert_ne!(code, 0, "{text}");
    assert!(nest.join("a/truth.csv").exists() && nest.join("a/.hil.lock").exists());
    for d in [root, repo, d, nest] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn force_deletes_exactly_the_earlier_runs_files() {
    let d = tmp("rerun");
    let (code, text) = short_run(&d, &[]);
    assert_eq!(code, 0, "{text}");
    let marker = std::fs::read_to_string(d.join(".hil-run")).unwrap();
    assert!(
        marker.lines().any(|l| l == "truth.csv"),
        "manifest: {marker}"
    );
    // Refused without --force; with a foreign file in it, refused with --force too.
    let (code, _) = short_run(&d, &[]);
    assert_ne!(code, 0);
    std::fs::write(d.join("notes.txt"), "mine").unwrap();
    let (code, text) = short_run(&d, &["--force"]);
    assert_ne!(code, 0, "{text}");
    assert!(text.contains("notes.txt"), "names what is there: {text}");
    assert!(d.join("notes.txt").exists() && d.join("truth.csv").exists());
    std::fs::remove_file(d.join("notes.txt")).unwrap();
    // A log replaced by a symlink to a file outside: the link goes, the file stays.
    let outside = tmp("outside").join("keep.log");
    std::fs::write(&outside, "keep").unwrap();
    std::fs::remove_file(d.join("bus.log")).unwrap();
    std::os::unix::fs::symlink(&outside, d.join("bus.log")).unwrap();
    let (code, text) = short_run(&d, &["--force"]);
    assert_eq!(code, 0, "{text}");
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
    assert!(!d.join("bus.log").is_symlink(), "a new bus.log was written");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn no_output_lands_on_an_input_or_another_output() {
    let d = tmp("overlap");
    let run = d.join("run");
    let (code, text) = short_run(&run, &[]);
    assert_eq!(code, 0, "{text}");
    let log = run.join("bus.log");
    let before = std::fs::read(&log).unwrap();
    // hil run --mcap onto its own bus.log.
    let other = d.join("other");
    let (code, text) = short_run(&other, &["--mcap", s(&other.join("bus.log"))]);
    assert_ne!(code, 0, "{text}");
    assert!(text.contains("bus.log"), "{text}");
    // hil replay: --record, --json, --steps-csv onto the log replayed.
    for flag in ["--record", "--json", "--steps-csv"] {
        let (code, text) = hil(&[
            "replay",
            s(&log),
            "--bus",
            "none",
            "-q",
            flag,
            s(&log),
            "--force",
        ]);
        assert_ne!(code, 0, "{flag}: {text}");
        assert_eq!(
            std::fs::read(&log).unwrap(),
            before,
            "{flag} left the log as it was"
        );
    }
    // hil replay --json onto an existing file: only with --force.
    let json = d.join("report.json");
    std::fs::write(&json, "mine").unwrap();
    let (code, text) = hil(&["replay", s(&log), "--bus", "none", "-q", "--json", s(&json)]);
    assert_ne!(code, 0, "{text}");
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "mine");
    let (code, text) = hil(&[
        "replay",
        s(&log),
        "--bus",
        "none",
        "-q",
        "--json",
        s(&json),
        "--force",
    ]);
    assert_eq!(code, 0, "{text}");
    assert!(std::fs::read_to_string(&json).unwrap().contains("\"pass\""));
    // hil mcap onto one of the files it reads.
    let truth = std::fs::read(run.join("truth.csv")).unwrap();
    let (code, text) = hil(&[
        "mcap",
        s(&run),
        "--out",
        s(&run.join("truth.csv")),
        "--force",
    ]);
    assert_ne!(code, 0, "{text}");
    assert_eq!(std::fs::read(run.join("truth.csv")).unwrap(), truth);
    // ... but its default, beside the files it reads, is fine.
    let (code, text) = hil(&["mcap", s(&run)]);
    assert_eq!(code, 0, "{text}");
    assert!(run.join("run.mcap").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn impossible_requests_are_refused_before_anything_runs() {
    let d = tmp("impossible");
    let out = d.join("o");
    for (args, needle) in [
        (vec!["ensemble", "--runs", "0"], "--runs"),
        (vec!["ensemble", "--runs", "2", "--jobs", "0"], "--jobs"),
        (vec!["ensemble", "--runs", "2", "--shard", "0/3"], "shard"),
        (
            vec!["run", "--minutes", "1e-9", "--out", s(&out)],
            "duration",
        ),
    ] {
        let (code, text) = hil(&args);
        assert_ne!(code, 0, "{args:?}: {text}");
        assert!(text.contains(needle), "{args:?}: {text}");
        assert!(!text.contains("panicked"), "{text}");
    }
    assert!(!out.exists(), "nothing written");
    // merge: a record whose detumble time is not a time of the run.
    let (code, text) = hil(&[
        "ensemble",
        "--controller",
        "bdot",
        "--runs",
        "1",
        "--minutes",
        "0.2",
        "--out",
        s(&d.join("e.jsonl")),
    ]);
    assert_eq!(code, 0, "{text}");
    let line = std::fs::read_to_string(d.join("e.jsonl")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    v["detumble_all_s"] = serde_json::json!(-5.0);
    std::fs::write(d.join("bad.jsonl"), format!("{v}\n")).unwrap();
    let (code, text) = hil(&["merge", s(&d.join("bad.jsonl"))]);
    assert_ne!(code, 0, "{text}");
    assert!(text.contains("detumble_all_s"), "{text}");
    // --member: a record whose ensemble duration was edited.
    let mut v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    v["ensemble"]["duration_s"] = serde_json::json!(600.0);
    std::fs::write(d.join("edited.jsonl"), format!("{v}\n")).unwrap();
    let (code, text) = hil(&[
        "run",
        "--member",
        s(&d.join("edited.jsonl")),
        "0",
        "--no-plots",
        "-q",
        "--out",
        s(&d.join("m")),
    ]);
    assert_ne!(code, 0, "{text}");
    assert!(text.contains("duration_s"), "{text}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_reader_has_a_line_limit() {
    let (code, text) = hil(&[
        "replay",
        "/dev/zero",
        "--bus",
        "none",
        "-q",
        "--on-error",
        "stop",
    ]);
    assert_ne!(code, 0, "{text}");
    assert!(
        text.contains("longer than") || text.contains("larger than"),
        "{text}"
    );
}
