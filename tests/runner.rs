//! End-to-end tests of `bedpose plan` and `bedpose run` on the `tiny` simulated preset
//! (1 design + 3 cross-validation participants: 3 LOSO folds), with the `mean_pose` and `knn` models.
//! All tests share one simulated data folder (`BEDPOSE_DATA_DIR`), which also exercises the
//! dataset lock when tests run in parallel; it is removed when the test process exits.
//! Checks: resume after SIGKILL/SIGINT (the run stopped at a deterministic pause point of
//! `bedpose::core::test_hooks`, never after a sleep) and `--jobs 1` vs `--jobs 2` (every model
//! kind) give the same parquet bytes, weights and records (less provenance and timings) as an
//! uninterrupted run into another results folder; reformatting a spec keeps every hash, changing one value moves it;
//! each kind of bad spec exits 2 with one line naming the file, the key and the reason.

use crate::util::{
    bedpose_in, entries_under as files_under, plan_units, start_paused, stderr, stdout, write_spec,
};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// `bedpose` in `cwd` with the shared data folder and no test hooks.
fn bedpose(cwd: &Path) -> std::process::Command {
    bedpose_in(cwd)
}

const SPEC: &str = "description = \"test\"\nseed = 7\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";

/// A small Direct ConvNet (1 epoch, every 4th frame, 2 MC passes) over the 3 LOSO folds: the
/// kill and interrupt tests stop it at the pause point after the first epoch of the second unit.
const CONV_SPEC: &str = "description = \"test\"\nseed = 7\n[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 4\ntest_stride = 4\n[model]\nkind = \"direct\"\nmc_passes = 2\n[train]\nepochs = 1\nbatch = 16\n";

fn plan_json(cwd: &Path, spec: &str) -> Vec<(String, bool, String)> {
    plan_units(cwd, spec)
}

/// Every unit's result under `results`, by path: the prediction table's parquet bytes, the
/// trained weights (`.npz`), and the record's JSON without what may differ between equal runs
/// (`provenance`: host, start time, wall time, threads, memory; `timings`; and at any depth the
/// keys that hold seconds: `seconds`, `*_s`, `*_seconds`).
fn results_of(results: &Path) -> BTreeMap<String, Vec<u8>> {
    fn drop_seconds(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(o) => {
                o.retain(|k, _| k != "seconds" && !k.ends_with("_s") && !k.ends_with("_seconds"));
                o.values_mut().for_each(drop_seconds);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(drop_seconds),
            _ => {}
        }
    }
    let mut out = BTreeMap::new();
    for f in files_under(results) {
        let p = results.join(&f);
        if f.contains(".partial") {
            continue;
        }
        if f.ends_with(".parquet") || f.ends_with(".npz") {
            out.insert(f, std::fs::read(&p).unwrap());
        } else if f.ends_with(".json") && f.contains("fold-") {
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let o = v.as_object_mut().unwrap();
            o.remove("provenance");
            o.remove("timings");
            drop_seconds(&mut v);
            out.insert(f, serde_json::to_vec(&v).unwrap());
        }
    }
    out
}

/// Assert two result sets hold the same units with identical contents.
fn assert_same_results(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>, what: &str) {
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: different units"
    );
    for (k, va) in a {
        assert!(
            va == &b[k],
            "{what}: {k} differs ({} vs {} bytes)",
            va.len(),
            b[k].len()
        );
    }
}

/// An uninterrupted `run --jobs 1` of `specs` into its own results folder `ref_dir` under `cwd`.
fn reference_results(cwd: &Path, ref_dir: &str, specs: &[&str]) -> BTreeMap<String, Vec<u8>> {
    let out = bedpose(cwd)
        .args(["run", "--quiet", "--jobs", "1", "--results", ref_dir])
        .args(specs)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    let r = results_of(&cwd.join(ref_dir));
    assert!(!r.is_empty());
    r
}

#[test]
fn plan_run_and_second_run_does_nothing() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "mp.toml", SPEC);
    let out = bedpose(t.path())
        .args(["plan", "mp.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("3 units: 0 cached, 3 pending"), "{text}");
    let units = plan_json(t.path(), "mp.toml");
    assert_eq!(units.len(), 3);
    for (h, cached, _) in &units {
        assert_eq!(h.len(), 16);
        assert!(h.chars().all(|c| c.is_ascii_hexdigit()));
        assert!(!cached);
        assert!(text.contains(h.as_str()), "plan shows the hash");
    }
    let folds: Vec<&str> = units.iter().map(|u| u.2.as_str()).collect();
    assert!(
        folds.iter().all(|f| f.starts_with('p')) && folds[0] != folds[1] && folds[1] != folds[2],
        "{folds:?}"
    );

    let out = bedpose(t.path())
        .args(["run", "--jobs", "2", "mp.toml"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stdout {}\nstderr {}",
        stdout(&out),
        stderr(&out)
    );
    assert!(
        stdout(&out).contains("3 units: 3 run, 0 cached, 0 failed"),
        "{}",
        stdout(&out)
    );
    for (h, _, fold) in &units {
        let dir = t.path().join("results/mp").join(h);
        let rec: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("fold-{fold}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(rec["hash"], h.as_str());
        assert_eq!(rec["fold_id"], fold.as_str());
        assert_eq!(rec["seed"], 7);
        assert_eq!(rec["model_kind"], "mean_pose");
        assert_eq!(rec["dataset_kind"], "simulated");
        assert!(rec["provenance"]["peak_rss_mb"].as_f64().unwrap() > 0.0);
        assert!(rec["provenance"]["crate_versions"]["burn-tensor"].is_string());
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        assert_eq!(
            rec["provenance"]["threads"].as_u64().unwrap() as usize,
            (cores / 2).max(1),
            "2 units at once share the cores"
        );
        let test_p: Vec<u64> = rec["test_participants"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let train_p: Vec<u64> = rec["train_participants"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(test_p.len(), 1);
        assert_eq!(
            train_p.len(),
            2,
            "LOSO trains on the other cv participants only (§7.1)"
        );
        assert!(!train_p.contains(&test_p[0]));
        assert!(dir.join(format!("fold-{fold}.parquet")).is_file());
        assert!(!t
            .path()
            .join("results/mp")
            .join(format!("{h}.partial"))
            .exists());
        assert!(!t
            .path()
            .join("results/mp")
            .join(format!("{h}.lock"))
            .exists());
    }
    let before = files_under(&t.path().join("results"));
    let start = Instant::now();
    let out = bedpose(t.path()).args(["run", "mp.toml"]).output().unwrap();
    assert!(out.status.success());
    assert!(
        stdout(&out).contains("3 units: 0 run, 3 cached"),
        "{}",
        stdout(&out)
    );
    assert_eq!(
        files_under(&t.path().join("results")),
        before,
        "a cached run writes nothing"
    );
    eprintln!("cached rerun took {:?}", start.elapsed());
    assert!(plan_json(t.path(), "mp.toml").iter().all(|u| u.1));
    // Cosmetic keys do not change the hash; the seed does.
    write_spec(
        t.path(),
        "mp2.toml",
        &SPEC.replace("\"test\"", "\"other words\""),
    );
    let h2: Vec<String> = plan_json(t.path(), "mp2.toml")
        .into_iter()
        .map(|u| u.0)
        .collect();
    assert_eq!(h2, units.iter().map(|u| u.0.clone()).collect::<Vec<_>>());
    write_spec(t.path(), "mp3.toml", &SPEC.replace("seed = 7", "seed = 8"));
    let h3: Vec<String> = plan_json(t.path(), "mp3.toml")
        .into_iter()
        .map(|u| u.0)
        .collect();
    assert!(h3.iter().all(|h| !h2.contains(h)));
}

#[test]
fn a_bad_spec_fails_fast_naming_file_key_and_reason() {
    let t = tempfile::tempdir().unwrap();
    write_spec(
        t.path(),
        "bad.toml",
        &format!("{SPEC}[train]\nepochs = 0\n"),
    );
    // Fast means before any work: with a data folder of its own, the rejected spec simulates
    // nothing and writes no results.
    let own_data = t.path().join("own-data");
    for verb in ["plan", "run"] {
        let out = bedpose(t.path())
            .env("BEDPOSE_DATA_DIR", &own_data)
            .args([verb, "bad.toml"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{verb}: {}", stderr(&out));
        let e = stderr(&out);
        assert!(
            e.contains("bad.toml") && e.contains("train.epochs") && e.contains("≥ 1"),
            "{e}"
        );
        assert!(
            files_under(&own_data).is_empty(),
            "{verb} of a bad spec did work first: {:?}",
            files_under(&own_data)
        );
        assert!(
            !t.path().join("results").exists(),
            "{verb} of a bad spec wrote results"
        );
    }
    write_spec(
        t.path(),
        "typo.toml",
        &format!("{SPEC}[folds]\nholdout = [99]\n"),
    );
    let out = bedpose(t.path())
        .args(["plan", "typo.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("folds.holdout") && stderr(&out).contains("99"),
        "{}",
        stderr(&out)
    );
    write_spec(
        t.path(),
        "sim.toml",
        &SPEC.replace("preset = \"tiny\"", "preset = \"tiny\", bogus_key = 1"),
    );
    let out = bedpose(t.path())
        .args(["plan", "sim.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("data.simulate"), "{}", stderr(&out));
    let out = bedpose(t.path())
        .args(["plan", "missing.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_sweep_expands_to_the_product() {
    let t = tempfile::tempdir().unwrap();
    write_spec(
        t.path(),
        "sw.toml",
        &format!("{SPEC}[sweep]\nseed = [1, 2]\n\"data.train_stride\" = [1, 2, 3]\n"),
    );
    let units = plan_json(t.path(), "sw.toml");
    assert_eq!(units.len(), 2 * 3 * 3);
    let mut hashes: Vec<&String> = units.iter().map(|u| &u.0).collect();
    hashes.sort();
    hashes.dedup();
    assert_eq!(hashes.len(), 18);
    let out = bedpose(t.path())
        .args(["plan", "sw.toml"])
        .output()
        .unwrap();
    assert!(
        stdout(&out).contains("data.train_stride=2,seed=1"),
        "{}",
        stdout(&out)
    );
}

#[test]
fn emit_shell_lines_run_one_unit_each() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "sh.toml", SPEC);
    let out = bedpose(t.path())
        .args(["plan", "--emit", "shell", "sh.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    let units = plan_json(t.path(), "sh.toml");
    for (l, u) in lines.iter().zip(&units) {
        assert!(
            l.contains(" run --results ")
                && l.contains(&format!("--unit {}", u.0))
                && l.contains("sh.toml"),
            "{l}"
        );
    }
    // Run the second line from elsewhere: it is self-contained.
    let elsewhere = tempfile::tempdir().unwrap();
    let status = std::process::Command::new("sh")
        .arg("-c")
        .arg(lines[1])
        .current_dir(elsewhere.path())
        .env_remove("BEDPOSE_DATA_DIR")
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", stderr(&status));
    let after = plan_json(t.path(), "sh.toml");
    assert_eq!(
        after.iter().map(|u| u.1).collect::<Vec<_>>(),
        [false, true, false]
    );
    let out = bedpose(t.path())
        .args(["plan", "--emit", "shell", "sh.toml"])
        .output()
        .unwrap();
    assert_eq!(stdout(&out).lines().count(), 2);
    let out = bedpose(t.path())
        .args(["plan", "--emit", "slurm", "sh.toml"])
        .output()
        .unwrap();
    let s = stdout(&out);
    assert!(
        s.starts_with("#!/bin/bash")
            && s.contains("#SBATCH --array=0-1")
            && s.contains(&units[0].0)
            && !s.contains(&units[1].0),
        "{s}"
    );
    // An unknown unit is bad input.
    let out = bedpose(t.path())
        .args(["run", "--unit", "ffffffffffffffff", "sh.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn one_failing_unit_does_not_stop_the_others() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "f.toml", SPEC);
    let units = plan_json(t.path(), "f.toml");
    std::fs::create_dir_all(t.path().join("results/f")).unwrap();
    // A file where the unit's work folder must go: that unit cannot run.
    std::fs::write(
        t.path().join(format!("results/f/{}.partial", units[0].0)),
        "in the way",
    )
    .unwrap();
    let out = bedpose(t.path())
        .args(["run", "--jobs", "1", "f.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    assert!(
        stdout(&out).contains("2 run, 0 cached, 1 failed"),
        "{}",
        stdout(&out)
    );
    assert_eq!(
        plan_json(t.path(), "f.toml")
            .iter()
            .map(|u| u.1)
            .collect::<Vec<_>>(),
        [false, true, true]
    );
}

fn n_cached(cwd: &Path, spec: &str) -> usize {
    plan_json(cwd, spec).iter().filter(|u| u.1).count()
}

#[test]
fn a_killed_run_resumes_without_redoing_finished_units() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "k.toml", CONV_SPEC);
    let units = plan_json(t.path(), "k.toml");
    let first = t.path().join("results/k").join(&units[0].0);
    let second_partial = t
        .path()
        .join("results/k")
        .join(format!("{}.partial", units[1].0));
    // One unit at a time: the first is published, the second stops after its first epoch's
    // checkpoint (the second time any unit reaches `epoch1`).
    let mut cmd = bedpose_in(t.path());
    cmd.args(["run", "--jobs", "1", "k.toml"]);
    let mut child = start_paused(cmd, "epoch1#2", &t.path().join("paused"), 300);
    child.0.kill().unwrap(); // SIGKILL: no clean-up at all.
    child.0.wait().unwrap();
    assert_eq!(
        n_cached(t.path(), "k.toml"),
        1,
        "one unit finished before the kill"
    );
    assert!(first.is_dir(), "the first unit in plan order finished");
    assert!(
        files_under(&second_partial)
            .iter()
            .any(|f| f.ends_with("checkpoint.json")),
        "the killed unit's checkpoint is on disk: {:?}",
        files_under(&second_partial)
    );
    let stamp = std::fs::metadata(first.join(format!("fold-{}.json", units[0].2)))
        .unwrap()
        .modified()
        .unwrap();
    // The killed unit left a lock (dead pid) and a work folder; no half result.
    let out = bedpose(t.path())
        .args(["run", "--jobs", "1", "k.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    assert!(stdout(&out).contains("2 run, 1 cached"), "{}", stdout(&out));
    assert_eq!(
        std::fs::metadata(first.join(format!("fold-{}.json", units[0].2)))
            .unwrap()
            .modified()
            .unwrap(),
        stamp,
        "finished unit was redone"
    );
    let leftovers: Vec<String> = files_under(&t.path().join("results"))
        .into_iter()
        .filter(|f| f.ends_with(".lock") || f.contains(".partial") || f.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let reference = reference_results(t.path(), "reference", &["k.toml"]);
    assert_same_results(
        &results_of(&t.path().join("results")),
        &reference,
        "SIGKILL + resume vs an uninterrupted run",
    );
}

#[test]
fn sigint_stops_writes_nothing_half_and_resumes() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "i.toml", CONV_SPEC);
    let units = plan_json(t.path(), "i.toml");
    let mut cmd = bedpose_in(t.path());
    cmd.args(["run", "--jobs", "1", "i.toml"]);
    let mut child = start_paused(cmd, "epoch1#2", &t.path().join("paused"), 300);
    // SAFETY: sending SIGINT to our own child.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGINT) };
    let status = crate::util::wait_timeout(&mut child.0, 120);
    let log =
        |ext: &str| std::fs::read_to_string(t.path().join("paused").with_extension(ext)).unwrap();
    let (out_text, err_text) = (log("stdout"), log("stderr"));
    assert_eq!(status.code(), Some(1), "{out_text}\n{err_text}");
    assert!(
        out_text.contains("1 run, 0 cached, 0 failed, 2 interrupted"),
        "{out_text}"
    );
    assert_eq!(
        plan_json(t.path(), "i.toml")
            .iter()
            .map(|u| u.1)
            .collect::<Vec<_>>(),
        [true, false, false]
    );
    assert!(
        !t.path().join("results/i").join(&units[1].0).exists(),
        "an interrupted unit is not written"
    );
    let out = bedpose(t.path()).args(["run", "i.toml"]).output().unwrap();
    assert!(out.status.success());
    assert!(stdout(&out).contains("2 run, 1 cached"), "{}", stdout(&out));
    let reference = reference_results(t.path(), "reference", &["i.toml"]);
    assert_same_results(
        &results_of(&t.path().join("results")),
        &reference,
        "SIGINT + resume vs an uninterrupted run",
    );
}

#[test]
fn two_concurrent_runs_do_not_corrupt() {
    // Run A stops at `unit-computed` holding its first unit's lock; run B is started then and must
    // compute the two other units and wait for A's lock (a live holder) rather than compute or
    // publish A's unit too; A is let go only once B has published its two. Deterministic: no
    // sleeps decide who does what.
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "c.toml", SPEC);
    let pause = t.path().join("paused");
    let mut a_cmd = bedpose_in(t.path());
    a_cmd.args(["run", "--jobs", "1", "c.toml"]);
    let mut a = start_paused(a_cmd, "unit-computed", &pause, 300);
    let b = bedpose_in(t.path())
        .args(["run", "--jobs", "2", "c.toml"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while n_cached(t.path(), "c.toml") < 2 {
        assert!(
            t0.elapsed().as_secs() < 300,
            "run B did not finish the two free units"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::fs::remove_file(&pause).unwrap(); // let A go on
    let sa = crate::util::wait_timeout(&mut a.0, 300);
    let log = |ext: &str| std::fs::read_to_string(pause.with_extension(ext)).unwrap();
    let oa = std::process::Output {
        status: sa,
        stdout: log("stdout").into_bytes(),
        stderr: log("stderr").into_bytes(),
    };
    let ob = b.wait_with_output().unwrap();
    assert!(oa.status.success(), "{}\n{}", stdout(&oa), stderr(&oa));
    assert!(ob.status.success(), "{}\n{}", stdout(&ob), stderr(&ob));
    let ran = |o: &std::process::Output| -> usize {
        let s = stdout(o);
        let line = s
            .lines()
            .find(|l| l.contains(" run, "))
            .unwrap()
            .to_string();
        line.split(": ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert_eq!(
        (ran(&oa), ran(&ob)),
        (1, 2),
        "each unit computed exactly once, A's by A:\n{}\n{}",
        stdout(&oa),
        stdout(&ob)
    );
    for (h, cached, fold) in plan_json(t.path(), "c.toml") {
        assert!(cached);
        let p = t
            .path()
            .join("results/c")
            .join(&h)
            .join(format!("fold-{fold}.json"));
        let _: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    }
    let leftovers: Vec<String> = files_under(&t.path().join("results"))
        .into_iter()
        .filter(|f| f.ends_with(".lock") || f.contains(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn knn_runs_through_the_runner() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "knn.toml", &SPEC.replace("mean_pose", "knn"));
    let out = bedpose(t.path())
        .args(["run", "knn.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    assert!(stdout(&out).contains("3 units: 3 run"), "{}", stdout(&out));
    let out = bedpose(t.path())
        .args(["run", "knn.toml"])
        .output()
        .unwrap();
    assert!(
        stdout(&out).contains("3 units: 0 run, 3 cached"),
        "{}",
        stdout(&out)
    );
}

#[test]
fn a_dataset_folder_is_planned_from_its_manifest_and_run() {
    let t = tempfile::tempdir().unwrap();
    let out = bedpose(t.path())
        .args(["simulate", "--preset", "tiny", "--quiet", "--out", "ds"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    write_spec(t.path(), "d.toml", "[data]\ndataset = \"ds\"\ntest_stride = 2\n[model]\nkind = \"mean_pose\"\n[folds]\nholdout = [4]\n");
    let units = plan_json(t.path(), "d.toml");
    assert_eq!(units.len(), 1);
    assert_eq!(units[0].2, "p4");
    let out = bedpose(t.path()).args(["run", "d.toml"]).output().unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    let rec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            t.path()
                .join(format!("results/d/{}/fold-p4.json", units[0].0)),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(rec["dataset_kind"], "recorded");
    assert_eq!(rec["test_participants"], serde_json::json!([4]));
    // A changed dataset changes every hash.
    let out = bedpose(t.path())
        .args([
            "simulate", "--preset", "tiny", "--quiet", "--seed", "5", "--force", "--out", "ds",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let again = plan_json(t.path(), "d.toml");
    assert_ne!(again[0].0, units[0].0);
    assert!(!again[0].1);
    // A missing folder is bad input naming the key.
    write_spec(
        t.path(),
        "m.toml",
        "[data]\ndataset = \"nowhere\"\n[model]\nkind = \"mean_pose\"\n",
    );
    let out = bedpose(t.path()).args(["plan", "m.toml"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("m.toml") && stderr(&out).contains("data.dataset"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_stage_runs_once_before_the_folds_that_need_it() {
    let t = tempfile::tempdir().unwrap();
    let spec = "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 8\ntest_stride = 8\n[model]\nkind = \"kinematic\"\nmc_passes = 2\npretrain = { epochs = 1, stride = 16 }\n[train]\nepochs = 1\nbatch = 16\n[folds]\nholdout = [4]\n[sweep]\n\"model.mc_passes\" = [2, 3]\n";
    write_spec(t.path(), "kin.toml", spec);
    let out = bedpose(t.path())
        .args(["plan", "kin.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        stdout(&out).matches("stage pretrain").count(),
        1,
        "{}",
        stdout(&out)
    );
    assert!(stdout(&out).contains(": pending"), "{}", stdout(&out));
    let out = bedpose(t.path())
        .args(["run", "kin.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    assert!(stdout(&out).contains("2 units: 2 run"), "{}", stdout(&out));
    assert_eq!(
        stderr(&out).matches(": done in").count(),
        3,
        "one stage and two folds:\n{}",
        stderr(&out)
    );
    let stages: Vec<String> = files_under(&t.path().join("results/_stages"))
        .into_iter()
        .filter(|f| f.ends_with("stage.json"))
        .collect();
    assert_eq!(stages.len(), 1, "{stages:?}");
    let out = bedpose(t.path())
        .args(["plan", "kin.toml"])
        .output()
        .unwrap();
    assert!(
        stdout(&out).contains(": cached") && stdout(&out).contains("2 cached, 0 pending"),
        "{}",
        stdout(&out)
    );
}

/// Every model kind gives the same bytes whatever its thread count: `--jobs 1` gives each unit
/// all the cores, `--jobs 2` half of them.
#[test]
fn jobs_1_and_jobs_2_give_identical_results() {
    let t = tempfile::tempdir().unwrap();
    let small = "[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 4\ntest_stride = 4\n[folds]\nholdout = [4]\n[train]\nepochs = 1\nbatch = 16\n";
    let pretrain = "mc_passes = 2\npretrain = { epochs = 1, stride = 8 }";
    let specs: Vec<(&str, String)> = vec![
        ("mp.toml", SPEC.to_string()),
        ("knn.toml", SPEC.replace("mean_pose", "knn")),
        ("lrr.toml", format!("seed = 7\n{small}[model]\nkind = \"ridge\"\n")),
        ("krr.toml", format!("seed = 7\n{small}[model]\nkind = \"kernel_ridge\"\n")),
        (
            "direct.toml",
            format!("seed = 7\n{small}[model]\nkind = \"direct\"\nmc_passes = 2\n"),
        ),
        (
            "kin_const.toml",
            format!("seed = 7\n{small}[model]\nkind = \"kinematic\"\nlengths = \"constant\"\n{pretrain}\n"),
        ),
        (
            "kin_regr.toml",
            format!("seed = 7\n{small}[model]\nkind = \"kinematic\"\nlengths = \"regressed\"\n{pretrain}\n"),
        ),
    ];
    for (f, text) in &specs {
        write_spec(t.path(), f, text);
    }
    let names: Vec<&str> = specs.iter().map(|s| s.0).collect();
    let one = reference_results(t.path(), "r1", &names);
    let out = bedpose(t.path())
        .args(["run", "--quiet", "--jobs", "2", "--results", "r2"])
        .args(&names)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    assert!(
        stdout(&out).contains("11 units: 11 run"),
        "{}",
        stdout(&out)
    );
    let two = results_of(&t.path().join("r2"));
    assert_eq!(
        one.keys().filter(|k| k.ends_with(".parquet")).count(),
        11,
        "{:?}",
        one.keys()
    );
    for kind in [
        "mp/",
        "knn/",
        "lrr/",
        "krr/",
        "direct/",
        "kin_const/",
        "kin_regr/",
    ] {
        assert!(
            one.keys()
                .any(|k| k.starts_with(kind) && k.ends_with(".parquet")),
            "no fold of {kind}"
        );
    }
    // The two runs really gave the units different thread counts (on a machine with 2+ cores).
    let threads = |root: &str| -> Vec<u64> {
        crate::util::find(&t.path().join(root), |p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("fold-") && n.ends_with(".json"))
        })
        .iter()
        .map(|p| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            v["provenance"]["threads"].as_u64().unwrap()
        })
        .collect()
    };
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if cores >= 2 {
        let (t1, t2) = (threads("r1"), threads("r2"));
        assert!(
            t1.iter().all(|&x| x as usize == cores) && t2.iter().all(|&x| x as usize == cores / 2),
            "threads per unit: --jobs 1 {t1:?}, --jobs 2 {t2:?} ({cores} cores)"
        );
    }
    assert_same_results(&one, &two, "--jobs 1 vs --jobs 2");
}

/// The unit hashes (in plan order) of a spec text.
fn hashes_of(cwd: &Path, name: &str, text: &str) -> Vec<String> {
    write_spec(cwd, name, text);
    plan_json(cwd, name).into_iter().map(|u| u.0).collect()
}

#[test]
fn reformatting_keeps_the_hash_and_changing_a_value_moves_it() {
    let t = tempfile::tempdir().unwrap();
    let base = "description = \"base\"\nseed = 7\n[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 2\ntest_stride = 3\n[model]\nkind = \"knn\"\nk = 3\n[train]\nepochs = 4\n";
    let h0 = hashes_of(t.path(), "base.toml", base);
    assert_eq!(h0.len(), 3);
    let same = [
        // Keys and tables reordered, comments, blank lines, odd whitespace, another description.
        "# a comment\n  seed   =   7   # the seed\ndescription = 'other words'\n\n[train]\nepochs=4\n\n[model]\nk = 3\n\tkind = \"knn\"\n[data]\ntest_stride = 3\ntrain_stride = 2\nsimulate = {preset=\"tiny\"}\n",
        // Dotted keys at the top level.
        "model.k = 3\nmodel.kind = \"knn\"\nseed = 7\ndata.test_stride = 3\ndata.simulate.preset = \"tiny\"\ndata.train_stride = 2\ntrain.epochs = 4\n",
        // Inline tables.
        "seed = 7\ndata = { train_stride = 2, test_stride = 3, simulate = { preset = \"tiny\" } }\nmodel = { k = 3, kind = \"knn\" }\ntrain = { epochs = 4 }\n",
        // Sub-tables and dotted keys inside tables; other integer spellings of the same values.
        "seed = 0x7\n[model]\nkind = \"knn\"\nk = +3\n[data.simulate]\npreset = \"tiny\"\n[data]\ntrain_stride = 2\ntest_stride = 3\n[train]\nepochs = 4\n",
        // A default spelled out changes nothing (knn's default weights are distance weights).
        &base.replace("k = 3\n", "k = 3\nweights = \"distance\"\n"),
    ];
    for (i, text) in same.iter().enumerate() {
        assert_eq!(
            hashes_of(t.path(), &format!("same{i}.toml"), text),
            h0,
            "variant {i}:\n{text}"
        );
    }
    let changed = [
        base.replace("seed = 7", "seed = 8"),
        base.replace("train_stride = 2", "train_stride = 1"),
        base.replace("test_stride = 3", "test_stride = 2"),
        base.replace("k = 3", "k = 4"),
        base.replace("epochs = 4", "epochs = 5"),
        base.replace("kind = \"knn\"\nk = 3", "kind = \"mean_pose\""),
        base.replace("preset = \"tiny\"", "preset = \"tiny\", seed = 3"),
        base.replace("k = 3\n", "k = 3\nweights = \"uniform\"\n"),
    ];
    let mut seen: Vec<String> = h0.clone();
    for (i, text) in changed.iter().enumerate() {
        let h = hashes_of(t.path(), &format!("changed{i}.toml"), text);
        assert_eq!(h.len(), 3);
        for x in &h {
            assert!(
                !seen.contains(x),
                "change {i} gives a hash seen before:\n{text}"
            );
        }
        seen.extend(h);
    }
}

#[test]
fn each_bad_spec_exits_2_with_one_clear_line() {
    let t = tempfile::tempdir().unwrap();
    let knn = SPEC.replace("mean_pose", "knn");
    // (file, text, fragments the one line must hold besides `error: <file>: `)
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "unknown_top.toml",
            SPEC.replace("seed = 7", "sed = 7"),
            vec!["key `sed`", "unknown key", "did you mean `seed`"],
        ),
        (
            "unknown_section.toml",
            format!("{SPEC}[trian]\nepochs = 2\n"),
            vec!["key `trian`", "did you mean `train`"],
        ),
        (
            "unknown_nested.toml",
            format!("{knn}kk = 3\n"),
            vec!["key `model.kk`", "did you mean `k`"],
        ),
        (
            "wrong_type.toml",
            SPEC.replace("seed = 7", "seed = \"seven\""),
            vec!["key `seed`", "expected an integer, got string"],
        ),
        (
            "wrong_type_nested.toml",
            format!("{SPEC}[train]\nepochs = \"ten\"\n"),
            vec![
                "key `train.epochs`",
                "expected a non-negative integer, got string \"ten\"",
            ],
        ),
        (
            "wrong_type_float.toml",
            SPEC.replace("[model]", "train_stride = 1.5\n[model]"),
            vec![
                "key `data.train_stride`",
                "expected a non-negative integer, got the number `1.5`",
            ],
        ),
        (
            "wrong_type_table.toml",
            format!("{SPEC}[train]\nlr = [1]\n"),
            vec!["key `train.lr`", "expected a number, got a list"],
        ),
        (
            "out_of_range.toml",
            format!("{SPEC}[train]\nepochs = 0\n"),
            vec!["key `train.epochs`", "must be ≥ 1"],
        ),
        (
            "out_of_range_model.toml",
            format!("{knn}k = 0\n"),
            vec!["key `model.k`", "≥ 1"],
        ),
        (
            "negative_seed.toml",
            SPEC.replace("seed = 7", "seed = -1"),
            vec!["key `seed`", "≥ 0"],
        ),
        (
            "unknown_kind.toml",
            SPEC.replace("mean_pose", "mean_pos"),
            vec![
                "key `model.kind`",
                "unknown model kind `mean_pos`",
                "did you mean `mean_pose`",
            ],
        ),
        (
            "no_model.toml",
            "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\n".to_string(),
            vec!["key `model`", "kind"],
        ),
        (
            "unknown_preset.toml",
            SPEC.replace("\"tiny\"", "\"tiy\""),
            vec!["key `data.simulate.preset`", "did you mean `tiny`"],
        ),
        (
            "no_such_participant.toml",
            format!("{SPEC}[folds]\nholdout = [99]\n"),
            vec!["key `folds.holdout`", "participant 99", "[4, 5, 6]"],
        ),
        (
            "no_dataset.toml",
            "[data]\ndataset = \"nowhere\"\n[model]\nkind = \"mean_pose\"\n".to_string(),
            vec!["key `data.dataset`", "nowhere", "not a dataset folder"],
        ),
        (
            "bad_toml.toml",
            SPEC.replace("seed = 7", "seed = 7 7"),
            vec!["line 2", "invalid TOML"],
        ),
    ];
    for (file, text, fragments) in &cases {
        write_spec(t.path(), file, text);
        for verb in ["plan", "run"] {
            let out = bedpose(t.path()).args([verb, file]).output().unwrap();
            let e = stderr(&out);
            assert_eq!(out.status.code(), Some(2), "{verb} {file}: {e}");
            assert_eq!(
                e.trim_end().lines().count(),
                1,
                "{verb} {file}: one line, got:\n{e}"
            );
            assert!(
                e.starts_with(&format!("error: {file}: ")),
                "{verb} {file}: {e}"
            );
            for f in fragments {
                assert!(e.contains(f), "{verb} {file}: `{f}` missing from: {e}");
            }
            assert!(stdout(&out).is_empty(), "{verb} {file}: {}", stdout(&out));
        }
    }
    assert!(
        !t.path().join("results").exists(),
        "a bad spec writes nothing"
    );
    let out = bedpose(t.path())
        .args(["run", "missing.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = stderr(&out);
    assert!(
        e.trim_end().lines().count() == 1 && e.contains("missing.toml"),
        "{e}"
    );
}
