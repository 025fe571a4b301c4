//! libFuzzer target: `bedpose::fuzz::spec` (see fuzz/README.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bedpose::fuzz::spec(data));
