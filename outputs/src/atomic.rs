//! Single output files written under a temporary name and renamed into place: a reader sees
//! the old file or the whole new one, and an interrupted write leaves the old one as it was.

use crate::logs::Named;
use crate::manifest::partial_name;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written to a temporary name beside `dest` (`.{name}.partial-{pid}`), moved
/// onto `dest` by [`AtomicFile::commit`]; dropped without a commit, the temporary file is
/// removed and `dest` is untouched. Write errors name `dest`.
#[derive(Debug)]
pub struct AtomicFile {
    dest: PathBuf,
    temp: PathBuf,
    force: bool,
    out: Option<BufWriter<Named<File>>>,
}

fn exists_message(dest: &Path) -> String {
    format!(
        "{} exists: give --force to overwrite it, or choose another path",
        dest.display()
    )
}

impl AtomicFile {
    /// Starts writing `dest`: refused when it exists unless `force`, and when it is a folder
    /// or a device (never replaced, with `force` or not).
    pub fn create(dest: &Path, force: bool) -> Result<Self, String> {
        if let Ok(m) = std::fs::symlink_metadata(dest) {
            if !force {
                return Err(exists_message(dest));
            }
            let t = m.file_type();
            if !(t.is_file() || t.is_symlink()) {
                return Err(format!(
                    "{} is not a regular file: choose a file path to write",
                    dest.display()
                ));
            }
        }
        let name = dest
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| format!("{}: not a file name to write", dest.display()))?;
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let temp = dir.join(partial_name(name));
        let f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(|e| {
                format!(
                    "cannot create {} (for {}): {e}",
                    temp.display(),
                    dest.display()
                )
            })?;
        Ok(Self {
            dest: dest.to_path_buf(),
            temp,
            force,
            out: Some(BufWriter::with_capacity(1 << 16, Named::new(f, dest))),
        })
    }

    /// The file this writes.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Flushes, syncs and moves the file onto `dest`. Without `force`, a `dest` that appeared
    /// meanwhile is refused (a hard link never replaces a file; where the file system has no
    /// hard links, a check just before the rename).
    pub fn commit(mut self) -> Result<(), String> {
        let Some(out) = self.out.take() else {
            return Err(format!("{}: already committed", self.dest.display()));
        };
        let file = out.into_inner().map_err(|e| e.error().to_string())?;
        file.get_ref()
            .sync_all()
            .map_err(|e| format!("{}: {e}", self.dest.display()))?;
        if self.force {
            std::fs::rename(&self.temp, &self.dest)
                .map_err(|e| format!("cannot write {}: {e}", self.dest.display()))?;
        } else {
            match std::fs::hard_link(&self.temp, &self.dest) {
                Ok(()) => {
                    let _ = std::fs::remove_file(&self.temp);
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                    return Err(exists_message(&self.dest))
                }
                Err(_) => {
                    if std::fs::symlink_metadata(&self.dest).is_ok() {
                        return Err(exists_message(&self.dest));
                    }
                    std::fs::rename(&self.temp, &self.dest)
                        .map_err(|e| format!("cannot write {}: {e}", self.dest.display()))?;
                }
            }
        }
        // The rename itself is durable once the folder is synced (best effort: not every
        // file system lets a folder be opened for that).
        if let Some(dir) = self.dest.parent().filter(|p| !p.as_os_str().is_empty()) {
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        match &mut self.out {
            Some(o) => o.write(b),
            None => Err(io::Error::other("already committed")),
        }
    }
    fn flush(&mut self) -> io::Result<()> {
        match &mut self.out {
            Some(o) => o.flush(),
            None => Ok(()),
        }
    }
}

// Seek within the temporary file (BLF fills in its header at the end).
impl io::Seek for AtomicFile {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        match &mut self.out {
            Some(o) => o.seek(pos),
            None => Err(io::Error::other("already committed")),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // Not committed (or the commit failed): the temporary file goes, `dest` stays as it
        // was. After a successful commit the temporary name no longer exists.
        if let Some(o) = self.out.take() {
            drop(o.into_parts());
        }
        let _ = std::fs::remove_file(&self.temp);
    }
}

/// Writes `bytes` to `dest` atomically ([`AtomicFile`]): refused when `dest` exists unless
/// `force`.
pub fn write_file(dest: &Path, force: bool, bytes: &[u8]) -> Result<(), String> {
    let mut f = AtomicFile::create(dest, force)?;
    f.write_all(bytes).map_err(|e| e.to_string())?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(d: &Path) -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".partial-"))
            .collect()
    }

    #[test]
    fn writes_whole_files_and_refuses_existing_ones() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("replay.json");
        write_file(&p, false, b"{\"a\":1}\n").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\":1}\n");
        let e = write_file(&p, false, b"new").unwrap_err();
        assert!(
            e.contains("replay.json exists: give --force to overwrite it"),
            "{e}"
        );
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\":1}\n");
        write_file(&p, true, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert!(leftovers(d.path()).is_empty());
        // A folder or a device is never replaced.
        assert!(write_file(d.path(), true, b"x")
            .unwrap_err()
            .contains("not a regular file"));
        assert!(write_file(Path::new("/dev/null"), true, b"x")
            .unwrap_err()
            .contains("not a regular file"));
    }

    #[test]
    fn an_interrupted_write_leaves_dest_untouched() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("truth.csv");
        std::fs::write(&p, "old\n").unwrap();
        {
            let mut f = AtomicFile::create(&p, true).unwrap();
            f.write_all(&vec![b'x'; 200_000]).unwrap();
            assert_eq!(
                leftovers(d.path()).len(),
                1,
                "written under a temporary name"
            );
            // Dropped without commit: as if the command failed half-way.
        }
        assert!(
            leftovers(d.path()).is_empty(),
            "the temporary file is removed"
        );
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
    }

    #[test]
    fn a_dest_that_appears_meanwhile_is_not_overwritten() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.mcap");
        let mut f = AtomicFile::create(&p, false).unwrap();
        f.write_all(b"mine").unwrap();
        std::fs::write(&p, "someone else's").unwrap();
        let e = f.commit().unwrap_err();
        assert!(e.contains("exists"), "{e}");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "someone else's");
        assert!(leftovers(d.path()).is_empty());
    }

    #[test]
    fn a_symlink_dest_is_replaced_never_written_through() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("input.log");
        std::fs::write(&target, "precious").unwrap();
        let link = d.path().join("out.json");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        write_file(&link, true, b"report").unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "precious");
        assert!(!std::fs::symlink_metadata(&link).unwrap().is_symlink());
        assert_eq!(std::fs::read_to_string(&link).unwrap(), "report");
    }

    #[test]
    fn write_errors_name_the_file() {
        // The temporary file cannot be created (no such folder): the message names dest.
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub").join("x.json");
        let e = write_file(&p, false, b"x").unwrap_err();
        assert!(e.contains("x.json"), "{e}");
    }
}
