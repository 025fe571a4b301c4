//! Replacing a dataset folder beside folders that are not this program's: `bedpose simulate`
//! (the `tiny` preset) over `ds`, with the user's own folders beside it, named as the dataset
//! writer once named what it moved aside (`ds.old-<digits>`), or as it names its staging and old
//! folders now (`.ds.bedpose-stage-*`, `.ds.bedpose-old-*`) but without a valid token. Only
//! folders that a replacement made and marked with its token may be renamed or removed; a kill
//! at each step of a replacement leaves a loadable dataset, and the next run cleans up after it.

use crate::util::{bedpose, exe, sha256_file, simulate_tiny};
use std::collections::BTreeMap;
use std::path::Path;

/// Every entry under `dir` (relative path) with the sha256 of each file ("dir" for a folder):
/// equal before and after means untouched, byte for byte.
fn tree(dir: &Path) -> BTreeMap<String, String> {
    fn walk(d: &Path, base: &Path, out: &mut BTreeMap<String, String>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
            if p.symlink_metadata().unwrap().is_dir() {
                out.insert(rel, "dir".into());
                walk(&p, base, out);
            } else {
                out.insert(rel, sha256_file(&p));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// A user's folder at `dir/name` holding a `manifest.toml` (a copy of a real one when `from` is
/// given) and a file of theirs.
fn users_folder(dir: &Path, name: &str, from: Option<&Path>) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::create_dir(&p).unwrap();
    match from {
        Some(ds) => std::fs::copy(ds.join("manifest.toml"), p.join("manifest.toml")).map(|_| ()),
        None => std::fs::write(p.join("manifest.toml"), "# the user's own\n"),
    }
    .unwrap();
    std::fs::write(p.join("notes.txt"), format!("{name}: mine, keep it\n")).unwrap();
    p
}

/// `bedpose simulate --preset tiny --quiet --out <out> <extra…>`: (exit code, stderr).
fn simulate(out: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let o = std::process::Command::new(exe())
        .args(["simulate", "--preset", "tiny", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .env_remove("BEDPOSE_TEST_KILL_AT")
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The seed recorded by the dataset at `ds` (loading it, which also recovers it).
fn seed_of(ds: &Path) -> Option<u64> {
    bedpose::data::Dataset::load(ds)
        .unwrap_or_else(|e| panic!("{}: {e}", ds.display()))
        .manifest
        .seed
}

/// The hidden entries of `dir`.
fn hidden(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    v.sort();
    v
}

/// A replacement token as the dataset writer writes it, for a writer that has ended.
fn token(target: &str, staging: &str, old: &str) -> String {
    format!(
        r#"{{"format":"bedpose-replace 1","target":"{target}","staging":"{staging}","old":"{old}","writer":{{"pid":1073741824,"boot_id":"","start_time":null}}}}"#
    )
}

#[test]
fn a_users_dated_backup_survives_force_byte_for_byte() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    simulate_tiny(&ds, &[]);
    let backup = users_folder(d.path(), "ds.old-20240101", Some(&ds));
    let before = tree(&backup);
    simulate_tiny(&ds, &["--force", "--seed", "7"]);
    assert_eq!(tree(&backup), before, "the user's backup changed");
    assert_eq!(seed_of(&ds), Some(7));
    assert!(hidden(d.path()).is_empty(), "{:?}", hidden(d.path()));
}

#[test]
fn with_the_dataset_missing_a_users_old_folder_is_neither_renamed_nor_deleted() {
    let d = tempfile::tempdir().unwrap();
    // A real dataset under the user's name `ds.old-5`, the most tempting one to "put back".
    let real = d.path().join("real");
    simulate_tiny(&real, &["--seed", "5"]);
    let old5 = d.path().join("ds.old-5");
    std::fs::rename(&real, &old5).unwrap();
    std::fs::write(old5.join("notes.txt"), "mine").unwrap();
    let before = tree(&old5);
    let ds = d.path().join("ds");
    let (code, err) = simulate(&ds, &["--seed", "6"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(tree(&old5), before, "ds.old-5 changed");
    assert_eq!(seed_of(&ds), Some(6), "ds is the new dataset, not ds.old-5");
    // Loading or verifying a missing dataset does not take the user's folder either.
    std::fs::remove_dir_all(&ds).unwrap();
    bedpose().arg("verify").arg(&ds).assert().failure();
    assert!(!ds.exists());
    assert_eq!(tree(&old5), before);
}

#[test]
fn a_look_alike_staging_folder_without_a_valid_token_is_never_touched() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    let no_token = users_folder(d.path(), ".ds.bedpose-stage-1-0", None);
    let bad_token = users_folder(d.path(), ".ds.bedpose-stage-2-0", None);
    std::fs::write(bad_token.join(".bedpose-replace.json"), "{\"format\": 1").unwrap();
    let empty_token = users_folder(d.path(), ".ds.bedpose-stage-3-0", None);
    std::fs::write(empty_token.join(".bedpose-replace.json"), "").unwrap();
    let hidden_old = users_folder(d.path(), ".ds.bedpose-old-1-0", None);
    let theirs = [&no_token, &bad_token, &empty_token, &hidden_old];
    let before: Vec<_> = theirs.iter().map(|p| tree(p)).collect();
    // With `ds` missing (where recovery looks for a dataset to put back), then with --force.
    simulate_tiny(&ds, &[]);
    simulate_tiny(&ds, &["--force"]);
    let after: Vec<_> = theirs.iter().map(|p| tree(p)).collect();
    assert_eq!(after, before);
    assert_eq!(hidden(d.path()).len(), theirs.len());
}

#[test]
fn a_staging_folder_whose_token_names_another_target_or_folder_is_not_touched() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    // Each would be a stale staging folder of `ds` (its writer has ended) but for one field.
    let cases = [
        (
            ".ds.bedpose-stage-9-0",
            token("other", ".ds.bedpose-stage-9-0", ".other.bedpose-old-9-0"),
        ),
        (
            ".ds.bedpose-stage-9-1",
            token("ds", ".ds.bedpose-stage-9-9", ".ds.bedpose-old-9-1"),
        ),
        (
            ".ds.bedpose-stage-9-2",
            token("ds", ".ds.bedpose-stage-9-2", "ds.old-5"),
        ),
        (
            ".ds.bedpose-stage-9-3",
            token(
                "ds",
                ".ds.bedpose-stage-9-3",
                ".ds.bedpose-old-9-3/../victim",
            ),
        ),
    ];
    let mut theirs = Vec::new();
    for (name, text) in &cases {
        let p = users_folder(d.path(), name, None);
        std::fs::write(p.join(".bedpose-replace.json"), text).unwrap();
        theirs.push(p);
    }
    // The folders those tokens name as the old one, holding datasets' manifests.
    theirs.push(users_folder(d.path(), ".other.bedpose-old-9-0", None));
    theirs.push(users_folder(d.path(), ".ds.bedpose-old-9-1", None));
    theirs.push(users_folder(d.path(), "ds.old-5", None));
    theirs.push(users_folder(d.path(), ".ds.bedpose-old-9-3", None));
    theirs.push(users_folder(d.path(), "victim", None));
    let before: Vec<_> = theirs.iter().map(|p| tree(p)).collect();
    simulate_tiny(&ds, &[]);
    simulate_tiny(&ds, &["--force"]);
    let after: Vec<_> = theirs.iter().map(|p| tree(p)).collect();
    assert_eq!(after, before);
    assert!(!ds.join(".bedpose-replace.json").exists());
}

#[test]
fn force_over_a_folder_that_is_not_a_dataset_is_refused_and_deletes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    std::fs::create_dir_all(ds.join("sub")).unwrap();
    std::fs::write(ds.join("thesis.tex"), "chapter one").unwrap();
    std::fs::write(ds.join("sub/data.csv"), "1,2,3").unwrap();
    let before = tree(d.path());
    let (code, err) = simulate(&ds, &["--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&ds.display().to_string()) && err.contains("not a dataset"),
        "{err}"
    );
    assert_eq!(tree(d.path()), before, "something changed");
}

#[test]
fn a_forged_token_in_a_dataset_never_removes_a_folder_that_is_not_a_dataset() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    simulate_tiny(&ds, &[]);
    // A token in `ds` as a replacement killed after its second rename leaves it, naming a
    // folder of the user's that holds no manifest.
    let victim = d.path().join(".ds.bedpose-old-9-0");
    std::fs::create_dir(&victim).unwrap();
    std::fs::write(victim.join("notes.txt"), "mine").unwrap();
    std::fs::write(
        ds.join(".bedpose-replace.json"),
        token("ds", ".ds.bedpose-stage-9-0", ".ds.bedpose-old-9-0"),
    )
    .unwrap();
    let before = tree(&victim);
    bedpose().arg("verify").arg(&ds).assert().success();
    assert_eq!(tree(&victim), before);
    assert!(
        !ds.join(".bedpose-replace.json").exists(),
        "the token is done"
    );
    simulate_tiny(&ds, &["--force"]);
    assert_eq!(tree(&victim), before);
}

#[test]
fn a_kill_at_each_step_of_force_leaves_a_dataset_and_the_next_run_cleans_up() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    let backup = users_folder(d.path(), "ds.old-1", None);
    let theirs = tree(&backup);
    for (point, survivor) in [
        ("replace-staged", 1),
        ("replace-old-moved", 1),
        ("replace-new-in-place", 2),
        ("replace-old-removed", 2),
    ] {
        simulate_tiny(&ds, &["--force", "--seed", "1"]);
        let o = std::process::Command::new(exe())
            .args([
                "simulate", "--preset", "tiny", "--quiet", "--force", "--seed", "2",
            ])
            .arg("--out")
            .arg(&ds)
            .env("BEDPOSE_TEST_KILL_AT", point)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), None, "{point}: not killed");
        let token_left = ds.join(".bedpose-replace.json").exists();
        assert!(
            !hidden(d.path()).is_empty() || token_left,
            "{point}: left nothing to clean"
        );
        if point == "replace-old-moved" {
            // `ds` is missing until a load (or the next run) puts the old dataset back.
            assert!(!ds.exists());
            assert_eq!(seed_of(&ds), Some(survivor), "killed at {point}");
        } else {
            // Read without loading, so that the next run, not a load, is what cleans up.
            let text = std::fs::read_to_string(ds.join("manifest.toml")).unwrap();
            let m: toml::Table = toml::from_str(&text).unwrap();
            assert_eq!(
                m["seed"].as_integer().map(|s| s as u64),
                Some(survivor),
                "killed at {point}"
            );
        }
        // The next run finishes or undoes what the kill left, and nothing else.
        simulate_tiny(&ds, &["--force", "--seed", "3"]);
        assert_eq!(seed_of(&ds), Some(3));
        assert!(
            hidden(d.path()).is_empty(),
            "{point}: {:?}",
            hidden(d.path())
        );
        assert!(!ds.join(".bedpose-replace.json").exists(), "{point}");
        assert_eq!(tree(&backup), theirs, "{point}");
    }
}
