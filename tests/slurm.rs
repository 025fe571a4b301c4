//! `plan --emit slurm` on a real single-node Slurm cluster (Debian's slurm-wlm, started by
//! `.ci/slurm-up`): the submit script's prepare job and unit array compute the same bytes as a
//! local `bedpose run`, a pre-training stage included; an array task cancelled before it ran
//! leaves exactly its unit pending, and the re-emitted script submits that unit alone. Skipped,
//! saying so, where no cluster answers `sinfo` (CI starts one).

use crate::util::{bedpose_in, entries_under, plan_units, stderr, stdout, write_spec};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// A kinematic ConvNet with its pre-training stage, 3 LOSO folds (tiny and short).
const KIN: &str = "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\ntrain_stride = 8\ntest_stride = 8\n[model]\nkind = \"kinematic\"\nmc_passes = 2\npretrain = { epochs = 1, stride = 16 }\n[train]\nepochs = 1\nbatch = 16\n";
const MEAN: &str =
    "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";

fn cluster() -> Result<(), String> {
    let out = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .map_err(|e| format!("no `sinfo` ({e}); run .ci/slurm-up"))?;
    let states = String::from_utf8_lossy(&out.stdout);
    if out.status.success()
        && ["idle", "mixed", "alloc"]
            .iter()
            .any(|s| states.contains(s))
    {
        Ok(())
    } else {
        Err(format!(
            "no Slurm node is up (sinfo: {} {}); run .ci/slurm-up",
            states.trim(),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// `bash <script>` with `env`; returns (prepare job id, unit array id).
fn submit(cwd: &Path, script: &str, env: &[(&str, &str)]) -> (String, String) {
    let path = cwd.join("submit.sh");
    std::fs::write(&path, script).unwrap();
    let mut c = Command::new("bash");
    c.arg(&path).current_dir(cwd);
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    let text = stdout(&out);
    let line = text
        .lines()
        .find(|l| l.starts_with("bedpose: submitted prepare job "))
        .unwrap_or_else(|| panic!("no submission line in: {text}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    (words[4].to_string(), words[8].to_string())
}

fn emit(cwd: &Path, specs: &[&str]) -> String {
    let out = bedpose_in(cwd)
        .args(["plan", "--emit", "slurm", "--slurm-cpus", "1"])
        .args(specs)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    stdout(&out)
}

fn scontrol(args: &[&str]) {
    let out = Command::new("scontrol").args(args).output().unwrap();
    assert!(out.status.success(), "scontrol {args:?}: {}", stderr(&out));
}

/// Wait until none of `jobs` is queued or running.
fn wait_for(jobs: &[&str], logs: &Path) {
    let t0 = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-o", "%i %T", "-j", &jobs.join(",")])
            .output()
            .unwrap();
        let q = stdout(&out);
        if q.trim().is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "Slurm jobs still queued after 600 s:\n{q}\nlogs: {:?}",
            entries_under(logs)
        );
        std::thread::sleep(Duration::from_millis(250));
    }
}

/// The Parquet and weight files under `results`, by path (logs and work folders left out).
fn result_bytes(results: &Path) -> BTreeMap<String, Vec<u8>> {
    entries_under(results)
        .into_iter()
        .filter(|f| {
            (f.ends_with(".parquet") || f.ends_with(".npz"))
                && !f.contains(".partial")
                && !f.contains("slurm-logs")
        })
        .map(|f| {
            let b = std::fs::read(results.join(&f)).unwrap();
            (f, b)
        })
        .collect()
}

fn logs_text(logs: &Path) -> String {
    entries_under(logs)
        .iter()
        .map(|f| {
            format!(
                "--- {f}\n{}",
                std::fs::read_to_string(logs.join(f)).unwrap_or_default()
            )
        })
        .collect()
}

#[test]
fn a_slurm_array_computes_what_a_local_run_does_and_resubmits_a_cancelled_task() {
    if let Err(why) = cluster() {
        eprintln!("skipped: slurm::a_slurm_array_computes_what_a_local_run_does: {why}");
        return;
    }
    let t = tempfile::tempdir().unwrap();
    write_spec(t.path(), "kin.toml", KIN);
    write_spec(t.path(), "mean.toml", MEAN);
    let specs = ["kin.toml", "mean.toml"];
    let logs = t.path().join("results/slurm-logs");

    // 1. Submitted held; one array task cancelled before anything runs; then released.
    let script = emit(t.path(), &specs);
    assert!(script.contains("#SBATCH --array=0-5"), "{script}");
    let (prep, array) = submit(t.path(), &script, &[("SBATCH_HOLD", "1")]);
    let cancelled = Command::new("scancel")
        .arg(format!("{array}_0"))
        .status()
        .unwrap();
    assert!(cancelled.success());
    scontrol(&["release", &prep]);
    scontrol(&["release", &array]);
    wait_for(&[&prep, &array], &logs);
    let pending: Vec<String> = specs
        .iter()
        .flat_map(|s| plan_units(t.path(), s))
        .filter(|u| !u.1)
        .map(|u| u.0)
        .collect();
    assert_eq!(
        pending.len(),
        1,
        "exactly the cancelled task's unit is missing: {pending:?}\n{}",
        logs_text(&logs)
    );
    assert!(
        script.contains(&format!("  {}\n", pending[0])),
        "the missing unit is one of the array's"
    );

    // 2. Re-emitted: an array of that one unit; it completes the set.
    let again = emit(t.path(), &specs);
    assert!(again.contains("#SBATCH --array=0-0"), "{again}");
    assert!(again.contains(&format!("  {}\n", pending[0])), "{again}");
    let (prep2, array2) = submit(t.path(), &again, &[]);
    wait_for(&[&prep2, &array2], &logs);
    assert!(
        specs
            .iter()
            .flat_map(|s| plan_units(t.path(), s))
            .all(|u| u.1),
        "every unit cached after the resubmission:\n{}",
        logs_text(&logs)
    );
    let log = logs_text(&logs);
    assert!(log.contains("prepared"), "the prepare job's log: {log}");

    // 3. The same bytes as a local run.
    let out = bedpose_in(t.path())
        .args(["run", "--quiet", "--results", "local"])
        .args(specs)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let (slurm, local) = (
        result_bytes(&t.path().join("results")),
        result_bytes(&t.path().join("local")),
    );
    assert_eq!(
        slurm.keys().collect::<Vec<_>>(),
        local.keys().collect::<Vec<_>>()
    );
    assert!(
        slurm.keys().any(|k| k.starts_with("_stages/")),
        "the stage's weights: {:?}",
        slurm.keys()
    );
    for (k, v) in &slurm {
        assert!(
            v == &local[k],
            "{k}: Slurm's bytes differ from the local run's"
        );
    }
}
