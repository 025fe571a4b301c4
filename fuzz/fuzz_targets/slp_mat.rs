//! libFuzzer target: `bedpose::fuzz::slp_mat`, an SLP `joints_gt_RGB.mat` (see fuzz/README.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bedpose::fuzz::slp_mat(data));
