//! The fuzz targets (`bedpose::fuzz`) over every checked-in input, in-process and without
//! instrumentation: the seeds under `fuzz/corpus/<target>/` and the inputs that once failed,
//! kept under `fuzz/regressions/<target>/` after their fix. A target panics when a reader
//! panics or refuses an input without naming the file or as a failure of the program rather
//! than bad input, so that each of those inputs stays fixed.

use bedpose::data::Manifest;
use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut files = Vec::new();
    for kind in ["corpus", "regressions"] {
        let dir = root.join(kind).join(target);
        if let Ok(rd) = std::fs::read_dir(&dir) {
            files.extend(rd.filter_map(|e| e.ok()).map(|e| e.path()));
        }
    }
    files.sort();
    files
}

fn replay(target: &str, run: impl Fn(&[u8])) {
    let files = inputs(target);
    assert!(
        !files.is_empty(),
        "no seeds under fuzz/corpus/{target}/: the fuzz target would start from nothing"
    );
    for f in files {
        let data = std::fs::read(&f).unwrap();
        // A panic names the target's oracle; say which input it was.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&data)));
        assert!(r.is_ok(), "fuzz target {target} fails on {}", f.display());
    }
}

#[test]
fn every_target_is_replayed() {
    assert_eq!(
        bedpose::fuzz::TARGETS,
        ["pickle", "npz", "manifest", "spec", "slp_mat", "slp_tree"]
    );
}

#[test]
fn pickle_corpus() {
    replay("pickle", bedpose::fuzz::pickle);
}

#[test]
fn npz_corpus() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/dataset");
    let manifest = Manifest::read(&dir).unwrap();
    // The main seed is a valid file, so that the fuzzer starts from one the reader accepts.
    let seed = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/npz/p2.npz");
    let p = bedpose::data::npz::read_participant(&seed, 2, &manifest.mat, &manifest).unwrap();
    assert_eq!(p.n_frames(), 38);
    replay("npz", |d| bedpose::fuzz::npz_with(&manifest, 2, d));
}

#[test]
fn manifest_corpus() {
    replay("manifest", bedpose::fuzz::manifest);
}

#[test]
fn spec_corpus() {
    replay("spec", bedpose::fuzz::spec);
}

#[test]
fn slp_mat_corpus() {
    // The seeds are the importer's fixtures, which the reader accepts.
    let seed = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/slp_mat/plain_subject1.mat");
    let m = bedpose::data::import_slp::subject::read_joints(&seed, None).unwrap();
    assert_eq!(m.0.dims, [3, 14, 45]);
    replay("slp_mat", bedpose::fuzz::slp_mat);
}

#[test]
fn slp_tree_corpus() {
    let template = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/slp_tree/danaLab");
    let opts = bedpose::data::import_slp::SlpOptions::default();
    let imp = bedpose::data::import_slp::read_folder(&template, &opts, None, &mut |_| {}).unwrap();
    assert_eq!(imp.participants.len(), 1);
    replay("slp_tree", |d| bedpose::fuzz::slp_tree_with(&template, d));
}
