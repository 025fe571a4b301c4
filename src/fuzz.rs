//! Fuzz targets: arbitrary bytes through each reader of outside data, with the oracle that the
//! standards ask of them. A target returns normally when the reader accepted the bytes or
//! refused them properly; it panics (which a fuzzer reports as a crash, with the input) when the
//! reader panicked, or refused them with an error that is not bad input (the binary would exit
//! 1, not 2) or that does not name the file. Running out of time or memory is caught by the
//! fuzzer's own limits (`-timeout`, `-rss_limit_mb`; see `fuzz/README.md`).
//!
//! The same functions run three ways: under libFuzzer (the `bedpose-fuzz` crate in `fuzz/`,
//! coverage-guided, on stable Rust), over the checked-in corpus as a regression test
//! (`tests/fuzz_corpus.rs`), and by hand (`bedpose-fuzz`'s binaries take files as arguments).
//!
//! Targets (each writes the bytes to a file in a per-process scratch folder, because the
//! readers read files, as the binary does):
//! - [`pickle`]: the bounded pickle reader, then the conversion of an unpickled `trainval_*.p`
//!   dict into frames, as `import-original` does;
//! - [`npz`]: one `p<ID>.npz` participant file, checked against a fixed manifest;
//! - [`manifest`]: a dataset's `manifest.toml`;
//! - [`spec`]: an experiment spec (its includes, sweeps and every bound);
//! - [`slp_mat`]: a subject's `joints_gt_RGB.mat` of the SLP dataset, through the MAT-file
//!   reader and the check of `joints_gt`'s dimensions, as `import-slp` reads it;
//! - [`slp_tree`]: one file of a small SLP tree (`fuzz/seeds/slp_tree/`) replaced by the bytes,
//!   then the whole tree read and converted as `import-slp` does.

use crate::data::import_original::{convert_file, parse_file_name, pickle as pickle_reader};
use crate::data::{npz::read_participant, Manifest, MatGeometry};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The targets by name, as the fuzz crate's binaries and the corpus test call them. `npz` needs
/// a manifest: [`npz_with`] with the one in `fuzz/seeds/dataset/`; `slp_tree` a tree:
/// [`slp_tree_with`] with the one in `fuzz/seeds/slp_tree/`.
pub const TARGETS: [&str; 6] = ["pickle", "npz", "manifest", "spec", "slp_mat", "slp_tree"];

static SCRATCH: OnceLock<PathBuf> = OnceLock::new();

/// Runs at exit: the scratch folder goes with the process (when it exits normally).
extern "C" fn remove_scratch() {
    if let Some(d) = SCRATCH.get() {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A per-process scratch folder, in memory where the system has one (`/dev/shm`).
fn scratch() -> &'static Path {
    SCRATCH.get_or_init(|| {
        let base = Path::new("/dev/shm");
        let base = if base.is_dir() {
            base.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let d = base.join(format!("bedpose-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("the fuzz scratch folder");
        // SAFETY: registers a plain `extern "C"` function with no arguments.
        unsafe { libc::atexit(remove_scratch) };
        d
    })
}

/// Write `data` to `scratch/name` (creating folders) and return its path.
fn put(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    if let Some(dir) = p.parent() {
        std::fs::create_dir_all(dir).expect("scratch folder");
    }
    std::fs::write(&p, data).expect("scratch file");
    p
}

/// The oracle for a refusal: bad input, and the message names the file (one of `names`).
fn check_refusal(what: &str, is_input: bool, message: &str, names: &[&str]) {
    assert!(
        is_input,
        "{what}: refused as a failure of the program (exit 1), not as bad input: {message}"
    );
    assert!(
        names.iter().any(|n| message.contains(n)),
        "{what}: the refusal does not name the file ({names:?}): {message}"
    );
}

/// Unpickle `data` with the bounded reader; when it reads, convert it as a `trainval_*.p` file
/// of two kinds: one whose name gives its segments and frame counts, one whose name gives none.
pub fn pickle(data: &[u8]) {
    let Ok(top) = pickle_reader::from_slice(data) else {
        return; // every reader error is a refusal of the input by construction
    };
    let mat = MatGeometry::paper();
    for name in ["trainval_2rlh1_1rllair.p", "trainval_unnamed.p"] {
        let path = Path::new("subject_9/p_files").join(name);
        let kind = parse_file_name(name).expect("fixed names parse");
        if let Err(e) = convert_file(&path, &top, &kind, &mat) {
            check_refusal("pickle", e.is_input(), &e.to_string(), &[name]);
        }
    }
}

/// Read `data` as participant `id`'s `p<ID>.npz` against `manifest`.
pub fn npz_with(manifest: &Manifest, id: u32, data: &[u8]) {
    let path = put(&format!("p{id}.npz"), data);
    if let Err(e) = read_participant(&path, id, &manifest.mat, manifest) {
        let name = format!("p{id}.npz");
        check_refusal("npz", e.is_input(), &e.to_string(), &[&name]);
    }
}

/// Read `data` as a dataset's `manifest.toml`.
pub fn manifest(data: &[u8]) {
    let dir = scratch().join("manifest");
    put("manifest/manifest.toml", data);
    if let Err(e) = Manifest::read(&dir) {
        check_refusal("manifest", e.is_input(), &e.to_string(), &["manifest.toml"]);
    }
}

/// Load `data` as an experiment spec, with a second file beside it that it may include
/// (`include = "common.toml"`, the same bytes: a self-similar include chain).
pub fn spec(data: &[u8]) {
    let path = put("spec/experiments/fuzz.toml", data);
    put("spec/experiments/common.toml", data);
    if let Err(e) = crate::spec::load(&path) {
        // The error names the spec or the include it lies in (an include of a file elsewhere
        // is named by the key `include`).
        let names = ["fuzz.toml", "common.toml", "include"];
        check_refusal("spec", e.is_input(), &e.to_string(), &names);
    }
}

/// Read `data` as a subject's `joints_gt_RGB.mat` of the SLP dataset.
pub fn slp_mat(data: &[u8]) {
    let path = put("slp_mat/joints_gt_RGB.mat", data);
    if let Err(e) = crate::data::import_slp::subject::read_joints(&path, None) {
        check_refusal(
            "slp_mat",
            e.is_input(),
            &e.to_string(),
            &["joints_gt_RGB.mat"],
        );
    }
}

/// The files of the `slp_tree` template that an input may replace; the input's first byte
/// chooses one (modulo their number), the rest is its content.
pub const SLP_TREE_FILES: [&str; 5] = [
    "physiqueData.npy",
    "00001/PMcali.npy",
    "00001/align_PTr_RGB.npy",
    "00001/joints_gt_RGB.mat",
    "00001/PMarray/uncover/000001.npy",
];

/// Copy the folder `from` into `to`.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("scratch folder");
    for e in std::fs::read_dir(from)
        .expect("the slp_tree template")
        .flatten()
    {
        let t = to.join(e.file_name());
        if e.path().is_dir() {
            copy_tree(&e.path(), &t);
        } else {
            std::fs::write(&t, std::fs::read(e.path()).expect("template file")).expect("copy");
        }
    }
}

/// Replace one file of a copy of the SLP tree `template` (a `danaLab` folder) by `data` (see
/// [`SLP_TREE_FILES`]) and read the tree as `import-slp` does.
pub fn slp_tree_with(template: &Path, data: &[u8]) {
    let Some((&which, content)) = data.split_first() else {
        return;
    };
    let dana = scratch().join("slp_tree/danaLab");
    if !dana.is_dir() {
        copy_tree(template, &dana);
    }
    let rel = SLP_TREE_FILES[which as usize % SLP_TREE_FILES.len()];
    let path = dana.join(rel);
    let original = std::fs::read(template.join(rel)).expect("template file");
    std::fs::write(&path, content).expect("scratch file");
    let opts = crate::data::import_slp::SlpOptions::default();
    let r = crate::data::import_slp::read_folder(&dana, &opts, None, &mut |_| {});
    std::fs::write(&path, original).expect("scratch file");
    if let Err(e) = r {
        let name = rel.rsplit('/').next().unwrap_or(rel);
        check_refusal("slp_tree", e.is_input(), &e.to_string(), &[name]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_accept_garbage_without_panicking() {
        for data in [&b""[..], b"\x80\x04", b"not toml = = =", b"PK\x03\x04"] {
            pickle(data);
            manifest(data);
            spec(data);
        }
    }

    #[test]
    #[should_panic(expected = "does not name the file")]
    fn the_oracle_fails_a_refusal_that_does_not_name_the_file() {
        check_refusal("t", true, "something is wrong", &["p4.npz"]);
    }
}
