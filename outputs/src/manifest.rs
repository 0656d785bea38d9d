//! The run folder's manifest: [`MARKER`], the program on its first line, then one line per
//! file name the run created.

use crate::dir::{LOCK, MARKER};
use crate::limited::read_to_string_limited;
use std::io::Write;
use std::os::unix::io::AsRawFd;
use std::path::Path;

/// The files a run wrote before runs kept a manifest: what `force` deletes from a folder whose
/// marker names only the program (or that has no marker but a `summary.json` or
/// `plant_report.json`), besides the captured stderr logs `*.stderr.log`.
pub const KNOWN_RUN_FILES: [&str; 18] = [
    "truth.csv",
    "bus.log",
    "flight_status.csv",
    "flight_bus.log",
    "summary.json",
    "plant_report.json",
    "run.mcap",
    "mcu_steps.csv",
    "scenario.toml",
    "flight.ready",
    "rates.png",
    "rates.svg",
    "rates_log.png",
    "rates_log.svg",
    "inputs.png",
    "inputs.svg",
    "residual.png",
    "residual.svg",
];

/// Files whose presence marks a folder written by a run before the marker existed.
pub(crate) const OLD_RUN_FILES: [&str; 2] = ["summary.json", "plant_report.json"];

/// A marker is a few hundred bytes; anything much larger is not one.
const MAX_MARKER_BYTES: u64 = 1 << 20;

/// What a run folder's marker says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Manifest {
    /// The program that claimed the folder.
    pub program: String,
    /// The files it created (plain names).
    pub names: Vec<String>,
}

impl Manifest {
    /// A manifest of `program` naming no file yet.
    pub fn new(program: &str) -> Self {
        Self {
            program: program.to_string(),
            names: Vec::new(),
        }
    }

    /// Written by a run before manifests (only the program line): the known run files stand
    /// for its list.
    pub fn is_legacy(&self) -> bool {
        self.names.is_empty()
    }

    /// Whether `name` is a file of this run (`force` may delete it).
    pub fn covers(&self, name: &str) -> bool {
        if self.is_legacy() {
            KNOWN_RUN_FILES.contains(&name) || name.ends_with(".stderr.log")
        } else {
            self.names.iter().any(|n| n == name)
        }
    }

    /// The marker's text.
    fn text(&self) -> String {
        let mut s = format!("{}\n", self.program);
        for n in &self.names {
            s.push_str(n);
            s.push('\n');
        }
        s
    }
}

/// Refuses a name that is not a plain file name of the folder: empty, `.`, `..`, with a `/`
/// or a newline, or the marker or lock themselves.
pub(crate) fn check_name(name: &str) -> Result<(), String> {
    let bad = name.is_empty()
        || name == "."
        || name == ".."
        || name.contains(['/', '\n', '\r', '\0'])
        || name == MARKER
        || name == LOCK;
    if bad {
        return Err(format!(
            "{name:?} is not a plain file name for a run folder's manifest (no '/', not . or .., not {MARKER} or {LOCK})"
        ));
    }
    Ok(())
}

/// Reads `dir`'s marker: `None` when there is none.
pub(crate) fn read(dir: &Path) -> Result<Option<Manifest>, String> {
    let path = dir.join(MARKER);
    if std::fs::symlink_metadata(&path).is_err() {
        return Ok(None);
    }
    let text = read_to_string_limited(&path, MAX_MARKER_BYTES)?;
    let mut lines = text.lines();
    let program = lines.next().unwrap_or("").to_string();
    let mut names = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        check_name(line).map_err(|e| {
            format!(
                "{} line {}: {e}: not a run manifest; nothing was deleted",
                path.display(),
                k + 2
            )
        })?;
        if !names.iter().any(|n| n == line) {
            names.push(line.to_string());
        }
    }
    Ok(Some(Manifest { program, names }))
}

/// The temporary name of a file written atomically in its folder.
pub(crate) fn partial_name(name: &str) -> String {
    format!(".{name}.partial-{}", std::process::id())
}

/// Whether `entry` is the leftover of an interrupted atomic write of `name`
/// (`.{name}.partial-{pid}`).
pub(crate) fn is_partial_of(entry: &str, name: &str) -> bool {
    entry
        .strip_prefix('.')
        .and_then(|e| e.strip_prefix(name))
        .and_then(|e| e.strip_prefix(".partial-"))
        .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Writes `m` as `dir`'s marker atomically (a temporary file renamed over it), so that a
/// reader never sees half a manifest.
pub(crate) fn write(dir: &Path, m: &Manifest) -> Result<(), String> {
    let path = dir.join(MARKER);
    let tmp = dir.join(partial_name(MARKER));
    let _ = std::fs::remove_file(&tmp);
    let r = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| {
            f.write_all(m.text().as_bytes())?;
            f.sync_all()
        })
        .and_then(|()| std::fs::rename(&tmp, &path));
    r.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot write {}: {e}", path.display())
    })
}

/// Adds `name` to `dir`'s manifest (a new one of `program` if the marker is gone), holding an
/// `flock` on the folder's lock file meanwhile: the processes of one run (`hil run --bus` and
/// its plant child) record into one manifest without losing each other's names.
pub(crate) fn record(dir: &Path, program: &str, name: &str) -> Result<(), String> {
    check_name(name)?;
    let lock = std::fs::File::open(dir.join(LOCK)).ok();
    if let Some(f) = &lock {
        // SAFETY: flock on a file descriptor we own; it is released when `f` is closed.
        unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
    }
    let mut m = read(dir)?.unwrap_or_else(|| Manifest::new(program));
    if m.names.iter().any(|n| n == name) {
        return Ok(());
    }
    m.names.push(name.to_string());
    write(dir, &m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_foreign_names() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(read(d.path()).unwrap(), None);
        write(d.path(), &Manifest::new("hil run")).unwrap();
        let m = read(d.path()).unwrap().unwrap();
        assert!(m.is_legacy() && m.covers("residual.png") && m.covers("plant.stderr.log"));
        assert!(!m.covers("notes.txt"));
        record(d.path(), "hil run", "truth.csv").unwrap();
        record(d.path(), "hil run", "truth.csv").unwrap();
        record(d.path(), "hil run", "notes.txt").unwrap();
        let text = std::fs::read_to_string(d.path().join(MARKER)).unwrap();
        assert_eq!(text, "hil run\ntruth.csv\nnotes.txt\n");
        let m = read(d.path()).unwrap().unwrap();
        assert!(!m.is_legacy() && m.covers("notes.txt") && !m.covers("bus.log"));
        for bad in ["", ".", "..", "a/b", "../x", "x\ny", MARKER, LOCK] {
            assert!(record(d.path(), "p", bad).is_err(), "{bad:?}");
        }
        // A tampered marker naming a path outside: refused, not followed.
        std::fs::write(d.path().join(MARKER), "p\n../../etc/passwd\n").unwrap();
        let e = read(d.path()).unwrap_err();
        assert!(
            e.contains("line 2") && e.contains("not a run manifest"),
            "{e}"
        );
        assert!(!d.path().join(partial_name(MARKER)).exists());
    }

    #[test]
    fn leftovers_of_atomic_writes_are_recognised() {
        assert!(is_partial_of(".summary.json.partial-123", "summary.json"));
        assert!(!is_partial_of(".summary.json.partial-", "summary.json"));
        assert!(!is_partial_of(".summary.json.partial-1x", "summary.json"));
        assert!(!is_partial_of("summary.json.partial-1", "summary.json"));
    }
}
