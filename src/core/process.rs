//! Whether a process that left its identity in a file (a lock, a replacement's token) may still
//! be running: the one liveness check of the crate.
//!
//! An identity is a pid, the boot id of the machine it ran on (`/proc/sys/kernel/random/boot_id`)
//! and the process start time (field 22 of `/proc/<pid>/stat`, clock ticks since boot). A pid
//! alone cannot tell a writer from a later process that got the same pid; the start time can, and
//! the boot id tells that the machine rebooted since (every process of that boot is gone).

use serde::{Deserialize, Serialize};

/// Who wrote a file: enough to tell later whether that process may still be running.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    pub pid: i32,
    /// Empty when unknown.
    pub boot_id: String,
    /// Field 22 of `/proc/<pid>/stat`; None when unknown.
    pub start_time: Option<u64>,
}

impl Identity {
    /// This process.
    pub fn current() -> Self {
        let pid = std::process::id() as i32;
        Self {
            pid,
            boot_id: boot_id(),
            start_time: process_start_time(pid),
        }
    }
}

/// Why the writer of an identity is known to have ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gone {
    /// The machine booted again since the identity was written.
    Rebooted,
    /// No process has that pid.
    Exited,
    /// The pid belongs to a process that started at another time.
    PidReused,
}

/// Whether the process that wrote `id` may still be running on this machine: `Ok(())` when it
/// may, `Err` with the reason when it has ended. Another boot and a reused pid count as ended; an
/// unknown start time or boot id (on either side) falls back to whether the pid exists.
pub fn check(id: &Identity) -> Result<(), Gone> {
    if !id.boot_id.is_empty() {
        let now = boot_id();
        if !now.is_empty() && now != id.boot_id {
            return Err(Gone::Rebooted);
        }
    }
    if !pid_exists(id.pid) {
        return Err(Gone::Exited);
    }
    match (id.start_time, process_start_time(id.pid)) {
        (Some(then), Some(now)) if then != now => Err(Gone::PidReused),
        _ => Ok(()),
    }
}

/// [`check`] as a yes or no: the process that wrote `id` may still be running.
pub fn may_be_running(id: &Identity) -> bool {
    check(id).is_ok()
}

/// Whether some process has pid `pid` on this machine (one we may not signal counts).
pub fn pid_exists(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission; nothing is sent.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// This boot's id (`/proc/sys/kernel/random/boot_id`), empty where there is none.
pub fn boot_id() -> String {
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The start time of process `pid` (field 22 of `/proc/<pid>/stat`, clock ticks since boot).
pub fn process_start_time(pid: i32) -> Option<u64> {
    if pid <= 0 {
        return None;
    }
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Field 2 (the command) is in parentheses and may hold spaces and parentheses itself.
    let rest = &stat[stat.rfind(')')? + 1..];
    // `rest` starts at field 3; field 22 is the 20th from there.
    rest.split_whitespace().nth(19)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exited_pid() -> i32 {
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id() as i32;
        c.wait().unwrap();
        pid
    }

    #[test]
    fn this_process_is_running_and_an_exited_child_is_not() {
        let me = Identity::current();
        assert!(me.start_time.is_some(), "start time read from /proc");
        assert_eq!(check(&me), Ok(()));
        let dead = Identity {
            pid: exited_pid(),
            ..me.clone()
        };
        assert_eq!(check(&dead), Err(Gone::Exited));
        for pid in [0, -1] {
            assert!(!pid_exists(pid));
            assert_eq!(process_start_time(pid), None);
        }
    }

    #[test]
    fn a_reused_pid_and_another_boot_count_as_ended() {
        // pid 1 is running, but not the process that started at another time.
        let st1 = process_start_time(1).expect("/proc/1/stat");
        let one = Identity {
            pid: 1,
            boot_id: boot_id(),
            start_time: Some(st1),
        };
        assert!(may_be_running(&one));
        let reused = Identity {
            start_time: Some(st1 + 12345),
            ..one.clone()
        };
        assert_eq!(check(&reused), Err(Gone::PidReused));
        let rebooted = Identity {
            boot_id: "another-boot".into(),
            ..one.clone()
        };
        assert_eq!(check(&rebooted), Err(Gone::Rebooted));
        // Unknown start time and boot id: the pid's existence decides.
        let bare = Identity {
            pid: 1,
            boot_id: String::new(),
            start_time: None,
        };
        assert!(may_be_running(&bare));
        assert_eq!(
            check(&Identity {
                pid: exited_pid(),
                ..bare
            }),
            Err(Gone::Exited)
        );
    }
}
