//! Crash-test hook: `BEDPOSE_TEST_KILL_AT=<point>` (or `<point>#<k>`) makes the process kill
//! itself with SIGKILL — no clean-up at all, as `kill -9` — the first (or `k`-th) time it
//! reaches the named point. The end-to-end tests use it to crash a run at exact places while it
//! writes a unit or a checkpoint. Without the variable this does nothing.
//!
//! Points: `unit-parquet`, `unit-record`, `unit-manifest` (after writing each of a unit's
//! files, before publishing); `ckpt-written` (a checkpoint's temporary folder is complete),
//! `ckpt-aside` (the previous checkpoint was moved aside), `ckpt-renamed` (the new one is in
//! place, the old one not yet deleted); `trained-weights`, `trained-json` (the finished weights,
//! then their marker, written; the checkpoint not yet deleted).

use std::collections::HashMap;
use std::sync::Mutex;

/// Kill this process (SIGKILL) if `BEDPOSE_TEST_KILL_AT` names `point` and this is the
/// chosen arrival at it.
pub fn kill_point(point: &str) {
    let Ok(spec) = std::env::var("BEDPOSE_TEST_KILL_AT") else {
        return;
    };
    let (name, k) = match spec.split_once('#') {
        Some((n, k)) => (n, k.trim().parse::<u64>().unwrap_or(1).max(1)),
        None => (spec.as_str(), 1),
    };
    if name.trim() != point {
        return;
    }
    static SEEN: Mutex<Option<HashMap<String, u64>>> = Mutex::new(None);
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
        eprintln!("BEDPOSE_TEST_KILL_AT: killing this process at {point} (#{n})");
        // SAFETY: sending SIGKILL to ourselves; nothing runs after it.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
        }
    }
}
