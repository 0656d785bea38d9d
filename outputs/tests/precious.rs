//! `force` never clears the home, current or root directory, or a folder containing one.
//! One test function: it changes HOME and the current directory of the whole process.

use outputs::{claim, MARKER};
use std::path::Path;

/// A folder that looks like a run folder (its manifest names every file), so that only the
/// precious-folder rule can refuse it.
fn run_like(d: &Path, files: &[&str]) {
    std::fs::create_dir_all(d).unwrap();
    let mut m = String::from("hil run\n");
    for f in files {
        std::fs::write(d.join(f), "keep").unwrap();
        m.push_str(f);
        m.push('\n');
    }
    std::fs::write(d.join(MARKER), m).unwrap();
}

#[test]
fn home_cwd_and_root_are_never_cleared() {
    let t = tempfile::tempdir().unwrap();
    let top = t.path().canonicalize().unwrap();
    let home = top.join("parent/home");
    run_like(&home, &[".bashrc", "thesis.tex"]);
    std::env::set_var("HOME", &home);
    let parent = top.join("parent");
    std::fs::write(parent.join(MARKER), "hil run\nhome\n").unwrap();
    for (dir, via) in [
        (home.clone(), "home itself"),
        (parent.clone(), "a parent of home"),
        (top.join("parent/./home/../home"), "another spelling"),
    ] {
        let e = claim(&dir, true, "hil run").unwrap_err();
        assert!(
            e.contains("home directory") && e.contains("nothing was deleted"),
            "{via}: {e}"
        );
    }
    assert!(home.join("thesis.tex").exists() && home.join(".bashrc").exists());
    assert!(
        !home.join(".hil.lock").exists(),
        "not even a lock was written into HOME"
    );

    let work = top.join("work");
    run_like(&work, &["notes.txt"]);
    let elsewhere = tempfile::tempdir().unwrap();
    std::env::set_var("HOME", elsewhere.path());
    std::env::set_current_dir(&work).unwrap();
    for dir in [Path::new("."), work.as_path(), top.as_path()] {
        let e = claim(dir, true, "hil run").unwrap_err();
        assert!(e.contains("current directory"), "{}: {e}", dir.display());
    }
    assert!(work.join("notes.txt").exists());
    let e = claim(Path::new("/"), true, "hil run").unwrap_err();
    assert!(e.contains("root directory"), "{e}");
    // Without force a non-empty folder is refused anyway; an unrelated one is claimed.
    assert!(claim(Path::new("."), false, "hil run").is_err());
    drop(claim(&top.join("fresh"), true, "hil run").unwrap());
    std::env::set_current_dir("/").unwrap();
}
