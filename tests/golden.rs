//! Golden snapshots: the sha256 of what the code writes today, pinned. They do not say the output
//! is right, only that it has not changed: the simulated `tiny` study, and one fold (held-out
//! participant 4) of every model kind trained on it with small settings (seed 7; ConvNets 2
//! epochs, batch 16, 3 MC-dropout passes, a 1-epoch kinematic pretrain). A change of any of these
//! bytes fails with the message below; when the change is intended, bump the simulator's
//! generator version (`bedpose::sim::GENERATOR_VERSION`) or `bedpose::runner::RESULTS_EPOCH`, so
//! that stored results are not mixed with new ones, and update the pinned hashes.
//!
//! The pinned values: the tiny study and the baselines' folds are those of the reference run of
//! these specs before this crate's layering refactor, which gave the same bytes after it; the
//! ConvNets' folds changed once since, on purpose, when their trunk moved to the CPU kernels
//! with counter-based dropout masks (results epoch 2).

use crate::util::{bedpose, find, sha256_file, simulate_tiny};

const CHANGED: &str = "golden snapshot changed: if this change of output is intended, bump the simulator's generator version or runner::RESULTS_EPOCH and update the pinned hashes";

/// `bedpose simulate --preset tiny`: every file's sha256 (the manifest holds each NPZ's too).
const TINY_STUDY: [(&str, &str); 6] = [
    (
        "manifest.toml",
        "7b8574f6f950935490cdcda40a29ffaa4e773484bcfbdeb593d79cfca785fcc5",
    ),
    (
        "p2.npz",
        "50ee4503432ebce2ceae30cdf37e8ac5e9aca3cee65fb37e7dd198e394d86a45",
    ),
    (
        "p3.npz",
        "5978ffee7c7700a595ccc2f375f01c3e71b1fe3b851e3575e460067fe0c34d73",
    ),
    (
        "p4.npz",
        "eff0065ff4cd2466416c9d9c824a8ee5500b879b93e4af53e666806245476442",
    ),
    (
        "p5.npz",
        "6102c3af1e12c8a9804f45033e21fddc6d7acd8c1582171965fa5782e53a14da",
    ),
    (
        "p6.npz",
        "b4a444738d1268e16c57759998fe8c7c7e35c4f5fb63a5c1e52c764f5da93315",
    ),
];

/// (spec name, `[model]` table, sha256 of `fold-p4.parquet`).
const FOLD_P4: [(&str, &str, &str); 7] = [
    (
        "mean_pose",
        "kind = \"mean_pose\"",
        "55254dd6559ee1f01e7bf14fbc1cdafff098ca1f85852aa90025024b2636f665",
    ),
    (
        "knn",
        "kind = \"knn\"",
        "7e006ff7fd0ce9c32ea244843162bfae8ec43066feebde6caa03fee1cf51fc15",
    ),
    (
        "ridge",
        "kind = \"ridge\"",
        "679f8389f67a0249322a13a9951fa682f42760357bb7e9654f0a4fe2e2ff7dfb",
    ),
    (
        "kernel_ridge",
        "kind = \"kernel_ridge\"",
        "68a4fd72fe25a8345833d91ba61cc9057b798ed0ee4d02c856b41441d7e0919d",
    ),
    (
        "direct",
        "kind = \"direct\"\nmc_passes = 3",
        "c180a38cec2a6c5c6eac235ba9daa1b5f9dc06d7b664f0fc99e1777f7b0c63b5",
    ),
    (
        "kin_const",
        "kind = \"kinematic\"\nlengths = \"constant\"\nmc_passes = 3\n[model.pretrain]\nepochs = 1",
        "5072063d6db0fc0e697cc604652dd12a81711ba7fbe0ce137c4e87aff945e4f0",
    ),
    (
        "kin_regr",
        "kind = \"kinematic\"\nlengths = \"regressed\"\nmc_passes = 3\n[model.pretrain]\nepochs = 1",
        "61eabb783bc14d8eabf54366a88a5bf2d84a572eba1f1b48e2b1ebc7f329f802",
    ),
];

/// Fails with [`CHANGED`] and every differing file.
fn assert_unchanged(what: &str, diffs: &[String]) {
    assert!(diffs.is_empty(), "{CHANGED}\n{what}:\n{}", diffs.join("\n"));
}

#[test]
fn golden_tiny_study() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny");
    simulate_tiny(&out, &[]);
    let mut diffs = Vec::new();
    for (file, want) in TINY_STUDY {
        let got = sha256_file(&out.join(file));
        if got != want {
            diffs.push(format!("{file}: sha256 {got}, pinned {want}"));
        }
    }
    let files = crate::util::entries_under(&out);
    if files.len() != TINY_STUDY.len() {
        diffs.push(format!("files written: {files:?}"));
    }
    assert_unchanged("bedpose simulate --preset tiny", &diffs);
}

/// The spec of one golden unit: the reference specs with the fold of participant 4 only.
fn spec_text(name: &str, model: &str) -> String {
    format!(
        "name = \"golden/{name}\"\ndescription = \"golden snapshot: {name} on the tiny study\"\nseed = 7\n\n[data]\nsimulate = {{ preset = \"tiny\" }}\n\n[folds]\nholdout = [4]\n\n[train]\nepochs = 2\nbatch = 16\n\n[model]\n{model}\n"
    )
}

#[test]
fn golden_one_fold_of_every_model_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mut specs = Vec::new();
    for (name, model, _) in FOLD_P4 {
        let f = format!("golden_{name}.toml");
        std::fs::write(dir.join(&f), spec_text(name, model)).unwrap();
        specs.push(f);
    }
    // The simulated study goes to `data/` under the working folder, as in a fresh checkout.
    let out = bedpose()
        .current_dir(dir)
        .env_remove("BEDPOSE_DATA_DIR")
        .args(["run", "--quiet", "--jobs", "2", "--results", "res"])
        .args(&specs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let mut diffs = Vec::new();
    for (name, _, want) in FOLD_P4 {
        let files = find(&dir.join("res/golden").join(name), |p| {
            p.extension().is_some_and(|e| e == "parquet")
        });
        match files.as_slice() {
            [f] if f.file_name().is_some_and(|n| n == "fold-p4.parquet") => {
                let got = sha256_file(f);
                if got != want {
                    diffs.push(format!(
                        "{name} fold-p4.parquet: sha256 {got}, pinned {want}"
                    ));
                }
            }
            other => diffs.push(format!(
                "{name}: expected one fold-p4.parquet, found {other:?}"
            )),
        }
    }
    assert_unchanged(
        "one fold of each model kind on the tiny study (bedpose run)",
        &diffs,
    );
}
