//! Lock files: one writer per unit (and per simulated dataset, per stage). A lock is a
//! file created with `O_EXCL` holding `pid host`; it is stale — and taken over — when its pid is
//! no longer alive on this host (a killed run). Dropping the guard removes the file.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A held lock; removed on drop.
#[derive(Debug)]
pub struct LockGuard {
    path: PathBuf,
}

impl Drop for LockGuard {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Who holds a lock.
#[derive(Clone, Debug, PartialEq)]
pub struct Holder {
    pub pid: i32,
    pub host: String,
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

/// Is process `pid` alive on this host?
pub fn pid_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let rc = unsafe { libc::kill(pid, 0) };
    if rc == 0 {
        return true;
    }
    std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

fn read_holder(path: &Path) -> Option<Holder> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut it = text.split_whitespace();
    let pid = it.next()?.parse().ok()?;
    let host = it.next().unwrap_or("").to_string();
    Some(Holder { pid, host })
}

/// Try once: `Ok(Ok(guard))` when taken, `Ok(Err(holder))` when someone alive holds it.
pub fn try_lock(path: &Path) -> std::io::Result<Result<LockGuard, Holder>> {
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let me = hostname();
    for _ in 0..3 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
        {
            Ok(mut f) => {
                writeln!(f, "{} {}", std::process::id(), me)?;
                f.sync_all()?;
                return Ok(Ok(LockGuard {
                    path: path.to_path_buf(),
                }));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                match read_holder(path) {
                    Some(h) if h.host == me && !pid_alive(h.pid) => {
                        // Stale: its process is gone. Remove and retry.
                        let _ = std::fs::remove_file(path);
                    }
                    Some(h) => return Ok(Err(h)),
                    None => {
                        // Being written right now, or garbage: give the writer a moment.
                        std::thread::sleep(Duration::from_millis(50));
                        if read_holder(path).is_none() && path.exists() {
                            let age = std::fs::metadata(path)
                                .and_then(|m| m.modified())
                                .ok()
                                .and_then(|t| t.elapsed().ok());
                            if age.is_some_and(|a| a > Duration::from_secs(5)) {
                                let _ = std::fs::remove_file(path);
                            }
                        }
                    }
                }
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Err(read_holder(path).unwrap_or(Holder {
        pid: 0,
        host: String::new(),
    })))
}

/// Take the lock, waiting while a live process holds it. `on_wait` is called once with the
/// holder when waiting starts; `give_up` is polled while waiting (e.g. SIGINT).
pub fn lock_wait(
    path: &Path,
    on_wait: &dyn Fn(&Holder),
    give_up: &dyn Fn() -> bool,
) -> std::io::Result<Option<LockGuard>> {
    let mut told = false;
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
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exclusive_and_released_on_drop() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        let g = try_lock(&p).unwrap().unwrap();
        let held = try_lock(&p).unwrap().unwrap_err();
        assert_eq!(held.pid, std::process::id() as i32);
        drop(g);
        assert!(!p.exists());
        assert!(try_lock(&p).unwrap().is_ok());
    }

    #[test]
    fn a_dead_pid_on_this_host_is_stale() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("u.lock");
        // A child that has exited: its pid is dead (and not reused this fast in practice).
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        c.wait().unwrap();
        std::fs::write(&p, format!("{pid} {}\n", hostname())).unwrap();
        assert!(!pid_alive(pid as i32));
        assert!(try_lock(&p).unwrap().is_ok());
        // Held by a live process on another host: never taken over.
        std::fs::write(&p, "1 some-other-host\n").unwrap();
        assert!(try_lock(&p).unwrap().is_err());
    }
}
