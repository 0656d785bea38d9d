//! Readers with a size limit: an input given by mistake (`/dev/zero`, a huge binary) is an
//! error naming it, never the machine's memory.

use std::io::{BufRead, Read};
use std::path::Path;

/// Reads the text file `path`, refusing one larger than `max_bytes`: a regular file by its
/// length before reading, anything else (a device, a pipe) by reading at most `max_bytes + 1`.
pub fn read_to_string_limited(path: &Path, max_bytes: u64) -> Result<String, String> {
    let f =
        std::fs::File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let meta = f
        .metadata()
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let too_large = || format!("{} is larger than {max_bytes} bytes", path.display());
    if meta.is_dir() {
        return Err(format!("cannot read {}: it is a folder", path.display()));
    }
    if meta.is_file() && meta.len() > max_bytes {
        return Err(format!("{} ({} bytes)", too_large(), meta.len()));
    }
    let mut bytes = Vec::new();
    f.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large());
    }
    String::from_utf8(bytes).map_err(|e| {
        format!(
            "{}: not UTF-8 text (byte {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })
}

/// The lines of a reader, each at most `max_line` bytes (without its line end): a longer one
/// is an error naming its number and the limit, after which the iteration ends, since the
/// rest of that line may never end (`/dev/zero`). At most `max_line + 1` bytes are read for
/// one line. Line ends (`\n`, `\r\n`) are taken off, as [`BufRead::lines`] does.
#[derive(Debug)]
pub struct LimitedLines<R> {
    input: R,
    max_line: usize,
    line_no: u64,
    name: Option<String>,
    done: bool,
    buf: Vec<u8>,
}

impl<R: BufRead> LimitedLines<R> {
    /// The lines of `input`, each at most `max_line` bytes.
    pub fn new(input: R, max_line: usize) -> Self {
        Self {
            input,
            max_line,
            line_no: 0,
            name: None,
            done: false,
            buf: Vec::new(),
        }
    }

    /// Names the input (a file's path) at the start of every error.
    pub fn named(mut self, name: impl Into<String>) -> Self {
        self.name = Some(name.into());
        self
    }

    /// The number of the last line read (1-based; 0 before the first).
    pub fn line_no(&self) -> u64 {
        self.line_no
    }

    fn error(&self, what: String) -> String {
        match &self.name {
            Some(n) => format!("{n}: {what}"),
            None => what,
        }
    }
}

impl<R: BufRead> Iterator for LimitedLines<R> {
    type Item = Result<String, String>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        self.buf.clear();
        let limit = self.max_line as u64 + 1;
        let n = match (&mut self.input)
            .take(limit)
            .read_until(b'\n', &mut self.buf)
        {
            Ok(n) => n,
            Err(e) => {
                self.done = true;
                let what = format!("line {}: read error: {e}", self.line_no + 1);
                return Some(Err(self.error(what)));
            }
        };
        if n == 0 {
            return None;
        }
        self.line_no += 1;
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            if self.buf.last() == Some(&b'\r') {
                self.buf.pop();
            }
        } else if n as u64 == limit {
            self.done = true;
            let what = format!("line {} longer than {} bytes", self.line_no, self.max_line);
            return Some(Err(self.error(what)));
        }
        Some(match String::from_utf8(std::mem::take(&mut self.buf)) {
            Ok(s) => Ok(s),
            Err(_) => Err(self.error(format!("line {}: not UTF-8 text", self.line_no))),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::BufReader;

    #[test]
    fn a_device_or_a_large_file_is_refused() {
        let e = read_to_string_limited(Path::new("/dev/zero"), 1000).unwrap_err();
        assert!(e.contains("/dev/zero is larger than 1000 bytes"), "{e}");
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.toml");
        std::fs::write(&p, "a = 1\n").unwrap();
        assert_eq!(read_to_string_limited(&p, 6).unwrap(), "a = 1\n");
        let e = read_to_string_limited(&p, 5).unwrap_err();
        assert!(
            e.contains("s.toml") && e.contains("larger than 5 bytes (6 bytes)"),
            "{e}"
        );
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(read_to_string_limited(&p, 5)
            .unwrap_err()
            .contains("not UTF-8"));
        let e = read_to_string_limited(d.path(), 5).unwrap_err();
        assert!(e.contains("folder"), "{e}");
        let e = read_to_string_limited(&d.path().join("missing"), 5).unwrap_err();
        assert!(e.contains("cannot read") && e.contains("missing"), "{e}");
    }

    #[test]
    fn lines_within_the_limit_and_one_too_long() {
        let text = "ab\r\ncde\n\nfghij\nxy";
        let got: Vec<_> = LimitedLines::new(text.as_bytes(), 4).collect();
        assert_eq!(got[0], Ok("ab".into()));
        assert_eq!(got[1], Ok("cde".into()));
        assert_eq!(got[2], Ok("".into()));
        assert_eq!(got[3], Err("line 4 longer than 4 bytes".into()));
        assert_eq!(got.len(), 4, "the iteration ends at the long line");
        // Exactly the limit is fine, with or without the last newline.
        let got: Vec<_> = LimitedLines::new("abcd\nefgh".as_bytes(), 4).collect();
        assert_eq!(got, vec![Ok("abcd".into()), Ok("efgh".into())]);
        let mut l = LimitedLines::new([0xffu8, b'\n', b'a'].as_slice(), 4).named("x.log");
        assert_eq!(l.next(), Some(Err("x.log: line 1: not UTF-8 text".into())));
        assert_eq!(l.next(), Some(Ok("a".into())));
        assert_eq!(l.line_no(), 2);
        assert_eq!(l.next(), None);
    }

    #[test]
    fn dev_zero_ends_at_once() {
        let f = std::fs::File::open("/dev/zero").unwrap();
        let mut l = LimitedLines::new(BufReader::new(f), 4096).named("/dev/zero");
        assert_eq!(
            l.next(),
            Some(Err("/dev/zero: line 1 longer than 4096 bytes".into()))
        );
        assert_eq!(l.next(), None);
    }
}
