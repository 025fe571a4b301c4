//! libFuzzer target: `bedpose::fuzz::slp_tree_with`, one file of the SLP tree in
//! `fuzz/seeds/slp_tree/danaLab/` replaced by the input (see fuzz/README.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let template = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("seeds/slp_tree/danaLab");
    bedpose::fuzz::slp_tree_with(&template, data)
});
