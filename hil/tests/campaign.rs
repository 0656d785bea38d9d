//! `hil campaign` as a CI job runs it: a passing campaign, a failing expectation (exit 1, the
//! measured value in the message and the JUnit XML), a case that cannot run (exit 2),
//! campaign files refused before anything runs (misspelt field, duplicate name), `--filter`,
//! `--list`, and the output-safety rule (an existing --junit, the campaign file itself).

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

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-campaign-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A B-dot run of 30 simulated seconds, with `expect` and, after it, a replay of its log.
fn campaign(expect: &str) -> String {
    format!(
        r#"
[[case]]
name = "bdot_short"
command = "run"
args = ["--controller", "bdot", "--minutes", "0.5", "--no-plots"]
expect = [{expect}]
series = [{{ file = "truth.csv", column = "wx_deg_s", from_s = 10, min = 5.0 }}]
events = [{{ file = "flight_status.csv", column = "mode", equals = "Detumble", within_s = 1 }}]

[[case]]
name = "replay_short"
command = "replay"
needs = ["bdot_short"]
args = ["{{out}}/bdot_short/bus.log", "--bus", "none"]
expect = ["mismatched == 0", "pass == true"]
"#
    )
}

fn write(d: &Path, text: &str) -> PathBuf {
    let f = d.join("c.toml");
    std::fs::write(&f, text).unwrap();
    f
}

#[test]
fn a_passing_campaign_exits_0_with_junit_and_markdown() {
    let d = tmp("pass");
    let f = write(
        &d,
        &campaign(r#""status == \"complete\"", "frames_rejected == 0""#),
    );
    let (out, junit) = (d.join("out"), d.join("j.xml"));
    let (code, _, err) = hil(&["campaign", s(&f), "--out", s(&out), "--junit", s(&junit)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("[1/2] bdot_short PASS") && err.contains("[2/2] replay_short PASS"),
        "{err}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("tests=\"2\" failures=\"0\" errors=\"0\""),
        "{xml}"
    );
    assert!(xml.contains("[[ATTACHMENT|"), "{xml}");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| `frames_rejected == 0` | 0 | pass |"), "{md}");
    assert!(out.join("bdot_short/summary.json").exists());
    assert!(out.join("replay_short/replay.json").exists());
    // Again without --force: refused, nothing run; with it, the cases' folders are reused.
    let (code, _, err) = hil(&["campaign", s(&f), "--out", s(&out)]);
    assert_ne!(code, 0);
    assert!(err.contains("--force"), "{err}");
    let (code, _, err) = hil(&["campaign", s(&f), "--out", s(&out), "--force"]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_failing_expectation_exits_1_with_the_measured_value() {
    let d = tmp("fail");
    let f = write(&d, &campaign(r#""frames_sent < 10""#));
    let junit = d.join("j.xml");
    let (code, _, err) = hil(&[
        "campaign",
        s(&f),
        "--out",
        s(&d.join("out")),
        "--junit",
        s(&junit),
        "--filter",
        "bdot",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("bdot_short FAIL") && err.contains("expected frames_sent < 10, measured "),
        "{err}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains(
            "<failure type=\"expectation\" message=\"expected frames_sent &lt; 10; measured "
        ),
        "{xml}"
    );
    assert!(
        !xml.contains("replay_short"),
        "--filter bdot ran the replay: {xml}"
    );
}

#[test]
fn a_case_that_cannot_run_exits_2() {
    let d = tmp("error");
    let text = campaign(r#""frames_sent < 10""#)
        .replace("\"--no-plots\"", "\"--no-plots\", \"--no-such-flag\"");
    let f = write(&d, &text);
    let junit = d.join("j.xml");
    let (code, _, err) = hil(&[
        "campaign",
        s(&f),
        "--out",
        s(&d.join("out")),
        "--junit",
        s(&junit),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bdot_short ERROR") && err.contains("wrote no summary.json"),
        "{err}"
    );
    // The replay needs the run, so it could not run either.
    assert!(
        err.contains("replay_short ERROR") && err.contains("needs case bdot_short"),
        "{err}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("errors=\"2\"") && xml.contains("<error type=\"could_not_run\""),
        "{xml}"
    );
}

#[test]
fn bad_campaign_files_are_refused_before_anything_runs() {
    let d = tmp("refused");
    let out = d.join("out");
    for (text, says) in [
        (
            campaign(r#""detumble_al_s < 5400""#),
            "unknown field `detumble_al_s`",
        ),
        (campaign(r#""frames_rejected = 0""#), "no operator"),
        (
            campaign(r#""status == \"complete\"""#).replace("replay_short", "bdot_short"),
            "used twice",
        ),
        (
            campaign(r#""status == \"complete\"""#).replace("wx_deg_s", "w_x"),
            "no column",
        ),
    ] {
        let f = write(&d, &text);
        let (code, _, err) = hil(&["campaign", s(&f), "--out", s(&out)]);
        if says == "no column" {
            // A column is checked when its file is read: the case runs, then is an error.
            assert_eq!(code, 2, "{err}");
            assert!(err.contains(says) && err.contains("wx_deg_s"), "{err}");
            std::fs::remove_dir_all(&out).unwrap();
            continue;
        }
        assert_eq!(code, 2, "{says}: {err}");
        assert!(
            err.contains(says) && err.contains("case \"bdot_short\""),
            "{says}: {err}"
        );
        assert!(!out.exists(), "{says}: a folder was made");
    }
}

#[test]
fn list_and_filter() {
    let d = tmp("list");
    let f = write(&d, &campaign(r#""status == \"complete\"""#));
    let (code, stdout, _) = hil(&["campaign", s(&f), "--list"]);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("bdot_short\trun") && stdout.contains("replay_short\treplay"),
        "{stdout}"
    );
    let (code, stdout, _) = hil(&["campaign", s(&f), "--list", "--filter", "replay"]);
    assert_eq!(code, 0);
    assert!(!stdout.contains("bdot_short"), "{stdout}");
    let (code, _, err) = hil(&["campaign", s(&f), "--filter", "nothing"]);
    assert_eq!(code, 2);
    assert!(err.contains("no case"), "{err}");
}

#[test]
fn outputs_are_never_an_input_or_an_existing_file() {
    let d = tmp("safety");
    let f = write(&d, &campaign(r#""status == \"complete\"""#));
    let out = d.join("out");
    let junit = d.join("j.xml");
    std::fs::write(&junit, "keep").unwrap();
    let (code, _, err) = hil(&["campaign", s(&f), "--out", s(&out), "--junit", s(&junit)]);
    assert_ne!(code, 0);
    assert!(err.contains("--force"), "{err}");
    assert_eq!(std::fs::read_to_string(&junit).unwrap(), "keep");
    let before = std::fs::read_to_string(&f).unwrap();
    let (code, _, err) = hil(&[
        "campaign",
        s(&f),
        "--out",
        s(&out),
        "--junit",
        s(&f),
        "--force",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("c.toml"), "{err}");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), before);
    assert!(!out.exists(), "a refused campaign made its folder");
}
