//! libFuzzer target: `bedpose::fuzz::pickle` (see fuzz/README.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bedpose::fuzz::pickle(data));
