//! Golden snapshots: the sha256 of what the code writes today, pinned. They do not say the output
//! is right, only that it has not changed: the simulated `tiny` study, and one fold (held-out
//! participant 4) of every model kind trained on it with small settings (seed 7; ConvNets 2
//! epochs, batch 16, 3 MC-dropout passes, a 1-epoch kinematic pretrain). A change of any of these
//! bytes fails with the message below; when the change is intended, bump the simulator's
//! generator version (`bedpose::sim::GENERATOR_VERSION`) or `bedpose::runner::RESULTS_EPOCH`, so
//! that stored results are not mixed with new ones, and update the pinned hashes.
//!
//! The pinned values: those of the second version of the simulated study (generator version 2),
//! which changed the tiny study and so every fold on it, on purpose. The first version stays
//! pinned on its own (`golden_first_version_study_is_unchanged`): `preset = "paper-v1"` must
//! keep writing the first generator's bytes.

use crate::util::{bedpose, find, sha256_file, simulate_tiny};

const CHANGED: &str = "golden snapshot changed: if this change of output is intended, bump the simulator's generator version or runner::RESULTS_EPOCH and update the pinned hashes";

/// `bedpose simulate --preset tiny`: every file's sha256 (the manifest holds each NPZ's too).
const TINY_STUDY: [(&str, &str); 6] = [
    (
        "manifest.toml",
        "ecd7ce54ee4c260779b14def3ee5f16b70ab9372a29773bad5e58b4eb494a5a0",
    ),
    (
        "p2.npz",
        "954809c8328ff3ff4ba775abdcaa9ef4c98187966c7e32d9a01d33507b2a9e0c",
    ),
    (
        "p3.npz",
        "a191851cb4ce02ea2e4ef7c08972372a363c7f4c47a7593661bfd035cd37bd96",
    ),
    (
        "p4.npz",
        "bdbcac5e4173f475da2df12f1142884a2b8129588a34d83ceadb3e238a99a65e",
    ),
    (
        "p5.npz",
        "5a66b2faa11296009c84f34d0d8d864166afe05f9453c960b5e0dd40f34c472d",
    ),
    (
        "p6.npz",
        "a8cfbaa09bee650d706d63b80ecffad5e4069adeb6857d7b89c8ebbcc54e6bce",
    ),
];

/// The first version of the study (`preset = "paper-v1"`) with the tiny preset's sizes: the
/// participants' NPZ files of the first generator, pinned before the second version existed.
/// Its data must never change: it is the named baseline that the second version is compared with.
const TINY_V1_CONFIG: &str = "[simulate]\npreset = \"paper-v1\"\n[simulate.participants]\nn_design = 2\nn_cv = 3\nn_female = 2\n[simulate.motion]\narm_sweep_frames = 4\nelbow_flex_frames = 3\narm_raised_frames = 3\nleg_air_frames = 3\nleg_mat_frames = 3\nseated_reach_frames = 3\nseated_knee_frames = 3\nuncertainty_frames_per_side = 2\ncycle_s = 1.0\n";
const TINY_V1_NPZ: [(&str, &str); 5] = [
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
        "1caa5413e28ab211881967b70bfafd2fc932b8f33a2e88d01beeab0db04120f5",
    ),
    (
        "knn",
        "kind = \"knn\"",
        "e586ed97f1d53dfc6ed32fe35257016cefac396b3f26d8d4110c70971f2b72fb",
    ),
    (
        "ridge",
        "kind = \"ridge\"",
        "e1a1357d556d315cde25323fabe0326d90f120a3c5965d39666ddb2e3a94a08c",
    ),
    (
        "kernel_ridge",
        "kind = \"kernel_ridge\"",
        "70bd8c91af90133f4be38e905440126f289796d93be1a7643b51199e374ae771",
    ),
    (
        "direct",
        "kind = \"direct\"\nmc_passes = 3",
        "47137e7092e82d0911cfec0171f2e20d01974d47dff767fb39b7838e1f2d2931",
    ),
    (
        "kin_const",
        "kind = \"kinematic\"\nlengths = \"constant\"\nmc_passes = 3\n[model.pretrain]\nepochs = 1",
        "ad8dd87b9302d94415082075610817d2af16c7ef8a7a8600b5834b0df35210c8",
    ),
    (
        "kin_regr",
        "kind = \"kinematic\"\nlengths = \"regressed\"\nmc_passes = 3\n[model.pretrain]\nepochs = 1",
        "d83d38b791cbe14a28bb341f0491c3e8ae34554fd5aed2e8ffa62d35d52c1245",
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

#[test]
fn golden_first_version_study_is_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("tiny-v1.toml");
    std::fs::write(&cfg, TINY_V1_CONFIG).unwrap();
    let out = tmp.path().join("tiny-v1");
    bedpose()
        .args(["simulate", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let mut diffs = Vec::new();
    for (file, want) in TINY_V1_NPZ {
        let got = sha256_file(&out.join(file));
        if got != want {
            diffs.push(format!("{file}: sha256 {got}, pinned {want}"));
        }
    }
    assert!(
        diffs.is_empty(),
        "the first version of the study (preset paper-v1) changed; it must stay as it was:\n{}",
        diffs.join("\n")
    );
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
