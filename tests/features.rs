//! End-to-end tests of `bedpose features` on the `tiny` simulated preset (issue 5): HOG and
//! network-input shapes, and a bad participant → exit 2.

use assert_cmd::Command;
use ndarray::{Array2, Array4};
use std::path::{Path, PathBuf};

fn bedpose() -> Command {
    Command::cargo_bin("bedpose").expect("bedpose binary")
}

/// A tiny dataset: `bedpose simulate --preset tiny`, or, while the simulator is not usable, a
/// small dataset written with the library's own writer (so these tests check `features` alone).
fn tiny(dir: &Path) -> PathBuf {
    let out = dir.join("tiny");
    let ok = bedpose().args(["simulate", "--preset", "tiny", "--out"]).arg(&out).output().map(|o| o.status.success()).unwrap_or(false);
    if ok && out.join("manifest.toml").exists() {
        return out;
    }
    eprintln!("`bedpose simulate --preset tiny` unavailable: writing a synthetic dataset instead");
    use bedpose::data::manifest::{Manifest, MotionInfo, ParticipantInfo, Role};
    use bedpose::data::{Dataset, MatGeometry, ParticipantData};
    use ndarray::{Array1, Array3};
    let mat = MatGeometry::paper();
    let mut parts = Vec::new();
    let mut infos = Vec::new();
    for id in [9u32, 10] {
        let n = 6;
        parts.push(ParticipantData {
            id,
            pressure: Array3::from_shape_fn((n, mat.rows, mat.cols), |(i, r, c)| ((i * 5 + r * 3 + c * 7 + id as usize) % 40) as f32),
            markers: Array3::from_shape_fn((n, 10, 3), |(i, j, k)| 0.4 + 0.05 * j as f32 + 0.01 * (i + k) as f32),
            bed_angle_deg: Array1::from_shape_fn(n, |i| (i * 10) as f32),
            posture: Array1::from_shape_fn(n, |i| (i % 2) as u8),
            motion: Array1::zeros(n),
            subset: Array1::zeros(n),
            joints_true: None,
            contact: None,
        });
        infos.push(ParticipantInfo { id, role: Role::Cv, sex: "F".into(), height_m: 1.7, weight_kg: 60.0, frames: n, sha256: String::new() });
    }
    let m = Manifest {
        format_version: 1,
        generator: "tests/features.rs".into(),
        source: "synthetic".into(),
        seed: Some(1),
        mat,
        motions: vec![MotionInfo { id: 0, name: "still".into() }],
        participants: infos,
        params: Default::default(),
    };
    Dataset::write(&out, &m, &parts, true).expect("write synthetic dataset");
    out
}

fn first_id(ds: &Path) -> u32 {
    let ds = bedpose::data::Dataset::load(ds).expect("load dataset");
    ds.participants[0].id
}

#[test]
fn hog_and_stack_have_the_documented_shapes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = tiny(tmp.path());
    let id = first_id(&ds);
    let n = bedpose::data::Dataset::load(&ds).expect("load").participant(id).expect("participant").n_frames();
    let hog = tmp.path().join("hog.npy");
    bedpose().arg("features").arg(&ds).args(["--participant", &id.to_string(), "--kind", "hog", "--out"]).arg(&hog).assert().success();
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
    bedpose().arg("features").arg(&ds).args(["--participant", &id.to_string(), "--kind", "stack", "--out"]).arg(&stack).assert().success();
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
    bedpose().arg("features").arg(tmp.path().join("nope")).args(["--participant", "1", "--out"]).arg(&out).assert().code(2);
}
