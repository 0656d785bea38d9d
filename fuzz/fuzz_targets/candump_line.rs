//! `bus::candump::parse_line` over arbitrary text.
//!
//! Input: any bytes (invalid UTF-8 is replaced, so every input reaches the parser).
//! Properties: never panics; an accepted line has exactly the three fields of a record, and
//! its record formats (`format_record`) to a line that parses to the same record.
#![no_main]
use bus::candump::{parse_line, ParseError};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let text = String::from_utf8_lossy(input);
    match parse_line(&text, 7) {
        Ok(rec) => {
            assert_eq!(text.split_ascii_whitespace().count(), 3, "{text:?}");
            hil_fuzz::check_record_roundtrip(&rec);
        }
        Err(e @ ParseError::Malformed { line, .. }) => {
            assert_eq!(line, 7);
            let _ = e.to_string();
        }
    }
});
