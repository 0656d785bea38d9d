//! Line-limited reading shared by the text formats: as candump's reader, a line longer than
//! the limit ends the stream at once (at most the limit + 1 bytes are read), a line that is
//! not UTF-8 is an error of its own and reading goes on.

use super::{ParseError, ReadError, Record, MAX_LINE};
use std::io::{BufRead, Read};

/// Lines of a text log with their numbers.
pub(crate) struct Lines<R> {
    input: R,
    line_no: u64,
    buf: Vec<u8>,
    max_line: usize,
    done: bool,
    what: &'static str,
}

/// One line: its text (trimmed) and whether it ended with a newline.
pub(crate) struct Line<'a> {
    pub(crate) text: &'a str,
    pub(crate) complete: bool,
    pub(crate) no: u64,
}

impl<'a> Line<'a> {
    /// A malformed-line error for this line.
    pub(crate) fn bad(&self, what: &'static str) -> ReadError {
        if !self.complete {
            return ReadError::Truncated { line: self.no };
        }
        ReadError::Parse(ParseError::Malformed {
            line: self.no,
            what,
            text: self.text.chars().take(120).collect(),
        })
    }
}

/// A [`Line`] copied out of the reader's buffer, for a parser that needs its reader mutably
/// while it reads the line.
pub(crate) struct OwnedLine {
    text: String,
    complete: bool,
    no: u64,
}

impl OwnedLine {
    /// The line, borrowed from this copy.
    pub(crate) fn line(&self) -> Line<'_> {
        Line {
            text: &self.text,
            complete: self.complete,
            no: self.no,
        }
    }
}

impl<R: BufRead> Lines<R> {
    /// Lines of `input`; `what` names the format in the too-long message.
    pub(crate) fn new(input: R, what: &'static str) -> Self {
        Self {
            input,
            line_no: 0,
            buf: Vec::new(),
            max_line: MAX_LINE,
            done: false,
            what,
        }
    }

    /// Lines of at most `max_line` bytes from now on.
    pub(crate) fn set_max_line(&mut self, max_line: usize) {
        self.max_line = max_line;
    }

    /// The number of the last line read.
    pub(crate) fn line_no(&self) -> u64 {
        self.line_no
    }

    /// [`Lines::next_line`], copied out of the buffer (see [`OwnedLine`]).
    pub(crate) fn next_owned(&mut self) -> Option<Result<OwnedLine, ReadError>> {
        Some(self.next_line()?.map(|l| OwnedLine {
            text: l.text.to_string(),
            complete: l.complete,
            no: l.no,
        }))
    }

    /// The next non-empty line, `None` at the end.
    pub(crate) fn next_line(&mut self) -> Option<Result<Line<'_>, ReadError>> {
        loop {
            if self.done {
                return None;
            }
            self.buf.clear();
            let limit = self.max_line as u64 + 1;
            let n = match (&mut self.input)
                .take(limit)
                .read_until(b'\n', &mut self.buf)
            {
                Ok(0) => return None,
                Ok(n) => n,
                Err(e) => {
                    self.done = true;
                    return Some(Err(ReadError::Io {
                        line: self.line_no + 1,
                        message: e.to_string(),
                    }));
                }
            };
            let complete = self.buf.last() == Some(&b'\n');
            if !complete && n as u64 == limit {
                self.done = true;
                return Some(Err(ReadError::Io {
                    line: self.line_no + 1,
                    message: format!(
                        "longer than {} bytes (a {} line is far shorter: is this a {} log?)",
                        self.max_line, self.what, self.what
                    ),
                }));
            }
            if std::str::from_utf8(&self.buf).is_err() {
                return Some(Err(ReadError::Io {
                    line: self.line_no + 1,
                    message: "stream did not contain valid UTF-8".into(),
                }));
            }
            self.line_no += 1;
            let text = std::str::from_utf8(&self.buf).unwrap_or_default().trim();
            if text.is_empty() {
                continue;
            }
            // Borrow again for the returned line (the checks above held no borrow).
            let text = std::str::from_utf8(&self.buf).unwrap_or_default().trim();
            return Some(Ok(Line {
                text,
                complete,
                no: self.line_no,
            }));
        }
    }
}

/// A text format's reader that parses one line at a time, with its settings: [`next_record`]
/// drives it.
pub(crate) trait LineParser {
    /// What the lines are read from.
    type Input: BufRead;
    /// The reader's lines.
    fn lines(&mut self) -> &mut Lines<Self::Input>;
    /// One line: a record, none (a header, comment or event line: read on), or an error.
    fn parse_line(&mut self, line: &Line<'_>) -> Result<Option<Record>, ReadError>;
}

/// The next record of `p`, `None` at the end: its lines, each copied out of the buffer (the
/// parser needs its reader mutably while it reads the line), until one gives a record or an
/// error.
pub(crate) fn next_record<P: LineParser>(p: &mut P) -> Option<Result<Record, ReadError>> {
    loop {
        let owned = match p.lines().next_owned()? {
            Ok(l) => l,
            Err(e) => return Some(Err(e)),
        };
        if let Some(r) = p.parse_line(&owned.line()).transpose() {
            return Some(r);
        }
    }
}
