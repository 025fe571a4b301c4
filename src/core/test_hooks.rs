//! Deterministic test hooks for the end-to-end tests, so that a test can stop the binary at a
//! known place (to kill it there, or to interrupt it) without sleeping and hoping. Both kinds
//! take a point's name, `<name>` or `<name>#<k>` (the k-th arrival in this process, 1-based);
//! without their environment variable they are one lookup and nothing else.
//!
//! **Pause points.**
//! With `BEDPOSE_TEST_PAUSE_AT=<name>` (or `<name>#<k>`: the k-th time this process reaches a
//! point of that name, 1-based), the matching [`pause_point`] creates the file named by
//! `BEDPOSE_TEST_PAUSE_FILE` (its content: the process id and the point's name) and then waits:
//! until the process is killed, until that file is removed (which lets it go on), or, for
//! [`pause_point_until`], until its `stop` condition holds (a SIGINT seen by the caller). Without
//! the variable a pause point is one environment lookup and nothing else.
//!
//! Where the points are: `epoch<N>` after the N-th epoch of a ConvNet training, once that
//! epoch's checkpoint (if one is due) is on disk ([`after_epoch`], called by
//! `models::convnet::train`); `unit-computed`, after a unit's model has run and before anything
//! of it is written (its lock held; the runner). Both stop waiting when the run is interrupted
//! (SIGINT).
//!
//! **Kill points.** With `BEDPOSE_TEST_KILL_AT=<name>` the matching [`kill_point`] kills the
//! process with SIGKILL, no clean-up at all, as `kill -9`. Points: `unit-parquet`,
//! `unit-record`, `unit-manifest` (after writing each of a unit's files, before publishing);
//! `ckpt-written` (a checkpoint's temporary folder is complete), `ckpt-aside` (the previous
//! checkpoint was moved aside), `ckpt-renamed` (the new one is in place, the old one not yet
//! deleted); `trained-weights`, `trained-json` (the finished weights, then their marker,
//! written; the checkpoint not yet deleted); `replace-staged`, `replace-old-moved`,
//! `replace-new-in-place`, `replace-old-removed` (the steps of replacing a folder by a staged one,
//! [`super::replace`]: a dataset written by `simulate` or an importer).

use super::progress::Progress;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// The point to pause at: `<name>` or `<name>#<k>`.
pub const PAUSE_AT_ENV: &str = "BEDPOSE_TEST_PAUSE_AT";
/// The file created once paused.
pub const PAUSE_FILE_ENV: &str = "BEDPOSE_TEST_PAUSE_FILE";
/// The point to kill this process at: `<name>` or `<name>#<k>`.
pub const KILL_AT_ENV: &str = "BEDPOSE_TEST_KILL_AT";

/// How many times this process reached the point named by `BEDPOSE_TEST_PAUSE_AT`.
static HITS: AtomicUsize = AtomicUsize::new(0);

/// The pause point `epoch<epoch>` of a training loop, after that epoch (and its checkpoint);
/// it stops waiting when `progress` says the run is cancelled.
pub fn after_epoch(epoch: usize, progress: &dyn Progress) {
    if std::env::var_os(PAUSE_AT_ENV).is_none() {
        return;
    }
    pause_point_until(&format!("epoch{epoch}"), || progress.cancelled());
}

/// `<name>` → (name, 1); `<name>#<k>` → (name, k).
fn parse(spec: &str) -> (&str, usize) {
    match spec.rsplit_once('#') {
        Some((name, k)) => match k.parse::<usize>() {
            Ok(k) => (name, k.max(1)),
            Err(_) => (spec, 1),
        },
        None => (spec, 1),
    }
}

/// Pause here when `BEDPOSE_TEST_PAUSE_AT` names this point (see the module's documentation).
pub fn pause_point(name: &str) {
    pause_point_until(name, || false);
}

/// [`pause_point`], which also stops waiting as soon as `stop()` holds.
pub fn pause_point_until(name: &str, stop: impl Fn() -> bool) {
    let Ok(spec) = std::env::var(PAUSE_AT_ENV) else {
        return;
    };
    let (want, nth) = parse(&spec);
    if want != name {
        return;
    }
    if HITS.fetch_add(1, Ordering::SeqCst) + 1 != nth {
        return;
    }
    let file = std::env::var_os(PAUSE_FILE_ENV).map(PathBuf::from);
    if let Some(f) = &file {
        // Written whole, then renamed: whoever sees the file sees its content.
        let tmp = f.with_extension("pausing");
        let _ = std::fs::write(&tmp, format!("{} {name}\n", std::process::id()));
        let _ = std::fs::rename(&tmp, f);
    }
    loop {
        if stop() || file.as_ref().is_some_and(|f| !f.exists()) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Kill this process (SIGKILL) if `BEDPOSE_TEST_KILL_AT` names `point` and this is the chosen
/// arrival at it (arrivals are counted per point name).
pub fn kill_point(point: &str) {
    let Ok(spec) = std::env::var(KILL_AT_ENV) else {
        return;
    };
    let (name, k) = parse(spec.trim());
    if name != point {
        return;
    }
    static SEEN: Mutex<Option<HashMap<String, usize>>> = Mutex::new(None);
    let n = {
        let mut g = SEEN.lock().unwrap_or_else(|p| p.into_inner());
        let c = g
            .get_or_insert_with(HashMap::new)
            .entry(point.to_string())
            .or_insert(0);
        *c += 1;
        *c
    };
    if n == k {
        eprintln!("{KILL_AT_ENV}: killing this process at {point} (#{n})");
        // SAFETY: sending SIGKILL to ourselves; nothing runs after it.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::parse;

    #[test]
    fn names_and_counts_parse() {
        assert_eq!(parse("epoch1"), ("epoch1", 1));
        assert_eq!(parse("epoch1#3"), ("epoch1", 3));
        assert_eq!(parse("epoch1#0"), ("epoch1", 1));
        assert_eq!(parse("a#b"), ("a#b", 1));
    }
}
