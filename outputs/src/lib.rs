//! Outputs that never destroy inputs, each other, or anything a run did not write.
//!
//! * [`Plan`]: what one command reads and writes, checked before anything is written: no
//!   output is, lies inside or contains an input; no two outputs overlap (a file inside a
//!   declared run folder is fine unless it is one of that folder's own files).
//! * Run folders ([`claim`], [`claim_for`], [`claim_shared`], [`OutDir`]): a lock
//!   ([`LOCK`]) stops two runs writing one folder at once; the marker ([`MARKER`]) is the
//!   folder's manifest, the program on its first line and then each file the run created.
//!   `force` deletes exactly those files, and refuses (deleting nothing) a folder that holds
//!   anything else, is or contains the home, current or root directory, holds a `.git`, or
//!   holds the live lock of another run anywhere below it.
//! * [`AtomicFile`], [`write_file`]: a single output file written under a temporary name and
//!   renamed into place, so that a reader never sees half of it and an interrupted write
//!   leaves the old file as it was.
//! * [`read_to_string_limited`], [`LimitedLines`]: reading inputs with a size limit, so that
//!   `/dev/zero` or a huge file given by mistake is an error, not the machine's memory.
//! * Log files whose write errors name the file ([`Named`], [`create_log`],
//!   [`create_line_log`]) and the clean-up after a failed run ([`trim_to_whole_lines`],
//!   [`write_or_remove`]).
#![deny(missing_docs)]

mod atomic;
mod clear;
mod dir;
mod limited;
mod logs;
mod manifest;
mod plan;

pub use atomic::{write_file, AtomicFile};
pub use dir::{claim, claim_for, claim_shared, OutDir, LOCK, MARKER};
pub use limited::{read_to_string_limited, LimitedLines};
pub use logs::{
    check_new_file, create_line_log, create_log, trim_to_whole_lines, write_or_remove, Named,
};
pub use manifest::KNOWN_RUN_FILES;
pub use plan::Plan;
