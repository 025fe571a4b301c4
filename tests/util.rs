//! Helpers shared by the end-to-end tests: the `bedpose` command, simulated datasets, file
//! walkers, and the Python probe.

use assert_cmd::Command;
use std::path::{Path, PathBuf};

/// The path of the `bedpose` executable under test.
pub fn exe() -> PathBuf {
    assert_cmd::cargo::cargo_bin("bedpose")
}

/// A command running the `bedpose` executable (the CLI lives in the binary only).
pub fn bedpose() -> Command {
    Command::cargo_bin("bedpose").expect("bedpose binary")
}

/// `bedpose simulate --preset tiny --quiet --out <out> <extra…>`; panics, with the command's
/// output, when it fails.
pub fn simulate_tiny(out: &Path, extra: &[&str]) {
    bedpose()
        .args(["simulate", "--preset", "tiny", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .assert()
        .success();
    assert!(
        out.join("manifest.toml").is_file(),
        "`bedpose simulate` wrote no {}",
        out.join("manifest.toml").display()
    );
}

/// The `tiny` simulated preset written to `dir/tiny`; returns that folder. Fails the test when
/// the simulator fails: there is no fallback dataset.
pub fn tiny(dir: &Path) -> PathBuf {
    let out = dir.join("tiny");
    simulate_tiny(&out, &[]);
    out
}

/// Every file (not folder) under `dir` for which `pred` holds, recursively, in sorted order.
pub fn find(dir: &Path, pred: impl Fn(&Path) -> bool) -> Vec<PathBuf> {
    fn walk(dir: &Path, pred: &dyn Fn(&Path) -> bool, out: &mut Vec<PathBuf>) {
        if let Ok(rd) = std::fs::read_dir(dir) {
            let mut v: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
            v.sort();
            for p in v {
                if p.is_dir() {
                    walk(&p, pred, out);
                } else if pred(&p) {
                    out.push(p);
                }
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, &pred, &mut out);
    out
}

/// Every entry under `dir`, folders included, as paths relative to `dir`, sorted.
pub fn entries_under(dir: &Path) -> Vec<String> {
    fn walk(d: &Path, base: &Path, out: &mut Vec<String>) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                let p = e.path();
                out.push(p.strip_prefix(base).unwrap().to_string_lossy().into_owned());
                if p.is_dir() {
                    walk(&p, base, out);
                }
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// A `python3` command (with the OpenBLAS core type pinned, for hosts it misdetects).
pub fn python3() -> std::process::Command {
    let mut c = std::process::Command::new("python3");
    c.env("OPENBLAS_CORETYPE", "Haswell");
    c
}

/// Whether `python3 -c "import <module>"` succeeds.
pub fn python_has(module: &str) -> bool {
    python3()
        .args(["-c", &format!("import {module}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}
