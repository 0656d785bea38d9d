//! `hil ensemble`, `merge`, `ensemble-plot` and `run --member` as a user runs them (issues 17,
//! 18): statistics on stdout, shards that merge to the whole, a member rerun from its line
//! (exit 0 only when it equals the record), refusals with one clear message. Short members.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Exit status, stdout, stderr.
fn hil(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn tmp() -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-enscli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn ensembles_from_the_command_line() {
    let d = tmp();
    let scen = d.join("disp.toml");
    std::fs::write(
        &scen,
        "[ensemble]\nvary_seed = true\nattitude = { sigma_deg = 10.0 }\n[ensemble.dispersions]\n\"orbit.mean_anomaly_deg\" = { uniform = [0, 360] }\n",
    )
    .unwrap();
    let set = [
        "--scenario",
        s(&scen),
        "--runs",
        "4",
        "--minutes",
        "3",
        "--jobs",
        "2",
    ];
    let run = |extra: &[&str]| {
        let mut a = vec!["ensemble"];
        a.extend_from_slice(&set);
        a.extend_from_slice(extra);
        hil(&a)
    };
    let (whole, s0, s1) = (d.join("all.jsonl"), d.join("s0.jsonl"), d.join("s1.jsonl"));
    let (code, stats_all, err) = run(&["--out", s(&whole)]);
    assert_eq!(code, 0, "{err}");
    let st: serde_json::Value = serde_json::from_str(&stats_all).expect("statistics on stdout");
    assert_eq!(st["runs"], 4);
    assert_eq!(std::fs::read_to_string(&whole).unwrap().lines().count(), 4);
    assert_eq!(run(&["--shard", "0/2", "--out", s(&s0)]).0, 0);
    assert_eq!(run(&["--shard", "1/2", "--out", s(&s1)]).0, 0);
    // The shards merge to the statistics of the whole, byte for byte.
    let (code, merged, err) = hil(&["merge", s(&s1), s(&s0)]);
    assert_eq!((code, merged.as_str()), (0, stats_all.as_str()), "{err}");
    // Refusals: a shard twice, one shard alone (the others missing).
    let (code, _, err) = hil(&["merge", s(&s0), s(&s0)]);
    assert_eq!(code, 1);
    assert!(err.contains("appears twice"), "{err}");
    let (code, _, err) = hil(&["merge", s(&s0)]);
    assert_eq!(code, 1);
    assert!(err.contains("missing") && err.contains("1, 3"), "{err}");
    assert_eq!(hil(&["merge", "--allow-incomplete", s(&s0)]).0, 0);
    // Member 3 alone from shard 1's line: full outputs, and its results equal the record.
    let m3 = d.join("m3");
    let (code, _, err) = hil(&["run", "--member", s(&s1), "3", "--out", s(&m3), "-q"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("equal the ensemble record"), "{err}");
    for f in ["truth.csv", "bus.log", "summary.json", "rates.png"] {
        assert!(m3.join(f).is_file(), "{f}");
    }
    // A record that was changed: the rerun says what differs, exit 1.
    let text = std::fs::read_to_string(&s1).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("{\"index\":3,"))
        .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
    v["min_v_am2"] = serde_json::json!(-5.0);
    let bad = d.join("bad.jsonl");
    std::fs::write(&bad, v.to_string() + "\n").unwrap();
    let (code, _, err) = hil(&[
        "run",
        "--member",
        s(&bad),
        "3",
        "--out",
        s(&d.join("m3b")),
        "-q",
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("differs from its record") && err.contains("min_v_am2"),
        "{err}"
    );
    // The CDF figure.
    let (code, out, err) = hil(&["ensemble-plot", s(&whole), "--out", s(&d)]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("detumble_cdf.png") && d.join("detumble_cdf.svg").is_file());
    // A bad [ensemble] key: one message naming it, nothing written.
    std::fs::write(&scen, "[ensemble]\nvary_seeds = true\n").unwrap();
    let nothing = d.join("nothing.jsonl");
    let (code, _, err) = run(&["--out", s(&nothing)]);
    assert_eq!(code, 1);
    assert!(
        err.contains("vary_seeds") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!nothing.exists());
    let _ = std::fs::remove_dir_all(&d);
}
