//! Lock files: one writer per unit (and per simulated dataset, per stage).
//!
//! A lock is the file `<folder>.lock`, created with `O_EXCL`, holding one line of JSON:
//!
//! ```json
//! {"pid":4242,"host":"node7","boot_id":"6f0c…","start_time":123456789,"token":"4242-1a2b…"}
//! ```
//!
//! `boot_id` is `/proc/sys/kernel/random/boot_id`, `start_time` field 22 of `/proc/<pid>/stat`
//! (the process start time, in clock ticks since boot), `token` a value unique to this lock.
//! Locks of older versions (`pid host`) are still read.
//!
//! Staleness (a lock is taken over only when stale):
//! - held from **another host**: never stale. It is waited for; when it shows no sign of life
//!   (its content and modification time unchanged) for the lock timeout (`run --lock-timeout`, else `BEDPOSE_LOCK_TIMEOUT`
//!   seconds, default [`DEFAULT_LOCK_TIMEOUT_S`]), the wait fails with a message naming the lock
//!   file and its holder. A holder refreshes its lock's modification time every
//!   [`HEARTBEAT`] while it holds it.
//! - on **this host**: stale when the boot id differs (the machine rebooted since), when the pid
//!   is dead, or when the pid is alive but started at another time (the pid was reused). A lock
//!   without boot id or start time (an older version) is stale when its pid is dead, or when the
//!   file is older than the current boot.
//! - an empty or unparsable lock file older than 5 s is stale (its writer died while creating it).
//!
//! Takeover never removes a lock another process just took: the stale file is renamed to a unique
//! name, its content compared with what was judged stale, and only then deleted (a fresh lock
//! moved by mistake is linked back); then the lock is created with `O_EXCL` again. Release checks
//! ownership: the guard removes the file only if it still holds its own content.

use crate::core::process::{self, Gone, Identity};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime};

/// How long a lock held from another host may go without a sign of life before a waiter gives
/// up (`BEDPOSE_LOCK_TIMEOUT`, seconds).
pub const DEFAULT_LOCK_TIMEOUT_S: f64 = 600.0;
/// How often a holder refreshes its lock's modification time.
pub const HEARTBEAT: Duration = Duration::from_secs(15);
/// An unparsable lock file older than this is removed.
const GARBAGE_AGE: Duration = Duration::from_secs(5);
/// How often a waiter looks at the lock again.
const POLL: Duration = Duration::from_millis(100);

/// The lock timeout: `BEDPOSE_LOCK_TIMEOUT` (seconds, ≥ 0), else [`DEFAULT_LOCK_TIMEOUT_S`].
pub fn lock_timeout_from_env() -> Result<Duration, String> {
    match std::env::var("BEDPOSE_LOCK_TIMEOUT") {
        Err(_) => Ok(Duration::from_secs_f64(DEFAULT_LOCK_TIMEOUT_S)),
        Ok(v) => v
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite() && *s >= 0.0)
            .map(Duration::from_secs_f64)
            .ok_or_else(|| format!("expected a number of seconds (≥ 0), got `{v}`")),
    }
}

/// Who holds a lock, as its file says.
#[derive(Clone, Debug, PartialEq)]
pub struct Holder {
    pub pid: i32,
    pub host: String,
    /// Empty when unknown (an older lock).
    pub boot_id: String,
    /// Field 22 of `/proc/<pid>/stat`; None when unknown (an older lock).
    pub start_time: Option<u64>,
    pub token: String,
}

impl Holder {
    fn unknown() -> Self {
        Self {
            pid: 0,
            host: String::new(),
            boot_id: String::new(),
            start_time: None,
            token: String::new(),
        }
    }
    /// "pid 42 on host node7"
    pub fn describe(&self) -> String {
        if self.pid == 0 && self.host.is_empty() {
            return "an unknown process (the lock file is empty or unreadable)".into();
        }
        format!(
            "pid {} on host {}",
            self.pid,
            if self.host.is_empty() {
                "?"
            } else {
                &self.host
            }
        )
    }
}

/// A held lock; removed on drop if it still holds this guard's content.
#[derive(Debug)]
pub struct LockGuard {
    path: PathBuf,
    content: String,
    stop: Option<mpsc::Sender<()>>,
    heartbeat: Option<std::thread::JoinHandle<()>>,
}

impl LockGuard {
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Upper bound on a lock file (a few lines: host, boot id, pid, start time, token).
const MAX_LOCK_BYTES: u64 = 64 << 10;

/// A lock file's text (bounded, regular files only: a results folder may come from elsewhere).
fn read_lock(path: &Path) -> std::io::Result<String> {
    crate::core::fs::read_text_limited(path, MAX_LOCK_BYTES, "MAX_LOCK_BYTES")
}

impl Drop for LockGuard {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(h) = self.heartbeat.take() {
            let _ = h.join();
        }
        // Only our own lock: after a (wrong) takeover the file may be someone else's.
        if read_lock(&self.path).is_ok_and(|c| c == self.content) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: buf is valid for buf.len() bytes; gethostname NUL-terminates on success (or truncates).
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr() as *mut libc::c_char, buf.len()) };
    if rc != 0 {
        return "unknown".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

pub use crate::core::process::{boot_id, process_start_time};

/// The time this machine booted (`btime` of `/proc/stat`).
fn boot_time() -> Option<SystemTime> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let secs: u64 = stat
        .lines()
        .find_map(|l| l.strip_prefix("btime "))?
        .trim()
        .parse()
        .ok()?;
    Some(SystemTime::UNIX_EPOCH + Duration::from_secs(secs))
}

/// Whether a lock's holder on this host may still be running, by the crate's one liveness check
/// (`core::process::check`: another boot and a reused pid count as ended; an unknown boot id or
/// start time falls back to whether the pid exists).
fn holder_alive(h: &Holder) -> Result<(), Gone> {
    process::check(&Identity {
        pid: h.pid,
        boot_id: h.boot_id.clone(),
        start_time: h.start_time,
    })
}

/// Whether some process has pid `pid` on this host (the liveness check without an identity).
pub fn pid_alive(pid: i32) -> bool {
    process::pid_exists(pid)
}

/// This process as a lock holder.
fn me() -> Holder {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let pid = std::process::id() as i32;
    let nanos = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    Holder {
        pid,
        host: hostname(),
        boot_id: boot_id(),
        start_time: process_start_time(pid),
        token: format!(
            "{pid}-{nanos:x}-{}",
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ),
    }
}

fn encode(h: &Holder) -> String {
    let mut s = serde_json::json!({
        "pid": h.pid,
        "host": h.host,
        "boot_id": h.boot_id,
        "start_time": h.start_time,
        "token": h.token,
    })
    .to_string();
    s.push('\n');
    s
}

/// The first character of a lock's JSON line: the opening brace of an object.
const JSON_OBJECT_START: char = '\u{7b}';

/// Parse a lock file's content: the JSON line, or an older `pid host` line.
fn parse_holder(text: &str) -> Option<Holder> {
    let t = text.trim();
    if t.starts_with(JSON_OBJECT_START) {
        let v: serde_json::Value = serde_json::from_str(t).ok()?;
        let s = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or("").to_string();
        return Some(Holder {
            pid: i32::try_from(v.get("pid")?.as_i64()?).ok()?,
            host: s("host"),
            boot_id: s("boot_id"),
            start_time: v.get("start_time").and_then(|x| x.as_u64()),
            token: s("token"),
        });
    }
    let mut it = t.split_whitespace();
    let pid = it.next()?.parse().ok()?;
    let host = it.next().unwrap_or("").to_string();
    Some(Holder {
        pid,
        host,
        ..Holder::unknown()
    })
}

/// What a lock's holder is, seen from here.
#[derive(Clone, Debug, PartialEq)]
enum Verdict {
    /// A live process on this host.
    Live,
    /// A process on another host: its liveness cannot be checked.
    Foreign,
    /// Dead: take it over (the reason is for messages).
    Stale(&'static str),
}

fn judge(h: &Holder, me: &Holder, lock_mtime: Option<SystemTime>) -> Verdict {
    if h.host != me.host {
        return Verdict::Foreign;
    }
    match holder_alive(h) {
        Err(Gone::Rebooted) => return Verdict::Stale("this host rebooted since it was taken"),
        Err(Gone::Exited) => return Verdict::Stale("its process is gone"),
        Err(Gone::PidReused) => return Verdict::Stale("its pid now belongs to another process"),
        Ok(()) => {}
    }
    match h.start_time {
        Some(_) => Verdict::Live,
        None => {
            // An older lock: no start time, no boot id. Older than this boot → stale.
            let before_boot = h.boot_id.is_empty()
                && matches!((lock_mtime, boot_time()), (Some(m), Some(b)) if m < b);
            if before_boot {
                Verdict::Stale("it was taken before this host booted")
            } else {
                Verdict::Live
            }
        }
    }
}

fn mtime(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

/// Remove the lock at `path` if it still holds `seen` (judged stale): rename it to a unique
/// name, compare, delete; a lock someone took in the meantime is put back.
fn take_over(path: &Path, seen: &str) -> std::io::Result<()> {
    let mut aside = path.as_os_str().to_os_string();
    aside.push(format!(".stale-{}", me().token));
    let aside = PathBuf::from(aside);
    match std::fs::rename(path, &aside) {
        Ok(()) => {}
        // Someone else removed it first.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    }
    let now = read_lock(&aside).unwrap_or_default();
    if now != seen {
        // A fresh lock replaced the stale one between our read and our rename: put it back
        // without clobbering one taken since (a hard link fails if the name exists).
        match std::fs::hard_link(&aside, path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(_) => {
                if !path.exists() {
                    let _ = std::fs::rename(&aside, path);
                }
            }
        }
    }
    let _ = std::fs::remove_file(&aside);
    Ok(())
}

fn start_heartbeat(file: std::fs::File) -> (mpsc::Sender<()>, std::thread::JoinHandle<()>) {
    let (tx, rx) = mpsc::channel::<()>();
    let h = std::thread::spawn(move || {
        // Until the guard drops its sender: touch our own file (the open handle follows our
        // inode even if the lock was wrongly moved away).
        while let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(HEARTBEAT) {
            let _ = file.set_modified(SystemTime::now());
        }
    });
    (tx, h)
}

/// Try once: `Ok(Ok(guard))` when taken, `Ok(Err(holder))` when held (by a live process here, a
/// process on another host, or a lock file still being written).
pub fn try_lock(path: &Path) -> std::io::Result<Result<LockGuard, Holder>> {
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let me = me();
    let content = encode(&me);
    for _ in 0..4 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
        {
            Ok(mut f) => {
                f.write_all(content.as_bytes())?;
                f.sync_all()?;
                let (stop, heartbeat) = start_heartbeat(f);
                return Ok(Ok(LockGuard {
                    path: path.to_path_buf(),
                    content,
                    stop: Some(stop),
                    heartbeat: Some(heartbeat),
                }));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let seen = match read_lock(path) {
                    Ok(s) => s,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                    Err(e) => return Err(e),
                };
                match parse_holder(&seen) {
                    Some(h) => match judge(&h, &me, mtime(path)) {
                        Verdict::Stale(_) => take_over(path, &seen)?,
                        Verdict::Live | Verdict::Foreign => return Ok(Err(h)),
                    },
                    None => {
                        // Being written right now, or left empty by a writer killed while
                        // creating it.
                        let age = mtime(path).and_then(|t| t.elapsed().ok());
                        if age.is_some_and(|a| a > GARBAGE_AGE) {
                            take_over(path, &seen)?;
                        } else {
                            return Ok(Err(Holder::unknown()));
                        }
                    }
                }
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Err(read_lock(path)
        .ok()
        .and_then(|s| parse_holder(&s))
        .unwrap_or_else(Holder::unknown)))
}

/// Take the lock, waiting while it is held. `on_wait` is called once with the holder when
/// waiting starts; `give_up` is polled while waiting (e.g. SIGINT): then `Ok(None)`. A lock held
/// from another host that shows no sign of life (content and modification time unchanged) for
/// `foreign_timeout` makes this fail (`ErrorKind::TimedOut`) with a message naming the lock file
/// and its holder. A live holder on this host is waited for without limit.
pub fn lock_wait(
    path: &Path,
    on_wait: &dyn Fn(&Holder),
    give_up: &dyn Fn() -> bool,
    foreign_timeout: Duration,
) -> std::io::Result<Option<LockGuard>> {
    let mut told = false;
    let here = hostname();
    let mut last_seen: Option<(String, Option<SystemTime>)> = None;
    let mut quiet_since = Instant::now();
    loop {
        match try_lock(path)? {
            Ok(g) => return Ok(Some(g)),
            Err(h) => {
                if !told {
                    on_wait(&h);
                    told = true;
                }
                if give_up() {
                    return Ok(None);
                }
                if !h.host.is_empty() && h.host != here {
                    let sign = (read_lock(path).unwrap_or_default(), mtime(path));
                    if last_seen.as_ref() != Some(&sign) {
                        last_seen = Some(sign);
                        quiet_since = Instant::now();
                    } else if quiet_since.elapsed() >= foreign_timeout {
                        return Err(std::io::Error::new(
                            std::io::ErrorKind::TimedOut,
                            format!(
                                "gave up waiting for the lock {}: it is held by {} and showed no sign of life for {:.0} s; \
                                 remove that file if the run that took it is gone (`run --lock-timeout` or BEDPOSE_LOCK_TIMEOUT sets the wait in seconds, default {DEFAULT_LOCK_TIMEOUT_S:.0})",
                                path.display(),
                                h.describe(),
                                foreign_timeout.as_secs_f64()
                            ),
                        ));
                    }
                } else {
                    last_seen = None;
                    quiet_since = Instant::now();
                }
                std::thread::sleep(POLL);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_lock(p: &Path, h: &Holder) {
        std::fs::write(p, encode(h)).unwrap();
    }

    #[test]
    fn exclusive_and_released_on_drop() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        let g = try_lock(&p).unwrap().unwrap();
        let held = try_lock(&p).unwrap().unwrap_err();
        assert_eq!(held.pid, std::process::id() as i32);
        assert_eq!(held.host, hostname());
        assert_eq!(held.boot_id, boot_id());
        assert!(held.start_time.is_some(), "start time read from /proc");
        assert_eq!(held.start_time, process_start_time(held.pid));
        drop(g);
        assert!(!p.exists());
        assert!(try_lock(&p).unwrap().is_ok());
    }

    #[test]
    fn release_leaves_a_lock_that_is_no_longer_ours() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        let g = try_lock(&p).unwrap().unwrap();
        let other = Holder {
            token: "someone else".into(),
            ..me()
        };
        write_lock(&p, &other);
        drop(g);
        assert!(p.exists(), "another holder's lock is not removed");
    }

    #[test]
    fn a_dead_pid_on_this_host_is_stale() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        // A child that has exited: its pid is dead (and not reused this fast in practice).
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        c.wait().unwrap();
        // The older format, then the current one.
        std::fs::write(&p, format!("{pid} {}\n", hostname())).unwrap();
        assert!(!pid_alive(pid as i32));
        drop(try_lock(&p).unwrap().unwrap());
        write_lock(
            &p,
            &Holder {
                pid: pid as i32,
                ..me()
            },
        );
        drop(try_lock(&p).unwrap().unwrap());
        // Held by a live process on another host: never taken over.
        std::fs::write(&p, "1 some-other-host\n").unwrap();
        assert!(try_lock(&p).unwrap().is_err());
    }

    #[test]
    fn pid_reuse_and_reboot_make_a_lock_stale() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        let here = me();
        // pid 1 is alive, but started at another time than the lock says: the pid was reused.
        let st1 = process_start_time(1).expect("/proc/1/stat");
        write_lock(
            &p,
            &Holder {
                pid: 1,
                start_time: Some(st1 + 12345),
                ..here.clone()
            },
        );
        let h = parse_holder(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(
            judge(&h, &here, None),
            Verdict::Stale("its pid now belongs to another process")
        );
        let g = try_lock(&p).unwrap().expect("taken over");
        drop(g);
        // The right start time: alive, held.
        write_lock(
            &p,
            &Holder {
                pid: 1,
                start_time: Some(st1),
                ..here.clone()
            },
        );
        assert!(try_lock(&p).unwrap().is_err());
        // Another boot of this host: stale whatever the pid.
        write_lock(
            &p,
            &Holder {
                pid: 1,
                start_time: Some(st1),
                boot_id: "another-boot".into(),
                ..here.clone()
            },
        );
        assert!(try_lock(&p).unwrap().is_ok());
    }

    #[test]
    fn takeover_does_not_remove_a_lock_taken_meanwhile() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        let fresh = encode(&me());
        std::fs::write(&p, &fresh).unwrap();
        // We judged some older content stale, but the file now holds a fresh lock.
        take_over(&p, "12345 old-content\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), fresh);
        // What we judged is what is there: removed.
        take_over(&p, &fresh).unwrap();
        assert!(!p.exists());
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            0,
            "no aside file left"
        );
    }

    #[test]
    fn a_foreign_lock_times_out_naming_the_file_and_holder() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        write_lock(
            &p,
            &Holder {
                pid: 77,
                host: "elsewhere".into(),
                boot_id: "b".into(),
                start_time: Some(5),
                token: "t".into(),
            },
        );
        let t0 = Instant::now();
        let e = lock_wait(&p, &|_| {}, &|| false, Duration::from_millis(300)).unwrap_err();
        assert!(t0.elapsed() >= Duration::from_millis(300));
        assert_eq!(e.kind(), std::io::ErrorKind::TimedOut);
        let m = e.to_string();
        assert!(
            m.contains(&p.display().to_string()) && m.contains("pid 77 on host elsewhere"),
            "{m}"
        );
        assert!(p.exists(), "never taken over");
    }

    #[test]
    fn start_times_and_lock_lines_parse() {
        assert!(process_start_time(std::process::id() as i32).is_some());
        assert_eq!(process_start_time(-1), None);
        let h = parse_holder("42 host\n").unwrap();
        assert_eq!((h.pid, h.host.as_str(), h.start_time), (42, "host", None));
        assert!(parse_holder("").is_none() && parse_holder("{bad").is_none());
    }
}
