//! Hostile results folders, crashes and foreign locks, end to end on the `tiny` simulated preset:
//! the cache must never lie and never lose work.
//!
//! - a truncated fold table, an edited record, a missing manifest: `plan` says not cached, `run`
//!   says why, moves the damaged folder aside (`<hash>.bad-<n>/`) and recomputes identical bytes;
//! - a lock whose pid is alive but was reused (pid 1 with another start time) is taken over; a
//!   lock from another host is waited for, then given up (`BEDPOSE_LOCK_TIMEOUT`) with exit 1 and
//!   a message naming the lock file and its holder;
//! - a results folder with two units for one fold makes `report` refuse (exit 2) naming both; a
//!   `.partial` work folder is never read;
//! - a ConvNet unit killed with SIGKILL at every step of writing its checkpoints, weights and
//!   results (`BEDPOSE_TEST_KILL_AT`), and at a time, finishes with the parquet and weights of an
//!   uninterrupted run.

use crate::util::{bedpose_in, entries_under, plan_units, stderr, stdout, write_spec};
use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// `bedpose` in `cwd`, with the shared data folder and no test hooks.
fn bedpose(cwd: &Path) -> Command {
    bedpose_in(cwd)
}

fn run_ok(cwd: &Path, args: &[&str]) -> Output {
    let out = bedpose(cwd).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "bedpose {args:?}: {:?}\n{}\n{}",
        out.status,
        stdout(&out),
        stderr(&out)
    );
    out
}

const SPEC: &str =
    "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";

/// (hash, cached, fold) of each unit, from `plan --emit json`.
fn plan(cwd: &Path, spec: &str) -> Vec<(String, bool, String)> {
    plan_units(cwd, spec)
}

/// A record without what differs between equal runs: provenance, timings, seconds.
fn comparable_record(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("provenance");
    o.remove("timings");
    if let Some(info) = o.get_mut("info").and_then(|i| i.as_object_mut()) {
        info.retain(|k, _| !k.ends_with("_s") && !k.ends_with("_seconds"));
    }
    if let Some(curve) = o.get_mut("loss_curve").and_then(|c| c.as_array_mut()) {
        for p in curve {
            p.as_object_mut().unwrap().remove("seconds");
        }
    }
    v
}

/// The parquet bytes and comparable record of one unit folder.
fn unit_result(dir: &Path, fold: &str) -> (Vec<u8>, serde_json::Value) {
    (
        std::fs::read(dir.join(format!("fold-{fold}.parquet"))).unwrap(),
        comparable_record(&dir.join(format!("fold-{fold}.json"))),
    )
}

#[test]
fn damaged_units_are_not_cached_and_recompute_to_identical_bytes() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "d.toml", SPEC);
    run_ok(t.path(), &["run", "--quiet", "d.toml"]);
    let units = plan(t.path(), "d.toml");
    assert_eq!(units.len(), 3);
    assert!(units.iter().all(|u| u.1));
    let dir = |i: usize| t.path().join("results/d").join(&units[i].0);
    let before: Vec<_> = (0..3).map(|i| unit_result(&dir(i), &units[i].2)).collect();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir(0).join("unit.json")).unwrap()).unwrap();
    assert_eq!(manifest["hash"], units[0].0.as_str());
    let names: Vec<&str> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    let (json0, pq0) = (
        format!("fold-{}.json", units[0].2),
        format!("fold-{}.parquet", units[0].2),
    );
    assert!(
        names.contains(&json0.as_str()) && names.contains(&pq0.as_str()),
        "{names:?}"
    );

    // 0: the fold table truncated; 1: the record edited (same length); 2: the manifest gone.
    let pq = dir(0).join(&pq0);
    let bytes = std::fs::read(&pq).unwrap();
    std::fs::write(&pq, &bytes[..bytes.len() / 2]).unwrap();
    let rec = dir(1).join(format!("fold-{}.json", units[1].2));
    let text = std::fs::read_to_string(&rec).unwrap();
    assert!(text.contains("\"seed\": 7"));
    std::fs::write(&rec, text.replacen("\"seed\": 7", "\"seed\": 8", 1)).unwrap();
    std::fs::remove_file(dir(2).join("unit.json")).unwrap();

    assert_eq!(
        plan(t.path(), "d.toml")
            .iter()
            .map(|u| u.1)
            .collect::<Vec<_>>(),
        [false, false, false],
        "plan shows damaged units as not cached"
    );
    let table = stdout(&run_ok(t.path(), &["plan", "d.toml"]));
    assert!(table.contains("3 units: 0 cached, 3 pending"), "{table}");

    let out = run_ok(t.path(), &["run", "--jobs", "1", "d.toml"]);
    let err = stderr(&out);
    for want in [
        format!("unit {}: {pq0}: size mismatch", units[0].0),
        format!(
            "unit {}: fold-{}.json: hash mismatch",
            units[1].0, units[1].2
        ),
        format!("unit {}: unit.json: missing", units[2].0),
    ] {
        assert!(err.contains(&want), "`{want}` in\n{err}");
    }
    assert!(err.matches("; recomputing").count() >= 3, "{err}");
    assert!(
        stdout(&out).contains("3 units: 3 run, 0 cached"),
        "{}",
        stdout(&out)
    );
    for i in 0..3 {
        assert_eq!(
            unit_result(&dir(i), &units[i].2),
            before[i],
            "unit {i} recomputed to the same bytes"
        );
        // The damaged folder was moved aside, not deleted.
        let aside = t
            .path()
            .join("results/d")
            .join(format!("{}.bad-1", units[i].0));
        assert!(aside.is_dir(), "{} kept aside", aside.display());
    }
    assert_eq!(
        std::fs::read(
            t.path()
                .join("results/d")
                .join(format!("{}.bad-1", units[0].0))
                .join(&pq0)
        )
        .unwrap()
        .len(),
        bytes.len() / 2
    );
    assert!(plan(t.path(), "d.toml").iter().all(|u| u.1));
    // A file the manifest does not list makes the unit unverified too.
    std::fs::write(dir(0).join("notes.txt"), b"mine").unwrap();
    assert!(!plan(t.path(), "d.toml")[0].1);
    let out = run_ok(t.path(), &["run", "d.toml"]);
    assert!(
        stderr(&out).contains("notes.txt: not listed in unit.json; recomputing"),
        "{}",
        stderr(&out)
    );
    assert_eq!(unit_result(&dir(0), &units[0].2), before[0]);
    assert!(t
        .path()
        .join("results/d")
        .join(format!("{}.bad-2", units[0].0))
        .join("notes.txt")
        .is_file());
}

fn lock_json(pid: i64, host: &str, boot: &str, start: u64) -> String {
    format!(
        "{}\n",
        serde_json::json!({"pid": pid, "host": host, "boot_id": boot, "start_time": start, "token": "planted"})
    )
}

#[test]
fn a_lock_with_a_reused_pid_is_taken_over() {
    use bedpose::runner::lock::{boot_id, hostname, process_start_time};
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "r.toml", SPEC);
    let units = plan(t.path(), "r.toml");
    let lock = t
        .path()
        .join("results/r")
        .join(format!("{}.lock", units[0].0));
    std::fs::create_dir_all(lock.parent().unwrap()).unwrap();
    // pid 1 is alive, on this host and boot, but it started at another time than the lock says.
    let start = process_start_time(1).expect("/proc/1/stat");
    std::fs::write(&lock, lock_json(1, &hostname(), &boot_id(), start + 1000)).unwrap();
    let t0 = Instant::now();
    let out = run_ok(t.path(), &["run", "--jobs", "1", "r.toml"]);
    assert!(stdout(&out).contains("3 units: 3 run"), "{}", stdout(&out));
    assert!(t0.elapsed() < Duration::from_secs(120));
    assert!(!lock.exists(), "the lock was taken over, then released");
    // Another boot of this host: stale too.
    std::fs::remove_dir_all(t.path().join("results")).unwrap();
    std::fs::create_dir_all(lock.parent().unwrap()).unwrap();
    std::fs::write(&lock, lock_json(1, &hostname(), "another-boot", start)).unwrap();
    let out = run_ok(t.path(), &["run", "--jobs", "1", "r.toml"]);
    assert!(stdout(&out).contains("3 units: 3 run"), "{}", stdout(&out));
}

#[test]
fn a_lock_from_another_host_is_waited_for_then_given_up() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "f.toml", SPEC);
    let units = plan(t.path(), "f.toml");
    let lock = t
        .path()
        .join("results/f")
        .join(format!("{}.lock", units[0].0));
    std::fs::create_dir_all(lock.parent().unwrap()).unwrap();
    let planted = lock_json(4242, "some-other-host", "their-boot", 99);
    std::fs::write(&lock, &planted).unwrap();
    let t0 = Instant::now();
    let out = bedpose(t.path())
        .env("BEDPOSE_LOCK_TIMEOUT", "1000") // the flag wins
        .args(["run", "--jobs", "1", "--lock-timeout", "1.5", "f.toml"])
        .output()
        .unwrap();
    let waited = t0.elapsed();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}\n{}",
        stdout(&out),
        stderr(&out)
    );
    assert!(waited >= Duration::from_millis(1500), "{waited:?}");
    let text = stdout(&out);
    assert!(
        text.contains("3 units: 2 run, 0 cached, 1 failed"),
        "{text}"
    );
    for want in [
        format!(
            "gave up waiting for the lock {}",
            Path::new("results/f")
                .join(format!("{}.lock", units[0].0))
                .display()
        ),
        "held by pid 4242 on host some-other-host".to_string(),
        "--lock-timeout".to_string(),
    ] {
        assert!(text.contains(&want), "`{want}` in\n{text}");
    }
    assert!(
        stderr(&out).contains("locked by pid 4242 on host some-other-host; waiting"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        std::fs::read_to_string(&lock).unwrap(),
        planted,
        "a foreign lock is never taken over"
    );
    // A bad timeout is bad input.
    let out = bedpose(t.path())
        .env("BEDPOSE_LOCK_TIMEOUT", "soon")
        .args(["run", "f.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("BEDPOSE_LOCK_TIMEOUT"),
        "{}",
        stderr(&out)
    );
    let out = bedpose(t.path())
        .args(["run", "--lock-timeout=-1", "f.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--lock-timeout"), "{}", stderr(&out));
}

#[test]
fn report_refuses_competing_units_and_never_reads_partial_folders() {
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "c.toml", SPEC);
    run_ok(t.path(), &["run", "--quiet", "c.toml"]);
    let first = plan(t.path(), "c.toml");
    // A `.partial` copy of a finished unit (same spec, point, fold) is not read.
    let res = t.path().join("results");
    let src = res.join("c").join(&first[0].0);
    let partial = res
        .join("c")
        .join(format!("{}.partial", "00000000deadbeef"));
    std::fs::create_dir_all(&partial).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), partial.join(e.file_name())).unwrap();
    }
    let out = run_ok(t.path(), &["report", "results", "--out", "rep1"]);
    assert!(stdout(&out).contains("from 3 fold(s)"), "{}", stdout(&out));
    // The same spec name with another seed: a second set of units beside the first.
    write_spec(t.path(), "c.toml", &SPEC.replace("seed = 7", "seed = 8"));
    run_ok(t.path(), &["run", "--quiet", "c.toml"]);
    let second = plan(t.path(), "c.toml");
    let out = bedpose(t.path())
        .args(["report", "results", "--out", "rep2"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}\n{}",
        stdout(&out),
        stderr(&out)
    );
    let err = stderr(&out);
    // The refusal names the first fold (in fold id order) with competing units.
    let f0 = first.iter().min_by(|a, b| a.2.cmp(&b.2)).unwrap();
    let s0 = second.iter().find(|u| u.2 == f0.2).unwrap();
    let code = format!(
        "(code {}+epoch{})",
        env!("CARGO_PKG_VERSION"),
        bedpose::runner::RESULTS_EPOCH
    );
    for want in [
        format!("fold {} has 2 competing units", f0.2),
        format!("{} {code}", Path::new("results/c").join(&f0.0).display()),
        format!("{} {code}", Path::new("results/c").join(&s0.0).display()),
    ] {
        assert!(err.contains(&want), "`{want}` in\n{err}");
    }
    assert!(!err.contains("deadbeef"), "{err}");
    // The spec itself picks its current units by hash.
    let out = run_ok(t.path(), &["report", "c.toml", "--out", "rep3"]);
    assert!(stdout(&out).contains("from 3 fold(s)"), "{}", stdout(&out));
    // Giving the work folder itself is refused.
    let out = bedpose(t.path())
        .args(["report"])
        .arg(&partial)
        .args(["--out", "rep4"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

/// Run `bedpose run` with `BEDPOSE_TEST_KILL_AT=<point>`: true when it killed itself there,
/// false when it finished without reaching it.
fn run_killed_at(cwd: &Path, spec: &str, point: &str) -> bool {
    let out = bedpose(cwd)
        .env("BEDPOSE_TEST_KILL_AT", point)
        .args(["run", "--jobs", "1", spec])
        .output()
        .unwrap();
    match out.status.signal() {
        Some(libc::SIGKILL) => {
            assert!(
                stderr(&out).contains(&format!(
                    "killing this process at {}",
                    point.split('#').next().unwrap()
                )),
                "{}",
                stderr(&out)
            );
            true
        }
        _ => {
            assert!(
                out.status.success(),
                "{point}: {:?}\n{}\n{}",
                out.status,
                stdout(&out),
                stderr(&out)
            );
            false
        }
    }
}

fn files(dir: &Path) -> BTreeMap<String, u64> {
    entries_under(dir)
        .into_iter()
        .filter(|f| dir.join(f).is_file())
        .map(|f| {
            let n = std::fs::metadata(dir.join(&f)).unwrap().len();
            (f, n)
        })
        .collect()
}

#[test]
fn a_convnet_unit_killed_anywhere_finishes_as_an_uninterrupted_one() {
    let t = tempfile::tempdir().unwrap();
    let spec = "seed = 5\n[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 6\ntest_stride = 8\n[model]\nkind = \"direct\"\nmc_passes = 2\n[train]\nepochs = 6\nbatch = 16\ncheckpoint_every = 1\n[folds]\nholdout = [4]\n";
    write_spec(t.path(), "k.toml", spec);
    let units = plan(t.path(), "k.toml");
    assert_eq!(units.len(), 1);
    let (hash, fold) = (&units[0].0, &units[0].2);
    let t0 = Instant::now();
    run_ok(
        t.path(),
        &["run", "--quiet", "--results", "reference", "k.toml"],
    );
    eprintln!("uninterrupted ConvNet unit: {:?}", t0.elapsed());
    let reference = t.path().join("reference/k").join(hash);

    // Kills at every step of writing, in the order one unit reaches them (each run resumes what
    // the killed one left): the first checkpoint of a run has nothing to move aside, so the
    // second run is killed at epoch 3, the third at epoch 4.
    let mut killed = Vec::new();
    for point in ["ckpt-written#1", "ckpt-aside#1", "ckpt-renamed#1"] {
        if run_killed_at(t.path(), "k.toml", point) {
            killed.push(point);
        }
    }
    // A kill at a time: once epoch 5's checkpoint is on disk, somewhere in epoch 6.
    let state = t
        .path()
        .join("results/k")
        .join(format!("{hash}.partial/checkpoint/checkpoint.json"));
    let epoch_on_disk = || -> u64 {
        std::fs::read_to_string(&state)
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|v| v["epoch"].as_u64())
            .unwrap_or(0)
    };
    assert_eq!(
        epoch_on_disk(),
        4,
        "killed right after epoch 4's checkpoint went in"
    );
    let mut child = bedpose(t.path())
        .args(["run", "--quiet", "--jobs", "1", "k.toml"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let w0 = Instant::now();
    while epoch_on_disk() < 5 && w0.elapsed() < Duration::from_secs(300) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before epoch 5 was seen"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    assert_eq!(child.wait().unwrap().signal(), Some(libc::SIGKILL));
    for point in [
        "trained-weights",
        "trained-json",
        "unit-parquet",
        "unit-record",
        "unit-manifest",
    ] {
        if run_killed_at(t.path(), "k.toml", point) {
            killed.push(point);
        }
    }
    assert_eq!(
        killed,
        [
            "ckpt-written#1",
            "ckpt-aside#1",
            "ckpt-renamed#1",
            "trained-weights",
            "trained-json",
            "unit-parquet",
            "unit-record",
            "unit-manifest"
        ],
        "each run was killed where it was told"
    );
    assert!(
        !t.path().join("results/k").join(hash).exists(),
        "nothing published yet"
    );
    let out = run_ok(t.path(), &["run", "--jobs", "1", "k.toml"]);
    assert!(stdout(&out).contains("1 units: 1 run"), "{}", stdout(&out));
    let done = t.path().join("results/k").join(hash);
    assert_eq!(
        std::fs::read(done.join(format!("fold-{fold}.parquet"))).unwrap(),
        std::fs::read(reference.join(format!("fold-{fold}.parquet"))).unwrap(),
        "parquet identical to an uninterrupted run"
    );
    assert_eq!(
        std::fs::read(done.join("weights.npz")).unwrap(),
        std::fs::read(reference.join("weights.npz")).unwrap(),
        "weights identical to an uninterrupted run"
    );
    assert_eq!(
        comparable_record(&done.join(format!("fold-{fold}.json"))),
        comparable_record(&reference.join(format!("fold-{fold}.json")))
    );
    assert_eq!(
        files(&done).keys().collect::<Vec<_>>(),
        files(&reference).keys().collect::<Vec<_>>(),
        "the same files, no checkpoint left over"
    );
    let leftovers: Vec<String> = entries_under(&t.path().join("results"))
        .into_iter()
        .filter(|f| {
            f.ends_with(".lock")
                || f.contains(".partial")
                || f.contains(".tmp")
                || f.contains("checkpoint")
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert!(plan(t.path(), "k.toml")[0].1);
}
