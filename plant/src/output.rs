//! Output folders and files: the `outputs` crate, under the name the plant's callers use.
pub use outputs::*;
