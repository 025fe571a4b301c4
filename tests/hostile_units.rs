//! Hostile trained units and results folders, end to end on the real binary and the `tiny`
//! preset: nothing a unit folder holds is trusted as it lies. One constant-length kinematic
//! ConvNet unit is trained once (1 epoch, `train_stride = 8`); each test copies it and damages
//! one thing. Every command runs under a 2 GiB address-space limit (`ulimit -v`) and a kill
//! timeout, so that a missing bound shows up as an abort, a crash or a hang, and every refusal
//! must be exit 2 naming the file (and the key, where one is at fault).
//!
//! - the record: `model.mc_passes = 10⁹`, a negative count, a fold id that is not its file's, a
//!   sparse 2 GB file, `train.batch = 10⁹` or a 1 × 500,000 showcase image (under `report`);
//! - `const_lengths.json`: a FIFO, a link to `/dev/zero`, NaN lengths, missing;
//! - `weights.npz`: all NaN, truncated, a FIFO;
//! - the unit folder itself a link loop, and `--passes 10⁹`.

use crate::util::{exe, find, simulate_tiny};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

/// The kill timeout of one command; a refusal must come well within it.
const TIMEOUT: Duration = Duration::from_secs(60);
/// How long a refusal may take (the valid unit's estimate takes a few seconds).
const QUICK: Duration = Duration::from_secs(20);

use crate::util::Limited as Outcome;

/// Run `bedpose <args>` in `dir` under `ulimit -v 2097152` (2 GiB) and [`TIMEOUT`].
fn limited(dir: &Path, args: &[&str]) -> Outcome {
    crate::util::bedpose_limited(dir, args, 2_097_152, TIMEOUT, &[("RAYON_NUM_THREADS", "2")])
}

/// Exit 2, quickly, with every needle in the message.
fn assert_refused(o: &Outcome, what: &str, needles: &[&str]) {
    assert_eq!(o.code, Some(2), "{what}: {o}");
    assert!(o.took < QUICK, "{what}: took {:?}\n{o}", o.took);
    for n in needles {
        assert!(o.stderr.contains(n), "{what}: `{n}` in\n{o}");
    }
    assert!(!o.stderr.contains("panicked"), "{what}: {o}");
}

/// The trained unit every test copies: the dataset, the unit folder, a test frame.
struct Trained {
    data: PathBuf,
    unit: PathBuf,
    frame: u32,
}

static TRAINED: OnceLock<Trained> = OnceLock::new();

extern "C" fn remove_trained() {
    if let Some(t) = TRAINED.get() {
        if let Some(root) = t.data.parent() {
            let _ = std::fs::remove_dir_all(root);
        }
    }
}

fn trained() -> &'static Trained {
    TRAINED.get_or_init(|| {
        let root =
            std::env::temp_dir().join(format!("bedpose-hostile-units-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        // SAFETY: registers a plain `extern "C"` function with no arguments.
        assert_eq!(unsafe { libc::atexit(remove_trained) }, 0);
        let data = root.join("data");
        simulate_tiny(&data, &[]);
        let spec = root.join("u.toml");
        std::fs::write(
            &spec,
            format!(
                "name = \"u\"\nseed = 7\n[data]\ndataset = \"{}\"\ntrain_stride = 8\ntest_stride = 8\n\
                 [model]\nkind = \"kinematic\"\nlengths = \"constant\"\nmc_passes = 2\n\
                 [model.pretrain]\nenabled = false\n[folds]\nholdout = [4]\n[train]\nepochs = 1\nbatch = 32\n",
                data.display()
            ),
        )
        .unwrap();
        let out = Command::new(exe())
            .current_dir(&root)
            .args(["run", "-q", "--jobs", "1", "--results"])
            .arg(root.join("results"))
            .arg(&spec)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "training the unit: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let w = find(&root.join("results"), |p| {
            p.file_name().is_some_and(|n| n == "fold-p4.json")
        });
        assert_eq!(w.len(), 1, "one trained unit");
        let unit = w[0].parent().unwrap().to_path_buf();
        for f in ["fold-p4.json", "fold-p4.parquet", "const_lengths.json"] {
            assert!(unit.join(f).is_file(), "{f} in {}", unit.display());
        }
        let table =
            bedpose::results::PredictionTable::read_parquet(&unit.join("fold-p4.parquet"))
                .unwrap();
        Trained {
            data,
            unit,
            frame: table.frame[0],
        }
    })
}

/// A fresh copy of the trained unit in `dir/unit` (its files, no manifest: each test damages
/// one file and the record must be read for what it says, not set aside as unverified).
fn copy_unit(dir: &Path) -> PathBuf {
    let t = trained();
    let unit = dir.join("unit");
    std::fs::create_dir_all(&unit).unwrap();
    for e in std::fs::read_dir(&t.unit).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() && e.file_name() != "unit.json" {
            std::fs::copy(e.path(), unit.join(e.file_name())).unwrap();
        }
    }
    unit
}

/// `bedpose predict` of the trained frame on `unit`, limited.
fn predict(dir: &Path, unit: &Path, extra: &[&str]) -> Outcome {
    let t = trained();
    let frame = t.frame.to_string();
    let mut args = vec![
        "predict",
        "--unit",
        unit.to_str().unwrap(),
        "--dataset",
        t.data.to_str().unwrap(),
        "--participant",
        "4",
        "--frame",
        &frame,
    ];
    args.extend_from_slice(extra);
    limited(dir, &args)
}

/// Edit the unit's record as JSON.
fn edit_record(unit: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let p = unit.join("fold-p4.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

fn mkfifo(p: &Path) {
    let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
}

#[test]
fn the_untouched_unit_predicts_under_the_limits() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    let o = predict(d.path(), &unit, &[]);
    assert_eq!(o.code, Some(0), "{o}");
    let v: serde_json::Value = serde_json::from_str(&o.stdout).expect("JSON");
    assert_eq!(v["mc_passes"], 2);
}

#[test]
fn a_record_out_of_the_spec_bounds_is_refused_naming_the_key() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    edit_record(&unit, |v| {
        v["spec"]["model"]["mc_passes"] = 1_000_000_000u64.into()
    });
    let o = predict(d.path(), &unit, &[]);
    assert_refused(
        &o,
        "mc_passes = 10⁹",
        &[
            "fold-p4.json",
            "key `spec.model.mc_passes`",
            "MAX_MC_PASSES",
        ],
    );
    // A negative count is no count at all.
    edit_record(&unit, |v| v["spec"]["model"]["mc_passes"] = (-1).into());
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "mc_passes = -1", &["fold-p4.json", "key `spec.model`"]);
    // Asked for on the command line: the same bound.
    let unit = copy_unit(&d.path().join("fresh"));
    let o = predict(d.path(), &unit, &["--passes", "1000000000"]);
    assert_refused(&o, "--passes 10⁹", &["--passes", "MAX_MC_PASSES"]);
}

#[test]
fn a_record_of_another_fold_or_of_gigabytes_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    edit_record(&unit, |v| v["fold_id"] = "p9".into());
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "fold id", &["fold-p4.json", "key `fold_id`", "p9"]);
    // A sparse file of 2 GB that starts with spaces: refused by its size, before reading.
    let rec = unit.join("fold-p4.json");
    std::fs::write(&rec, b"      ").unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&rec)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "2 GB record", &["fold-p4.json", "MAX_RECORD_BYTES"]);
}

#[test]
fn const_lengths_that_are_no_regular_file_are_refused_at_once() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    let f = unit.join("const_lengths.json");
    std::fs::remove_file(&f).unwrap();
    mkfifo(&f);
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "FIFO", &["const_lengths.json", "not a regular file"]);
    std::fs::remove_file(&f).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &f).unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(
        &o,
        "/dev/zero",
        &["const_lengths.json", "not a regular file"],
    );
    std::fs::remove_file(&f).unwrap();
    let nan = format!("[{}]", vec!["NaN"; 17].join(","));
    std::fs::write(&f, nan).unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "NaN lengths", &["const_lengths.json"]);
    std::fs::write(&f, "[0.1, 0.2]").unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(
        &o,
        "2 lengths",
        &["const_lengths.json", "expected 17 lengths"],
    );
    // A constant-length unit without its lengths would silently use the regressed ones.
    std::fs::remove_file(&f).unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "missing", &["const_lengths.json"]);
}

#[test]
fn bad_weights_are_input_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    let w = unit.join("weights.npz");
    // Every array NaN, same names and shapes.
    let names: Vec<String> = {
        let mut r = ndarray_npy::NpzReader::new(std::fs::File::open(&w).unwrap()).unwrap();
        r.names().unwrap()
    };
    let arrays: Vec<(String, ndarray::ArrayD<f32>)> = {
        let mut r = ndarray_npy::NpzReader::new(std::fs::File::open(&w).unwrap()).unwrap();
        names
            .iter()
            .map(|n| {
                let a: ndarray::ArrayD<f32> = r.by_name(n).unwrap();
                (n.trim_end_matches(".npy").to_string(), a.mapv(|_| f32::NAN))
            })
            .collect()
    };
    let bytes = std::fs::read(&w).unwrap();
    {
        let mut z = ndarray_npy::NpzWriter::new(std::fs::File::create(&w).unwrap());
        for (n, a) in &arrays {
            z.add_array(n.as_str(), a).unwrap();
        }
        z.finish().unwrap();
    }
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "NaN weights", &["weights.npz"]);
    // Truncated.
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "truncated weights", &["weights.npz"]);
    // A FIFO.
    std::fs::remove_file(&w).unwrap();
    mkfifo(&w);
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "FIFO weights", &["weights.npz", "not a regular file"]);
}

#[test]
fn a_unit_folder_that_is_a_link_loop_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let unit = d.path().join("loop");
    std::os::unix::fs::symlink(&unit, &unit).unwrap();
    let o = predict(d.path(), &unit, &[]);
    assert_refused(&o, "link loop", &["loop"]);
    // A results folder with a link to itself is scanned once.
    let res = d.path().join("res");
    let unit = copy_unit(&res);
    std::os::unix::fs::symlink(&res, res.join("again")).unwrap();
    std::os::unix::fs::symlink(&res, unit.join("above")).unwrap();
    let o = limited(
        d.path(),
        &["report", "res", "--out", "rep", "--results", "res"],
    );
    assert_eq!(o.code, Some(0), "{o}");
    assert!(o.stdout.contains("from 1 fold(s)"), "{o}");
}

#[test]
fn report_refuses_a_showcase_beyond_the_mat_bounds_naming_the_record() {
    let d = tempfile::tempdir().unwrap();
    let unit = copy_unit(d.path());
    edit_record(&unit, |v| {
        let s = &mut v["showcase"][0];
        s["rows"] = 1.into();
        s["cols"] = 500_000.into();
        s["pressure"] = serde_json::Value::Array(vec![0.into(); 500_000]);
    });
    let o = limited(
        d.path(),
        &["report", "unit", "--out", "rep", "--results", "unit"],
    );
    assert_refused(
        &o,
        "1 × 500,000 showcase",
        &[
            "fold-p4.json",
            "key `showcase[0].cols`",
            "MAX_PADDED_TAXELS",
        ],
    );
    // A record whose stored spec asks for what no spec may.
    let unit = copy_unit(&d.path().join("b"));
    edit_record(&unit, |v| {
        v["spec"]["train"]["batch"] = 1_000_000_000u64.into()
    });
    let o = limited(
        d.path(),
        &["report", "b/unit", "--out", "rep2", "--results", "b"],
    );
    assert_refused(
        &o,
        "train.batch = 10⁹",
        &["fold-p4.json", "key `spec.train.batch`", "MAX_TRAIN_BATCH"],
    );
}
