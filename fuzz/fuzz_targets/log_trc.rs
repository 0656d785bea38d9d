//! `bus::formats::Reader` of TRC over arbitrary bytes: the properties of
//! `hil_fuzz::check_log_reader` (never panics, ends, line numbers only grow, what it reads
//! is written and read back as the same kinds of record).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    hil_fuzz::check_log_reader(bus::formats::Format::Trc, input);
});
