//! End-to-end tests of `bedpose import-original` on the fixtures of
//! tests/fixtures/original/ (written once by tools/make_original_fixtures.py; the Python-2 form
//! checked byte for byte against Python 2.7 `cPickle.dumps`): the round trip, each broken
//! input → exit 2 naming the file and the fault, and nothing written when an input fails.

use crate::util::bedpose;
use bedpose::core::reference;
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::{NpzReader, ReadNpyExt};
use std::fs::File;
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/original")
}

fn expected_json() -> serde_json::Value {
    let text =
        std::fs::read_to_string(fixtures().join("expected/expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("expected.json parses")
}

fn npy<T: ndarray_npy::ReadableElement>(name: &str) -> ArrayD<T> {
    let f = File::open(fixtures().join("expected").join(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    ArrayD::<T>::read_npy(f).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn npz<T: ndarray_npy::ReadableElement>(path: &Path, array: &str) -> ArrayD<T> {
    let mut r = NpzReader::new(File::open(path).expect("npz")).expect("npz reader");
    r.by_name::<ndarray::OwnedRepr<T>, IxDyn>(array)
        .unwrap_or_else(|e| panic!("{}: {array}: {e}", path.display()))
}

/// Import the good fixtures into `dir/ds`; returns the dataset folder and stderr.
fn import_good(dir: &Path) -> (PathBuf, String) {
    let out = dir.join("ds");
    let o = bedpose()
        .arg("import-original")
        .arg(fixtures().join("good"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "import failed: {stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("imported 3 participants, 14 frames"),
        "{stdout}"
    );
    (out, stderr)
}

#[test]
fn round_trip_equals_what_the_generator_wrote() {
    let tmp = tempfile::tempdir().unwrap();
    let (ds, stderr) = import_good(tmp.path());
    let exp = expected_json();
    // Every array of every participant, bit for bit.
    for p in exp["participants"].as_array().unwrap() {
        let id = p["id"].as_u64().unwrap();
        let path = ds.join(format!("p{id}.npz"));
        for array in ["pressure", "markers", "bed_angle_deg"] {
            let got = npz::<f32>(&path, array);
            let want = npy::<f32>(&format!("p{id}_{array}.npy"));
            assert_eq!(got.shape(), want.shape(), "p{id} {array}");
            let diff = got
                .iter()
                .zip(want.iter())
                .position(|(a, b)| a.to_bits() != b.to_bits());
            assert!(
                diff.is_none(),
                "p{id} {array}: first difference at flat index {diff:?}"
            );
        }
        for array in ["posture", "motion", "subset"] {
            assert_eq!(
                npz::<u8>(&path, array),
                npy::<u8>(&format!("p{id}_{array}.npy")),
                "p{id} {array}"
            );
        }
    }
    // The manifest: participants, roles, frame counts, and every source file with its sha256.
    let text = std::fs::read_to_string(ds.join("manifest.toml")).unwrap();
    let m: toml::Table = toml::from_str(&text).unwrap();
    let parts = m["participants"].as_array().unwrap();
    assert_eq!(parts.len(), 3);
    for (got, want) in parts.iter().zip(exp["participants"].as_array().unwrap()) {
        assert_eq!(
            got["id"].as_integer().unwrap() as u64,
            want["id"].as_u64().unwrap()
        );
        assert_eq!(
            got["role"].as_str().unwrap(),
            want["role"].as_str().unwrap()
        );
        assert_eq!(
            got["frames"].as_integer().unwrap() as u64,
            want["frames"].as_u64().unwrap()
        );
    }
    let files = m["params"]["files"].as_array().unwrap();
    let want_files = exp["files"].as_array().unwrap();
    assert_eq!(files.len(), want_files.len(), "{files:?}");
    for w in want_files {
        let path = w["path"].as_str().unwrap();
        let row = files
            .iter()
            .find(|f| f["path"].as_str() == Some(path))
            .unwrap_or_else(|| panic!("{path} not in the manifest"));
        assert_eq!(
            row["sha256"].as_str().unwrap(),
            w["sha256"].as_str().unwrap(),
            "{path}"
        );
        assert_eq!(
            row["bytes"].as_integer().unwrap() as u64,
            w["bytes"].as_u64().unwrap(),
            "{path}"
        );
    }
    assert_eq!(m["params"]["weights_unknown"].as_bool(), Some(true));
    // The HOG file is skipped, the non-zero padding of participant 2 is reported.
    assert!(
        stderr.contains("trainval_1rlh1_1rllair_HOGshift.p: baseline HOG features, skipped"),
        "{stderr}"
    );
    assert!(
        stderr.contains("1 of 4 frames have non-zero values in the 10-taxel padding"),
        "{stderr}"
    );
}

#[test]
fn the_library_loads_the_imported_dataset() {
    // The dataset reader (data::npz) on an importer's output: Dataset::load checks every array.
    let tmp = tempfile::tempdir().unwrap();
    let (ds, _) = import_good(tmp.path());
    let d = bedpose::data::Dataset::load(&ds).expect("Dataset::load");
    assert_eq!(
        d.participants.iter().map(|p| p.id).collect::<Vec<_>>(),
        vec![2, 9, 10]
    );
    let p9 = d.participant(9).unwrap();
    assert_eq!(p9.n_frames(), 8);
    assert_eq!(p9.subset.to_vec(), vec![0, 0, 0, 0, 0, 0, 2, 2]);
    assert_eq!(p9.posture.to_vec(), vec![0, 0, 0, 0, 1, 1, 0, 0]);
    assert_eq!(d.manifest.motion_name(p9.motion[4]), "seated_knee_raise_r");
    assert_eq!(
        d.manifest.motion_name(p9.motion[7]),
        "supine_leg_abduct_mat_l"
    );
    let p10 = d.participant(10).unwrap();
    assert_eq!(p10.subset.to_vec(), vec![1, 1]);
    assert_eq!(
        d.manifest.ids_with_role(bedpose::data::Role::Design),
        vec![2]
    );
    // The manifest's sha256 of each p<ID>.npz is that of the file written.
    for info in &d.manifest.participants {
        use sha2::{Digest, Sha256};
        let bytes = std::fs::read(ds.join(format!("p{}.npz", info.id))).unwrap();
        assert_eq!(
            info.sha256,
            hex::encode(Sha256::digest(&bytes)),
            "p{}.npz",
            info.id
        );
    }
    // Heights are the original study's pseudoheights (P9 = 1.69 m).
    assert_eq!(d.manifest.participant(9).unwrap().height_m, 1.69);
    // The ceiling value 100 and the last unpadded taxel survive the crop.
    let p2 = d.participant(2).unwrap();
    assert_eq!(p2.pressure[[0, 0, 3]], 100.0);
    assert_eq!(p2.pressure[[0, 63, 26]], 0.125);
    assert!(p2.pressure.iter().all(|v| (0.0..=100.0).contains(v)));
    // The frame iterator sees the main set and the uncertainty sets.
    let f = bedpose::data::Frames::gather(&d, &[9, 10], bedpose::data::frames::FrameFilter::TEST)
        .expect("gather");
    assert_eq!(f.len(), 10);
}

#[test]
fn same_input_same_bytes() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let (da, _) = import_good(a.path());
    let (db, _) = import_good(b.path());
    for name in ["p2.npz", "p9.npz", "p10.npz", "manifest.toml"] {
        assert_eq!(
            std::fs::read(da.join(name)).unwrap(),
            std::fs::read(db.join(name)).unwrap(),
            "{name}"
        );
    }
}

#[test]
fn numpy_reads_the_imported_dataset() {
    if !reference::available("numpy_reads_the_imported_dataset", &["numpy"]) {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (ds, _) = import_good(tmp.path());
    let script = r#"
import sys, numpy as np
ds, exp = sys.argv[1], sys.argv[2]
for pid in (2, 9, 10):
    z = np.load('%s/p%d.npz' % (ds, pid))
    for k in ('pressure', 'markers', 'bed_angle_deg', 'posture', 'motion', 'subset'):
        e = np.load('%s/p%d_%s.npy' % (exp, pid, k))
        assert z[k].dtype == e.dtype and z[k].shape == e.shape, (pid, k, z[k].dtype, z[k].shape)
        assert np.array_equal(z[k], e), (pid, k)
print('ok')
"#;
    let expected = fixtures().join("expected");
    let out = reference::run(script, &[ds.to_str().unwrap(), expected.to_str().unwrap()]);
    assert_eq!(out.trim(), "ok", "{out}");
}

/// Run on a broken fixture folder: exit 2, the file and the fault named, nothing written.
fn refused(case: &str, fragments: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let o = bedpose()
        .arg("import-original")
        .arg(fixtures().join("broken").join(case))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{case}: {stderr}");
    assert!(
        stderr.contains("subject_9/p_files/trainval_1rlh1.p"),
        "{case}: the message must name the file: {stderr}"
    );
    for f in fragments {
        assert!(stderr.contains(f), "{case}: expected `{f}` in: {stderr}");
    }
    assert!(!out.exists(), "{case}: --out was created");
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "{case}: files left behind: {left:?}");
}

#[test]
fn truncated_file_is_refused_and_nothing_is_written() {
    // Participant 2's good file is read first; the truncated file of participant 9 must still
    // leave no dataset behind.
    refused("truncated", &["truncated", "ends inside"]);
}

#[test]
fn wrong_key_is_refused() {
    refused("wrong_key", &["missing key `bed_angle_deg`", "`bed_angle`"]);
}

#[test]
fn wrong_image_length_is_refused() {
    refused(
        "wrong_length",
        &["frame 0: `images` entry has 3900 values, expected 3948"],
    );
}

#[test]
fn wrong_marker_length_is_refused() {
    refused(
        "wrong_marker_length",
        &["frame 0: `markers_xyz_m` entry has 27 values, expected 30"],
    );
}

#[test]
fn forbidden_global_is_refused_and_never_run() {
    let _ = std::fs::remove_file("/tmp/bedpose-pwned");
    refused("forbidden_global", &["global `os.system` is refused"]);
    assert!(!Path::new("/tmp/bedpose-pwned").exists());
}

#[test]
fn missing_folder_and_existing_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let o = bedpose()
        .arg("import-original")
        .arg(tmp.path().join("nope"))
        .arg("--out")
        .arg(tmp.path().join("ds"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"));
    // An existing dataset is kept unless --force.
    let (ds, _) = import_good(tmp.path());
    let o = bedpose()
        .arg("import-original")
        .arg(fixtures().join("good"))
        .arg("--out")
        .arg(&ds)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    let o = bedpose()
        .arg("import-original")
        .arg(fixtures().join("good"))
        .arg("--out")
        .arg(&ds)
        .arg("--force")
        .output()
        .unwrap();
    assert!(o.status.success());
    // A folder that is not a dataset is never overwritten, even with --force.
    let other = tmp.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let o = bedpose()
        .arg("import-original")
        .arg(fixtures().join("good"))
        .arg("--out")
        .arg(&other)
        .arg("--force")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is not a dataset"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(other.join("notes.txt")).unwrap(),
        "mine"
    );
}
