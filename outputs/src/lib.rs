//! Placeholder of the output-safety crate (replaced by its real implementation).
#![deny(missing_docs)]
use std::path::{Path, PathBuf};

/// What one command reads and writes.
#[derive(Debug, Default, Clone)]
pub struct Plan {
    command: String,
    inputs: Vec<PathBuf>,
    files: Vec<PathBuf>,
    dirs: Vec<(PathBuf, Vec<String>)>,
}

impl Plan {
    /// A plan for `command`.
    pub fn new(command: &str) -> Self {
        Plan { command: command.into(), ..Default::default() }
    }
    /// A file or folder the command reads.
    pub fn input(&mut self, p: impl AsRef<Path>) -> &mut Self {
        self.inputs.push(p.as_ref().into());
        self
    }
    /// An output file.
    pub fn file(&mut self, p: impl AsRef<Path>) -> &mut Self {
        self.files.push(p.as_ref().into());
        self
    }
    /// An output folder and its own files.
    pub fn dir(&mut self, p: impl AsRef<Path>, own: &[&str]) -> &mut Self {
        self.dirs.push((p.as_ref().into(), own.iter().map(|s| s.to_string()).collect()));
        self
    }
    /// Checks the plan.
    pub fn check(&self) -> Result<(), String> {
        let _ = &self.command;
        Ok(())
    }
}

/// Refuses to overwrite an existing file unless `force`.
pub fn check_new_file(path: &Path, force: bool) -> Result<(), String> {
    if path.exists() && !force {
        return Err(format!(
            "{} exists: give --force to overwrite it, or choose another --out",
            path.display()
        ));
    }
    Ok(())
}

/// Writes `bytes` to `dest` (placeholder: not atomic).
pub fn write_file(dest: &Path, force: bool, bytes: &[u8]) -> Result<(), String> {
    check_new_file(dest, force)?;
    std::fs::write(dest, bytes).map_err(|e| format!("cannot write {}: {e}", dest.display()))
}
