//! Output folders and files that are never silently mixed, and log files whose write errors
//! name the file.
//!
//! The rules (`hil run --out`, `plant --out`):
//! * a missing or empty folder is used;
//! * a folder an earlier run wrote (it holds [`MARKER`], `summary.json` or
//!   `plant_report.json`) is refused unless `force`, which deletes its contents first;
//! * any other non-empty folder is refused too unless `force` (which clears it; never the
//!   current directory, one of its parents, or the home directory);
//! * [`LOCK`] (created with `create_new`, holding the pid, removed at the end) stops two runs
//!   writing one folder at once; the lock of a process that no longer exists is taken over,
//!   with a message. `force` does not override a live lock.
//!
//! A process started by the run that holds the lock (the `plant` child of `hil run --bus`) uses
//! the folder without checking or locking it again.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file of a folder being written.
pub const LOCK: &str = ".hil.lock";
/// The marker of a folder written by a run (`hil run`, `plant`).
pub const MARKER: &str = ".hil-run";
/// Files whose presence also marks a folder written by a run (before the marker existed).
const RUN_FILES: [&str; 2] = ["summary.json", "plant_report.json"];

/// A claimed output folder; the lock (if this process took it) goes when this is dropped.
#[derive(Debug)]
pub struct OutDir {
    path: PathBuf,
    lock: Option<PathBuf>,
}

impl OutDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if let Some(l) = &self.lock {
            let _ = std::fs::remove_file(l);
        }
    }
}

fn pid_alive(pid: u32) -> bool {
    if pid == 0 || pid > i32::MAX as u32 {
        return false;
    }
    // Signal 0: no signal, only the check whether the process exists.
    // SAFETY: kill with signal 0 has no effect besides the error code.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn lock_holder(lock: &Path) -> Option<u32> {
    std::fs::read_to_string(lock)
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|p| p.parse().ok()))
}

/// Takes the folder's lock: `Ok(true)` taken, `Ok(false)` held by our parent process.
fn take_lock(dir: &Path, program: &str) -> Result<bool, String> {
    let lock = dir.join(LOCK);
    for _ in 0..2 {
        match OpenOptions::new().write(true).create_new(true).open(&lock) {
            Ok(mut f) => {
                writeln!(f, "{} {program}", std::process::id())
                    .map_err(|e| format!("cannot write {}: {e}", lock.display()))?;
                return Ok(true);
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                let holder = lock_holder(&lock);
                match holder {
                    Some(p) if p == std::os::unix::process::parent_id() => return Ok(false),
                    Some(p) if pid_alive(p) => {
                        return Err(format!(
                            "{} is being written by another run (pid {p}, see {}); wait for it or choose another --out (--force does not override this)",
                            dir.display(),
                            lock.display()
                        ))
                    }
                    _ => {
                        eprintln!(
                            "{program}: taking over the stale lock {} ({}: no longer running)",
                            lock.display(),
                            holder.map(|p| format!("pid {p}")).unwrap_or("unreadable".into())
                        );
                        let _ = std::fs::remove_file(&lock);
                    }
                }
            }
            Err(e) => return Err(format!("cannot create {}: {e}", lock.display())),
        }
    }
    Err(format!(
        "cannot take the lock {}: another run took it first",
        lock.display()
    ))
}

/// Whether clearing `dir` could delete something precious: the current directory (or a
/// parent of it), the home directory, the root.
fn too_precious_to_clear(dir: &Path) -> bool {
    let Ok(d) = dir.canonicalize() else {
        return false;
    };
    let cwd = std::env::current_dir().and_then(|c| c.canonicalize());
    let home = std::env::var_os("HOME").and_then(|h| PathBuf::from(h).canonicalize().ok());
    d.parent().is_none() || cwd.is_ok_and(|c| c.starts_with(&d)) || home.is_some_and(|h| h == d)
}

/// Creates `dir` and takes its lock for `program`: `None` when this process's parent already
/// holds it (the folder is then used as it is).
fn lock_dir(dir: &Path, program: &str) -> Result<Option<OutDir>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let owned = take_lock(dir, program)?;
    Ok(owned.then(|| OutDir {
        path: dir.to_path_buf(),
        lock: Some(dir.join(LOCK)),
    }))
}

/// Claims `dir` for the outputs of `program` (see the module's rules).
pub fn claim(dir: &Path, force: bool, program: &str) -> Result<OutDir, String> {
    let Some(out) = lock_dir(dir, program)? else {
        return Ok(OutDir {
            path: dir.to_path_buf(),
            lock: None,
        });
    };
    let entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("cannot read {}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n != LOCK))
        .collect();
    if !entries.is_empty() {
        let a_run = std::iter::once(MARKER)
            .chain(RUN_FILES)
            .any(|f| dir.join(f).exists());
        if !force {
            return Err(if a_run {
                format!(
                    "{} holds the output of an earlier run: give --force to replace it (its contents are deleted first), or choose another --out",
                    dir.display()
                )
            } else {
                let mut names: Vec<String> = entries
                    .iter()
                    .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .collect();
                names.sort();
                names.truncate(3);
                format!(
                    "{} is not empty and was not written by a run ({} entries: {}{}): choose an empty or new --out, or give --force to delete its contents",
                    dir.display(),
                    entries.len(),
                    names.join(", "),
                    if entries.len() > 3 { ", ..." } else { "" }
                )
            });
        }
        if too_precious_to_clear(dir) {
            return Err(format!(
                "--force would delete the contents of {} (the current, home or root directory): choose a folder of its own",
                dir.display()
            ));
        }
        for p in &entries {
            let r = if p.is_dir() && !p.is_symlink() {
                std::fs::remove_dir_all(p)
            } else {
                std::fs::remove_file(p)
            };
            r.map_err(|e| format!("--force: cannot delete {}: {e}", p.display()))?;
        }
    }
    std::fs::write(dir.join(MARKER), format!("{program}\n"))
        .map_err(|e| format!("cannot write {}: {e}", dir.join(MARKER).display()))?;
    Ok(out)
}

/// Claims `dir` shared with other processes' files: only `own` files (and [`MARKER`]) of an
/// earlier run are refused, or deleted with `force`; anything else is left alone.
pub fn claim_shared(
    dir: &Path,
    own: &[&str],
    force: bool,
    program: &str,
) -> Result<OutDir, String> {
    let Some(out) = lock_dir(dir, program)? else {
        return Ok(OutDir {
            path: dir.to_path_buf(),
            lock: None,
        });
    };
    let present: Vec<&str> = own
        .iter()
        .copied()
        .chain([MARKER])
        .filter(|f| dir.join(f).exists())
        .collect();
    if !present.is_empty() {
        if !force {
            return Err(format!(
                "{} holds {} of an earlier run: give --force to delete them, or choose another --out",
                dir.display(),
                present.join(", ")
            ));
        }
        for f in present {
            let p = dir.join(f);
            std::fs::remove_file(&p)
                .map_err(|e| format!("--force: cannot delete {}: {e}", p.display()))?;
        }
    }
    std::fs::write(dir.join(MARKER), format!("{program}\n"))
        .map_err(|e| format!("cannot write {}: {e}", dir.join(MARKER).display()))?;
    Ok(out)
}

/// Refuses to overwrite an existing file unless `force` (`hil ensemble --out`, `hil compare`).
pub fn check_new_file(path: &Path, force: bool) -> Result<(), String> {
    if path.exists() && !force {
        return Err(format!(
            "{} exists: give --force to overwrite it, or choose another --out",
            path.display()
        ));
    }
    Ok(())
}

/// A writer whose errors name its file ("DIR/truth.csv: No space left on device").
#[derive(Debug)]
pub struct Named<W> {
    inner: W,
    path: PathBuf,
}

impl<W> Named<W> {
    /// `inner`, writing `path`.
    pub fn new(inner: W, path: impl Into<PathBuf>) -> Self {
        Self {
            inner,
            path: path.into(),
        }
    }

    fn name(&self, e: io::Error) -> io::Error {
        io::Error::new(e.kind(), format!("{}: {e}", self.path.display()))
    }
}

impl<W: Write> Write for Named<W> {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        self.inner.write(b).map_err(|e| self.name(e))
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush().map_err(|e| self.name(e))
    }
}

/// Creates `dir/name`, buffered, its errors naming it.
pub fn create_log(dir: &Path, name: &str) -> Result<Box<dyn Write + Send>, String> {
    let p = dir.join(name);
    let f = File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
    Ok(Box::new(BufWriter::with_capacity(
        1 << 16,
        Named::new(f, p),
    )))
}

/// Creates `dir/name`, written line by line (for the truth log: a row a simulated second or
/// so), so that when another log fills the disk this one still holds every row until then.
pub fn create_line_log(dir: &Path, name: &str) -> Result<Box<dyn Write + Send>, String> {
    let p = dir.join(name);
    let f = File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
    Ok(Box::new(io::LineWriter::new(Named::new(f, p))))
}

/// Writes `text` to `path` (best effort: a file that could not be written whole is removed,
/// rather than left empty or cut short).
pub fn write_or_remove(path: &Path, text: &str) {
    if std::fs::write(path, text).is_err() {
        let _ = std::fs::remove_file(path);
    }
}

/// Cuts a text file after its last newline, so that a log cut short (a full disk) still ends
/// with a whole line. Missing files and devices are left alone.
pub fn trim_to_whole_lines(path: &Path) -> io::Result<()> {
    let mut f = match OpenOptions::new().read(true).write(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    let meta = f.metadata()?;
    if !meta.is_file() || meta.len() == 0 {
        return Ok(());
    }
    let len = meta.len();
    let mut end = len;
    let mut buf = vec![0u8; 1 << 16];
    while end > 0 {
        let start = end.saturating_sub(buf.len() as u64);
        let n = (end - start) as usize;
        f.seek(SeekFrom::Start(start))?;
        f.read_exact(&mut buf[..n])?;
        if let Some(i) = buf[..n].iter().rposition(|&b| b == b'\n') {
            let keep = start + i as u64 + 1;
            if keep < len {
                f.set_len(keep)?;
            }
            return Ok(());
        }
        end = start;
    }
    f.set_len(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("plant-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn folders_are_never_silently_mixed() {
        let d = tmp("claim");
        {
            let o = claim(&d, false, "test").expect("a new folder");
            assert!(d.join(LOCK).exists() && d.join(MARKER).exists());
            // A second run while the first holds the lock: refused, even with force.
            let e = claim(&d, true, "test").unwrap_err();
            assert!(e.contains("another run"), "{e}");
            drop(o);
        }
        assert!(!d.join(LOCK).exists(), "lock removed at the end");
        std::fs::write(d.join("residual.png"), "old").unwrap();
        let e = claim(&d, false, "test").unwrap_err();
        assert!(e.contains("earlier run") && e.contains("--force"), "{e}");
        let o = claim(&d, true, "test").unwrap();
        assert!(
            !d.join("residual.png").exists(),
            "--force clears the old files"
        );
        drop(o);
        // Not a run folder.
        let f = tmp("foreign");
        std::fs::create_dir_all(&f).unwrap();
        std::fs::write(f.join("notes.txt"), "mine").unwrap();
        let e = claim(&f, false, "test").unwrap_err();
        assert!(
            e.contains("not written by a run") && e.contains("notes.txt"),
            "{e}"
        );
        assert!(f.join("notes.txt").exists());
        // A stale lock (a pid that cannot exist) is taken over.
        std::fs::remove_file(f.join("notes.txt")).unwrap();
        std::fs::write(f.join(LOCK), "2147483647 old\n").unwrap();
        let o = claim(&f, false, "test").expect("stale lock taken over");
        assert!(std::fs::read_to_string(f.join(LOCK))
            .unwrap()
            .starts_with(&std::process::id().to_string()));
        drop(o);
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_dir_all(&f);
    }

    #[test]
    fn trim_keeps_whole_lines_and_errors_name_the_file() {
        let d = tmp("trim");
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("a.csv");
        std::fs::write(&p, "h\n1,2\n3,").unwrap();
        trim_to_whole_lines(&p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "h\n1,2\n");
        trim_to_whole_lines(&d.join("missing")).unwrap();
        struct Full;
        impl Write for Full {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::from_raw_os_error(libc::ENOSPC))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let e = Named::new(Full, "/x/truth.csv").write(b"1").unwrap_err();
        assert!(e.to_string().contains("/x/truth.csv"), "{e}");
        assert!(e.to_string().contains("No space left"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
