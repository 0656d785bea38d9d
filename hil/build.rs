//! Captures the git commit the `hil` binary is built from, for summary.json (`git_commit`).
//!
//! Without git, or outside a repository (a source tarball), the commit is "unknown": the
//! build never fails for it. The commit is that of HEAD; changes not committed yet are not
//! seen.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!s.is_empty()).then_some(s)
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=HIL_GIT_COMMIT={commit}");
    // Rebuild when HEAD moves (a commit, a checkout); its reflog changes with every move.
    if let Some(paths) = git(&[
        "rev-parse",
        "--path-format=absolute",
        "--git-path",
        "HEAD",
        "--git-path",
        "logs/HEAD",
    ]) {
        for p in paths.lines() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
