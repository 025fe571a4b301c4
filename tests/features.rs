//! End-to-end tests of `bedpose features` on the `tiny` simulated preset: HOG and network-input
//! shapes, and a bad participant → exit 2. The dataset comes from `bedpose simulate` (a failing
//! simulator fails these tests).

use crate::util::{bedpose, tiny};
use ndarray::{Array2, Array4};
use std::path::Path;

fn first_id(ds: &Path) -> u32 {
    let ds = bedpose::data::Dataset::load(ds).expect("load dataset");
    ds.participants[0].id
}

#[test]
fn hog_and_stack_have_the_documented_shapes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = tiny(tmp.path());
    let id = first_id(&ds);
    let n = bedpose::data::Dataset::load(&ds)
        .expect("load")
        .participant(id)
        .expect("participant")
        .n_frames();
    let hog = tmp.path().join("hog.npy");
    bedpose()
        .arg("features")
        .arg(&ds)
        .args(["--participant", &id.to_string(), "--kind", "hog", "--out"])
        .arg(&hog)
        .assert()
        .success();
    let h: Array2<f64> = ndarray_npy::read_npy(&hog).expect("read hog");
    assert_eq!(h.dim(), (n, 3328));
    assert!(h.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= 1.0));
    // L1-normalised cells (ε = 1e-5): each 8-bin group sums to at most 1, and cells with any
    // real gradient to nearly 1.
    let mut full = 0;
    for row in h.rows() {
        for cell in row.as_slice().expect("row").chunks(8) {
            let s: f64 = cell.iter().sum();
            assert!(s <= 1.0 + 1e-12, "cell sums to {s}");
            full += (s > 0.99) as usize;
        }
    }
    assert!(full > n, "only {full} cells carry a gradient");
    let stack = tmp.path().join("stack.npy");
    bedpose()
        .arg("features")
        .arg(&ds)
        .args(["--participant", &id.to_string(), "--kind", "stack", "--out"])
        .arg(&stack)
        .assert()
        .success();
    let s: Array4<f32> = ndarray_npy::read_npy(&stack).expect("read stack");
    assert_eq!(s.dim(), (n, 3, 128, 54));
    assert!(s.iter().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn an_unknown_participant_is_bad_input() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = tiny(tmp.path());
    let out = tmp.path().join("x.npy");
    bedpose()
        .arg("features")
        .arg(&ds)
        .args(["--participant", "9999", "--kind", "hog", "--out"])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicates::str::contains("9999"));
    assert!(!out.exists());
    // A folder that is not a dataset is bad input too.
    bedpose()
        .arg("features")
        .arg(tmp.path().join("nope"))
        .args(["--participant", "1", "--out"])
        .arg(&out)
        .assert()
        .code(2);
}
