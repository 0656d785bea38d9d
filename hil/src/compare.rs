//! `hil compare A B`: the comparison figure of two run folders, each labelled with the
//! controller its own summary.json names, never with the position of its argument.

use std::path::{Path, PathBuf};

/// A run folder and the label of its panel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Labelled {
    /// The run folder.
    pub dir: PathBuf,
    /// "B-dot", "MPC", or the folder's name when it holds no summary.json.
    pub label: String,
    /// The summary's `controller` ("bdot", "mpc"), if there is a summary.
    pub controller: Option<String>,
}

/// The controller a run folder's summary.json names: `None` without a summary.json; an error
/// for one that is not a run summary.
pub fn controller_of(dir: &Path) -> Result<Option<String>, String> {
    let path = dir.join("summary.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: not JSON: {e}", path.display()))?;
    match v.get("controller") {
        Some(serde_json::Value::String(c)) => Ok(Some(c.clone())),
        // A failed run's summary holds only status and error.
        None if v.get("status").and_then(|s| s.as_str()) == Some("failed") => Err(format!(
            "{}: the run failed ({}): nothing to compare",
            path.display(),
            v.get("error")
                .and_then(|e| e.as_str())
                .unwrap_or("no error given")
        )),
        _ => Err(format!(
            "{}: no \"controller\" string: not a hil run summary",
            path.display()
        )),
    }
}

fn label_of(dir: &Path, controller: Option<&str>) -> String {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    match controller {
        Some("bdot") => "B-dot".into(),
        Some("mpc") => "MPC".into(),
        Some(other) => format!("{other} ({name})"),
        None => name,
    }
}

/// The two runs in panel order with their labels: the B-dot run on top when one run is B-dot
/// and the other MPC, whatever the argument order; otherwise `a` on top. Two runs of one
/// controller are told apart by their folder names.
pub fn panels(a: &Path, b: &Path) -> Result<[Labelled; 2], String> {
    let ca = controller_of(a)?;
    let cb = controller_of(b)?;
    let mut la = label_of(a, ca.as_deref());
    let mut lb = label_of(b, cb.as_deref());
    if la == lb {
        la = format!("{la} ({})", a.display());
        lb = format!("{lb} ({})", b.display());
    }
    let x = Labelled {
        dir: a.to_path_buf(),
        label: la,
        controller: ca,
    };
    let y = Labelled {
        dir: b.to_path_buf(),
        label: lb,
        controller: cb,
    };
    let swap = x.controller.as_deref() == Some("mpc") && y.controller.as_deref() == Some("bdot");
    Ok(if swap { [y, x] } else { [x, y] })
}

/// Draws `comparison.png`/`.svg` into `out` from run folders `a` and `b` (see [`panels`]);
/// returns the files written.
pub fn compare_runs(a: &Path, b: &Path, out: &Path) -> Result<Vec<PathBuf>, String> {
    let [top, bottom] = panels(a, b)?;
    plot::plot_comparison_labelled((&top.dir, &top.label), (&bottom.dir, &bottom.label), out)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_dir(name: &str, summary: Option<&str>) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hil-compare-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        if let Some(s) = summary {
            std::fs::write(d.join("summary.json"), s).unwrap();
        }
        d
    }

    #[test]
    fn labels_come_from_the_summaries_not_the_argument_order() {
        let b = run_dir("b", Some(r#"{"status":"complete","controller":"bdot"}"#));
        let m = run_dir("m", Some(r#"{"status":"complete","controller":"mpc"}"#));
        for (x, y) in [(&b, &m), (&m, &b)] {
            let [top, bottom] = panels(x, y).unwrap();
            assert_eq!((top.label.as_str(), &top.dir), ("B-dot", &b));
            assert_eq!((bottom.label.as_str(), &bottom.dir), ("MPC", &m));
        }
        // Two MPC runs: in argument order, told apart by their folders.
        let m2 = run_dir("m2", Some(r#"{"status":"complete","controller":"mpc"}"#));
        let [top, bottom] = panels(&m2, &m).unwrap();
        assert_eq!(top.dir, m2);
        assert!(top.label.starts_with("MPC (") && top.label != bottom.label);
        // No summary: the folder's name.
        let bare = run_dir("bare", None);
        let [top, _] = panels(&bare, &m).unwrap();
        assert_eq!(top.label, bare.file_name().unwrap().to_string_lossy());
        // A failed run, or a JSON file that is not a summary: a clear error naming the file.
        let failed = run_dir("failed", Some(r#"{"status":"failed","error":"disk full"}"#));
        let e = panels(&failed, &m).unwrap_err();
        assert!(e.contains("failed") && e.contains("disk full"), "{e}");
        let junk = run_dir("junk", Some("[1, 2]"));
        let e = panels(&m, &junk).unwrap_err();
        assert!(
            e.contains("summary.json") && e.contains("not a hil run summary"),
            "{e}"
        );
        for d in [b, m, m2, bare, failed, junk] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}
