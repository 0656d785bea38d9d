//! Log files whose write errors name the file, and the clean-up of a failed run's files.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Refuses to overwrite an existing file unless `force` (`hil ensemble --out`, `hil compare`).
pub fn check_new_file(path: &Path, force: bool) -> Result<(), String> {
    if path.exists() && !force {
        return Err(format!(
            "{} exists: give --force to overwrite it, or choose another path",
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

    /// The writer inside.
    pub fn get_ref(&self) -> &W {
        &self.inner
    }

    fn name(&self, e: io::Error) -> io::Error {
        io::Error::new(e.kind(), format!("{}: {e}", self.path.display()))
    }
}

// Seek: BLF writes its file header last, over the placeholder at the start.
impl<W: io::Seek> io::Seek for Named<W> {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.inner.seek(pos).map_err(|e| self.name(e))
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

    #[test]
    fn trim_keeps_whole_lines_and_errors_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.csv");
        std::fs::write(&p, "h\n1,2\n3,").unwrap();
        trim_to_whole_lines(&p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "h\n1,2\n");
        // No newline at all: nothing whole is left.
        std::fs::write(&p, "abc").unwrap();
        trim_to_whole_lines(&p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "");
        trim_to_whole_lines(&d.path().join("missing")).unwrap();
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
    }

    #[test]
    fn an_existing_file_needs_force() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("e.jsonl");
        check_new_file(&p, false).unwrap();
        std::fs::write(&p, "x").unwrap();
        let e = check_new_file(&p, false).unwrap_err();
        assert!(e.contains("e.jsonl") && e.contains("--force"), "{e}");
        check_new_file(&p, true).unwrap();
    }

    #[test]
    fn write_or_remove_leaves_no_partial_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("summary.json");
        write_or_remove(&p, "{}\n");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{}\n");
        // A path that cannot be written: nothing is left behind (and no panic).
        let bad = d.path().join("missing-dir").join("summary.json");
        write_or_remove(&bad, "{}\n");
        assert!(!bad.exists());
    }
}
