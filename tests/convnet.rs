//! End-to-end: the Direct and Kinematic ConvNets through the real binary on the `tiny` preset
//! (1 epoch, few MC passes), then `bedpose predict` on one frame of the trained unit.

use crate::util::{bedpose, find, simulate_tiny};
use std::path::{Path, PathBuf};

fn run_spec(tmp: &Path, data: &Path, name: &str, model: &str) -> PathBuf {
    let spec = tmp.join(format!("{name}.toml"));
    let text = format!(
        "name = \"{name}\"\nseed = 7\n[data]\ndataset = \"{}\"\n[model]\n{model}\n[folds]\nscheme = \"loso\"\nholdout = [4]\n[train]\nepochs = 1\nbatch = 64\nlr = 1e-3\n",
        data.display()
    );
    std::fs::write(&spec, text).unwrap();
    let results = tmp.join("results");
    bedpose()
        .current_dir(tmp)
        .args(["run", "-q", "--jobs", "1", "--results"])
        .arg(&results)
        .arg(&spec)
        .assert()
        .success();
    results.join(name)
}

#[test]
fn direct_and_kinematic_train_predict_and_serve_a_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    simulate_tiny(&data, &[]);

    for (name, model) in [
        ("e2e_direct", "kind = \"direct\"\nmc_passes = 3"),
        ("e2e_kin", "kind = \"kinematic\"\nlengths = \"constant\"\nmc_passes = 3\n[model.pretrain]\nepochs = 1"),
    ] {
        let dir = run_spec(tmp.path(), &data, name, model);
        let pq = find(&dir, |p| p.extension().is_some_and(|e| e == "parquet"));
        assert!(!pq.is_empty(), "{name}: no predictions under {}", dir.display());
        let w = find(&dir, |p| p.file_name().is_some_and(|n| n == "weights.npz"));
        assert_eq!(w.len(), 1, "{name}: trained weights stored once");
        let unit = w[0].parent().unwrap().to_path_buf();
        let out = bedpose().args(["predict", "--unit"]).arg(&unit).args(["--dataset"]).arg(&data).args(["--participant", "4", "--frame", "0", "--passes", "4"]).output().unwrap();
        assert!(out.status.success(), "{name}: predict failed: {}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
        let pred = v["pred_mm"].as_array().expect("pred_mm");
        assert_eq!(pred.len(), 10);
        assert!(v["std_mm"].as_array().unwrap().iter().all(|s| s.as_f64().unwrap() >= 0.0));
        if name == "e2e_kin" {
            assert_eq!(v["extra_joint_names"].as_array().unwrap().len(), 8);
        }
    }
    // A bad option fails fast with exit code 2.
    let spec = tmp.path().join("bad.toml");
    std::fs::write(&spec, format!("name = \"bad\"\n[data]\ndataset = \"{}\"\n[model]\nkind = \"kinematic\"\nlengths = \"sometimes\"\n", data.display())).unwrap();
    bedpose()
        .current_dir(tmp.path())
        .args(["run", "-q", "--results"])
        .arg(tmp.path().join("results"))
        .arg(&spec)
        .assert()
        .code(2);
}

/// `bench convnet --profile` prints every piece of the step split (tiny batch, no PyTorch: a
/// smoke test of the command, not a timing); bad counts are input errors (exit 2).
#[test]
fn bench_convnet_profile_prints_every_piece() {
    let out = bedpose()
        .args([
            "bench",
            "convnet",
            "--profile",
            "--no-torch",
            "--batch",
            "2",
            "--steps",
            "1",
            "--mc-reps",
            "1",
            "--passes",
            "2",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    for piece in [
        "step: forward + loss",
        "step: backward",
        "step: adam update",
        "dropout masks",
        "conv1 7x7/2 3->64 fwd",
        "conv4 3x3 128->128 bwd",
        "maxpool 3x3/2 bwd",
        "relu+dropout (conv1 out) fwd",
        "linear 22400->30 bwd",
    ] {
        assert!(s.contains(piece), "missing {piece:?} in:\n{s}");
    }
    bedpose()
        .args(["bench", "convnet", "--steps", "0", "--no-torch"])
        .assert()
        .code(2);
}
