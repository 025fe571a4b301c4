//! End-to-end tests of `bedpose import-slp` on the fixtures of tests/fixtures/slp/ (written by
//! tests/fixtures/slp/make_fixtures.py with numpy and scipy, the MAT files of subjects 2 and 95
//! compressed): the round trip in 2D, in 3D and resampled to the paper's mat, against what the
//! generator computed independently; each broken input → exit 2 naming the file and the fault,
//! nothing written; hostile files under a memory and time limit.

use crate::util::{bedpose, exe};
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::NpzReader;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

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
    assert_eq!(mat["pitch_m"].as_float(), Some(0.01));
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
                * 0.01
                * 0.01;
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
        // 3.39 cm in from the side, 4.48 cm in from the head end, pad 10 at 2.86 cm).
        let ma = npz::<f32>(&native.join(format!("p{sid}.npz")), "markers");
        let mb = npz::<f32>(&paper.join(format!("p{sid}.npz")), "markers");
        let u = |x: f32| x as f64 - 10.0 * 0.01; // native: x = u − 0.5 cm + pad
        let x_paper = |xa: f32| (u(xa) + 0.005 - 0.0339) + 10.0 * 0.0286 - 0.5 * 0.0286;
        close(
            mb[[0, 0, 0]] as f64,
            x_paper(ma[[0, 0, 0]]),
            1e-4,
            "marker x",
        );
    }
}

// ---- broken inputs ----------------------------------------------------------------------

/// A copy of the fixture tree (without the 3D joints) in `dir/src`.
fn copy_fixture(dir: &Path) -> PathBuf {
    fn cp(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap().flatten() {
            let t = to.join(e.file_name());
            if e.path().is_dir() {
                cp(&e.path(), &t);
            } else {
                std::fs::copy(e.path(), t).unwrap();
            }
        }
    }
    let src = dir.join("src");
    cp(&fixtures().join("danaLab"), &src.join("danaLab"));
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
        &["00001/align_PTr_RGB.npy", "not a homography onto the mat"],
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
    let log = out.with_extension("stderr.txt");
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v {MEMORY_LIMIT_KIB} && exec \"$0\" \"$@\""
        ))
        .arg(exe())
        .arg("import-slp")
        .arg(src)
        .arg("--out")
        .arg(out)
        .env("MALLOC_ARENA_MAX", "2")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(&log).unwrap())
        .spawn()
        .expect("spawn sh");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIME_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{}: still running after {TIME_LIMIT:?} (a hang)",
                src.display()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    (
        status.code(),
        std::fs::read_to_string(&log).unwrap_or_default(),
    )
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
