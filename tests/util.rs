//! Helpers shared by the end-to-end tests: the `bedpose` command, simulated datasets, file
//! walkers, file hashes, and children started at a pause point. The reference tools (Python)
//! are run through `bedpose::core::reference`.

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

/// The sha256 (hex) of a file's bytes.
pub fn sha256_file(path: &Path) -> String {
    use sha2::{Digest, Sha256};
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    hex::encode(Sha256::digest(&bytes))
}

/// A child process that is killed (SIGKILL) and reaped when dropped, so that a failing test
/// leaves no process behind.
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Wait for `child` to exit; panics when it has not within `timeout_s` seconds.
pub fn wait_timeout(child: &mut std::process::Child, timeout_s: u64) -> std::process::ExitStatus {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            return st;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(timeout_s),
            "the child did not exit within {timeout_s} s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Start `cmd` paused at the pause point `at` (`core::test_hooks`: `BEDPOSE_TEST_PAUSE_AT`),
/// its output going to files beside `pause_file`, and wait until it has paused there: the file
/// `pause_file` appears. Panics, with the child's output, when the child exits first or does not
/// pause within `timeout_s` seconds.
pub fn start_paused(
    mut cmd: std::process::Command,
    at: &str,
    pause_file: &Path,
    timeout_s: u64,
) -> KillOnDrop {
    let log = |ext: &str| {
        let p = pause_file.with_extension(ext);
        (std::fs::File::create(&p).expect("log file"), p)
    };
    let ((out, out_p), (err, err_p)) = (log("stdout"), log("stderr"));
    let _ = std::fs::remove_file(pause_file);
    cmd.env("BEDPOSE_TEST_PAUSE_AT", at)
        .env("BEDPOSE_TEST_PAUSE_FILE", pause_file)
        .stdout(out)
        .stderr(err);
    let mut child = KillOnDrop(cmd.spawn().expect("spawn bedpose"));
    let t0 = std::time::Instant::now();
    let logs = || {
        format!(
            "stdout:\n{}\nstderr:\n{}",
            std::fs::read_to_string(&out_p).unwrap_or_default(),
            std::fs::read_to_string(&err_p).unwrap_or_default()
        )
    };
    loop {
        if pause_file.exists() {
            return child;
        }
        if let Some(st) = child.0.try_wait().expect("try_wait") {
            panic!(
                "the child exited ({st}) before pausing at `{at}`:\n{}",
                logs()
            );
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(timeout_s),
            "the child did not pause at `{at}` within {timeout_s} s:\n{}",
            logs()
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

static SHARED_DATA_DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

/// Runs when the test process exits: the shared data folder goes with it.
extern "C" fn remove_shared_data_dir() {
    if let Some(d) = SHARED_DATA_DIR.get() {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// One simulated-data folder (`BEDPOSE_DATA_DIR`) for every test of this process that runs specs
/// with `simulate = {…}`: the `tiny` study is simulated once (under the dataset lock, which the
/// parallel tests thereby exercise) and the folder is removed when the process exits.
pub fn shared_data_dir() -> PathBuf {
    SHARED_DATA_DIR
        .get_or_init(|| {
            let d = std::env::temp_dir().join(format!("bedpose-tests-data-{}", std::process::id()));
            std::fs::create_dir_all(&d).unwrap();
            // SAFETY: registers a plain `extern "C"` function with no arguments.
            assert_eq!(unsafe { libc::atexit(remove_shared_data_dir) }, 0);
            d
        })
        .clone()
}

/// `bedpose` in `cwd` with the shared data folder and every test hook cleared (a test sets the
/// one it wants).
pub fn bedpose_in(cwd: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(exe());
    c.current_dir(cwd)
        .env("BEDPOSE_DATA_DIR", shared_data_dir())
        .env_remove("BEDPOSE_TEST_KILL_AT")
        .env_remove("BEDPOSE_TEST_PAUSE_AT")
        .env_remove("BEDPOSE_TEST_PAUSE_FILE")
        .env_remove("BEDPOSE_LOCK_TIMEOUT");
    c
}

/// A command's standard output, as text.
pub fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A command's standard error, as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Write a spec file `dir/name`; returns its path.
pub fn write_spec(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// (hash, cached, fold) of each unit of `spec`, from `bedpose plan --emit json` in `cwd`.
pub fn plan_units(cwd: &Path, spec: &str) -> Vec<(String, bool, String)> {
    let out = bedpose_in(cwd)
        .args(["plan", "--emit", "json", spec])
        .output()
        .unwrap();
    assert!(out.status.success(), "plan {spec}: {}", stderr(&out));
    stdout(&out)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["hash"].as_str().unwrap().to_string(),
                v["cached"].as_bool().unwrap(),
                v["fold"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

/// What a run of `bedpose` under a memory cap and a deadline did ([`run_limited`]).
pub struct Limited {
    pub code: Option<i32>,
    /// The signal that ended it (an abort, a stack overflow, the kernel's OOM killer).
    pub signal: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    pub took: std::time::Duration,
    /// Killed at the deadline.
    pub hung: bool,
}

impl Limited {
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }
    /// How it ended, in words, for a failing assertion.
    pub fn ending(&self) -> String {
        match (self.hung, self.code, self.signal) {
            (true, ..) => format!("killed at the deadline after {:?} (a hang)", self.took),
            (_, Some(c), _) => format!("exit code {c}"),
            (_, None, Some(s)) => {
                format!("killed by signal {s} (abort, stack overflow or out of memory)")
            }
            _ => "no exit status".into(),
        }
    }
}

impl std::fmt::Display for Limited {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} after {:?}\nstdout: {}\nstderr: {}",
            self.ending(),
            self.took,
            self.stdout,
            self.stderr
        )
    }
}

/// The memory cap (`ulimit -v`, KiB of address space) and the deadline of a [`run_limited`].
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    pub memory_kib: u64,
    pub timeout: std::time::Duration,
}

/// Run `bedpose <args>` under `limits`: a shell sets `ulimit -v` and execs the binary, which is
/// killed at the deadline. Its stdout and stderr go to the files `logs` names (a pipe could fill
/// and block it) and are read back. `configure` sets the working folder and the environment.
pub fn run_limited(
    args: &[&std::ffi::OsStr],
    logs: (&Path, &Path),
    limits: Limits,
    configure: impl FnOnce(&mut std::process::Command),
) -> Limited {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let (out_path, err_path) = logs;
    let t0 = std::time::Instant::now();
    let mut c = std::process::Command::new("sh");
    c.arg("-c")
        .arg(format!(
            "ulimit -v {} && exec \"$0\" \"$@\"",
            limits.memory_kib
        ))
        .arg(exe())
        .args(args)
        // Bounded malloc arenas: the address-space limit counts their reservations.
        .env("MALLOC_ARENA_MAX", "2")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(out_path).unwrap())
        .stderr(std::fs::File::create(err_path).unwrap());
    configure(&mut c);
    let mut child = c.spawn().expect("sh");
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if t0.elapsed() > limits.timeout {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    Limited {
        code: status.and_then(|s| s.code()),
        signal: status.and_then(|s| s.signal()),
        stdout: std::fs::read_to_string(out_path).unwrap_or_default(),
        stderr: std::fs::read_to_string(err_path).unwrap_or_default(),
        took: t0.elapsed(),
        hung: status.is_none(),
    }
}

/// Run `bedpose <args>` in `dir` under `ulimit -v <memory_kib>` with its data folder in `dir`,
/// killed at `timeout`; its output goes through the files `.stdout` and `.stderr` in `dir`.
pub fn bedpose_limited(
    dir: &Path,
    args: &[&str],
    memory_kib: u64,
    timeout: std::time::Duration,
    env: &[(&str, &str)],
) -> Limited {
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
    run_limited(
        &args,
        (&dir.join(".stdout"), &dir.join(".stderr")),
        Limits {
            memory_kib,
            timeout,
        },
        |c| {
            c.current_dir(dir).env("BEDPOSE_DATA_DIR", dir.join("data"));
            for (k, v) in env {
                c.env(k, v);
            }
        },
    )
}
