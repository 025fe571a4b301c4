//! End-to-end tests of `bedpose simulate` and `bedpose inspect` on the `tiny` preset.

use crate::util::{bedpose, simulate_tiny as simulate};
use bedpose::core::reference;
use predicates::prelude::*;

#[test]
fn simulate_tiny_writes_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny");
    simulate(&out, &[]);
    let text = std::fs::read_to_string(out.join("manifest.toml")).unwrap();
    let m: toml::Table = toml::from_str(&text).unwrap();
    let parts = m["participants"].as_array().unwrap();
    assert_eq!(parts.len(), 5);
    for p in parts {
        let id = p["id"].as_integer().unwrap();
        assert!(p["frames"].as_integer().unwrap() > 20);
        assert!(out.join(format!("p{id}.npz")).is_file());
    }
    let ds = bedpose::data::Dataset::load(&out).unwrap();
    assert_eq!(ds.participants.len(), 5);
    assert!(ds
        .participants
        .iter()
        .all(|p| p.pressure.shape()[1..] == [64, 27]));
    // No temporary folder is left beside the dataset.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
    // A second run refuses to overwrite without --force, with exit 2.
    bedpose()
        .args(["simulate", "--preset", "tiny", "--quiet", "--out"])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--force"));
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    simulate(&a, &[]);
    simulate(&b, &[]);
    simulate(&c, &["--seed", "11"]);
    for f in ["manifest.toml", "p2.npz", "p4.npz", "p6.npz"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between equal seeds"
        );
    }
    assert_ne!(
        std::fs::read(a.join("p4.npz")).unwrap(),
        std::fs::read(c.join("p4.npz")).unwrap()
    );
}

#[test]
fn numpy_reads_the_files() {
    if !reference::available("numpy_reads_the_files", &["numpy"]) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny");
    simulate(&out, &[]);
    let ds = bedpose::data::Dataset::load(&out).unwrap();
    let p = &ds.participants[0];
    let script = "import sys, numpy as np\nz = np.load(sys.argv[1])\nprint(z['pressure'].dtype, z['pressure'].shape, z['markers'].shape, z['posture'].dtype, float(z['pressure'].sum()), float(z['markers'][3, 4, 1]))";
    let npz = out.join(format!("p{}.npz", p.id));
    let text = reference::run(script, &[npz.to_str().unwrap()]);
    let n = p.n_frames();
    assert!(
        text.starts_with(&format!("float32 ({n}, 64, 27) ({n}, 10, 3) uint8 ")),
        "{text}"
    );
    let vals: Vec<f64> = text
        .split_whitespace()
        .rev()
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    let sum: f64 = p.pressure.iter().map(|v| *v as f64).sum();
    assert!((vals[1] - sum).abs() < 1e-3 * sum.max(1.0), "{text}");
    assert!(
        (vals[0] - p.markers[[3, 4, 1]] as f64).abs() < 1e-6,
        "{text}"
    );
}

#[test]
fn inspect_prints_a_summary_and_draws_a_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny");
    simulate(&out, &[]);
    bedpose()
        .arg("inspect")
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("5 participants"))
        .stdout(predicate::str::contains("supine_arm_sweep_right"))
        .stdout(predicate::str::contains("leg_air"))
        .stdout(predicate::str::contains("supine F/W"));
    let png = dir.path().join("f.png");
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "4:3", "--png"])
        .arg(&png)
        .assert()
        .success()
        .stdout(predicate::str::contains("Right Elbow"));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 2000);
}

/// `inspect --diagnostics` on the tiny study: the table on stdout and the same numbers as JSON.
#[test]
fn inspect_diagnostics_print_and_write_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny");
    simulate(&out, &[]);
    let json = dir.path().join("d.json");
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--diagnostics", "--stride", "1", "--json"])
        .arg(&json)
        .assert()
        .success()
        .stdout(predicate::str::contains(
            "Oracle nearest other-participant pose",
        ))
        .stdout(predicate::str::contains("| sacrum |"));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let nn = v["oracle_nn_mm"].as_f64().unwrap();
    let mp = v["mean_pose_mm"].as_f64().unwrap();
    assert!(nn > 0.0 && mp > nn, "oracle {nn} mm, mean pose {mp} mm");
    assert_eq!(v["participants"].as_array().unwrap().len(), 5);
    assert_eq!(v["regions"].as_array().unwrap().len(), 5);
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--diagnostics", "--frame", "4:3"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--diagnostics and --frame"));
}

#[test]
fn bad_arguments_exit_2_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    bedpose()
        .args(["simulate", "--preset", "tinny", "--out"])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("did you mean `tiny`"));
    bedpose()
        .args([
            "simulate",
            "--preset",
            "tiny",
            "--set",
            "sensor.noize_sd=1",
            "--out",
        ])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("sensor.noize_sd"));
    bedpose()
        .args([
            "simulate",
            "--preset",
            "tiny",
            "--set",
            "mat.rows=0",
            "--out",
        ])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("mat.rows"));
    bedpose()
        .args(["inspect"])
        .arg(dir.path().join("missing"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("manifest.toml"));
    simulate(&out, &[]);
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "99:0", "--png"])
        .arg(dir.path().join("a.png"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("participant 99"));
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "4:100000"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("frames"));
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "nonsense"])
        .assert()
        .code(2);
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "4:0", "--png"])
        .arg(dir.path().join("a.jpg"))
        .assert()
        .code(2);
    // A corrupted file is named with its array.
    std::fs::write(out.join("p3.npz"), b"not a zip").unwrap();
    bedpose()
        .arg("inspect")
        .arg(&out)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("p3.npz"));
}

#[test]
fn config_file_and_set_override_the_preset() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("s.toml");
    std::fs::write(&cfg, "[simulate]\npreset = \"tiny\"\nseed = 4\n[simulate.participants]\nn_cv = 1\nn_female = 0\n").unwrap();
    let out = dir.path().join("d");
    bedpose()
        .args([
            "simulate",
            "--quiet",
            "--set",
            "sensor.noise_sd=0",
            "--set",
            "motion.arm_sweep_frames=1",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let ds = bedpose::data::Dataset::load(&out).unwrap();
    assert_eq!(ds.participants.len(), 3);
    assert_eq!(ds.manifest.seed, Some(4));
    assert_eq!(
        ds.manifest.params["sensor"]["noise_sd"].as_float(),
        Some(0.0)
    );
    assert!(ds.manifest.participants.iter().all(|p| p.sex == "M"));
    let svg = dir.path().join("f.svg");
    bedpose()
        .arg("inspect")
        .arg(&out)
        .args(["--frame", "2:0", "--png"])
        .arg(&svg)
        .assert()
        .success();
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
}

/// The simulator's output does not depend on its thread count: the `tiny` study simulated on one
/// rayon thread and on two gives the same bytes in every file.
#[test]
fn simulate_is_the_same_on_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.path().join(format!("t{threads}"));
        bedpose()
            .env("RAYON_NUM_THREADS", threads)
            .args(["simulate", "--preset", "tiny", "--quiet", "--out"])
            .arg(&out)
            .assert()
            .success();
        files.push(out);
    }
    let names = crate::util::entries_under(&files[0]);
    assert_eq!(names, crate::util::entries_under(&files[1]));
    assert!(
        names.iter().filter(|n| n.ends_with(".npz")).count() == 5,
        "{names:?}"
    );
    for n in &names {
        assert!(
            std::fs::read(files[0].join(n)).unwrap() == std::fs::read(files[1].join(n)).unwrap(),
            "{n} differs between RAYON_NUM_THREADS=1 and =2"
        );
    }
}
