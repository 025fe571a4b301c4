//! libFuzzer target: `bedpose::fuzz::npz_with`, participant 2 of the manifest in
//! `fuzz/seeds/dataset/` (see fuzz/README.md).
#![no_main]

use bedpose::data::Manifest;
use std::sync::OnceLock;

fn manifest() -> &'static Manifest {
    static M: OnceLock<Manifest> = OnceLock::new();
    M.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("seeds/dataset");
        Manifest::read(&dir).expect("fuzz/seeds/dataset/manifest.toml")
    })
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| bedpose::fuzz::npz_with(manifest(), 2, data));
