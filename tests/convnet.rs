//! End-to-end: the Direct and Kinematic ConvNets through the real binary on the `tiny` preset
//! (1 epoch, few MC passes): the stored MC-dropout mean and uncertainty against the stored MC
//! samples, `bedpose predict` on one frame of the trained unit against the unit's stored
//! prediction, and a training killed after an epoch and resumed to the same bytes.

use crate::util::{bedpose, exe, find, simulate_tiny, start_paused};
use bedpose::results::{PredictionTable, UnitRecord};
use std::path::{Path, PathBuf};

/// Per joint of one frame's MC samples (V × J × 3, mm): the mean and the norm of the per-axis
/// population std, recomputed here.
fn mc_mean_and_std(samples: &[Vec<[f32; 3]>], j: usize) -> ([f64; 3], f64) {
    let v = samples.len() as f64;
    let mut mean = [0.0; 3];
    let mut var = 0.0;
    for a in 0..3 {
        mean[a] = samples.iter().map(|s| s[j][a] as f64).sum::<f64>() / v;
        var += samples
            .iter()
            .map(|s| (s[j][a] as f64 - mean[a]).powi(2))
            .sum::<f64>()
            / v;
    }
    (mean, var.sqrt())
}

/// The row index of (participant, frame, joint) in a fold's table.
fn row_of(t: &PredictionTable, participant: u32, frame: u32, joint: usize) -> usize {
    (0..t.len())
        .find(|&r| {
            t.participant[r] == participant
                && t.frame[r] == frame
                && t.joint_index[r] as usize == joint
        })
        .unwrap_or_else(|| {
            panic!("no row for participant {participant} frame {frame} joint {joint}")
        })
}

fn predict_json(unit: &Path, data: &Path, frame: u32, extra: &[&str]) -> serde_json::Value {
    let out = bedpose()
        .args(["predict", "--unit"])
        .arg(unit)
        .args(["--dataset"])
        .arg(data)
        .args(["--participant", "4", "--frame", &frame.to_string()])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "predict failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

fn xyz(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().expect("[x, y, z]");
    [0, 1, 2].map(|k| a[k].as_f64().unwrap())
}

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
        assert!(
            find(&dir, |p| p.file_name().is_some_and(|n| n == "fold-p4.json")).len() == 1,
            "{name}: one fold record"
        );
        let pq = find(&dir, |p| p.extension().is_some_and(|e| e == "parquet"));
        assert!(!pq.is_empty(), "{name}: no predictions under {}", dir.display());
        let w = find(&dir, |p| p.file_name().is_some_and(|n| n == "weights.npz"));
        assert_eq!(w.len(), 1, "{name}: trained weights stored once");
        let unit = w[0].parent().unwrap().to_path_buf();
        let table = PredictionTable::read_parquet(&pq[0]).unwrap();
        let record = UnitRecord::read(&unit.join("fold-p4.json")).unwrap();
        // The stored uncertainty is the MC samples' own: recompute the mean and the std norm of
        // every showcase frame from its samples (f32, mm) and compare with its stored rows.
        let mut checked = 0;
        for sc in &record.showcase {
            let Some(mc) = &sc.mc else { continue };
            assert_eq!(mc.samples_mm.len(), 3, "{name}: one sample per MC pass");
            for j in 0..10 {
                let (m, sd) = mc_mean_and_std(&mc.samples_mm, j);
                let r = row_of(&table, sc.participant, sc.frame, j);
                let std = table.std_mm[r].expect("a ConvNet stores its MC std");
                assert!((std - sd).abs() < 1e-3, "{name}: frame {} joint {j}: stored std {std} mm, from the samples {sd} mm", sc.frame);
                for a in 0..3 {
                    assert!((table.pred_mm[r][a] - m[a]).abs() < 1e-3, "{name}: frame {} joint {j}: stored mean {:?}, from the samples {m:?}", sc.frame, table.pred_mm[r]);
                    assert_eq!(sc.pred_mm[j][a] as f64, table.pred_mm[r][a]);
                }
            }
            checked += 1;
        }
        assert!(checked >= 1, "{name}: no showcase frame with MC samples");
        // `predict` masks its MC passes with the `mc/0` stream of the unit's seed: the fold's
        // first test frame (test index 0) drew the same masks, so with the unit's own passes it
        // gives that frame's stored prediction (other frames drew `mc/<index>`: by design not
        // the same numbers).
        let f0 = table.frame[0];
        let v = predict_json(&unit, &data, f0, &[]);
        assert_eq!(v["mc_passes"], 3, "{name}: the unit's own passes by default");
        assert_eq!(v["seed"], 7);
        for j in 0..10 {
            let r = row_of(&table, 4, f0, j);
            let (p, g) = (xyz(&v["pred_mm"][j]), xyz(&v["gt_mm"][j]));
            for a in 0..3 {
                assert!((p[a] - table.pred_mm[r][a]).abs() <= 1e-4, "{name}: joint {j}: predict {p:?} mm, stored {:?} mm", table.pred_mm[r]);
                assert!((g[a] - table.gt_mm[r][a]).abs() <= 1e-3, "{name}: joint {j}: truth {g:?} vs {:?}", table.gt_mm[r]);
            }
            let s = v["std_mm"][j].as_f64().unwrap();
            assert!((s - table.std_mm[r].unwrap()).abs() <= 1e-4, "{name}: joint {j}: std {s} vs {:?}", table.std_mm[r]);
            let e = v["error_mm"][j].as_f64().unwrap();
            assert!((e - table.error_mm[r]).abs() <= 1e-3, "{name}: joint {j}: error {e} vs {}", table.error_mm[r]);
        }
        // More passes are more samples: another estimate, reported as such.
        let v4 = predict_json(&unit, &data, f0, &["--passes", "4"]);
        assert_eq!(v4["mc_passes"], 4);
        assert_ne!(v4["pred_mm"], v["pred_mm"], "{name}: 4 passes give another mean than 3");
        if name == "e2e_kin" {
            assert_eq!(v["extra_joint_names"].as_array().unwrap().len(), 8);
            assert_eq!(v["extra_pred_mm"].as_array().unwrap().len(), 8);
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

/// `bench backend`: flex against itself prints both networks' rows, every difference 0 and
/// within tolerance (exit 0); a backend this binary was built without, or a zero count, is an
/// input error (exit 2) that names the flag.
#[test]
fn bench_backend_compares_and_refuses_what_it_cannot_run() {
    let out = bedpose()
        .args([
            "bench",
            "backend",
            "--backend",
            "flex",
            "--batch",
            "0",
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
    for net in ["direct", "kinematic_regr"] {
        let row = s
            .lines()
            .find(|l| l.starts_with(net))
            .unwrap_or_else(|| panic!("no {net} row in:\n{s}"));
        assert!(row.contains("0.00e0") && row.ends_with("yes"), "{row}");
    }
    let cuda = bedpose()
        .args(["bench", "backend", "--backend", "cuda"])
        .output()
        .unwrap();
    assert_eq!(cuda.status.code(), Some(2));
    let err = String::from_utf8_lossy(&cuda.stderr);
    assert!(
        err.contains("--backend cuda") && err.contains("--features cuda"),
        "{err}"
    );
    bedpose()
        .args(["bench", "backend", "--backend", "flex", "--passes", "0"])
        .assert()
        .code(2);
}

/// A Direct ConvNet unit killed (SIGKILL) right after its first epoch's checkpoint, at the
/// `epoch1` pause point of `bedpose::core::test_hooks`, then rerun without it: it resumes from
/// the checkpoint (the resumed record's first epoch is the checkpoint's own) and writes the
/// same prediction table and weights, byte for byte, as a run that was never interrupted.
#[test]
fn a_training_killed_after_an_epoch_resumes_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dir.join("data");
    simulate_tiny(&data, &[]);
    std::fs::write(
        dir.join("k.toml"),
        format!(
            "name = \"k\"\nseed = 7\n[data]\ndataset = \"{}\"\ntrain_stride = 2\ntest_stride = 4\n[model]\nkind = \"direct\"\nmc_passes = 2\n[folds]\nholdout = [4]\n[train]\nepochs = 2\nbatch = 16\ncheckpoint_every = 1\n",
            data.display()
        ),
    )
    .unwrap();
    let run = |results: &str| {
        let out = bedpose()
            .current_dir(dir)
            .env_remove("BEDPOSE_TEST_PAUSE_AT")
            .args(["run", "-q", "--jobs", "1", "--results", results, "k.toml"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run("ref");
    let mut cmd = std::process::Command::new(exe());
    cmd.current_dir(dir)
        .args(["run", "-q", "--jobs", "1", "--results", "res", "k.toml"]);
    let mut child = start_paused(cmd, "epoch1", &dir.join("paused"), 300);
    child.0.kill().unwrap();
    child.0.wait().unwrap();
    let ckpt = find(&dir.join("res"), |p| {
        p.file_name().is_some_and(|n| n == "checkpoint.json")
    });
    assert_eq!(
        ckpt.len(),
        1,
        "one checkpoint in the killed unit's work folder: {ckpt:?}"
    );
    assert!(
        ckpt[0].to_string_lossy().contains(".partial/"),
        "{}",
        ckpt[0].display()
    );
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ckpt[0]).unwrap()).unwrap();
    assert_eq!(
        (state["epoch"].as_u64(), state["batch"].as_u64()),
        (Some(1), Some(0))
    );
    assert!(
        find(&dir.join("res"), |p| p
            .extension()
            .is_some_and(|e| e == "parquet"))
        .is_empty(),
        "nothing published by the killed run"
    );
    run("res");
    // The unit's own files (results/_trained/ keeps a shared copy of the weights).
    let file = |root: &str, name: &str| -> PathBuf {
        let f = find(&dir.join(root).join("k"), |p| {
            p.file_name().is_some_and(|n| n == name)
        });
        assert_eq!(f.len(), 1, "{root}: {name}: {f:?}");
        f[0].clone()
    };
    for name in ["fold-p4.parquet", "weights.npz"] {
        assert!(
            std::fs::read(file("res", name)).unwrap() == std::fs::read(file("ref", name)).unwrap(),
            "{name}: the resumed run differs from the uninterrupted one"
        );
    }
    let rec = UnitRecord::read(&file("res", "fold-p4.json")).unwrap();
    assert_eq!(rec.loss_curve.len(), 2);
    // The first epoch comes from the checkpoint, not from training again: its wall time is the
    // killed run's own.
    let saved = &state["loss_curve"][0];
    let (got, want) = (
        rec.loss_curve[0].seconds,
        saved["seconds"].as_f64().unwrap(),
    );
    assert!(
        (got - want).abs() <= 1e-12 * want,
        "epoch 1 took {got} s in the resumed record, {want} s in the checkpoint"
    );
    assert_eq!(rec.loss_curve[0].epoch, 1);
    let loss = saved["train_loss"].as_f64().unwrap();
    assert!((rec.loss_curve[0].train_loss - loss).abs() <= 1e-12 * loss.abs());
}

/// V (`mc_passes`) is an evaluation setting: the points of a V sweep train one network per fold
/// and evaluate it V ways. Run with two jobs, so that both points start together: the shared
/// training's lock makes one wait for the other's weights. A V = 3 unit run alone (its own
/// results folder, so it trains) gives the same prediction table byte for byte.
#[test]
fn an_mc_passes_sweep_trains_once_and_changes_no_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dir.join("data");
    simulate_tiny(&data, &[]);
    let spec = |sweep: &str| {
        format!(
            "name = \"v\"\nseed = 7\n[data]\ndataset = \"{}\"\ntrain_stride = 4\ntest_stride = 4\n[model]\nkind = \"direct\"\nmc_passes = 3\n[folds]\nholdout = [4]\n[train]\nepochs = 1\nbatch = 16\n{sweep}",
            data.display()
        )
    };
    std::fs::write(
        dir.join("sweep.toml"),
        spec("[sweep]\n\"model.mc_passes\" = [2, 3]\n"),
    )
    .unwrap();
    std::fs::write(dir.join("alone.toml"), spec("")).unwrap();
    let mut logs = Vec::new();
    for (results, file) in [("res", "sweep.toml"), ("alone", "alone.toml")] {
        let out = bedpose()
            .current_dir(dir)
            .args(["run", "--jobs", "2", "--results", results, file])
            .output()
            .unwrap();
        let log = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "{log}");
        logs.push(log);
    }
    let records = find(&dir.join("res/v"), |p| {
        p.extension().is_some_and(|e| e == "json")
            && p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("fold-"))
    });
    assert_eq!(records.len(), 2, "{records:?}");
    let count = |log: &str, what: &str| log.lines().filter(|l| l.contains(what)).count();
    let shared = bedpose::models::convnet::train::SHARED_WEIGHTS_PHASE;
    assert_eq!(
        (count(&logs[0], "epoch 1/1"), count(&logs[0], shared)),
        (1, 1),
        "one point trains, the other uses its weights:\n{}",
        logs[0]
    );
    assert_eq!(count(&logs[1], shared), 0, "alone, it trains: {}", logs[1]);
    let trained = std::fs::read_dir(dir.join("res/_trained"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().is_dir())
        .count();
    assert_eq!(trained, 1, "one shared training for the one fold");
    let weights = find(&dir.join("res/v"), |p| {
        p.file_name().is_some_and(|n| n == "weights.npz")
    });
    assert_eq!(weights.len(), 2);
    assert_eq!(
        crate::util::sha256_file(&weights[0]),
        crate::util::sha256_file(&weights[1])
    );
    let table = |root: &Path, v: u64| -> String {
        let rec = find(root, |p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("fold-"))
                && p.extension().is_some_and(|e| e == "json")
        })
        .into_iter()
        .find(|r| UnitRecord::read(r).unwrap().info["mc_passes"] == v)
        .unwrap();
        crate::util::sha256_file(&rec.with_extension("parquet"))
    };
    assert_eq!(
        table(&dir.join("res/v"), 3),
        table(&dir.join("alone/v"), 3),
        "V = 3 from shared weights equals V = 3 trained alone"
    );
    assert_ne!(table(&dir.join("res/v"), 2), table(&dir.join("res/v"), 3));
}
