//! docs/OUTPUTS.md stays complete: short B-dot and MPC runs write their folders, and every
//! file they hold, every CSV column header and every JSON key (summary.json, plant_report.json,
//! ensemble records and statistics) must be named in backticks in the document's section of
//! its file. A failure names what is missing.

use flight::ControllerChoice;
use hil::ensemble::{self, Perturbation};
use hil::run::{run_in_process, RunOptions};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/OUTPUTS.md")).expect("docs/OUTPUTS.md")
}

/// The text of the `## ` section whose heading contains `heading` (up to the next `## `).
fn section<'a>(doc: &'a str, heading: &str) -> &'a str {
    let mut parts = doc.split("\n## ");
    parts.next();
    parts
        .find(|s| s.lines().next().is_some_and(|h| h.contains(heading)))
        .unwrap_or_else(|| panic!("docs/OUTPUTS.md has no section `## ...{heading}...`"))
}

/// The names in `names` that `text` does not hold in backticks.
fn undocumented<'a>(text: &str, names: impl IntoIterator<Item = &'a String>) -> Vec<String> {
    names
        .into_iter()
        .filter(|n| !text.contains(&format!("`{n}`")))
        .cloned()
        .collect()
}

/// Every object key in `v`, at any depth, except below the keys in `skip`.
fn keys(v: &serde_json::Value, skip: &[&str], out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                out.insert(k.clone());
                if !skip.contains(&k.as_str()) {
                    keys(x, skip, out);
                }
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| keys(x, skip, out)),
        _ => {}
    }
}

fn header(path: &Path) -> Vec<String> {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let first = t.lines().next().unwrap_or_default();
    first.split(',').map(str::to_string).collect()
}

fn assert_documented(what: &str, missing: Vec<String>) {
    assert!(
        missing.is_empty(),
        "docs/OUTPUTS.md does not document these {what}: {missing:?}"
    );
}

fn run_folder(controller: ControllerChoice, name: &str) -> PathBuf {
    run_folder_with(controller, name, false)
}

/// [`run_folder`], with `[flight.estimator]` on if `estimator` (its columns and figure).
fn run_folder_with(controller: ControllerChoice, name: &str, estimator: bool) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("it-outputs-doc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(controller);
    if estimator {
        let f = flight::FlightConfig::from_toml_str("[estimator]\nenabled = true\n");
        o.flight = flight::FlightConfig {
            controller,
            ..f.expect("the estimator's settings")
        };
        assert!(o.flight.estimator.is_some());
    }
    o.scenario.sim.duration_s = 120.0;
    o.out_dir = Some(dir.clone());
    o.flight_bus_log = true;
    let s = run_in_process(&o).expect("the run");
    assert_eq!(s.status, "complete");
    dir
}

#[test]
fn every_file_column_and_key_written_is_documented() {
    let doc = doc();
    for (controller, name, estimator) in [
        (ControllerChoice::Bdot, "bdot", false),
        (ControllerChoice::Mpc, "mpc", false),
        (ControllerChoice::Mpc, "mpc-estimator", true),
    ] {
        let dir = run_folder_with(controller, name, estimator);
        let figures = plot::plot_run(&dir, name).expect("the figures");
        let drawn = figures.iter().any(|f| f.ends_with("estimator.png"));
        assert_eq!(
            drawn, estimator,
            "{name}: the estimator figure: {figures:?}"
        );
        assert!(figures.len() >= 4, "{figures:?}");
        // A figure is named by its stem (each is written as .png and .svg).
        let files: BTreeSet<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                match n.strip_suffix(".png").or_else(|| n.strip_suffix(".svg")) {
                    Some(stem) => stem.to_string(),
                    None => n,
                }
            })
            .collect();
        for f in [
            "truth.csv",
            "bus.log",
            "flight_status.csv",
            "flight_bus.log",
        ] {
            assert!(files.contains(f), "{name}: {f} written: {files:?}");
        }
        assert_documented(
            &format!("files of a {name} run"),
            undocumented(&doc, &files),
        );
        for f in ["truth.csv", "flight_status.csv"] {
            let cols = header(&dir.join(f));
            assert!(cols.len() > 5, "{f}: {cols:?}");
            assert_documented(
                &format!("{f} columns ({name} run)"),
                undocumented(section(&doc, &format!("`{f}`")), &cols),
            );
        }
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        let mut k = BTreeSet::new();
        // The scenario's keys are those of the scenario file, documented in scenarios/paper.toml.
        keys(&summary, &["scenario"], &mut k);
        assert!(k.len() > 30, "{k:?}");
        assert_documented(
            &format!("summary.json keys ({name} run)"),
            undocumented(section(&doc, "`summary.json`"), &k),
        );
        let mcap = dir.join("run.mcap");
        let r = hil::mcap_export::export(&dir, &mcap).expect("the MCAP export");
        assert_eq!(r.skipped, 0, "{r:?}");
        let topics: Vec<String> = r.messages.keys().cloned().collect();
        assert!(topics.len() >= 9, "{topics:?}");
        assert_documented(
            &format!("MCAP topics ({name} run)"),
            undocumented(section(&doc, "MCAP"), &topics),
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn plant_report_and_ensemble_keys_are_documented() {
    let doc = doc();
    let report: serde_json::Value =
        serde_json::from_str(&plant::node::PlantReport::default().to_json()).unwrap();
    let mut k = BTreeSet::new();
    keys(&report, &[], &mut k);
    assert!(k.len() > 15, "{k:?}");
    assert_documented(
        "plant_report.json keys",
        undocumented(section(&doc, "`plant_report.json`"), &k),
    );

    let mut base = RunOptions::paper(ControllerChoice::Bdot);
    base.scenario.sim.duration_s = 60.0;
    let p = Perturbation {
        omega_sigma_rad_s: 1e-3,
        vary_seed: false,
    };
    let members = ensemble::run_members(&base, &p, &[0], 1, |_| {}).expect("one member");
    let mut k = BTreeSet::new();
    keys(&serde_json::to_value(&members[0]).unwrap(), &[], &mut k);
    keys(
        &serde_json::to_value(ensemble::stats(&members)).unwrap(),
        &[],
        &mut k,
    );
    assert!(k.len() > 15, "{k:?}");
    assert_documented(
        "ensemble record or statistics keys",
        undocumented(section(&doc, "Ensemble"), &k),
    );
}

/// summary.json says which tool wrote it, holds the settings as JSON (not Rust debug text),
/// and `null` where a value does not apply (the MPC-only ones in a B-dot run).
#[test]
fn summary_json_is_structured_and_null_where_not_applicable() {
    for (controller, name) in [
        (ControllerChoice::Bdot, "sum-bdot"),
        (ControllerChoice::Mpc, "sum-mpc"),
    ] {
        let dir = run_folder(controller, name);
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(s["status"], "complete");
        assert_eq!(s["hil_version"], env!("CARGO_PKG_VERSION"), "{name}");
        let commit = s["git_commit"].as_str().expect("git_commit");
        assert!(
            commit == "unknown"
                || (commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit())),
            "{commit}"
        );
        let settings = &s["settings"];
        assert!(settings.is_object(), "settings: {settings}");
        assert_eq!(settings["controller"], s["controller"]);
        assert_eq!(settings["mpc"]["n"], 20, "{settings}");
        assert_eq!(settings["mpc"]["field_model"], "predict", "{settings}");
        assert_eq!(settings["bdot"]["law"], "paper", "{settings}");
        assert!(settings["mpc"]["tf_s"].as_f64().unwrap() > 0.0);
        for k in hil::run::MPC_ONLY_KEYS {
            assert!(s.get(k).is_some(), "{name}: {k} present");
            let is_null = s[k].is_null();
            match controller {
                ControllerChoice::Bdot => assert!(is_null, "B-dot: {k} = {}", s[k]),
                // The last time over 1.5 may be null in an MPC run too (never over it).
                ControllerChoice::Mpc if k != "last_f_norm_over_1_5_s" => {
                    assert!(!is_null, "MPC: {k} null")
                }
                ControllerChoice::Mpc => {}
            }
        }
        if controller == ControllerChoice::Mpc {
            assert!(s["min_v_am2"].as_f64().unwrap() > 0.0, "MPC's v > 0");
            assert!(s["max_f_norm"].as_f64().unwrap() > 0.0);
        }
        // What applies to both stays a number.
        assert!(s["max_abs_m_x_am2"].as_f64().unwrap() > 0.0, "{name}");
    }
}
