//! End-to-end tests of `bedpose import-slp` on the fixtures of tests/fixtures/slp/ (written by
//! tests/fixtures/slp/make_fixtures.py with numpy and scipy, the MAT files of subjects 2 and 95
//! compressed): the round trip in 2D, in 3D and resampled to the paper's mat, against what the
//! generator computed independently; subject 7 on its real published homography
//! (tests/fixtures/slp/real7/) against the authors' calibration; each broken input → exit 2
//! naming the file and the fault, nothing written; hostile files and trees (FIFOs, devices,
//! compressed decoys, degenerate homographies) under a memory and time limit.

use crate::util::{bedpose, run_limited, Limited, Limits};
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::NpzReader;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/slp")
}

fn expected() -> serde_json::Value {
    let text = std::fs::read_to_string(fixtures().join("expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("expected.json parses")
}

fn npz<T: ndarray_npy::ReadableElement>(path: &Path, array: &str) -> ArrayD<T> {
    let mut r = NpzReader::new(File::open(path).expect("npz")).expect("npz reader");
    r.by_name::<ndarray::OwnedRepr<T>, IxDyn>(array)
        .unwrap_or_else(|e| panic!("{}: {array}: {e}", path.display()))
}

/// `bedpose import-slp <src> --out <out> <extra…>`; returns (success, stdout, stderr).
fn import(src: &Path, out: &Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let o = bedpose()
        .arg("import-slp")
        .arg(src)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// Import the fixtures into `dir/<name>` and return the dataset folder.
pub fn import_fixture(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let (code, stdout, stderr) = import(&fixtures(), &out, extra);
    assert_eq!(code, Some(0), "import failed: {stderr}");
    assert!(
        stdout.contains("imported 4 participants, 20 frames (uncover 12, cover1 4, cover2 4)"),
        "{stdout}"
    );
    out
}

fn manifest(ds: &Path) -> toml::Table {
    toml::from_str(&std::fs::read_to_string(ds.join("manifest.toml")).unwrap()).unwrap()
}

fn close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-6),
        "{what}: {a} vs expected {b}"
    );
}

/// Compare markers of every subject with the generator's `key` (markers_2d / markers_3d).
fn check_markers(ds: &Path, key: &str) {
    let exp = expected();
    for (sid, e) in exp["subjects"].as_object().unwrap() {
        let m = npz::<f32>(&ds.join(format!("p{sid}.npz")), "markers");
        let want = e[key].as_array().unwrap();
        assert_eq!(m.shape(), &[want.len(), 10, 3], "p{sid} markers");
        for (f, fm) in want.iter().enumerate() {
            for (k, xyz) in fm.as_array().unwrap().iter().enumerate() {
                for a in 0..3 {
                    let w = xyz[a].as_f64().unwrap();
                    let got = m[[f, k, a]] as f64;
                    assert!(
                        (got - w).abs() < 2e-5,
                        "p{sid} frame {f} marker {k} axis {a}: {got} vs {w}"
                    );
                }
            }
        }
    }
}

#[test]
fn round_trip_2d_equals_what_the_generator_computed() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = import_fixture(tmp.path(), "slp", &[]);
    let m = manifest(&ds);
    let mat = m["mat"].as_table().unwrap();
    assert_eq!(mat["rows"].as_integer(), Some(192));
    assert_eq!(mat["cols"].as_integer(), Some(84));
    assert_eq!(mat["pitch_m"].as_float(), Some(0.0102));
    assert_eq!(mat["head_rest_rows"].as_integer(), Some(0));
    let labels = m["params"]["labels"].as_table().unwrap();
    assert_eq!(labels["dims"].as_integer(), Some(2));
    assert_eq!(labels["joint_map"].as_str(), Some("slp-lsp14-2d/v1"));
    let map: Vec<&str> = labels["map"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(map[1], "chest <- SLP Thorax");
    let motions: std::collections::BTreeMap<i64, String> = m["motions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["id"].as_integer().unwrap(),
                t["name"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let exp = expected();
    let parts = m["participants"].as_array().unwrap();
    for (sid, e) in exp["subjects"].as_object().unwrap() {
        let info = parts
            .iter()
            .find(|p| p["id"].as_integer() == Some(sid.parse().unwrap()))
            .unwrap_or_else(|| panic!("participant {sid} in the manifest"));
        assert_eq!(info["sex"].as_str(), e["sex"].as_str(), "p{sid} sex");
        close(
            info["height_m"].as_float().unwrap(),
            e["height_m"].as_f64().unwrap(),
            1e-12,
            "height",
        );
        close(
            info["weight_kg"].as_float().unwrap(),
            e["weight_kg"].as_f64().unwrap(),
            1e-12,
            "weight",
        );
        assert_eq!(info["role"].as_str(), Some("cv"));
        let path = ds.join(format!("p{sid}.npz"));
        let p = npz::<f32>(&path, "pressure");
        let motion = npz::<u8>(&path, "motion");
        let posture = npz::<u8>(&path, "posture");
        let bed = npz::<f32>(&path, "bed_angle_deg");
        let n = e["frames"].as_array().unwrap().len();
        assert_eq!(p.shape(), &[n, 192, 84]);
        assert!(posture.iter().all(|v| *v == 0) && bed.iter().all(|v| *v == 0.0));
        for f in 0..n {
            assert_eq!(
                motions[&(motion[[f]] as i64)],
                e["motion"][f].as_str().unwrap(),
                "p{sid} frame {f} motion"
            );
            let frame = p.index_axis(ndarray::Axis(0), f);
            let sum: f64 = frame.iter().map(|v| *v as f64).sum();
            close(
                sum,
                e["sum_mmhg"][f].as_f64().unwrap(),
                1e-5,
                "pressure sum",
            );
            let peak = frame.iter().cloned().fold(0.0f32, f32::max) as f64;
            close(peak, e["peak_mmhg"][f].as_f64().unwrap(), 1e-6, "peak");
            for t in e["taxels"][f].as_array().unwrap() {
                let (r, c) = (
                    t[0].as_u64().unwrap() as usize,
                    t[1].as_u64().unwrap() as usize,
                );
                close(
                    frame[[r, c]] as f64,
                    t[2].as_f64().unwrap(),
                    1e-6,
                    &format!("p{sid} frame {f} taxel ({r}, {c})"),
                );
            }
        }
    }
    check_markers(&ds, "markers_2d");
    // The dataset loads and verifies (sha256 of every file, every range).
    let o = bedpose().arg("verify").arg(&ds).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn round_trip_3d_uses_the_joint_files() {
    let tmp = tempfile::tempdir().unwrap();
    let j3 = fixtures().join("joints3d");
    let ds = import_fixture(tmp.path(), "slp3d", &["--joints-3d", j3.to_str().unwrap()]);
    let m = manifest(&ds);
    assert_eq!(m["params"]["labels"]["dims"].as_integer(), Some(3));
    assert_eq!(
        m["params"]["labels"]["joint_map"].as_str(),
        Some("slp-smpl24-3d/v1")
    );
    check_markers(&ds, "markers_3d");
    // The wrong unit puts the joints kilometres away: refused, naming a joint file.
    let (code, _, stderr) = import(
        &fixtures(),
        &tmp.path().join("bad"),
        &["--joints-3d", j3.to_str().unwrap(), "--joints-3d-unit", "m"],
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("_gt_jtr.npy") && stderr.contains("--joints-3d-unit"),
        "{stderr}"
    );
}

#[test]
fn resampling_to_the_paper_mat_conserves_force() {
    let tmp = tempfile::tempdir().unwrap();
    let native = import_fixture(tmp.path(), "native", &[]);
    let paper = import_fixture(tmp.path(), "paper", &["--resample", "paper"]);
    let m = manifest(&paper);
    assert_eq!(m["mat"]["rows"].as_integer(), Some(64));
    assert_eq!(m["mat"]["cols"].as_integer(), Some(27));
    assert_eq!(m["mat"]["pitch_m"].as_float(), Some(0.0286));
    let kept = m["params"]["realism"]["force_kept_min"].as_float().unwrap();
    assert!(
        kept > 0.999,
        "the fixture's bodies lie inside the covered part: {kept}"
    );
    for sid in [1, 2, 85, 95] {
        let a = npz::<f32>(&native.join(format!("p{sid}.npz")), "pressure");
        let b = npz::<f32>(&paper.join(format!("p{sid}.npz")), "pressure");
        assert_eq!(b.shape()[1..], [64, 27]);
        for f in 0..a.shape()[0] {
            let fa: f64 = a
                .index_axis(ndarray::Axis(0), f)
                .iter()
                .map(|v| *v as f64)
                .sum::<f64>()
                * 0.0102
                * 0.0102;
            let fb: f64 = b
                .index_axis(ndarray::Axis(0), f)
                .iter()
                .map(|v| *v as f64)
                .sum::<f64>()
                * 0.0286
                * 0.0286;
            close(fb, fa, 1e-3, &format!("p{sid} frame {f} force"));
        }
        // The markers move with the grid: same mat point, new origin (centred 64×27 grid,
        // 4.23 cm in from the side of SLP's 0.8568 m, 6.40 cm in from the head end of its
        // 1.9584 m, pad 10 at 2.86 cm).
        let ma = npz::<f32>(&native.join(format!("p{sid}.npz")), "markers");
        let mb = npz::<f32>(&paper.join(format!("p{sid}.npz")), "markers");
        let u = |x: f32| x as f64 - 10.0 * 0.0102; // native: x = u − ½ pitch + pad
        let x_paper = |xa: f32| (u(xa) + 0.0051 - 0.0423) + 10.0 * 0.0286 - 0.5 * 0.0286;
        close(
            mb[[0, 0, 0]] as f64,
            x_paper(ma[[0, 0, 0]]),
            1e-4,
            "marker x",
        );
    }
}

// ---- broken inputs ----------------------------------------------------------------------

/// Copy the folder `from` to `to`, recursively (copies are writable).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let t = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), &t).unwrap();
            let mut perm = std::fs::metadata(&t).unwrap().permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&t, perm).unwrap();
        }
    }
}

/// A copy of the fixture tree (without the 3D joints) in `dir/src`.
fn copy_fixture(dir: &Path) -> PathBuf {
    let src = dir.join("src");
    copy_dir(&fixtures().join("danaLab"), &src.join("danaLab"));
    src
}

/// A version-1 `.npy` file.
pub fn npy_bytes(descr: &str, shape: &[u64], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend((dict.len() as u16).to_le_bytes());
    b.extend(dict.as_bytes());
    b.extend(data);
    b
}

fn f64s(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Break the copied tree with `edit`, import it, expect exit 2 naming every fragment, and no
/// `--out`.
fn refused(edit: impl FnOnce(&Path), fragments: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let src = copy_fixture(tmp.path());
    edit(&src.join("danaLab"));
    let out = tmp.path().join("ds");
    let (code, _, stderr) = import(&src, &out, &[]);
    assert_eq!(code, Some(2), "stderr: {stderr}");
    for f in fragments {
        assert!(stderr.contains(f), "expected `{f}` in: {stderr}");
    }
    assert!(!out.exists(), "--out was written");
}

#[test]
fn broken_inputs_are_refused_naming_the_file() {
    refused(
        |d| std::fs::remove_file(d.join("physiqueData.npy")).unwrap(),
        &["physiqueData.npy", "missing"],
    );
    refused(
        |d| {
            std::fs::write(
                d.join("00002/PMarray/cover1/000001.npy"),
                npy_bytes("|u1", &[64, 27], &[0; 64 * 27]),
            )
            .unwrap()
        },
        &["00002/PMarray/cover1/000001.npy", "[64, 27]", "[192, 84]"],
    );
    refused(
        |d| {
            let p = d.join("00085/PMarray/uncover/000016.npy");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() - 100]).unwrap();
        },
        &["00085/PMarray/uncover/000016.npy", "truncated"],
    );
    refused(
        |d| {
            let mut c = vec![0.02; 3 * 45];
            c[45] = -1.0; // cover 1 (cover1), pose 1
            std::fs::write(
                d.join("00001/PMcali.npy"),
                npy_bytes("<f8", &[3, 45], &f64s(&c)),
            )
            .unwrap()
        },
        &["00001/PMcali.npy", "cover 1, pose 1", "positive"],
    );
    refused(
        |d| {
            std::fs::write(
                d.join("00001/align_PTr_RGB.npy"),
                npy_bytes("<f8", &[3, 3], &f64s(&[0.0; 9])),
            )
            .unwrap()
        },
        &["00001/align_PTr_RGB.npy", "singular"],
    );
    refused(
        |d| {
            let p = d.join("00095/joints_gt_RGB.mat");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() / 2]).unwrap();
        },
        &["00095/joints_gt_RGB.mat", "offset 128"],
    );
    refused(
        |d| std::fs::write(d.join("00002/joints_gt_RGB.mat"), b"MATLAB 5.0 but short").unwrap(),
        &["00002/joints_gt_RGB.mat", "128-byte MAT-file header"],
    );
    refused(
        |d| {
            std::fs::write(
                d.join("00002/PMarray/cover2/000046.npy"),
                npy_bytes("|u1", &[192, 84], &[0; 192 * 84]),
            )
            .unwrap()
        },
        &["000046.npy", "outside SLP's poses 1–45"],
    );
    refused(
        |d| {
            let mut p = vec![0.0; 102 * 10];
            p[0] = 7.0; // gender of subject 1
            std::fs::write(
                d.join("physiqueData.npy"),
                npy_bytes("<f8", &[102, 10], &f64s(&p)),
            )
            .unwrap()
        },
        &["physiqueData.npy", "subject 1", "gender"],
    );
    refused(
        |d| {
            for e in std::fs::read_dir(d).unwrap().flatten() {
                if e.path().is_dir() {
                    std::fs::remove_dir_all(e.path()).unwrap();
                }
            }
        },
        &["holds no subject folders"],
    );
}

#[test]
fn a_source_inside_out_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let src = copy_fixture(&out);
    let (code, _, stderr) = import(&src, &out, &["--force"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("lies inside --out"), "{stderr}");
    assert!(src.join("danaLab/physiqueData.npy").is_file());
}

// ---- hostile files, under limits --------------------------------------------------------

const MEMORY_LIMIT_KIB: u64 = 1 << 20;
const TIME_LIMIT: Duration = Duration::from_secs(20);

/// Import `src` with the real binary under 1 GiB of address space and 20 s; exit code and stderr.
fn import_limited(src: &Path, out: &Path) -> (Option<i32>, String) {
    let r = import_run(src, out);
    (r.code, r.stderr)
}

/// [`import_limited`]'s whole run; past the deadline the test fails (a hang).
fn import_run(src: &Path, out: &Path) -> Limited {
    let args: Vec<&std::ffi::OsStr> = vec![
        "import-slp".as_ref(),
        src.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    let limits = Limits {
        memory_kib: MEMORY_LIMIT_KIB,
        timeout: TIME_LIMIT,
    };
    let (stdout, stderr) = (
        out.with_extension("stdout.txt"),
        out.with_extension("stderr.txt"),
    );
    let logs = (stdout.as_path(), stderr.as_path());
    let r = run_limited(&args, logs, limits, |_| {});
    assert!(!r.hung, "{}: {}", src.display(), r.ending());
    r
}

fn hostile(name: &str, rel: &str, bytes: Vec<u8>, fragments: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let src = copy_fixture(tmp.path());
    std::fs::write(src.join("danaLab").join(rel), bytes).unwrap();
    let out = tmp.path().join("ds");
    let (code, stderr) = import_limited(&src, &out);
    assert_eq!(code, Some(2), "{name}: {stderr}");
    assert!(
        stderr.contains(rel),
        "{name}: the message names {rel}: {stderr}"
    );
    for f in fragments {
        assert!(stderr.contains(f), "{name}: expected `{f}` in: {stderr}");
    }
    assert!(!out.exists(), "{name}: --out was written");
}

/// A MAT-file header followed by `body`.
fn mat_with(body: &[u8]) -> Vec<u8> {
    let mut f = vec![b' '; 116];
    f[..10].copy_from_slice(b"MATLAB 5.0");
    f.extend([0u8; 8]);
    f.extend(0x0100u16.to_le_bytes());
    f.extend(b"IM");
    f.extend(body);
    f
}

#[test]
fn hostile_files_are_refused_before_allocating() {
    // A pressure frame whose header declares 2^60 bytes of data.
    hostile(
        "huge npy",
        "00001/PMarray/uncover/000001.npy",
        npy_bytes("<f8", &[1 << 30, 1 << 27], &[]),
        &["MAX_NPY_FILE_BYTES"],
    );
    // A shape whose product overflows 64 bits.
    hostile(
        "overflowing npy",
        "00001/PMcali.npy",
        npy_bytes("<f8", &[1 << 40, 1 << 40], &[]),
        &["overflows"],
    );
    // A header that claims 4 GB of header.
    let mut h = b"\x93NUMPY\x02\x00".to_vec();
    h.extend(u32::MAX.to_le_bytes());
    hostile(
        "huge npy header",
        "00002/align_PTr_RGB.npy",
        h,
        &["MAX_NPY_HEADER_BYTES"],
    );
    // A matrix element that declares 4 GB.
    let mut body = 14u32.to_le_bytes().to_vec();
    body.extend(u32::MAX.to_le_bytes());
    body.extend([0u8; 64]);
    hostile(
        "huge mat element",
        "00001/joints_gt_RGB.mat",
        mat_with(&body),
        &["offset 128", "truncated or corrupt"],
    );
    // A compressed variable whose inner tag declares 2 GB (a zlib stored block of 8 bytes).
    let mut inner = 14u32.to_le_bytes().to_vec();
    inner.extend(2_000_000_000u32.to_le_bytes());
    let mut z = vec![0x78, 0x01, 0x01, 8, 0, !8u8, 0xFF];
    z.extend(&inner);
    let mut body = 15u32.to_le_bytes().to_vec();
    body.extend((z.len() as u32).to_le_bytes());
    body.extend(&z);
    hostile(
        "mat zip bomb",
        "00002/joints_gt_RGB.mat",
        mat_with(&body),
        &["MAX_MAT_INFLATED_BYTES"],
    );
    // Dimensions whose product overflows.
    let mut m = Vec::new();
    m.extend(6u32.to_le_bytes());
    m.extend(8u32.to_le_bytes());
    m.extend(6u32.to_le_bytes());
    m.extend(0u32.to_le_bytes());
    m.extend(5u32.to_le_bytes());
    m.extend(12u32.to_le_bytes());
    for _ in 0..3 {
        m.extend(i32::MAX.to_le_bytes());
    }
    m.extend([0u8; 4]);
    m.extend(1u32.to_le_bytes());
    m.extend(9u32.to_le_bytes());
    m.extend(b"joints_gt\0\0\0\0\0\0\0");
    m.extend(9u32.to_le_bytes());
    m.extend(8u32.to_le_bytes());
    m.extend(0f64.to_le_bytes());
    let mut body = 14u32.to_le_bytes().to_vec();
    body.extend((m.len() as u32).to_le_bytes());
    body.extend(&m);
    hostile(
        "overflowing mat dims",
        "00085/joints_gt_RGB.mat",
        mat_with(&body),
        &["joints_gt"],
    );
}

// ---- hostile trees and the mechanisms behind them ------------------------------------------

/// [`import_limited`], also returning how long it took.
fn import_timed(src: &Path, out: &Path) -> (Option<i32>, String, Duration) {
    let r = import_run(src, out);
    (r.code, r.stderr, r.took)
}

/// Break a copy of the fixture tree with `edit`, import it under the limits, and expect exit 2
/// within `within`, naming `rel` and every fragment, and nothing at `--out`.
fn hostile_tree(
    name: &str,
    rel: &str,
    edit: impl FnOnce(&Path),
    within: Duration,
    fragments: &[&str],
) {
    let tmp = tempfile::tempdir().unwrap();
    let src = copy_fixture(tmp.path());
    edit(&src.join("danaLab"));
    let out = tmp.path().join("ds");
    let (code, stderr, took) = import_timed(&src, &out);
    assert_eq!(code, Some(2), "{name}: {stderr}");
    assert!(took < within, "{name}: took {took:?}, more than {within:?}");
    assert!(
        stderr.contains(rel),
        "{name}: the message names {rel}: {stderr}"
    );
    for f in fragments {
        assert!(stderr.contains(f), "{name}: expected `{f}` in: {stderr}");
    }
    assert!(!out.exists(), "{name}: --out was written");
}

fn mkfifo(path: &Path) {
    let _ = std::fs::remove_file(path);
    let st = Command::new("mkfifo").arg(path).status().expect("mkfifo");
    assert!(st.success());
}

#[test]
fn fifos_devices_and_folders_in_place_of_files_are_refused_at_once() {
    let quick = Duration::from_secs(5);
    // A FIFO as a pose frame: opening it would wait for a writer forever.
    hostile_tree(
        "fifo frame",
        "00001/PMarray/uncover/000001.npy",
        |d| mkfifo(&d.join("00001/PMarray/uncover/000001.npy")),
        quick,
        &["not a regular file", "FIFO"],
    );
    hostile_tree(
        "fifo mat",
        "00095/joints_gt_RGB.mat",
        |d| mkfifo(&d.join("00095/joints_gt_RGB.mat")),
        quick,
        &["not a regular file"],
    );
    // A device (its read never ends) in place of the calibration.
    hostile_tree(
        "device",
        "00002/PMcali.npy",
        |d| {
            let p = d.join("00002/PMcali.npy");
            std::fs::remove_file(&p).unwrap();
            std::os::unix::fs::symlink("/dev/zero", &p).unwrap();
        },
        quick,
        &["not a regular file", "device"],
    );
    // A folder in place of the joint file, and a FIFO in place of the physique table.
    hostile_tree(
        "folder",
        "00085/joints_gt_RGB.mat",
        |d| {
            let p = d.join("00085/joints_gt_RGB.mat");
            std::fs::remove_file(&p).unwrap();
            std::fs::create_dir(&p).unwrap();
        },
        quick,
        &["a folder"],
    );
    hostile_tree(
        "fifo physique",
        "physiqueData.npy",
        |d| mkfifo(&d.join("physiqueData.npy")),
        quick,
        &["not a regular file"],
    );
}

fn tag(ty: u32, len: usize) -> Vec<u8> {
    let mut v = ty.to_le_bytes().to_vec();
    v.extend((len as u32).to_le_bytes());
    v
}

fn pad8(v: &mut Vec<u8>) {
    while !v.len().is_multiple_of(8) {
        v.push(0);
    }
}

/// A `miMATRIX` element of doubles (tag included), as scipy writes one; `data` column-major.
fn mat_var(name: &str, dims: &[usize], data: &[f64]) -> Vec<u8> {
    let mut body = tag(6, 8);
    body.extend(6u32.to_le_bytes());
    body.extend(0u32.to_le_bytes());
    body.extend(tag(5, 4 * dims.len()));
    for d in dims {
        body.extend((*d as i32).to_le_bytes());
    }
    pad8(&mut body);
    body.extend(tag(1, name.len()));
    body.extend(name.as_bytes());
    pad8(&mut body);
    body.extend(tag(9, 8 * data.len()));
    body.extend(f64s(data));
    pad8(&mut body);
    let mut el = tag(14, body.len());
    el.extend(body);
    el
}

/// `el` as a `miCOMPRESSED` element (zlib at `level`).
fn compressed(el: &[u8], level: u32) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(level));
    e.write_all(el).unwrap();
    let z = e.finish().unwrap();
    let mut v = tag(15, z.len());
    v.extend(z);
    v
}

/// The fixture's `joints_gt` of `subject`, as (dims, column-major values), read back from its
/// uncompressed MAT file (subjects 1 and 85).
fn fixture_joints(subject: &str) -> Vec<f64> {
    let b = std::fs::read(
        fixtures()
            .join("danaLab")
            .join(subject)
            .join("joints_gt_RGB.mat"),
    )
    .unwrap();
    // scipy: header 128, matrix tag 8, flags 16, dims 8 + 12 (+4 pad), name 8 + 9 (+7 pad),
    // data tag 8, then 3 × 14 × 45 doubles.
    let at = 128 + 8 + 16 + 24 + 24 + 8;
    b[at..at + 8 * 3 * 14 * 45]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn a_mat_file_of_compressed_decoys_is_read_in_a_few_seconds() {
    // Decoys of 64 MiB each (the most one variable may declare), zeros: about 64 kB each
    // compressed, as many as fit under the 16 MiB file limit. Only a short prefix of each is
    // inflated, for its name.
    let n = (64usize << 20) / 8 - 8;
    let mut decoy = mat_var("decoy", &[1, n], &[]);
    let data_tag = decoy.len() - 8;
    decoy[data_tag + 4..data_tag + 8].copy_from_slice(&((8 * n) as u32).to_le_bytes());
    let declared = (decoy.len() - 8 + 8 * n) as u32;
    decoy[4..8].copy_from_slice(&declared.to_le_bytes());
    decoy.resize(decoy.len() + 8 * n, 0);
    assert_eq!(decoy.len(), 64 << 20);
    let decoy = compressed(&decoy, 9);
    let joints = fixture_joints("00001");
    let real = compressed(&mat_var("joints_gt", &[3, 14, 45], &joints), 6);
    let count = ((15usize << 20) - real.len()) / decoy.len();
    assert!(count >= 100, "{count} decoys");
    let mut body = Vec::new();
    for _ in 0..count {
        body.extend(&decoy);
    }
    body.extend(&real);
    let tmp = tempfile::tempdir().unwrap();
    let src = copy_fixture(tmp.path());
    std::fs::write(src.join("danaLab/00001/joints_gt_RGB.mat"), mat_with(&body)).unwrap();
    let out = tmp.path().join("ds");
    let (code, stderr, took) = import_timed(&src, &out);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        took < Duration::from_secs(5),
        "{count} decoys took {took:?}"
    );
    // The same markers as from the fixture's own file.
    let m = npz::<f32>(&out.join("p1.npz"), "markers");
    let want = &expected()["subjects"]["1"]["markers_2d"];
    assert!((m[[0, 0, 0]] as f64 - want[0][0][0].as_f64().unwrap()).abs() < 2e-5);
    // Decoys that each declare more than the limit are refused from their tag.
    let mut big = Vec::new();
    for _ in 0..4 {
        let mut el = tag(14, 100 << 20);
        el.extend([0u8; 64]);
        big.extend(compressed(&el, 1));
    }
    big.extend(&real);
    hostile_tree(
        "oversized decoys",
        "00001/joints_gt_RGB.mat",
        |d| std::fs::write(d.join("00001/joints_gt_RGB.mat"), mat_with(&big)).unwrap(),
        Duration::from_secs(5),
        &["MAX_MAT_INFLATED_BYTES"],
    );
    // More variables than a file may hold.
    let mut many = Vec::new();
    for _ in 0..2000 {
        many.extend(mat_var("x", &[1, 1], &[0.0]));
    }
    hostile_tree(
        "many variables",
        "00001/joints_gt_RGB.mat",
        |d| std::fs::write(d.join("00001/joints_gt_RGB.mat"), mat_with(&many)).unwrap(),
        Duration::from_secs(5),
        &["MAX_MAT_VARIABLES", "none named `joints_gt`"],
    );
}

#[test]
fn a_wrong_adler32_or_a_cut_stream_is_refused_naming_the_file() {
    // Subject 2's MAT file is one compressed variable: its zlib stream ends the file, with the
    // Adler-32 checksum in the last four bytes.
    let orig = std::fs::read(fixtures().join("danaLab/00002/joints_gt_RGB.mat")).unwrap();
    let mut bad = orig.clone();
    *bad.last_mut().unwrap() ^= 0x01;
    hostile(
        "adler",
        "00002/joints_gt_RGB.mat",
        bad,
        &["offset 128", "Adler-32 checksum"],
    );
    // The stream cut short inside its deflate data (the element's size says what is there).
    let mut cut = orig[..orig.len() - 40].to_vec();
    let len = (cut.len() - 136) as u32;
    cut[132..136].copy_from_slice(&len.to_le_bytes());
    hostile(
        "cut stream",
        "00002/joints_gt_RGB.mat",
        cut,
        &["offset 128", "corrupt or truncated"],
    );
}

#[test]
fn degenerate_homographies_are_refused_naming_the_file() {
    let write = |d: &Path, h: [f64; 9]| {
        std::fs::write(
            d.join("00085/align_PTr_RGB.npy"),
            npy_bytes("<f8", &[3, 3], &f64s(&h)),
        )
        .unwrap()
    };
    // Rank 1: every joint of the participant to one mat point (40, 90).
    refused(
        |d| write(d, [0.0, 0.0, 40.0, 0.0, 0.0, 90.0, 0.0, 0.0, 1.0]),
        &["00085/align_PTr_RGB.npy", "singular"],
    );
    // The horizon crosses the mat: the map folds the image over.
    refused(
        |d| {
            write(
                d,
                [-0.35, 0.15, -60.0, 0.0, -0.25, -40.0, 0.0, -0.0025, 1.0],
            )
        },
        &["00085/align_PTr_RGB.npy", "folded"],
    );
    // One direction collapsed a hundred times.
    refused(
        |d| write(d, [0.25, 0.0, -60.0, 0.0, 25.0, -4000.0, 0.0, 0.0, 1.0]),
        &["00085/align_PTr_RGB.npy", "collapsed"],
    );
    // The whole mat inside a thousandth of a pixel.
    refused(
        |d| write(d, [1e5, 0.0, 0.0, 0.0, 1e5, 0.0, 0.0, 0.0, 1.0]),
        &["00085/align_PTr_RGB.npy", "absurdly scaled"],
    );
}

fn real7() -> PathBuf {
    fixtures().join("real7")
}

#[test]
fn subject_7_on_its_published_patch_matches_the_authors_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let (code, stdout, stderr) = import(&real7(), &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains("imported 1 participants, 1 frames"),
        "{stdout}"
    );
    let exp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(real7().join("expected.json")).unwrap())
            .unwrap();
    // The markers: the notebook's joints through the real homography, at 1.02 cm a pixel.
    let m = npz::<f32>(&out.join("p7.npz"), "markers");
    for (k, xyz) in exp["markers_2d"].as_array().unwrap().iter().enumerate() {
        for a in 0..3 {
            let w = xyz[a].as_f64().unwrap();
            let got = m[[0, k, a]] as f64;
            assert!((got - w).abs() < 2e-5, "marker {k} axis {a}: {got} vs {w}");
        }
    }
    // The head lies 1.02 cm × its mat row from the head end's row (pixel 21.9), not 1 cm ×.
    let py = exp["mat_pixels"][13][1].as_f64().unwrap();
    let y_head = m[[0, 0, 1]] as f64;
    close(y_head, (191.0 + 10.0 - py) * 0.0102, 1e-6, "head y");
    // The frame's force over the body weight: the authors' calibration makes it 9.8/9.81
    // (it would read 0.961 on a 1 cm pitch).
    let man = manifest(&out);
    let ratio = man["params"]["realism"]["force_over_weight_mean"]
        .as_float()
        .unwrap();
    close(
        ratio,
        exp["force_over_weight"].as_f64().unwrap(),
        1e-9,
        "force over weight",
    );
    assert_eq!(man["mat"]["pitch_m"].as_float(), Some(0.0102));
}

#[test]
fn subject_7_without_the_published_patch_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    copy_dir(&real7().join("danaLab"), &src.join("danaLab"));
    // The patch's homography with one entry (row 0, column 2) changed in its last digit.
    let p = src.join("danaLab/00007/align_PTr_RGB.npy");
    let mut b = std::fs::read(&p).unwrap();
    let n = b.len();
    b[n - 72 + 16] ^= 0x01;
    std::fs::write(&p, b).unwrap();
    let out = tmp.path().join("ds");
    let (code, _, stderr) = import(&src, &out, &[]);
    assert_eq!(code, Some(2), "{stderr}");
    for f in [
        "00007/align_PTr_RGB.npy",
        "published patch of subject 7",
        "1abaaedadde4",
    ] {
        assert!(stderr.contains(f), "expected `{f}` in: {stderr}");
    }
    assert!(!out.exists());
}

#[test]
fn occluded_joints_keep_their_labels() {
    // The third row of joints_gt is if_occluded (1 = occluded): the fixture flags about a fifth
    // of the joints, and every one of them is imported at its labelled position (the round trip
    // compares all markers).
    let exp = expected();
    let occluded: usize = exp["subjects"]
        .as_object()
        .unwrap()
        .values()
        .flat_map(|e| e["occluded_markers"].as_array().unwrap().iter())
        .map(|f| f.as_array().unwrap().len())
        .sum();
    assert!(occluded >= 10, "{occluded} occluded markers in the fixture");
    let tmp = tempfile::tempdir().unwrap();
    let ds = import_fixture(tmp.path(), "slp", &[]);
    check_markers(&ds, "markers_2d");
    // A joints_gt of the wrong shape is refused, saying what the rows are.
    refused(
        |d| {
            std::fs::write(
                d.join("00001/joints_gt_RGB.mat"),
                mat_with(&mat_var("joints_gt", &[3, 13, 45], &[1.0; 3 * 13 * 45])),
            )
            .unwrap()
        },
        &["00001/joints_gt_RGB.mat", "x, y, if_occluded"],
    );
}

#[test]
fn only_the_values_an_import_uses_are_checked() {
    let cali_with = |d: &Path, c: usize, pose: usize| {
        let mut v = vec![0.02; 3 * 45];
        v[c * 45 + pose - 1] = f64::NAN;
        std::fs::write(
            d.join("00001/PMcali.npy"),
            npy_bytes("<f8", &[3, 45], &f64s(&v)),
        )
        .unwrap();
    };
    // Subject 1 has frames uncover 1, 16, 31, cover1 1 and cover2 16: a NaN factor of cover2
    // pose 45 is read by nothing.
    let tmp = tempfile::tempdir().unwrap();
    let src = copy_fixture(tmp.path());
    cali_with(&src.join("danaLab"), 2, 45);
    // Nor is another subject's physique row (subject 50's), nor the joints of a pose without
    // a frame (subject 1's pose 44), nor the if_occluded row.
    let ppath = src.join("danaLab/physiqueData.npy");
    let phys = std::fs::read(&ppath).unwrap();
    let mut phys_nan = phys.clone();
    let row50 = phys.len() - 102 * 10 * 8 + 49 * 10 * 8;
    phys_nan[row50..row50 + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(&ppath, &phys_nan).unwrap();
    let mut joints = fixture_joints("00001");
    for j in 0..14 {
        joints[3 * j + 3 * 14 * 43] = f64::NAN; // x of pose 44
        joints[3 * j + 2] = f64::NAN; // if_occluded of pose 1
    }
    std::fs::write(
        src.join("danaLab/00001/joints_gt_RGB.mat"),
        mat_with(&mat_var("joints_gt", &[3, 14, 45], &joints)),
    )
    .unwrap();
    let out = tmp.path().join("ds");
    let (code, _, stderr) = import(&src, &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    check_markers(&out, "markers_2d");
    // Where the value is used, it is refused, naming the file and the index.
    refused(
        |d| cali_with(d, 0, 16),
        &[
            "00001/PMcali.npy",
            "element 15 (cover 0, pose 16) is NaN",
            "finite and positive",
        ],
    );
    refused(
        |d| {
            let mut p = phys.clone();
            let at = p.len() - 102 * 10 * 8 + (84 * 10 + 2) * 8;
            p[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
            std::fs::write(d.join("physiqueData.npy"), p).unwrap();
        },
        &[
            "physiqueData.npy",
            "row 84 (subject 85), column 2 (weight, kg): NaN",
        ],
    );
    refused(
        |d| {
            let mut j = fixture_joints("00001");
            j[3 * 13 + 3 * 14 * 15] = f64::NAN; // the head's x in pose 16
            std::fs::write(
                d.join("00001/joints_gt_RGB.mat"),
                mat_with(&mat_var("joints_gt", &[3, 14, 45], &j)),
            )
            .unwrap();
        },
        &[
            "00001/joints_gt_RGB.mat",
            "joint Head of pose 16",
            "not finite",
        ],
    );
    // A float pressure frame with a NaN taxel.
    refused(
        |d| {
            let mut v = vec![0.0f32; 192 * 84];
            v[84 + 3] = f32::NAN;
            let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            std::fs::write(
                d.join("00002/PMarray/uncover/000016.npy"),
                npy_bytes("<f4", &[192, 84], &b),
            )
            .unwrap();
        },
        &[
            "00002/PMarray/uncover/000016.npy",
            "element 87 (row 1, column 3) is NaN",
        ],
    );
}

// ---- the six methods on an imported fixture study ------------------------------------------

const SIX: [&str; 6] = [
    "knn",
    "ridge",
    "kernel_ridge",
    "direct",
    "kinematic_const",
    "kinematic_regr",
];

/// Specs in `dir/experiments/slp/quick/` that include the repository's
/// experiments/slp/quick/<method>.toml, on dataset `ds`, every frame, ConvNets for 1 epoch.
fn fixture_specs(dir: &Path, ds: &Path, methods: &[&str], profile: &str) -> Vec<PathBuf> {
    let spec_dir = dir.join("experiments/slp").join(profile);
    std::fs::create_dir_all(&spec_dir).unwrap();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/slp")
        .join(profile);
    methods
        .iter()
        .map(|m| {
            let convnet = matches!(*m, "direct" | "kinematic_const" | "kinematic_regr");
            let mut text = format!(
                "include = [{:?}]\n\n[data]\ndataset = {:?}\ntrain_stride = 1\ntest_stride = 1\n",
                repo.join(format!("{m}.toml")).display().to_string(),
                ds.display().to_string()
            );
            if convnet {
                text.push_str("\n[model]\nmc_passes = 2\n\n[train]\nepochs = 1\nbatch = 4\n");
            }
            let p = spec_dir.join(format!("{m}.toml"));
            std::fs::write(&p, text).unwrap();
            p
        })
        .collect()
}

fn run_specs(specs: &[PathBuf], results: &Path) {
    let o = bedpose()
        .arg("run")
        .args(specs)
        .arg("--results")
        .arg(results)
        .args(["-q", "-j", "2"])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "bedpose run: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn quick_profile_of_the_six_methods_runs_on_the_imported_fixture_and_reports_the_protocol() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = import_fixture(tmp.path(), "slp-64x27", &["--resample", "paper"]);
    let specs = fixture_specs(tmp.path(), &ds, &SIX, "quick");
    let results = tmp.path().join("results");
    run_specs(&specs, &results);
    let out = tmp.path().join("report");
    let o = bedpose()
        .arg("report")
        .args(&specs)
        .arg("--results")
        .arg(&results)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let label = "slp-80-22 v1 (2D errors, slp-lsp14-2d/v1)";
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(
        readme.contains(&format!("| Protocol | {label}")),
        "{readme}"
    );
    let t1 = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(t1.contains(&format!("protocol {label}")), "{t1}");
    // Every method ran (one fold: train 1, 2; test 85, 95), and the paper's columns are empty.
    let csv = std::fs::read_to_string(out.join("table1.csv")).unwrap();
    let mut lines = csv.lines();
    // Split one CSV line, honouring double quotes (method labels hold commas).
    fn cells(line: &str) -> Vec<String> {
        let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        for ch in line.chars() {
            match ch {
                '"' => quoted = !quoted,
                ',' if !quoted => out.push(std::mem::take(&mut cur)),
                c => cur.push(c),
            }
        }
        out.push(cur);
        out
    }
    let head = cells(lines.next().unwrap());
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    for line in lines {
        let cells = cells(line);
        if cells[0].contains("Mean pose") {
            continue;
        }
        assert_eq!(cells[col("Folds run")], "1", "{line}");
        assert_eq!(cells[col("Supine paper")], "", "{line}");
        let v: f64 = cells[col("Supine")].parse().unwrap_or(f64::NAN);
        assert!(v.is_finite() && v > 0.0, "{line}");
    }
    // The stored spec of every unit carries the protocol.
    let records = crate::util::find(&results, |p| {
        p.file_name().is_some_and(|n| {
            n.to_string_lossy().starts_with("fold-") && n.to_string_lossy().ends_with(".json")
        })
    });
    assert_eq!(records.len(), 6, "{records:?}");
    for r in records {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
        assert_eq!(
            v["spec"]["protocol"]["name"],
            "slp-80-22",
            "{}",
            r.display()
        );
        assert_eq!(v["spec"]["protocol"]["dims"], 2);
        assert_eq!(v["test_participants"], serde_json::json!([85, 95]));
    }
}

#[test]
fn the_convnet_runs_on_slps_own_192_by_84_mat() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = import_fixture(tmp.path(), "slp", &[]);
    let specs = fixture_specs(tmp.path(), &ds, &["direct", "knn"], "full");
    let results = tmp.path().join("results");
    run_specs(&specs, &results);
    // A spec without a protocol, or with one whose labels differ, is refused before it runs.
    let bad = tmp.path().join("experiments/bad.toml");
    std::fs::write(
        &bad,
        format!(
            "protocol = \"slp-80-22-3d\"\n[data]\ndataset = {:?}\n[model]\nkind = \"mean_pose\"\n",
            ds.display().to_string()
        ),
    )
    .unwrap();
    let o = bedpose().arg("plan").arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("key `protocol`") && e.contains("3D labels"),
        "{e}"
    );
    std::fs::write(
        &bad,
        format!(
            "[data]\ndataset = {:?}\n[model]\nkind = \"mean_pose\"\n",
            ds.display().to_string()
        ),
    )
    .unwrap();
    let o = bedpose().arg("plan").arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("key `protocol`") && e.contains("slp-lopo"),
        "{e}"
    );
}
