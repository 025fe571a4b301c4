//! Provenance of a unit: git revision and dirty flag (recorded, never hashed), the
//! versions of the crates that decide results (from the Cargo.lock the binary was built with),
//! host, threads, wall time and peak memory (getrusage `ru_maxrss`, of the whole process, MB).

use crate::results::Provenance;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const CARGO_LOCK: &str = include_str!("../../Cargo.lock");
/// Crates whose versions are recorded.
pub const TRACKED_CRATES: [&str; 8] = [
    "burn-tensor",
    "faer",
    "linfa-nn",
    "ndarray",
    "polars",
    "rand",
    "rand_chacha",
    "statrs",
];

/// name → version of [`TRACKED_CRATES`] as locked at build time.
pub fn crate_versions() -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let Ok(lock) = CARGO_LOCK.parse::<toml::Table>() else {
        return out;
    };
    if let Some(pkgs) = lock.get("package").and_then(|p| p.as_array()) {
        for p in pkgs {
            let (Some(name), Some(ver)) = (
                p.get("name").and_then(|v| v.as_str()),
                p.get("version").and_then(|v| v.as_str()),
            ) else {
                continue;
            };
            if TRACKED_CRATES.contains(&name) {
                out.entry(name.to_string())
                    .and_modify(|v: &mut String| {
                        if !v.split(", ").any(|x| x == ver) {
                            v.push_str(", ");
                            v.push_str(ver);
                        }
                    })
                    .or_insert_with(|| ver.to_string());
            }
        }
    }
    out
}

fn find_git_dir() -> Option<PathBuf> {
    let mut starts: Vec<PathBuf> = Vec::new();
    if let Ok(d) = std::env::current_dir() {
        starts.push(d);
    }
    starts.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    for s in starts {
        let mut cur: Option<&Path> = Some(&s);
        while let Some(d) = cur {
            if d.join(".git").is_dir() {
                return Some(d.to_path_buf());
            }
            cur = d.parent();
        }
    }
    None
}

/// The checked-out revision, read from `.git` without running git.
fn git_revision(root: &Path) -> Option<String> {
    let git = root.join(".git");
    let head = std::fs::read_to_string(git.join("HEAD")).ok()?;
    let head = head.trim();
    let Some(r) = head.strip_prefix("ref: ") else {
        return Some(head.to_string());
    };
    if let Ok(s) = std::fs::read_to_string(git.join(r)) {
        return Some(s.trim().to_string());
    }
    let packed = std::fs::read_to_string(git.join("packed-refs")).ok()?;
    packed
        .lines()
        .find_map(|l| l.strip_suffix(r).map(|h| h.trim().to_string()))
}

/// (revision, dirty) of the source tree, once per process. The dirty flag asks
/// `git --no-optional-locks status --porcelain -uno` (read-only); false when git is unavailable.
pub fn git_state() -> (String, bool) {
    static STATE: std::sync::OnceLock<(String, bool)> = std::sync::OnceLock::new();
    STATE
        .get_or_init(|| {
            let Some(root) = find_git_dir() else {
                return ("unknown".into(), false);
            };
            let rev = git_revision(&root).unwrap_or_else(|| "unknown".into());
            let dirty = std::process::Command::new("git")
                .args(["--no-optional-locks", "status", "--porcelain", "-uno"])
                .current_dir(&root)
                .stderr(std::process::Stdio::null())
                .output()
                .ok()
                .filter(|o| o.status.success())
                .map(|o| !o.stdout.is_empty())
                .unwrap_or(false);
            (rev, dirty)
        })
        .clone()
}

/// Peak resident memory of this process so far, MB.
pub fn peak_rss_mb() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct we pass.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    if rc != 0 {
        return 0.0;
    }
    // Linux reports kilobytes.
    ru.ru_maxrss as f64 / 1024.0
}

/// Seconds since the Unix epoch as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86400), secs.rem_euclid(86400));
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Provenance of a unit that started at `started_utc`, ran `wall_seconds` on `threads` threads.
pub fn collect(threads: usize, started_utc: String, wall_seconds: f64) -> Provenance {
    let (git_revision, git_dirty) = git_state();
    Provenance {
        git_revision,
        git_dirty,
        bedpose_version: env!("CARGO_PKG_VERSION").to_string(),
        crate_versions: crate_versions(),
        host: super::lock::hostname(),
        threads,
        started_utc,
        wall_seconds,
        peak_rss_mb: peak_rss_mb(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn versions_and_memory_are_known() {
        let v = crate_versions();
        assert!(
            v.get("burn-tensor").is_some_and(|s| s.starts_with("0.22")),
            "{v:?}"
        );
        assert!(peak_rss_mb() > 1.0);
        let t = utc_now();
        assert_eq!(t.len(), 20, "{t}");
        assert!(t.starts_with("20"));
    }
}
