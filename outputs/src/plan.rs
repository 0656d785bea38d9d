//! [`Plan`]: what one command reads and writes, checked before it writes anything.

use crate::dir::{LOCK, MARKER};
use std::ffi::OsString;
use std::path::{Component, Path, PathBuf};

/// Symlinks followed within one resolution before the rest is taken as written (the kernel's
/// own limit is 40 too).
const MAX_LINKS: u32 = 40;

/// One declared output.
#[derive(Debug, Clone)]
enum Output {
    /// A single file.
    File(PathBuf),
    /// A run folder and the names of the files it writes into itself.
    Dir(PathBuf, Vec<String>),
}

/// What one command reads (inputs) and writes (outputs), checked as a whole by
/// [`Plan::check`] before anything is written.
///
/// ```
/// let mut p = outputs::Plan::new("hil run");
/// p.input("scenarios/paper.toml");
/// p.dir("out/run", &["truth.csv", "bus.log", "summary.json"]);
/// p.file("out/run/run.mcap"); // inside the folder but not one of its own files: fine
/// assert!(p.check().is_ok());
/// p.file("out/run/bus.log"); // one of the folder's own files: refused
/// assert!(p.check().unwrap_err().contains("bus.log"));
/// ```
#[derive(Debug, Clone)]
pub struct Plan {
    command: String,
    inputs: Vec<PathBuf>,
    outputs: Vec<Output>,
}

/// One path as the user gave it and as resolved.
struct Seen {
    given: PathBuf,
    real: PathBuf,
}

impl Seen {
    /// The path as given, with its resolution when that reads differently.
    fn show(&self) -> String {
        if self.given == self.real {
            self.given.display().to_string()
        } else {
            format!("{} (= {})", self.given.display(), self.real.display())
        }
    }
}

/// How `a` relates to `b`: `None` when neither is inside the other.
fn relation(a: &Path, b: &Path) -> Option<&'static str> {
    if a == b {
        Some("is")
    } else if a.starts_with(b) {
        Some("lies inside")
    } else if b.starts_with(a) {
        Some("contains")
    } else {
        None
    }
}

impl Plan {
    /// An empty plan for `command` (named in every refusal, e.g. "hil run").
    pub fn new(command: impl Into<String>) -> Self {
        Self {
            command: command.into(),
            inputs: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// The command's name.
    pub fn command(&self) -> &str {
        &self.command
    }

    /// Declares a file or folder the command reads.
    pub fn input(&mut self, path: impl AsRef<Path>) -> &mut Self {
        self.inputs.push(path.as_ref().to_path_buf());
        self
    }

    /// Declares a run folder the command writes and the names of the files it writes into it
    /// (plain names; [`MARKER`] and [`LOCK`] count as its own files too).
    pub fn dir(&mut self, path: impl AsRef<Path>, own: &[&str]) -> &mut Self {
        let own = own.iter().map(|s| s.to_string()).collect();
        self.outputs
            .push(Output::Dir(path.as_ref().to_path_buf(), own));
        self
    }

    /// Declares a single file the command writes.
    pub fn file(&mut self, path: impl AsRef<Path>) -> &mut Self {
        self.outputs.push(Output::File(path.as_ref().to_path_buf()));
        self
    }

    /// The declared inputs, as given.
    pub fn inputs(&self) -> impl Iterator<Item = &Path> {
        self.inputs.iter().map(PathBuf::as_path)
    }

    /// Resolves `path` as the command would meet it: made absolute against the current
    /// directory, the longest existing prefix canonicalised (symlinks followed, also a
    /// dangling one to where it points), the rest appended lexically (`.` dropped, `..`
    /// taking off the last component).
    pub fn resolve(path: impl AsRef<Path>) -> PathBuf {
        let path = path.as_ref();
        let abs = if path.is_absolute() {
            path.to_path_buf()
        } else {
            match std::env::current_dir() {
                Ok(c) => c.join(path),
                Err(_) => path.to_path_buf(),
            }
        };
        let mut real = PathBuf::new();
        let mut tail = Vec::new();
        walk(&abs, &mut real, &mut tail, 0);
        real.extend(tail);
        real
    }

    /// Refuses the plan when an output is, lies inside or contains an input, or when two
    /// outputs are the same path or one lies inside the other (except a declared file inside
    /// a declared folder that is not one of the folder's own files). The message names the
    /// command, both paths and the rule.
    pub fn check(&self) -> Result<(), String> {
        let inputs: Vec<Seen> = self.inputs.iter().map(|p| seen(p)).collect();
        // Every output path, each folder's own files included (`true`), with how to name it.
        let mut outs: Vec<(usize, bool, String, Seen)> = Vec::new();
        for (k, o) in self.outputs.iter().enumerate() {
            match o {
                Output::File(p) => outs.push((k, false, "output file".into(), seen(p))),
                Output::Dir(d, own) => {
                    outs.push((k, false, "output folder".into(), seen(d)));
                    for name in own {
                        let what = format!("file {name} of the output folder {}", d.display());
                        outs.push((k, true, what, seen(&d.join(name))));
                    }
                }
            }
        }
        for (_, _, what, o) in &outs {
            for i in &inputs {
                if let Some(rel) = relation(&o.real, &i.real) {
                    return Err(format!(
                        "{}: the {what} {} {rel} the input {}: an output must not overwrite or clear what the command reads; choose another output path",
                        self.command,
                        o.show(),
                        i.show()
                    ));
                }
            }
        }
        for (a, (ka, own_a, wa, oa)) in outs.iter().enumerate() {
            for (kb, own_b, wb, ob) in &outs[a + 1..] {
                if ka == kb {
                    continue;
                }
                let Some(rel) = relation(&oa.real, &ob.real) else {
                    continue;
                };
                // A folder's own file that meets another output is always refused (a symlink
                // among them may point anywhere); the folder itself may hold other files.
                if !own_a && !own_b && self.file_in_dir_allowed(*ka, *kb) {
                    continue;
                }
                return Err(format!(
                    "{}: the {wa} {} {rel} the {wb} {}: two outputs of one command must not overlap; choose another path",
                    self.command,
                    oa.show(),
                    ob.show()
                ));
            }
        }
        Ok(())
    }

    /// Whether outputs `a` and `b` (nested) are a file inside a folder that is not one of the
    /// folder's own files: a `--mcap RUN/run.mcap` beside the run's logs.
    fn file_in_dir_allowed(&self, a: usize, b: usize) -> bool {
        let pair = match (&self.outputs[a], &self.outputs[b]) {
            (Output::File(f), Output::Dir(d, own)) | (Output::Dir(d, own), Output::File(f)) => {
                (f, d, own)
            }
            _ => return false,
        };
        let (f, d, own) = pair;
        let (rf, rd) = (Self::resolve(f), Self::resolve(d));
        let Ok(rest) = rf.strip_prefix(&rd) else {
            return false;
        };
        let Some(first) = rest.components().next() else {
            return false; // the file is the folder itself
        };
        let first = first.as_os_str();
        !(first == MARKER || first == LOCK || own.iter().any(|n| first == n.as_str()))
    }
}

fn seen(p: &Path) -> Seen {
    Seen {
        given: p.to_path_buf(),
        real: Plan::resolve(p),
    }
}

/// Appends the components of `path` to `real` (canonical, existing) and `tail` (lexical, not
/// existing), following symlinks while the path exists.
fn walk(path: &Path, real: &mut PathBuf, tail: &mut Vec<OsString>, links: u32) {
    for c in path.components() {
        match c {
            Component::Prefix(p) => {
                *real = PathBuf::from(p.as_os_str());
                tail.clear();
            }
            Component::RootDir => {
                real.push(Component::RootDir);
                tail.clear();
            }
            Component::CurDir => {}
            Component::ParentDir => {
                // `real` holds no symlinks, so its parent is its last component taken off.
                if tail.pop().is_none() {
                    real.pop();
                }
            }
            Component::Normal(n) => {
                if !tail.is_empty() {
                    tail.push(n.to_os_string());
                    continue;
                }
                let next = real.join(n);
                match std::fs::symlink_metadata(&next) {
                    Ok(m) if m.file_type().is_symlink() => match std::fs::canonicalize(&next) {
                        Ok(c) => *real = c,
                        Err(_) => match std::fs::read_link(&next) {
                            // Dangling: it is where a write through it would land.
                            Ok(target) if links < MAX_LINKS => {
                                let target = real.join(target);
                                walk(&target, real, tail, links + 1);
                            }
                            _ => tail.push(n.to_os_string()),
                        },
                    },
                    Ok(_) => real.push(n),
                    Err(_) => tail.push(n.to_os_string()),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    fn tree() -> (tempfile::TempDir, PathBuf) {
        let t = tempfile::tempdir().unwrap();
        let root = t.path().canonicalize().unwrap();
        std::fs::create_dir_all(root.join("a/b")).unwrap();
        std::fs::write(root.join("a/s.toml"), "x").unwrap();
        symlink("a/b", root.join("link")).unwrap();
        symlink("a/new", root.join("dangling")).unwrap();
        (t, root)
    }

    #[test]
    fn resolves_existing_prefixes_links_and_dots() {
        let (_t, r) = tree();
        assert_eq!(Plan::resolve(r.join("a/./b/../s.toml")), r.join("a/s.toml"));
        assert_eq!(Plan::resolve(r.join("link/x/y")), r.join("a/b/x/y"));
        // `..` after a symlink is the parent of its target, as the kernel has it.
        assert_eq!(Plan::resolve(r.join("link/..")), r.join("a"));
        // Nonexistent components are taken lexically.
        assert_eq!(Plan::resolve(r.join("nope/../a/b")), r.join("a/b"));
        assert_eq!(Plan::resolve(r.join("nope/x/..")), r.join("nope"));
        // A dangling link is where writing through it would land.
        assert_eq!(Plan::resolve(r.join("dangling/f")), r.join("a/new/f"));
        // A loop does not hang.
        symlink("loop", r.join("loop")).unwrap();
        assert_eq!(Plan::resolve(r.join("loop/x")), r.join("loop/x"));
        let rel = Plan::resolve("some/rel");
        assert!(rel.is_absolute() && rel.ends_with("some/rel"), "{rel:?}");
    }

    #[test]
    fn an_output_never_meets_an_input() {
        let (_t, r) = tree();
        let scen = r.join("a/s.toml");
        // `hil replay LOG --json LOG`, through a symlink and a `..`.
        let mut p = Plan::new("hil replay");
        p.input(&scen).file(r.join("link/../s.toml"));
        let e = p.check().unwrap_err();
        assert!(
            e.starts_with("hil replay: the output file")
                && e.contains(" is the input ")
                && e.contains("s.toml"),
            "{e}"
        );
        // `--scenario D/my.toml --out D`: the folder contains the input.
        let mut p = Plan::new("hil run");
        p.input(&scen).dir(r.join("a"), &["truth.csv"]);
        let e = p.check().unwrap_err();
        assert!(
            e.contains("output folder") && e.contains("contains the input"),
            "{e}"
        );
        // An output inside an input folder.
        let mut p = Plan::new("hil x");
        p.input(r.join("a")).file(r.join("link/out.csv"));
        let e = p.check().unwrap_err();
        assert!(e.contains("lies inside the input"), "{e}");
        // A folder's own file that is a symlink onto the input.
        std::fs::create_dir(r.join("run")).unwrap();
        symlink(&scen, r.join("run/truth.csv")).unwrap();
        let mut p = Plan::new("hil run");
        p.input(&scen).dir(r.join("run"), &["truth.csv"]);
        let e = p.check().unwrap_err();
        assert!(e.contains("file truth.csv of the output folder"), "{e}");
        // Disjoint: fine.
        let mut p = Plan::new("hil run");
        p.input(&scen).dir(r.join("out"), &["truth.csv"]);
        p.check().unwrap();
    }

    #[test]
    fn outputs_never_overlap_except_a_file_beside_a_folders_own() {
        let (_t, r) = tree();
        let d = r.join("D");
        let own = ["truth.csv", "bus.log", "summary.json"];
        let mut ok = Plan::new("hil run");
        ok.dir(&d, &own).file(d.join("run.mcap"));
        ok.check().unwrap();
        for bad in ["bus.log", "./truth.csv", ".hil-run", ""] {
            let mut p = Plan::new("hil run");
            p.dir(&d, &own).file(d.join(bad));
            let e = p.check().unwrap_err();
            assert!(e.contains("must not overlap"), "{bad}: {e}");
        }
        // Two files, one path (`hil mcap RUN --out X --json X` and the like).
        let mut p = Plan::new("cmd");
        p.file(r.join("x")).file(r.join("a/../x"));
        assert!(p.check().unwrap_err().contains("output file"));
        // Nested folders.
        let mut p = Plan::new("cmd");
        p.dir(&d, &own).dir(d.join("sub"), &own);
        let e = p.check().unwrap_err();
        assert!(
            e.contains("output folder") && e.contains("contains the output folder"),
            "{e}"
        );
        // `hil mcap RUN`: reads RUN's logs, writes RUN/run.mcap; `--out RUN/truth.csv` refused.
        let mut p = Plan::new("hil mcap");
        for f in ["truth.csv", "bus.log", "flight_status.csv"] {
            p.input(d.join(f));
        }
        let mut q = p.clone();
        p.file(d.join("run.mcap"));
        p.check().unwrap();
        q.file(d.join("truth.csv"));
        let e = q.check().unwrap_err();
        assert!(
            e.starts_with("hil mcap:") && e.contains("is the input"),
            "{e}"
        );
    }
}
