//! What `force` may delete from a run folder, and the checks that make it delete nothing.

use crate::dir::{lock_holder, pid_alive, LOCK, MARKER};
use crate::manifest::{is_partial_of, Manifest};
use crate::plan::Plan;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The walk below a folder to clear goes this deep at most (top-level entries are depth 1)...
const MAX_DEPTH: usize = 8;
/// ...and looks at this many entries at most; past either, `force` refuses.
const MAX_ENTRIES: usize = 100_000;
/// Entries named in a refusal.
const SHOWN: usize = 5;

/// The folders `force` never clears: the home and current directories (and `/`), resolved.
pub(crate) struct Guards {
    home: Option<PathBuf>,
    cwd: Option<PathBuf>,
}

impl Guards {
    /// `$HOME` and the current directory of this process.
    pub fn from_env() -> Self {
        let home = std::env::var_os("HOME")
            .filter(|h| !h.is_empty())
            .map(Plan::resolve);
        let cwd = std::env::current_dir().ok().map(Plan::resolve);
        Self { home, cwd }
    }

    /// Refuses `dir` when it is or contains the home, current or root directory.
    pub fn refuse_precious(&self, dir: &Path, program: &str) -> Result<(), String> {
        let d = Plan::resolve(dir);
        let what = if d.parent().is_none() {
            Some("the root directory".to_string())
        } else if let Some(h) = self.home.as_ref().filter(|h| h.starts_with(&d)) {
            Some(format!("the home directory {}", h.display()))
        } else {
            let c = self.cwd.as_ref().filter(|c| c.starts_with(&d));
            c.map(|c| format!("the current directory {}", c.display()))
        };
        match what {
            Some(w) => Err(format!(
                "{program}: --force would delete files in {} (it is or contains {w}): nothing was deleted; choose a folder of its own for --out",
                dir.display()
            )),
            None => Ok(()),
        }
    }
}

/// Refuses an output folder that is or contains one of `plan`'s inputs.
pub(crate) fn refuse_inputs(dir: &Path, program: &str, plan: &Plan) -> Result<(), String> {
    let d = Plan::resolve(dir);
    for i in plan.inputs() {
        let r = Plan::resolve(i);
        if r.starts_with(&d) {
            let rel = if r == d { "is" } else { "contains" };
            return Err(format!(
                "{program}: the output folder {} {rel} the input {} ({}): nothing was deleted; choose another --out",
                dir.display(),
                i.display(),
                r.display()
            ));
        }
    }
    Ok(())
}

/// Whether `dir` exists and holds anything.
pub(crate) fn has_entries(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut r| r.next().is_some())
}

/// The names in `dir` other than its lock.
pub(crate) fn entries(dir: &Path) -> Result<Vec<OsString>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    let mut names = Vec::new();
    for e in rd {
        let e = e.map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
        if e.file_name() != LOCK {
            names.push(e.file_name());
        }
    }
    names.sort();
    Ok(names)
}

/// "N entries: a, b, c, d, e, ..." (sorted, the first [`SHOWN`]).
fn some_names<S: AsRef<std::ffi::OsStr>>(names: &[S]) -> String {
    let shown: Vec<String> = names
        .iter()
        .take(SHOWN)
        .map(|n| n.as_ref().to_string_lossy().into_owned())
        .collect();
    let more = if names.len() > SHOWN { ", ..." } else { "" };
    let n = names.len();
    let s = if n == 1 { "entry" } else { "entries" };
    format!("{n} {s}: {}{more}", shown.join(", "))
}

/// The refusal of a non-empty folder without `force`.
pub(crate) fn not_empty_message(dir: &Path, entries: &[OsString], a_run: bool) -> String {
    if a_run {
        format!(
            "{} holds the output of an earlier run: give --force to replace it (the files that run recorded are deleted first), or choose another --out",
            dir.display()
        )
    } else {
        format!(
            "{} is not empty and was not written by a run ({}): choose an empty or new --out (--force deletes only the files of a run)",
            dir.display(),
            some_names(entries)
        )
    }
}

/// The refusal of `force` on a folder no run wrote.
pub(crate) fn not_a_run_message(dir: &Path, program: &str, entries: &[OsString]) -> String {
    format!(
        "{program}: --force: {} was not written by a run ({}): nothing was deleted; choose an empty or new --out",
        dir.display(),
        some_names(entries)
    )
}

/// Walks below `dir` (not following symlinks) and refuses it when it holds a `.git`, the live
/// lock of another run, or more than the walk's bounds.
pub(crate) fn scan(dir: &Path, program: &str) -> Result<(), String> {
    scan_within(dir, program, MAX_DEPTH, MAX_ENTRIES)
}

/// [`scan`] with its bounds given.
fn scan_within(
    dir: &Path,
    program: &str,
    max_depth: usize,
    max_entries: usize,
) -> Result<(), String> {
    let refuse = |why: String| -> Result<(), String> {
        Err(format!(
            "{program}: --force: {} {why}: nothing was deleted; choose a folder of its own for --out",
            dir.display()
        ))
    };
    let own_lock = dir.join(LOCK);
    let mut seen = 0usize;
    let mut stack = vec![(dir.to_path_buf(), 1usize)];
    while let Some((d, depth)) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| {
            format!(
                "{program}: --force: cannot read {}: {e}: nothing was deleted",
                d.display()
            )
        })?;
        for e in rd {
            let e = e.map_err(|e| format!("{program}: cannot read {}: {e}", d.display()))?;
            seen += 1;
            if seen > max_entries {
                return refuse(format!("holds more than {max_entries} entries"));
            }
            let p = e.path();
            let name = e.file_name();
            if name == ".git" {
                return refuse(format!("holds a git repository ({})", p.display()));
            }
            if name == LOCK && p != own_lock {
                if let Some(pid) = lock_holder(&p).filter(|&pid| pid_alive(pid)) {
                    return refuse(format!(
                        "holds {}, the lock of another run (pid {pid}) still writing there",
                        p.display()
                    ));
                }
            }
            let is_dir = std::fs::symlink_metadata(&p).is_ok_and(|m| m.is_dir());
            if is_dir {
                if depth >= max_depth {
                    if has_entries(&p) {
                        return refuse(format!("is nested deeper than {max_depth} levels"));
                    }
                } else {
                    stack.push((p, depth + 1));
                }
            }
        }
    }
    Ok(())
}

/// The entries of `dir` that `force` deletes: the files `m` names and the leftovers of their
/// atomic writes; refused, naming them, when anything else is there.
pub(crate) fn doomed(
    dir: &Path,
    program: &str,
    entries: &[OsString],
    m: &Manifest,
) -> Result<Vec<PathBuf>, String> {
    let mut doomed = Vec::new();
    let mut foreign = Vec::new();
    for e in entries {
        let ours = e.to_str().is_some_and(|n| {
            n == MARKER
                || m.covers(n)
                || is_partial_of(n, MARKER)
                || n.strip_prefix('.')
                    .and_then(|r| r.rsplit_once(".partial-"))
                    .is_some_and(|(base, _)| m.covers(base) && is_partial_of(n, base))
        });
        if ours {
            doomed.push(dir.join(e));
        } else {
            foreign.push(e.clone());
        }
    }
    if !foreign.is_empty() {
        let whose = if m.is_legacy() {
            "the files a run writes"
        } else {
            "the files its run recorded in its manifest"
        };
        return Err(format!(
            "{program}: --force: {} holds what is not among {whose} ({}): nothing was deleted; move them away or choose another --out",
            dir.display(),
            some_names(&foreign)
        ));
    }
    refuse_folders(&doomed, program)?;
    Ok(doomed)
}

/// Refuses when one of `paths` is a folder (not a symlink to one): a run writes only files.
pub(crate) fn refuse_folders(paths: &[PathBuf], program: &str) -> Result<(), String> {
    for p in paths {
        if std::fs::symlink_metadata(p).is_ok_and(|m| m.is_dir()) {
            return Err(format!(
                "{program}: --force: {} is a folder, and a run writes only files: nothing was deleted",
                p.display()
            ));
        }
    }
    Ok(())
}

/// Deletes each of `paths` as the entry itself (a symlink is removed, never followed).
pub(crate) fn delete(paths: &[PathBuf]) -> Result<(), String> {
    for p in paths {
        match std::fs::remove_file(p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(format!("--force: cannot delete {}: {e}", p.display())),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_walk_is_bounded() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        std::fs::create_dir_all(d.join("a/b/c")).unwrap();
        scan_within(d, "p", 3, 10).unwrap();
        std::fs::write(d.join("a/b/c/f"), "").unwrap();
        let e = scan_within(d, "p", 3, 10).unwrap_err();
        assert!(
            e.contains("deeper than 3 levels") && e.contains("nothing was deleted"),
            "{e}"
        );
        scan_within(d, "p", 4, 10).unwrap();
        for k in 0..10 {
            std::fs::write(d.join(format!("f{k}")), "").unwrap();
        }
        let e = scan_within(d, "p", 4, 10).unwrap_err();
        assert!(e.contains("more than 10 entries"), "{e}");
        // A symlink to a deep tree is not followed.
        let t2 = tempfile::tempdir().unwrap();
        std::os::unix::fs::symlink(d, t2.path().join("link")).unwrap();
        scan_within(t2.path(), "p", 1, 2).unwrap();
    }

    #[test]
    fn names_are_listed_five_at_most() {
        let names: Vec<OsString> = (0..7).map(|k| format!("n{k}").into()).collect();
        assert_eq!(some_names(&names), "7 entries: n0, n1, n2, n3, n4, ...");
        assert_eq!(some_names(&names[..1]), "1 entry: n0");
    }
}
