//! Running the reference tools (NumPy, SciPy, scikit-learn, scikit-image) for the comparison
//! tests. A comparison may skip only when `python3` or one of its modules is absent, and then it
//! says so on the test output as `skipped: <test>: <reason>` (written to the process's stderr
//! directly, so the test harness does not swallow it). With `BEDPOSE_REQUIRE_REFERENCES=1`
//! (set by CI) a skip is a failure. Any other Python error (a script error, a crash of its
//! BLAS) always fails the test.

use std::io::Write;
use std::process::Command;

/// The environment variable that turns every skip into a failure.
pub const REQUIRE_ENV: &str = "BEDPOSE_REQUIRE_REFERENCES";

fn python() -> Command {
    let mut c = Command::new("python3");
    // numpy/scipy's bundled OpenBLAS crashes in its AVX-512 kernels on some machines.
    c.env("OPENBLAS_CORETYPE", "Haswell");
    c
}

/// Why the reference tools cannot run here, or None when `modules` all import.
pub fn unavailable(modules: &[&str]) -> Option<String> {
    let import = format!("import {}", modules.join(", "));
    match python().args(["-c", &import]).output() {
        Err(e) => Some(format!("python3 cannot be started ({e})")),
        Ok(o) if o.status.success() => None,
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            if err.contains("ModuleNotFoundError") || err.contains("ImportError") {
                Some(format!(
                    "{} not importable ({})",
                    modules.join(", "),
                    err.lines().last().unwrap_or("").trim()
                ))
            } else {
                panic!(
                    "`python3 -c '{import}'` failed with {} (not a missing module):\n{err}",
                    o.status
                )
            }
        }
    }
}

/// True when the comparison `test` can run; false (after reporting the skip) when it cannot.
/// Panics when a skip is not allowed (`BEDPOSE_REQUIRE_REFERENCES=1`).
pub fn available(test: &str, modules: &[&str]) -> bool {
    let Some(reason) = unavailable(modules) else {
        return true;
    };
    skip(test, &reason);
    false
}

/// Report that `test` cannot run here and why, on the test output; panics instead when a skip
/// is not allowed (`BEDPOSE_REQUIRE_REFERENCES=1`).
pub fn skip(test: &str, reason: &str) {
    if std::env::var(REQUIRE_ENV).is_ok_and(|v| v == "1") {
        panic!("{test}: the reference comparison cannot run: {reason} ({REQUIRE_ENV}=1 forbids skipping)");
    }
    let _ = writeln!(std::io::stderr().lock(), "skipped: {test}: {reason}");
}

/// Run `python3 -c script args…` and return its stdout; panics, with Python's stderr, when the
/// script fails. Call after [`available`].
pub fn run(script: &str, args: &[&str]) -> String {
    let o = python()
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("python3 was available a moment ago");
    if !o.status.success() {
        panic!(
            "the reference script failed with {}:\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
    }
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_module_is_a_reason_to_skip_and_a_script_error_is_not() {
        if python().arg("--version").output().is_err() {
            // No python3 at all: nothing else to check here.
            return;
        }
        let r = unavailable(&["no_such_module_bedpose"]).expect("a missing module is unavailable");
        assert!(r.contains("no_such_module_bedpose"), "{r}");
        assert!(unavailable(&["sys"]).is_none());
        let e = std::panic::catch_unwind(|| run("raise SystemExit(3)", &[])).unwrap_err();
        let msg = e.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(msg.contains("failed"), "{msg}");
    }
}
