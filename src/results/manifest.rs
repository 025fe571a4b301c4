//! `unit.json`: the file manifest of a finished unit (or stage) folder. It lists every other file
//! of the folder, recursively, with its size and sha256, and is written last, just before the
//! folder is published. A folder counts as finished only when its manifest is readable, names the
//! expected hash, and every file on disk matches it exactly (none missing, none extra, same sizes
//! and hashes): a folder copied from elsewhere, truncated, edited or half-deleted is then recomputed
//! instead of being served as current (docs/cache.md).
//!
//! ```json
//! { "format": 1, "kind": "unit", "hash": "0123456789abcdef", "code_version": "0.1.0+epoch1",
//!   "files": [ { "name": "fold-p9.json", "bytes": 5310, "sha256": "…" },
//!              { "name": "fold-p9.parquet", "bytes": 20110, "sha256": "…" } ] }
//! ```
//!
//! Names are relative to the folder, `/`-separated, sorted; the manifest does not list itself.

use super::StoreError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Component, Path, PathBuf};

/// The manifest's file name, in the unit (or stage) folder.
pub const MANIFEST_FILE: &str = "unit.json";
/// The manifest format written now.
pub const MANIFEST_FORMAT: u32 = 1;
/// Upper bound on a unit's `unit.json` (a line per file of the unit).
pub const MAX_UNIT_MANIFEST_BYTES: u64 = 16 << 20;

/// One file of a unit folder.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Relative to the folder, `/`-separated.
    pub name: String,
    pub bytes: u64,
    /// Lower-case hex.
    pub sha256: String,
}

/// `unit.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnitManifest {
    pub format: u32,
    /// "unit" or "stage".
    pub kind: String,
    /// The unit's (or stage's) content hash: the folder's name.
    pub hash: String,
    /// The code version that wrote the folder (`runner::code_version()`).
    pub code_version: String,
    /// Every other file of the folder, sorted by name.
    pub files: Vec<FileEntry>,
}

/// Why a folder does not count as finished. The `Display` form starts with the file concerned:
/// `fold-p9.parquet: size mismatch (812 bytes, expected 20110)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Unverified {
    /// No folder at all: simply not computed (nothing to report).
    Absent,
    /// A folder without `unit.json`: written before file manifests existed, or not by bedpose.
    NoManifest,
    BadManifest(String),
    /// The manifest names another unit.
    WrongUnit(String),
    /// A file the manifest (or the caller) requires is not there.
    Missing(String),
    /// A file on disk that the manifest does not list.
    Extra(String),
    Size {
        name: String,
        expected: u64,
        found: u64,
    },
    Hash(String),
    NotAFile(String),
    Io {
        name: String,
        msg: String,
    },
}

impl std::fmt::Display for Unverified {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Absent => write!(f, "not computed"),
            Self::NoManifest => write!(
                f,
                "{MANIFEST_FILE}: missing (written before file manifests, or not by bedpose), so the files cannot be verified"
            ),
            Self::BadManifest(m) => write!(f, "{MANIFEST_FILE}: unreadable: {m}"),
            Self::WrongUnit(h) => write!(f, "{MANIFEST_FILE}: belongs to unit {h}"),
            Self::Missing(n) => write!(f, "{n}: missing"),
            Self::Extra(n) => write!(f, "{n}: not listed in {MANIFEST_FILE}"),
            Self::Size {
                name,
                expected,
                found,
            } => write!(
                f,
                "{name}: size mismatch ({found} bytes, expected {expected})"
            ),
            Self::Hash(n) => write!(f, "{n}: hash mismatch (sha256 differs from {MANIFEST_FILE})"),
            Self::NotAFile(n) => write!(f, "{n}: not a regular file"),
            Self::Io { name, msg } => write!(f, "{name}: {msg}"),
        }
    }
}

/// Size and sha256 of one file (streamed).
pub fn file_digest(path: &Path) -> std::io::Result<(u64, String)> {
    let mut f = crate::core::fs::open_regular(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    Ok((n, hex::encode(h.finalize())))
}

/// What is on disk under `dir` (less the top-level manifest): (relative name, path), sorted.
/// A non-UTF-8 name or something that is neither a file nor a folder is an error naming it.
fn files_on_disk(dir: &Path) -> Result<Vec<(String, PathBuf)>, Unverified> {
    fn walk(d: &Path, prefix: &str, out: &mut Vec<(String, PathBuf)>) -> Result<(), Unverified> {
        let io = |name: &str, e: std::io::Error| Unverified::Io {
            name: if name.is_empty() {
                ".".into()
            } else {
                name.into()
            },
            msg: e.to_string(),
        };
        let mut entries: Vec<std::fs::DirEntry> = std::fs::read_dir(d)
            .map_err(|e| io(prefix, e))?
            .collect::<Result<_, _>>()
            .map_err(|e| io(prefix, e))?;
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let Some(n) = e.file_name().to_str().map(str::to_string) else {
                return Err(Unverified::NotAFile(format!(
                    "{prefix}{}",
                    e.file_name().to_string_lossy()
                )));
            };
            let name = format!("{prefix}{n}");
            if prefix.is_empty() && n == MANIFEST_FILE {
                continue;
            }
            let ty = e.file_type().map_err(|err| io(&name, err))?;
            if ty.is_dir() {
                walk(&e.path(), &format!("{name}/"), out)?;
            } else if ty.is_file() {
                out.push((name, e.path()));
            } else {
                return Err(Unverified::NotAFile(name));
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, "", &mut out)?;
    out.sort();
    Ok(out)
}

/// A manifest name must stay inside the folder.
fn safe_name(n: &str) -> bool {
    !n.is_empty()
        && Path::new(n)
            .components()
            .all(|c| matches!(c, Component::Normal(_)))
}

impl UnitManifest {
    /// The manifest of what is in `dir` now.
    pub fn of_folder(
        dir: &Path,
        kind: &str,
        hash: &str,
        code_version: &str,
    ) -> Result<Self, StoreError> {
        let files = files_on_disk(dir).map_err(|e| StoreError::Io {
            path: dir.to_path_buf(),
            msg: e.to_string(),
        })?;
        let mut entries = Vec::with_capacity(files.len());
        for (name, path) in files {
            let (bytes, sha256) = file_digest(&path).map_err(|e| StoreError::Io {
                path: path.clone(),
                msg: e.to_string(),
            })?;
            entries.push(FileEntry {
                name,
                bytes,
                sha256,
            });
        }
        Ok(Self {
            format: MANIFEST_FORMAT,
            kind: kind.to_string(),
            hash: hash.to_string(),
            code_version: code_version.to_string(),
            files: entries,
        })
    }

    /// Write `dir/unit.json` atomically and sync the folder.
    pub fn write(&self, dir: &Path) -> Result<(), StoreError> {
        let path = dir.join(MANIFEST_FILE);
        let io = |msg: String| StoreError::Io {
            path: path.clone(),
            msg,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(e.to_string()))?;
        crate::core::write_atomic(&path, text.as_bytes()).map_err(|e| io(e.to_string()))?;
        crate::core::fs::sync_dir(dir);
        Ok(())
    }

    /// Read `dir/unit.json`.
    pub fn read(dir: &Path) -> Result<Self, Unverified> {
        let path = dir.join(MANIFEST_FILE);
        let text = match crate::core::fs::read_text_limited(
            &path,
            MAX_UNIT_MANIFEST_BYTES,
            "MAX_UNIT_MANIFEST_BYTES",
        ) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Unverified::NoManifest)
            }
            Err(e) => return Err(Unverified::BadManifest(e.to_string())),
        };
        let m: UnitManifest =
            serde_json::from_str(&text).map_err(|e| Unverified::BadManifest(e.to_string()))?;
        if m.format != MANIFEST_FORMAT {
            return Err(Unverified::BadManifest(format!(
                "format {} (this bedpose reads {MANIFEST_FORMAT})",
                m.format
            )));
        }
        if let Some(bad) = m.files.iter().find(|f| !safe_name(&f.name)) {
            return Err(Unverified::BadManifest(format!(
                "file name `{}` leaves the folder",
                bad.name
            )));
        }
        Ok(m)
    }

    pub fn lists(&self, name: &str) -> bool {
        self.files.iter().any(|f| f.name == name)
    }
}

/// Check the folder `dir` against its manifest: it must name `hash` (when given), list every
/// name in `required`, and match the disk exactly. Sizes are compared before any file is hashed.
pub fn verify_folder(
    dir: &Path,
    hash: Option<&str>,
    required: &[&str],
) -> Result<UnitManifest, Unverified> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(Unverified::NotAFile(".".into())),
        Err(_) => return Err(Unverified::Absent),
    }
    let m = UnitManifest::read(dir)?;
    if let Some(h) = hash {
        if m.hash != h {
            return Err(Unverified::WrongUnit(m.hash.clone()));
        }
    }
    if let Some(r) = required.iter().find(|r| !m.lists(r)) {
        return Err(Unverified::Missing(r.to_string()));
    }
    let disk = files_on_disk(dir)?;
    let on_disk: std::collections::BTreeMap<&str, &PathBuf> =
        disk.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let mut seen = std::collections::BTreeSet::new();
    for f in &m.files {
        if !seen.insert(f.name.as_str()) {
            return Err(Unverified::BadManifest(format!(
                "`{}` is listed twice",
                f.name
            )));
        }
        let Some(p) = on_disk.get(f.name.as_str()) else {
            return Err(Unverified::Missing(f.name.clone()));
        };
        let found = std::fs::metadata(p)
            .map_err(|e| Unverified::Io {
                name: f.name.clone(),
                msg: e.to_string(),
            })?
            .len();
        if found != f.bytes {
            return Err(Unverified::Size {
                name: f.name.clone(),
                expected: f.bytes,
                found,
            });
        }
    }
    if let Some((extra, _)) = disk.iter().find(|(n, _)| !m.lists(n)) {
        return Err(Unverified::Extra(extra.clone()));
    }
    for f in &m.files {
        let (bytes, sha) = file_digest(&dir.join(&f.name)).map_err(|e| Unverified::Io {
            name: f.name.clone(),
            msg: e.to_string(),
        })?;
        if bytes != f.bytes {
            return Err(Unverified::Size {
                name: f.name.clone(),
                expected: f.bytes,
                found: bytes,
            });
        }
        if !sha.eq_ignore_ascii_case(&f.sha256) {
            return Err(Unverified::Hash(f.name.clone()));
        }
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("fold-a.json"), b"{}").unwrap();
        std::fs::write(d.path().join("fold-a.parquet"), b"PAR1....PAR1").unwrap();
        std::fs::create_dir(d.path().join("sub")).unwrap();
        std::fs::write(d.path().join("sub/w.npz"), b"weights").unwrap();
        UnitManifest::of_folder(d.path(), "unit", "h1", "0.1.0+epoch1")
            .unwrap()
            .write(d.path())
            .unwrap();
        d
    }

    #[test]
    fn a_written_folder_verifies_and_lists_every_file() {
        let d = folder();
        let m = verify_folder(d.path(), Some("h1"), &["fold-a.json", "fold-a.parquet"]).unwrap();
        let names: Vec<&str> = m.files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["fold-a.json", "fold-a.parquet", "sub/w.npz"]);
        assert_eq!(m.files[1].bytes, 12);
        assert_eq!(
            m.files[0].sha256,
            "44136fa355b3678a1146ad16f7e8649e94fb4fc21fe77e8310c060f61caaff8a"
        );
        assert_eq!(
            verify_folder(d.path(), Some("h2"), &[]).unwrap_err(),
            Unverified::WrongUnit("h1".into())
        );
        assert_eq!(
            verify_folder(d.path(), None, &["fold-b.json"]).unwrap_err(),
            Unverified::Missing("fold-b.json".into())
        );
        assert_eq!(
            verify_folder(&d.path().join("nope"), None, &[]).unwrap_err(),
            Unverified::Absent
        );
    }

    #[test]
    fn truncated_edited_missing_and_extra_files_are_caught() {
        let d = folder();
        let p = d.path().join("fold-a.parquet");
        std::fs::write(&p, b"PAR1").unwrap();
        let e = verify_folder(d.path(), None, &[]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("fold-a.parquet: size mismatch (4 bytes, expected 12)"),
            "{e}"
        );
        std::fs::write(&p, b"PAR1....PAR1").unwrap();
        assert!(verify_folder(d.path(), None, &[]).is_ok());
        std::fs::write(d.path().join("fold-a.json"), b"{]").unwrap();
        let e = verify_folder(d.path(), None, &[]).unwrap_err();
        assert_eq!(e, Unverified::Hash("fold-a.json".into()));
        assert!(e.to_string().contains("hash mismatch"), "{e}");
        std::fs::write(d.path().join("fold-a.json"), b"{}").unwrap();
        std::fs::write(d.path().join("sub/extra.txt"), b"x").unwrap();
        assert_eq!(
            verify_folder(d.path(), None, &[]).unwrap_err(),
            Unverified::Extra("sub/extra.txt".into())
        );
        std::fs::remove_file(d.path().join("sub/extra.txt")).unwrap();
        std::fs::remove_file(d.path().join("sub/w.npz")).unwrap();
        assert_eq!(
            verify_folder(d.path(), None, &[]).unwrap_err(),
            Unverified::Missing("sub/w.npz".into())
        );
        std::fs::remove_file(d.path().join(MANIFEST_FILE)).unwrap();
        assert_eq!(
            verify_folder(d.path(), None, &[]).unwrap_err(),
            Unverified::NoManifest
        );
        std::fs::write(d.path().join(MANIFEST_FILE), b"{\"format\": 1").unwrap();
        assert!(matches!(
            verify_folder(d.path(), None, &[]).unwrap_err(),
            Unverified::BadManifest(_)
        ));
        std::fs::write(
            d.path().join(MANIFEST_FILE),
            br#"{"format":1,"kind":"unit","hash":"h","code_version":"v","files":[{"name":"../x","bytes":0,"sha256":""}]}"#,
        )
        .unwrap();
        assert!(
            matches!(verify_folder(d.path(), None, &[]).unwrap_err(), Unverified::BadManifest(m) if m.contains("leaves the folder"))
        );
    }
}
