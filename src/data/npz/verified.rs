//! The verified-state cache ([`VERIFIED_FILE`]).

use super::VERIFIED_FILE;
use crate::data::manifest::is_sha256_hex;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

const HEADER: &str = "bedpose-verified 1";
/// A cache file larger than this is ignored (a line is under 150 bytes).
const MAX_BYTES: u64 = 1 << 20;

/// What identifies an unchanged file: size, modification time (ns since the epoch) and, on
/// Unix, change time (ns) and inode (0 elsewhere).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stamp {
    size: u64,
    mtime_ns: i128,
    ctime_ns: i128,
    ino: u64,
}

/// The file's stamp; None when its modification time is unknown (then it is never cached).
pub fn stamp(meta: &std::fs::Metadata) -> Option<Stamp> {
    let mtime_ns = meta
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?
        .as_nanos() as i128;
    #[cfg(unix)]
    let (ctime_ns, ino) = {
        use std::os::unix::fs::MetadataExt;
        (
            meta.ctime() as i128 * 1_000_000_000 + meta.ctime_nsec() as i128,
            meta.ino(),
        )
    };
    #[cfg(not(unix))]
    let (ctime_ns, ino) = (0, 0);
    Some(Stamp {
        size: meta.len(),
        mtime_ns,
        ctime_ns,
        ino,
    })
}

pub type Cache = BTreeMap<String, (Stamp, String)>;

/// The cache of `dir`; empty when it is missing, too large or does not parse as a whole.
pub fn read(dir: &Path) -> Cache {
    let Ok(f) = crate::core::fs::open_regular(&dir.join(VERIFIED_FILE)) else {
        return Cache::new();
    };
    let mut text = String::new();
    if f.take(MAX_BYTES + 1).read_to_string(&mut text).is_err() || text.len() as u64 > MAX_BYTES {
        return Cache::new();
    }
    parse(&text).unwrap_or_default()
}

fn parse(text: &str) -> Option<Cache> {
    let mut lines = text.lines();
    if lines.next()? != HEADER {
        return None;
    }
    let mut out = Cache::new();
    for line in lines {
        let f: Vec<&str> = line.split_whitespace().collect();
        let [name, size, mtime, ctime, ino, sha] = f[..] else {
            return None;
        };
        let valid_name = name
            .strip_prefix('p')
            .and_then(|r| r.strip_suffix(".npz"))
            .is_some_and(|id| id.parse::<u32>().is_ok());
        if !valid_name || !is_sha256_hex(sha) {
            return None;
        }
        let stamp = Stamp {
            size: size.parse().ok()?,
            mtime_ns: mtime.parse().ok()?,
            ctime_ns: ctime.parse().ok()?,
            ino: ino.parse().ok()?,
        };
        out.insert(name.to_string(), (stamp, sha.to_string()));
    }
    Some(out)
}

/// Write the cache of `dir` atomically; best effort (a read-only dataset is re-hashed on
/// every load, nothing worse).
pub fn write(dir: &Path, cache: &Cache) {
    let mut text = format!("{HEADER}\n");
    for (name, (s, sha)) in cache {
        text.push_str(&format!(
            "{name} {} {} {} {} {sha}\n",
            s.size, s.mtime_ns, s.ctime_ns, s.ino
        ));
    }
    let _ = crate::core::fs::write_atomic(&dir.join(VERIFIED_FILE), text.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_cache_is_ignored_whole() {
        let sha = "a".repeat(64);
        let good = format!("{HEADER}\np9.npz 10 20 30 40 {sha}\n");
        assert_eq!(parse(&good).unwrap().len(), 1);
        for bad in [
            String::new(),
            format!("bedpose-verified 2\np9.npz 10 20 30 40 {sha}\n"),
            format!("{HEADER}\np9.npz 10 20 30 {sha}\n"),
            format!("{HEADER}\np9.npz x 20 30 40 {sha}\n"),
            format!("{HEADER}\n../x.npz 10 20 30 40 {sha}\n"),
            format!("{HEADER}\np9.npz 10 20 30 40 {}\n", "A".repeat(64)),
            format!("{HEADER}\np9.npz 10 20 30 40 {sha}\ngarbage\n"),
        ] {
            assert!(parse(&bad).is_none(), "{bad}");
        }
    }
}
