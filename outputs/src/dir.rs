//! Run folders: claimed with a lock, listed in a manifest, cleared only of what a run wrote.
//!
//! The rules (`hil run --out`, `plant --out`):
//! * a missing or empty folder is used;
//! * a folder an earlier run wrote (it holds [`MARKER`], `summary.json` or
//!   `plant_report.json`) is refused unless `force`, which deletes exactly the files its
//!   manifest names (see [`crate::KNOWN_RUN_FILES`] for a marker of an older run that names
//!   none);
//! * any other non-empty folder is refused, `force` or not;
//! * `force` refuses, deleting nothing, a folder holding anything its manifest does not name,
//!   one that is or contains the home, current or root directory, one holding a `.git`, and
//!   one holding the live lock of another run anywhere below it;
//! * [`LOCK`] (created with `create_new`, holding the pid, removed at the end) stops two runs
//!   writing one folder at once; the lock of a process that no longer exists is taken over,
//!   with a message. `force` does not override a live lock.
//!
//! A process started by the run that holds the lock (the `plant` child of `hil run --bus`) uses
//! the folder without checking or locking it again, and records its files into the same
//! manifest.

use crate::atomic::AtomicFile;
use crate::clear;
use crate::manifest::{self, Manifest, OLD_RUN_FILES};
use crate::plan::Plan;
use std::fs::OpenOptions;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// The lock file of a folder being written.
pub const LOCK: &str = ".hil.lock";
/// The marker of a folder written by a run (`hil run`, `plant`): its manifest.
pub const MARKER: &str = ".hil-run";

/// A claimed output folder; the lock (if this process took it) goes when this is dropped.
#[derive(Debug)]
pub struct OutDir {
    path: PathBuf,
    lock: Option<PathBuf>,
    program: String,
}

impl OutDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Adds the file `name` (a plain name, no `/`) to the folder's manifest, so that a later
    /// `force` may delete it; call it before creating the file.
    pub fn record(&self, name: &str) -> Result<(), String> {
        manifest::record(&self.path, &self.program, name)
    }

    /// Records `name`, then creates it buffered, its errors naming it ([`crate::create_log`]).
    pub fn create_log(&self, name: &str) -> Result<Box<dyn Write + Send>, String> {
        self.record(name)?;
        crate::create_log(&self.path, name)
    }

    /// Records `name`, then creates it written line by line ([`crate::create_line_log`]).
    pub fn create_line_log(&self, name: &str) -> Result<Box<dyn Write + Send>, String> {
        self.record(name)?;
        crate::create_line_log(&self.path, name)
    }

    /// Records `name`, then starts writing it atomically ([`AtomicFile`]; an existing one of
    /// this run is replaced).
    pub fn atomic_file(&self, name: &str) -> Result<AtomicFile, String> {
        self.record(name)?;
        AtomicFile::create(&self.path.join(name), true)
    }

    fn borrowed(dir: &Path, program: &str) -> Self {
        Self {
            path: dir.to_path_buf(),
            lock: None,
            program: program.to_string(),
        }
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if let Some(l) = &self.lock {
            let _ = std::fs::remove_file(l);
        }
    }
}

/// Whether process `pid` exists.
pub(crate) fn pid_alive(pid: u32) -> bool {
    if pid == 0 || pid > i32::MAX as u32 {
        return false;
    }
    // Signal 0: no signal, only the check whether the process exists.
    // SAFETY: kill with signal 0 has no effect besides the error code.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// The pid written in a lock file.
pub(crate) fn lock_holder(lock: &Path) -> Option<u32> {
    crate::read_to_string_limited(lock, 4096)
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

/// Creates `dir` and takes its lock for `program`: `None` when this process's parent already
/// holds it (the folder is then used as it is).
fn lock_dir(dir: &Path, program: &str) -> Result<Option<OutDir>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let owned = take_lock(dir, program)?;
    Ok(owned.then(|| OutDir {
        path: dir.to_path_buf(),
        lock: Some(dir.join(LOCK)),
        program: program.to_string(),
    }))
}

/// Claims `dir` for the outputs of `program` (see the module's rules): [`claim_for`] with a
/// plan that reads nothing.
pub fn claim(dir: &Path, force: bool, program: &str) -> Result<OutDir, String> {
    claim_for(dir, force, program, &Plan::new(program))
}

/// Claims `dir` for the outputs of `program` (see the module's rules), refusing, `force` or
/// not, a folder that is or contains one of `plan`'s inputs (`--scenario D/my.toml --out D`).
pub fn claim_for(dir: &Path, force: bool, program: &str, plan: &Plan) -> Result<OutDir, String> {
    clear::refuse_inputs(dir, program, plan)?;
    let guards = clear::Guards::from_env();
    // Before the lock file is written into it: a home folder is not touched at all.
    if force && clear::has_entries(dir) {
        guards.refuse_precious(dir, program)?;
    }
    let Some(out) = lock_dir(dir, program)? else {
        return Ok(OutDir::borrowed(dir, program));
    };
    let entries = clear::entries(dir)?;
    if !entries.is_empty() {
        let found = manifest::read(dir)?;
        let old_run = OLD_RUN_FILES
            .iter()
            .any(|f| std::fs::symlink_metadata(dir.join(f)).is_ok());
        let a_run = found.is_some() || old_run;
        if !force {
            return Err(clear::not_empty_message(dir, &entries, a_run));
        }
        guards.refuse_precious(dir, program)?;
        clear::scan(dir, program)?;
        let m = match found {
            Some(m) => m,
            None if old_run => Manifest::new(""),
            None => return Err(clear::not_a_run_message(dir, program, &entries)),
        };
        let doomed = clear::doomed(dir, program, &entries, &m)?;
        clear::delete(&doomed)?;
    }
    manifest::write(dir, &Manifest::new(program))?;
    Ok(out)
}

/// Claims `dir` shared with other processes' files: only `own` files (and [`MARKER`]) of an
/// earlier run are refused, or deleted with `force` (a symlink among them as the link itself);
/// anything else is left alone. The new manifest names the `own` files.
pub fn claim_shared(
    dir: &Path,
    own: &[&str],
    force: bool,
    program: &str,
) -> Result<OutDir, String> {
    for name in own {
        manifest::check_name(name)?;
    }
    let Some(out) = lock_dir(dir, program)? else {
        return Ok(OutDir::borrowed(dir, program));
    };
    let present: Vec<&str> = own
        .iter()
        .copied()
        .chain([MARKER])
        .filter(|f| std::fs::symlink_metadata(dir.join(f)).is_ok())
        .collect();
    if !present.is_empty() {
        if !force {
            return Err(format!(
                "{} holds {} of an earlier run: give --force to delete them, or choose another --out",
                dir.display(),
                present.join(", ")
            ));
        }
        let paths: Vec<PathBuf> = present.iter().map(|f| dir.join(f)).collect();
        clear::refuse_folders(&paths, program)?;
        clear::delete(&paths)?;
    }
    let mut m = Manifest::new(program);
    m.names = own.iter().map(|s| s.to_string()).collect();
    manifest::write(dir, &m)?;
    Ok(out)
}
