//! Reading and writing `p<ID>.npz` files, with every shape, dtype and range checked on load.
//!
//! Reading never trusts a file. The zip structure is parsed here (bounded by
//! [`MAX_NPZ_MEMBERS`]), each member's `.npy` header is decoded first and its declared shape is
//! checked (checked products) against the manifest's frame count, the mat geometry, the size
//! the zip entry declares, the file's size and [`MAX_ARRAY_BYTES`] before anything the size of
//! the array is allocated; the member is then inflated into a buffer of exactly the declared
//! size, so that a deflate stream that inflates to more (a "zip bomb") is refused when it
//! overflows that buffer, not inflated. Every file is also checked against the sha256 its
//! manifest records, with a cache of what was verified (`.verified`, see [`HashCheck`]).

use super::manifest::{is_sha256_hex, Manifest, ParticipantInfo, FORMAT_VERSION};
use super::{
    DataError, MatGeometry, Posture, Subset, MAX_ARRAY_BYTES, MAX_NPY_HEADER_BYTES,
    MAX_NPZ_MEMBERS, N_MARKERS,
};
use ndarray::{Array1, Array2, Array3, ArrayD};
use ndarray_npy::NpzWriter;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// All frames of one participant (docs/data-format.md "Dataset format").
#[derive(Clone, Debug, PartialEq)]
pub struct ParticipantData {
    pub id: u32,
    /// N×rows×cols taxel values, sensor units.
    pub pressure: Array3<f32>,
    /// N×10×3 markers, metres, mat frame, paper order.
    pub markers: Array3<f32>,
    /// N head-rest angles (degrees).
    pub bed_angle_deg: Array1<f32>,
    /// N posture codes (`Posture`).
    pub posture: Array1<u8>,
    /// N motion ids (named in the manifest).
    pub motion: Array1<u8>,
    /// N subset codes (`Subset`).
    pub subset: Array1<u8>,
    /// Optional, simulator only: N×J×3 true joint centres (names in manifest params `joints_true_names`).
    pub joints_true: Option<Array3<f32>>,
    /// Optional, simulator only: N×S contact flags per body segment.
    pub contact: Option<Array2<u8>>,
}

impl ParticipantData {
    pub fn n_frames(&self) -> usize {
        self.pressure.shape()[0]
    }
    pub fn file_name(id: u32) -> String {
        format!("p{id}.npz")
    }
}

/// A loaded dataset: its manifest and its participants (sorted by id).
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub manifest: Manifest,
    pub participants: Vec<ParticipantData>,
}

/// How [`Dataset::load_with`] checks each `p<ID>.npz` against the sha256 its manifest records.
/// Either way a file that does not match is refused ([`DataError::Checksum`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum HashCheck {
    /// Hash a file only when it is not recorded in the dataset's [`VERIFIED_FILE`] as verified
    /// against the manifest's sha256 with its current size, modification time and (on Unix)
    /// change time and inode; any difference, a missing entry or a broken cache file means a
    /// re-hash. The default of [`Dataset::load`].
    #[default]
    Cached,
    /// Hash every file, whatever the cache says (`bedpose verify`).
    Always,
}

/// The verified-state cache in a dataset folder: one line per file that matched the manifest's
/// sha256, with the size, modification time, change time and inode it had then. It is only ever
/// used to skip re-hashing a file that has not changed since; a cache that does not parse is
/// ignored (and rewritten), and an entry whose sha256 is not the manifest's is ignored.
pub const VERIFIED_FILE: &str = ".verified";

impl Dataset {
    pub fn participant(&self, id: u32) -> Option<&ParticipantData> {
        self.participants.iter().find(|p| p.id == id)
    }

    /// Load and check a dataset folder: the manifest, each file's sha256 against the manifest
    /// ([`HashCheck::Cached`]), and every array (docs/data-format.md "Checks on load").
    pub fn load(dir: &Path) -> Result<Self, DataError> {
        Self::load_with(dir, HashCheck::Cached)
    }

    /// [`Dataset::load`], choosing how the files' checksums are checked.
    pub fn load_with(dir: &Path, check: HashCheck) -> Result<Self, DataError> {
        let manifest = Manifest::read(dir)?;
        let cache = match check {
            HashCheck::Cached => verified::read(dir),
            HashCheck::Always => BTreeMap::new(),
        };
        let mut fresh = BTreeMap::new();
        let mut participants = Vec::with_capacity(manifest.participants.len());
        for info in &manifest.participants {
            let name = ParticipantData::file_name(info.id);
            let path = dir.join(&name);
            let (mut file, stamp) = open_regular(&path)?;
            let expected = recorded_sha(dir, info)?;
            let cached =
                stamp.is_some_and(|s| cache.get(&name) == Some(&(s, expected.to_string())));
            if !cached {
                let actual = sha256_of(&mut file, &path)?;
                if actual != expected {
                    return Err(DataError::Checksum {
                        path,
                        expected: expected.to_string(),
                        actual,
                    });
                }
            }
            // Record the file only when it did not change while it was hashed.
            let after = file.metadata().ok().and_then(|m| verified::stamp(&m));
            if let Some(s) = stamp.filter(|s| Some(*s) == after) {
                fresh.insert(name, (s, expected.to_string()));
            }
            let mut problems = Vec::new();
            match read_checked(
                &path,
                file,
                info.id,
                &manifest.mat,
                &manifest,
                false,
                &mut problems,
            ) {
                Some(p) if problems.is_empty() => participants.push(p),
                _ => return Err(first_problem(problems, &path)),
            }
        }
        if check == HashCheck::Cached && fresh != cache {
            verified::write(dir, &fresh);
        }
        participants.sort_by_key(|p| p.id);
        Ok(Self {
            root: dir.to_path_buf(),
            manifest,
            participants,
        })
    }

    /// Whether `dir` holds a dataset (a `manifest.toml`), after putting back one that an
    /// interrupted [`Dataset::write`] left as `<dir>.old-<pid>`.
    pub fn is_dataset_folder(dir: &Path) -> bool {
        recover_interrupted_write(dir);
        dir.join("manifest.toml").is_file()
    }

    /// Check a dataset folder explicitly and return every problem (empty when it is clean): the
    /// manifest; every listed file's presence, size and sha256, hashed whatever [`VERIFIED_FILE`]
    /// says (the cache is neither read nor written); every array's shape, dtype and range as
    /// [`Dataset::load`] checks them; and `p<ID>.npz` files the manifest does not list.
    pub fn verify(dir: &Path) -> Vec<DataError> {
        let manifest = match Manifest::read(dir) {
            Ok(m) => m,
            Err(e) => return vec![e],
        };
        let mut problems = Vec::new();
        for info in &manifest.participants {
            let path = dir.join(ParticipantData::file_name(info.id));
            let mut file = match open_regular(&path) {
                Ok((f, _)) => f,
                Err(e) => {
                    problems.push(e);
                    continue;
                }
            };
            match recorded_sha(dir, info) {
                Err(e) => problems.push(e),
                Ok(expected) => match sha256_of(&mut file, &path) {
                    Err(e) => problems.push(e),
                    Ok(actual) if actual != expected => problems.push(DataError::Checksum {
                        path: path.clone(),
                        expected: expected.to_string(),
                        actual,
                    }),
                    Ok(_) => {}
                },
            }
            read_checked(
                &path,
                file,
                info.id,
                &manifest.mat,
                &manifest,
                true,
                &mut problems,
            );
        }
        if let Ok(rd) = std::fs::read_dir(dir) {
            let mut extra: Vec<String> = rd
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|n| {
                    n.strip_prefix('p')
                        .and_then(|r| r.strip_suffix(".npz"))
                        .and_then(|id| id.parse::<u32>().ok())
                        .is_some_and(|id| manifest.participant(id).is_none())
                })
                .collect();
            extra.sort();
            for n in extra {
                problems.push(DataError::Manifest {
                    path: dir.join(n),
                    msg: "a participant file that the manifest does not list".into(),
                });
            }
        }
        problems
    }

    /// Write a dataset folder atomically: everything goes to a temporary sibling folder, which
    /// then replaces `dir` (see [`swap_into_place`]: a kill at any point leaves the old or the new
    /// dataset loadable at `dir`). Fills in the per-file sha256 and frame counts of the manifest.
    /// It writes no [`VERIFIED_FILE`] (the same data give the same folder, byte for byte); the
    /// first load writes one.
    pub fn write(
        dir: &Path,
        manifest: &Manifest,
        participants: &[ParticipantData],
        force: bool,
    ) -> Result<Manifest, DataError> {
        recover_interrupted_write(dir);
        if dir.symlink_metadata().is_ok() && !dir.is_dir() {
            return Err(DataError::NotAFolder {
                path: dir.to_path_buf(),
            });
        }
        if dir.join("manifest.toml").exists() && !force {
            return Err(DataError::Exists {
                path: dir.to_path_buf(),
            });
        }
        if dir.exists()
            && !dir.join("manifest.toml").exists()
            && dir
                .read_dir()
                .map(|mut d| d.next().is_some())
                .unwrap_or(false)
        {
            return Err(DataError::NotEmpty {
                path: dir.to_path_buf(),
            });
        }
        let parent = parent_of(dir);
        std::fs::create_dir_all(parent).map_err(|source| DataError::Write {
            path: parent.to_path_buf(),
            source,
        })?;
        let tmp = tempfile::Builder::new()
            .prefix(".bedpose-dataset-")
            .tempdir_in(parent)
            .map_err(|source| DataError::Write {
                path: parent.to_path_buf(),
                source,
            })?;
        let mut manifest = manifest.clone();
        manifest.format_version = FORMAT_VERSION;
        // Compress the participants' files in parallel (each file depends only on its data, and
        // the results are collected in order, so the bytes do not depend on the thread count).
        use rayon::prelude::*;
        let shas: Vec<Result<String, DataError>> = participants
            .par_iter()
            .map(|p| {
                let path = tmp.path().join(ParticipantData::file_name(p.id));
                write_participant(&path, p)?;
                let mut file = File::open(&path).map_err(|source| DataError::Write {
                    path: path.clone(),
                    source,
                })?;
                sha256_of(&mut file, &path)
            })
            .collect();
        for (p, sha) in participants.iter().zip(shas) {
            let sha = sha?;
            let info = manifest
                .participants
                .iter_mut()
                .find(|i| i.id == p.id)
                .ok_or(DataError::NoManifestRow { id: p.id })?;
            info.sha256 = sha;
            info.frames = p.n_frames();
        }
        manifest.validate().map_err(|e| DataError::Manifest {
            path: dir.join("manifest.toml"),
            msg: e.to_string(),
        })?;
        let text = toml::to_string(&manifest).map_err(|e| DataError::Encode {
            path: dir.join("manifest.toml"),
            msg: e.to_string(),
        })?;
        let mpath = tmp.path().join("manifest.toml");
        std::fs::write(&mpath, text).map_err(|source| DataError::Write {
            path: mpath,
            source,
        })?;
        // From here on the temporary folder is removed only by the swap (or on its failure).
        let tmp_path = tmp.keep();
        if let Err(e) = swap_into_place(&tmp_path, dir, &mut |_| true) {
            let _ = std::fs::remove_dir_all(&tmp_path);
            return Err(e);
        }
        Ok(manifest)
    }
}

fn parent_of(dir: &Path) -> &Path {
    dir.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// The sha256 the manifest records for `info`'s file; a manifest without one is refused.
fn recorded_sha<'a>(dir: &Path, info: &'a ParticipantInfo) -> Result<&'a str, DataError> {
    if is_sha256_hex(&info.sha256) {
        Ok(&info.sha256)
    } else {
        Err(DataError::Manifest {
            path: dir.join("manifest.toml"),
            msg: format!(
                "participants.{}.sha256 is missing: the manifest records no checksum for {}",
                info.id,
                ParticipantData::file_name(info.id)
            ),
        })
    }
}

/// Open a participant file, which must be a regular file, with its cache stamp.
fn open_regular(path: &Path) -> Result<(File, Option<verified::Stamp>), DataError> {
    let io = |source| DataError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = crate::core::fs::open_regular(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::InvalidInput => DataError::Array {
            path: path.to_path_buf(),
            array: "(zip)".into(),
            msg: e.to_string(),
        },
        _ => io(e),
    })?;
    let meta = file.metadata().map_err(io)?;
    Ok((file, verified::stamp(&meta)))
}

/// sha256 (hex) of a whole file, streamed from its start.
fn sha256_of(file: &mut File, path: &Path) -> Result<String, DataError> {
    use sha2::{Digest, Sha256};
    let io = |source| DataError::Io {
        path: path.to_path_buf(),
        source,
    };
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    #[cfg(test)]
    tests::HASHED.with(|h| h.set(h.get() + 1));
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = match file.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(io(e)),
        };
        h.update(&buf[..n]);
    }
    Ok(hex::encode(h.finalize()))
}

fn first_problem(mut problems: Vec<DataError>, path: &Path) -> DataError {
    if problems.is_empty() {
        DataError::Array {
            path: path.to_path_buf(),
            array: "(zip)".into(),
            msg: "unreadable".into(),
        }
    } else {
        problems.swap_remove(0)
    }
}

/// The verified-state cache ([`VERIFIED_FILE`]).
mod verified {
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
        if f.take(MAX_BYTES + 1).read_to_string(&mut text).is_err() || text.len() as u64 > MAX_BYTES
        {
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
}

/// `<dir>.old-<pid>`: where [`swap_into_place`] moves the dataset it replaces.
fn old_path(dir: &Path, pid: u32) -> Option<PathBuf> {
    let mut name = dir.file_name()?.to_os_string();
    name.push(format!(".old-{pid}"));
    Some(parent_of(dir).join(name))
}

/// The `<dir>.old-<pid>` folders beside `dir` that hold a dataset, newest first.
fn old_datasets(dir: &Path) -> Vec<(PathBuf, u32)> {
    let Some(prefix) = dir
        .file_name()
        .and_then(|n| n.to_str())
        .map(|n| format!("{n}.old-"))
    else {
        return Vec::new();
    };
    let Ok(rd) = std::fs::read_dir(parent_of(dir)) else {
        return Vec::new();
    };
    let mut v: Vec<(PathBuf, u32, Option<std::time::SystemTime>)> = rd
        .filter_map(|e| {
            let e = e.ok()?;
            let name = e.file_name().into_string().ok()?;
            let pid = name.strip_prefix(&prefix)?;
            if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            let pid: u32 = pid.parse().ok()?;
            let path = e.path();
            let meta = std::fs::symlink_metadata(&path).ok()?;
            (meta.is_dir() && path.join("manifest.toml").is_file())
                .then(|| (path, pid, meta.modified().ok()))
        })
        .collect();
    v.sort_by(|a, b| b.2.cmp(&a.2).then(a.0.cmp(&b.0)));
    v.into_iter().map(|(p, pid, _)| (p, pid)).collect()
}

/// Whether process `pid` may still be running (only known on Linux; elsewhere: no).
fn process_alive(pid: u32) -> bool {
    cfg!(target_os = "linux") && Path::new("/proc").join(pid.to_string()).exists()
}

/// Put back the dataset that a [`Dataset::write`] killed between its two renames left as
/// `<dir>.old-<pid>` (when `dir` itself is gone). A writer that is still running gets a moment
/// to finish its swap first.
pub(crate) fn recover_interrupted_write(dir: &Path) {
    if dir.symlink_metadata().is_ok() {
        return;
    }
    let Some((old, pid)) = old_datasets(dir).into_iter().next() else {
        return;
    };
    if pid != std::process::id() && process_alive(pid) {
        for _ in 0..40 {
            std::thread::sleep(std::time::Duration::from_millis(50));
            if dir.symlink_metadata().is_ok() {
                return;
            }
        }
    }
    let _ = std::fs::rename(&old, dir);
}

/// Remove a dataset folder: one that holds `manifest.toml` (removed last, so that a folder whose
/// removal was interrupted is still recognised as a dataset) or is empty. Anything else is
/// refused; a symbolic link is removed, never followed.
fn remove_dataset_folder(path: &Path) -> std::io::Result<()> {
    let meta = std::fs::symlink_metadata(path)?;
    if !meta.is_dir() {
        return std::fs::remove_file(path);
    }
    let manifest = path.join("manifest.toml");
    let mut entries = std::fs::read_dir(path)?.peekable();
    if !manifest.is_file() && entries.peek().is_some() {
        return Err(std::io::Error::other(
            "not a dataset folder (no manifest.toml): not removed",
        ));
    }
    for e in entries {
        let e = e?;
        if e.file_name() == "manifest.toml" {
            continue;
        }
        if e.file_type()?.is_dir() {
            std::fs::remove_dir_all(e.path())?;
        } else {
            std::fs::remove_file(e.path())?;
        }
    }
    if manifest.is_file() {
        std::fs::remove_file(&manifest)?;
    }
    std::fs::remove_dir(path)
}

/// The steps of [`swap_into_place`], after each of which a kill leaves a loadable dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SwapStep {
    /// The old dataset was renamed to `<dir>.old-<pid>` (`dir` is missing until the next step;
    /// [`recover_interrupted_write`] puts the old one back if the process dies here).
    OldMoved,
    /// The new dataset was renamed to `dir`.
    NewInPlace,
    /// The old dataset, and any `<dir>.old-*` dataset that earlier interrupted writes left, were
    /// removed.
    OldRemoved,
}

/// Replace `dir` (a dataset folder, an empty folder, or nothing) by the folder `new`: rename the
/// old to `<dir>.old-<pid>`, rename `new` to `dir`, remove the old. `hook` is called after each
/// step and stops the swap when it returns false (the tests' simulated kill).
pub(crate) fn swap_into_place(
    new: &Path,
    dir: &Path,
    hook: &mut dyn FnMut(SwapStep) -> bool,
) -> Result<(), DataError> {
    let werr = |path: &Path, source| DataError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut old = None;
    if dir.symlink_metadata().is_ok() {
        let o = old_path(dir, std::process::id())
            .ok_or_else(|| werr(dir, std::io::Error::other("the path has no folder name")))?;
        if o.symlink_metadata().is_ok() {
            remove_dataset_folder(&o).map_err(|e| werr(&o, e))?;
        }
        std::fs::rename(dir, &o).map_err(|e| werr(dir, e))?;
        old = Some(o);
        if !hook(SwapStep::OldMoved) {
            return Ok(());
        }
    }
    if let Err(source) = std::fs::rename(new, dir) {
        if let Some(o) = &old {
            let _ = std::fs::rename(o, dir);
        }
        return Err(werr(dir, source));
    }
    crate::core::fs::sync_dir(parent_of(dir));
    if !hook(SwapStep::NewInPlace) {
        return Ok(());
    }
    if let Some(o) = &old {
        let _ = remove_dataset_folder(o);
    }
    for (o, _) in old_datasets(dir) {
        let _ = remove_dataset_folder(&o);
    }
    hook(SwapStep::OldRemoved);
    Ok(())
}

/// Write one participant's arrays (deflate-compressed, fixed zip timestamps: same data, same bytes).
pub fn write_participant(path: &Path, p: &ParticipantData) -> Result<(), DataError> {
    let file = File::create(path).map_err(|source| DataError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let err = |array: &str, e: ndarray_npy::WriteNpzError| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg: e.to_string(),
    };
    let mut w = NpzWriter::new_compressed(std::io::BufWriter::new(file));
    w.add_array("pressure", &p.pressure)
        .map_err(|e| err("pressure", e))?;
    w.add_array("markers", &p.markers)
        .map_err(|e| err("markers", e))?;
    w.add_array("bed_angle_deg", &p.bed_angle_deg)
        .map_err(|e| err("bed_angle_deg", e))?;
    w.add_array("posture", &p.posture)
        .map_err(|e| err("posture", e))?;
    w.add_array("motion", &p.motion)
        .map_err(|e| err("motion", e))?;
    w.add_array("subset", &p.subset)
        .map_err(|e| err("subset", e))?;
    if let Some(j) = &p.joints_true {
        w.add_array("joints_true", j)
            .map_err(|e| err("joints_true", e))?;
    }
    if let Some(c) = &p.contact {
        w.add_array("contact", c).map_err(|e| err("contact", e))?;
    }
    w.finish().map_err(|e| err("(zip)", e))?;
    Ok(())
}

/// Read and check one participant file against the manifest's mat, frame count and motions
/// (its sha256 is checked by [`Dataset::load`], not here).
pub fn read_participant(
    path: &Path,
    id: u32,
    mat: &MatGeometry,
    manifest: &Manifest,
) -> Result<ParticipantData, DataError> {
    let (file, _) = open_regular(path)?;
    let mut problems = Vec::new();
    match read_checked(path, file, id, mat, manifest, false, &mut problems) {
        Some(p) if problems.is_empty() => Ok(p),
        _ => Err(first_problem(problems, path)),
    }
}

/// The arrays of the format; any other member is refused.
const KNOWN_ARRAYS: [&str; 8] = [
    "pressure",
    "markers",
    "bed_angle_deg",
    "posture",
    "motion",
    "subset",
    "joints_true",
    "contact",
];

/// One axis of an expected shape.
#[derive(Clone, Copy)]
enum Dim {
    /// The participant's frame count, from the manifest.
    Frames,
    Fixed(usize),
    /// Any length (the joints of `joints_true`, the segments of `contact`); bounded by
    /// [`MAX_ARRAY_BYTES`] and the member's declared size.
    Free,
}

/// Read and check one participant file. Every problem goes to `problems`; with `all` false the
/// reading stops at the first. Returns the data when every required array could be read.
fn read_checked(
    path: &Path,
    file: File,
    id: u32,
    mat: &MatGeometry,
    manifest: &Manifest,
    all: bool,
    problems: &mut Vec<DataError>,
) -> Option<ParticipantData> {
    let bad = |array: &str, msg: String| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg,
    };
    let Some(n) = manifest.participant(id).map(|i| i.frames) else {
        problems.push(DataError::NoManifestRow { id });
        return None;
    };
    let mut npz = match zip::Npz::open(file) {
        Ok(z) => z,
        Err(msg) => {
            problems.push(bad("(zip)", format!("not a readable npz file: {msg}")));
            return None;
        }
    };
    for m in &npz.members {
        if !KNOWN_ARRAYS.contains(&m.array.as_str()) {
            problems.push(bad(
                &m.array,
                "unexpected array (not in the dataset format)".into(),
            ));
            if !all {
                return None;
            }
        }
    }
    let mut failed = false;
    macro_rules! get {
        ($name:literal, $t:ty, $dims:expr, $required:expr) => {{
            let r: Result<Option<ArrayD<$t>>, String> = npz.read_array($name, &$dims, n);
            match r {
                Ok(Some(a)) => Some(a),
                Ok(None) => {
                    if $required {
                        problems.push(bad($name, "missing".into()));
                        failed = true;
                        if !all {
                            return None;
                        }
                    }
                    None
                }
                Err(msg) => {
                    problems.push(bad($name, msg));
                    failed = true;
                    if !all {
                        return None;
                    }
                    None
                }
            }
        }};
    }
    use Dim::{Fixed, Frames, Free};
    let pressure = get!(
        "pressure",
        f32,
        [Frames, Fixed(mat.rows), Fixed(mat.cols)],
        true
    );
    let markers = get!("markers", f32, [Frames, Fixed(N_MARKERS), Fixed(3)], true);
    let bed_angle_deg = get!("bed_angle_deg", f32, [Frames], true);
    let posture = get!("posture", u8, [Frames], true);
    let motion = get!("motion", u8, [Frames], true);
    let subset = get!("subset", u8, [Frames], true);
    let joints_true = get!("joints_true", f32, [Frames, Free, Fixed(3)], false);
    let contact = get!("contact", u8, [Frames, Free], false);

    // Ranges (shapes are exact by now).
    let mut range = |array: &str, msg: Option<String>| {
        if let Some(msg) = msg {
            problems.push(bad(array, msg));
            failed = true;
        }
    };
    if let Some(a) = &pressure {
        range(
            "pressure",
            a.iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite() || **v < 0.0 || **v > mat.saturation)
                .map(|(i, v)| {
                    format!(
                        "value {v} at flat index {i} is outside [0, {}]",
                        mat.saturation
                    )
                }),
        );
    }
    if let Some(a) = &markers {
        range(
            "markers",
            a.iter()
                .find(|v| !v.is_finite() || v.abs() > 10.0)
                .map(|v| format!("value {v} is not a plausible position in metres")),
        );
    }
    if let Some(a) = &joints_true {
        range(
            "joints_true",
            a.iter()
                .find(|v| !v.is_finite() || v.abs() > 10.0)
                .map(|v| format!("value {v} is not a plausible position in metres")),
        );
    }
    if let Some(a) = &bed_angle_deg {
        range(
            "bed_angle_deg",
            a.iter()
                .find(|v| !v.is_finite() || **v < -5.0 || **v > 90.0)
                .map(|v| format!("angle {v} is outside [-5, 90] degrees")),
        );
    }
    if let Some(a) = &posture {
        range(
            "posture",
            a.iter()
                .find(|v| Posture::from_code(**v).is_none())
                .map(|v| format!("code {v} is not 0 (supine) or 1 (seated)")),
        );
    }
    if let Some(a) = &subset {
        range(
            "subset",
            a.iter()
                .find(|v| Subset::from_code(**v).is_none())
                .map(|v| format!("code {v} is not 0, 1 or 2")),
        );
    }
    if let Some(a) = &motion {
        range(
            "motion",
            a.iter()
                .find(|v| !manifest.motions.iter().any(|m| m.id == **v))
                .map(|v| format!("motion id {v} is not named in the manifest")),
        );
    }
    if failed {
        return None;
    }
    let (
        Some(pressure),
        Some(markers),
        Some(bed_angle_deg),
        Some(posture),
        Some(motion),
        Some(subset),
    ) = (pressure, markers, bed_angle_deg, posture, motion, subset)
    else {
        return None; // each missing array was reported
    };
    macro_rules! fix {
        ($name:literal, $a:expr) => {
            match $a.into_dimensionality() {
                Ok(a) => a,
                Err(e) => {
                    problems.push(bad($name, format!("wrong rank: {e}")));
                    return None;
                }
            }
        };
    }
    let joints_true = match joints_true {
        Some(a) => Some(fix!("joints_true", a)),
        None => None,
    };
    let contact = match contact {
        Some(a) => Some(fix!("contact", a)),
        None => None,
    };
    Some(ParticipantData {
        id,
        pressure: fix!("pressure", pressure),
        markers: fix!("markers", markers),
        bed_angle_deg: fix!("bed_angle_deg", bed_angle_deg),
        posture: fix!("posture", posture),
        motion: fix!("motion", motion),
        subset: fix!("subset", subset),
        joints_true,
        contact,
    })
}

/// Element types of the arrays.
trait Elem: Copy + Sized {
    /// Size in bytes.
    const SIZE: usize;
    /// NumPy's name, for messages.
    const NAME: &'static str;
    /// Whether `descr` is this type, and if so whether it is big-endian.
    fn accepts(descr: &str) -> Option<bool>;
    fn from_bytes(b: &[u8], big_endian: bool) -> Vec<Self>;
}

impl Elem for f32 {
    const SIZE: usize = 4;
    const NAME: &'static str = "float32 (`<f4`)";
    fn accepts(descr: &str) -> Option<bool> {
        match descr {
            "<f4" => Some(false),
            ">f4" => Some(true),
            _ => None,
        }
    }
    fn from_bytes(b: &[u8], big_endian: bool) -> Vec<Self> {
        b.chunks_exact(4)
            .map(|c| {
                let c = [c[0], c[1], c[2], c[3]];
                if big_endian {
                    f32::from_be_bytes(c)
                } else {
                    f32::from_le_bytes(c)
                }
            })
            .collect()
    }
}

impl Elem for u8 {
    const SIZE: usize = 1;
    const NAME: &'static str = "uint8 (`|u1`)";
    fn accepts(descr: &str) -> Option<bool> {
        matches!(descr, "|u1" | "<u1" | ">u1" | "=u1" | "u1").then_some(false)
    }
    fn from_bytes(b: &[u8], _: bool) -> Vec<Self> {
        b.to_vec()
    }
}

/// A `.npy` member's header.
#[derive(Debug, PartialEq)]
pub(crate) struct NpyHeader {
    pub(crate) descr: String,
    pub(crate) fortran_order: bool,
    pub(crate) shape: Vec<u64>,
    /// Bytes before the data: magic, version, length and dictionary.
    pub(crate) data_offset: usize,
}

/// Parse a `.npy` header from the first bytes of a member (at most [`MAX_NPY_HEADER_BYTES`]).
pub(crate) fn parse_npy_header(b: &[u8]) -> Result<NpyHeader, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy array (no NumPy magic)".into());
    }
    let (len, pre) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        2 | 3 => return Err("the .npy header is truncated".into()),
        v => return Err(format!(".npy format version {v} is not supported")),
    };
    if len > MAX_NPY_HEADER_BYTES - pre {
        return Err(format!(
            "the .npy header declares {len} bytes, more than the maximum of \
             {MAX_NPY_HEADER_BYTES} (`MAX_NPY_HEADER_BYTES`)"
        ));
    }
    let end = pre + len;
    if b.len() < end {
        return Err("the .npy header is truncated".into());
    }
    let text =
        std::str::from_utf8(&b[pre..end]).map_err(|_| "the .npy header is not text".to_string())?;
    let mut p = PyLit {
        s: text.as_bytes(),
        i: 0,
    };
    let dict = p.dict()?;
    let mut descr = None;
    let mut fortran = None;
    let mut shape = None;
    for (k, v) in dict {
        match (k.as_str(), v) {
            ("descr", PyVal::Str(s)) => descr = Some(s),
            ("fortran_order", PyVal::Bool(f)) => fortran = Some(f),
            ("shape", PyVal::Tuple(t)) => shape = Some(t),
            (k, _) => return Err(format!("the .npy header has an unexpected entry `{k}`")),
        }
    }
    match (descr, fortran, shape) {
        (Some(descr), Some(fortran_order), Some(shape)) => Ok(NpyHeader {
            descr,
            fortran_order,
            shape,
            data_offset: end,
        }),
        _ => Err("the .npy header lacks descr, fortran_order or shape".into()),
    }
}

enum PyVal {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

/// The small Python literal subset of a `.npy` header: a dict of strings, booleans and tuples of
/// integers.
struct PyLit<'a> {
    s: &'a [u8],
    i: usize,
}

impl PyLit<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        self.ws();
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn err(&self, what: &str) -> String {
        format!("the .npy header does not parse ({what} at byte {})", self.i)
    }
    fn dict(&mut self) -> Result<Vec<(String, PyVal)>, String> {
        if !self.eat(b'{') {
            return Err(self.err("expected `{`"));
        }
        let mut out = Vec::new();
        loop {
            if self.eat(b'}') {
                break;
            }
            let PyVal::Str(k) = self.value()? else {
                return Err(self.err("expected a string key"));
            };
            if !self.eat(b':') {
                return Err(self.err("expected `:`"));
            }
            let v = self.value()?;
            if out.iter().any(|(x, _)| *x == k) {
                return Err(self.err("repeated key"));
            }
            out.push((k, v));
            if !self.eat(b',') {
                if self.eat(b'}') {
                    break;
                }
                return Err(self.err("expected `,` or `}`"));
            }
        }
        self.ws();
        if self.i != self.s.len() {
            return Err(self.err("text after the dictionary"));
        }
        Ok(out)
    }
    fn value(&mut self) -> Result<PyVal, String> {
        self.ws();
        let rest = &self.s[self.i..];
        match rest.first() {
            Some(&q @ (b'\'' | b'"')) => {
                let end = rest[1..]
                    .iter()
                    .position(|&c| c == q || c == b'\\')
                    .filter(|&e| rest[1 + e] == q)
                    .ok_or_else(|| self.err("unterminated string"))?;
                let s = String::from_utf8_lossy(&rest[1..1 + end]).into_owned();
                self.i += end + 2;
                Ok(PyVal::Str(s))
            }
            Some(b'(') => {
                self.i += 1;
                let mut t = Vec::new();
                loop {
                    if self.eat(b')') {
                        break;
                    }
                    t.push(self.int()?);
                    if !self.eat(b',') {
                        if self.eat(b')') {
                            break;
                        }
                        return Err(self.err("expected `,` or `)`"));
                    }
                }
                Ok(PyVal::Tuple(t))
            }
            _ if rest.starts_with(b"True") => {
                self.i += 4;
                Ok(PyVal::Bool(true))
            }
            _ if rest.starts_with(b"False") => {
                self.i += 5;
                Ok(PyVal::Bool(false))
            }
            _ => Err(self.err("unsupported value (a structured dtype?)")),
        }
    }
    fn int(&mut self) -> Result<u64, String> {
        self.ws();
        let start = self.i;
        let mut v: u64 = 0;
        while let Some(&c) = self.s.get(self.i).filter(|c| c.is_ascii_digit()) {
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add((c - b'0') as u64))
                .ok_or_else(|| self.err("a dimension overflows 64 bits"))?;
            self.i += 1;
        }
        if self.i == start {
            return Err(self.err("expected a dimension"));
        }
        // Python 2's long suffix, written by old NumPy versions.
        if self.s.get(self.i) == Some(&b'L') {
            self.i += 1;
        }
        Ok(v)
    }
}

fn shape_text(shape: &[u64]) -> String {
    format!(
        "[{}]",
        shape
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// The zip structure of an `.npz` file, parsed without trusting it.
mod zip {
    use super::{inflate, Dim, Elem, MAX_ARRAY_BYTES, MAX_NPY_HEADER_BYTES, MAX_NPZ_MEMBERS};
    use ndarray::{Array, ArrayD, IxDyn, ShapeBuilder};
    use std::fs::File;
    use std::io::{Read, Seek, SeekFrom};

    /// The central directory may not be larger than this (64 members with long names).
    const MAX_CENTRAL_DIRECTORY: u64 = 1 << 22;
    /// Deflate cannot inflate one byte to more than 1032 (a 258-byte match in 2 bits).
    pub(super) const DEFLATE_MAX_RATIO: u64 = 1032;
    /// Compressed bytes read to decode a member's `.npy` header (which is at most
    /// MAX_NPY_HEADER_BYTES; deflate needs less than 2 bytes per byte of it, plus block headers).
    const PEEK_INPUT: u64 = 4 * MAX_NPY_HEADER_BYTES as u64;

    pub(super) struct Member {
        /// Name without the `.npy` suffix.
        pub array: String,
        method: u16,
        crc32: u32,
        compressed: u64,
        uncompressed: u64,
        data_offset: u64,
    }

    pub(super) struct Npz {
        file: File,
        pub members: Vec<Member>,
    }

    fn u16_at(b: &[u8], i: usize) -> u16 {
        u16::from_le_bytes([b[i], b[i + 1]])
    }
    fn u32_at(b: &[u8], i: usize) -> u32 {
        u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
    }
    fn u64_at(b: &[u8], i: usize) -> u64 {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[i..i + 8]);
        u64::from_le_bytes(a)
    }

    /// `len` bytes at `offset`; an error when the file is shorter.
    fn read_at(file: &mut File, offset: u64, len: u64) -> Result<Vec<u8>, String> {
        file.seek(SeekFrom::Start(offset))
            .map_err(|e| format!("cannot seek: {e}"))?;
        // Every caller has bounded `len` by the file's size first.
        let mut out = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
        (&mut *file)
            .take(len)
            .read_to_end(&mut out)
            .map_err(|e| format!("cannot read: {e}"))?;
        if (out.len() as u64) < len {
            return Err(format!(
                "the file ends {} bytes into a {len}-byte record at offset {offset} (truncated)",
                out.len()
            ));
        }
        Ok(out)
    }

    impl Npz {
        /// Parse the central directory (and each member's local header).
        pub fn open(mut file: File) -> Result<Npz, String> {
            let size = file
                .metadata()
                .map_err(|e| format!("cannot stat: {e}"))?
                .len();
            const EOCD: usize = 22;
            if size < EOCD as u64 {
                return Err(format!(
                    "{size} bytes is too short for a zip file (truncated?)"
                ));
            }
            let tail_len = size.min(EOCD as u64 + 65_535);
            let tail = read_at(&mut file, size - tail_len, tail_len)?;
            let at = (0..=tail.len() - EOCD)
                .rev()
                .find(|&i| {
                    u32_at(&tail, i) == 0x0605_4b50
                        && i + EOCD + u16_at(&tail, i + 20) as usize == tail.len()
                })
                .ok_or("no zip end-of-central-directory record (truncated, or not a zip file)")?;
            let eocd_pos = size - tail_len + at as u64;
            let e = &tail[at..at + EOCD];
            if u16_at(e, 4) != 0 || u16_at(e, 6) != 0 {
                return Err("a multi-disk zip file is not supported".into());
            }
            let mut n = u16_at(e, 10) as u64;
            let mut cd_size = u32_at(e, 12) as u64;
            let mut cd_off = u32_at(e, 16) as u64;
            let mut cd_end_limit = eocd_pos;
            if n == 0xFFFF || cd_size == 0xFFFF_FFFF || cd_off == 0xFFFF_FFFF {
                let loc_pos = eocd_pos
                    .checked_sub(20)
                    .ok_or("the zip64 locator is missing (truncated?)")?;
                let loc = read_at(&mut file, loc_pos, 20)?;
                if u32_at(&loc, 0) != 0x0706_4b50 {
                    return Err("the zip64 locator is missing".into());
                }
                let z_off = u64_at(&loc, 8);
                if z_off.checked_add(56).is_none_or(|end| end > loc_pos) {
                    return Err("the zip64 end record lies outside the file".into());
                }
                let z = read_at(&mut file, z_off, 56)?;
                if u32_at(&z, 0) != 0x0606_4b50 {
                    return Err("the zip64 end record is missing".into());
                }
                n = u64_at(&z, 32);
                cd_size = u64_at(&z, 40);
                cd_off = u64_at(&z, 48);
                cd_end_limit = z_off;
            }
            if n > MAX_NPZ_MEMBERS as u64 {
                return Err(format!(
                    "{n} members, more than the maximum of {MAX_NPZ_MEMBERS} (`MAX_NPZ_MEMBERS`)"
                ));
            }
            if cd_size > MAX_CENTRAL_DIRECTORY
                || cd_off
                    .checked_add(cd_size)
                    .is_none_or(|end| end > cd_end_limit)
            {
                return Err(format!(
                    "the central directory ({cd_size} bytes at offset {cd_off}) does not fit in \
                     the file's {size} bytes (truncated?)"
                ));
            }
            let cd = read_at(&mut file, cd_off, cd_size)?;
            let mut members: Vec<Member> = Vec::new();
            let mut i = 0usize;
            for _ in 0..n {
                if i + 46 > cd.len() || u32_at(&cd, i) != 0x0201_4b50 {
                    return Err("a central directory entry is broken".into());
                }
                let flags = u16_at(&cd, i + 8);
                let method = u16_at(&cd, i + 10);
                let crc32 = u32_at(&cd, i + 16);
                let mut compressed = u32_at(&cd, i + 20) as u64;
                let mut uncompressed = u32_at(&cd, i + 24) as u64;
                let name_len = u16_at(&cd, i + 28) as usize;
                let extra_len = u16_at(&cd, i + 30) as usize;
                let comment_len = u16_at(&cd, i + 32) as usize;
                let mut local = u32_at(&cd, i + 42) as u64;
                let end = i + 46 + name_len + extra_len + comment_len;
                if end > cd.len() {
                    return Err("a central directory entry is broken".into());
                }
                let name = std::str::from_utf8(&cd[i + 46..i + 46 + name_len])
                    .map_err(|_| "a member name is not UTF-8".to_string())?
                    .to_string();
                // The zip64 extra field holds the sizes and offset that are 0xFFFFFFFF above.
                let mut x = &cd[i + 46 + name_len..i + 46 + name_len + extra_len];
                while x.len() >= 4 {
                    let (id, len) = (u16_at(x, 0), u16_at(x, 2) as usize);
                    let body = x.get(4..4 + len).ok_or("a zip extra field is broken")?;
                    if id == 1 {
                        let mut b = body;
                        for field in [&mut uncompressed, &mut compressed, &mut local] {
                            if *field == 0xFFFF_FFFF {
                                if b.len() < 8 {
                                    return Err("a zip64 extra field is broken".into());
                                }
                                *field = u64_at(b, 0);
                                b = &b[8..];
                            }
                        }
                    }
                    x = &x[4 + len..];
                }
                i = end;
                let array = name.strip_suffix(".npy").unwrap_or(&name).to_string();
                let what = |m: &str| format!("member `{name}`: {m}");
                if flags & 1 != 0 {
                    return Err(what("encrypted"));
                }
                if method != 0 && method != 8 {
                    return Err(what(&format!(
                        "compression method {method} is not supported (only stored and deflate)"
                    )));
                }
                if members.iter().any(|m| m.array == array) {
                    return Err(what("appears twice"));
                }
                if local.checked_add(30).is_none_or(|e| e > cd_off) {
                    return Err(what("its local header lies outside the file"));
                }
                let lh = read_at(&mut file, local, 30)?;
                if u32_at(&lh, 0) != 0x0403_4b50 {
                    return Err(what("its local header is missing"));
                }
                let data_offset = local + 30 + u16_at(&lh, 26) as u64 + u16_at(&lh, 28) as u64;
                if data_offset
                    .checked_add(compressed)
                    .is_none_or(|e| e > cd_off)
                {
                    return Err(what(&format!(
                        "its {compressed} compressed bytes do not fit in the file's {size} bytes \
                         (truncated?)"
                    )));
                }
                if method == 0 && compressed != uncompressed {
                    return Err(what("stored, but its sizes differ"));
                }
                members.push(Member {
                    array,
                    method,
                    crc32,
                    compressed,
                    uncompressed,
                    data_offset,
                });
            }
            Ok(Npz { file, members })
        }

        /// Read array `name` (None when absent), checking its header against `dims` (`n` is the
        /// frame count) before anything its size is allocated.
        pub fn read_array<T: Elem>(
            &mut self,
            name: &str,
            dims: &[Dim],
            n: usize,
        ) -> Result<Option<ArrayD<T>>, String> {
            let Some(m) = self.members.iter().find(|m| m.array == name) else {
                return Ok(None);
            };
            let (e, c) = (m.uncompressed, m.compressed);
            if m.method == 8 && e > c.saturating_mul(DEFLATE_MAX_RATIO).saturating_add(1024) {
                return Err(format!(
                    "its zip entry declares {e} bytes from {c} compressed bytes, more than \
                     deflate can produce (a zip bomb?)"
                ));
            }
            if e > MAX_ARRAY_BYTES + MAX_NPY_HEADER_BYTES as u64 {
                return Err(format!(
                    "its zip entry declares {e} bytes, more than the maximum of \
                     {MAX_ARRAY_BYTES} bytes per array (`MAX_ARRAY_BYTES`)"
                ));
            }
            // The header first, from at most MAX_NPY_HEADER_BYTES of output decoded from at most
            // PEEK_INPUT compressed bytes, before anything the size of the array is read.
            let peek_len = e.min(MAX_NPY_HEADER_BYTES as u64);
            let prefix: Vec<u8> = if m.method == 0 {
                read_at(&mut self.file, m.data_offset, peek_len)?
            } else {
                let head = read_at(&mut self.file, m.data_offset, c.min(PEEK_INPUT))?;
                let mut p = vec![0u8; peek_len as usize];
                let got = match inflate::inflate(&head, &mut p, true) {
                    Err(inflate::Error::Truncated) if c > PEEK_INPUT => {
                        return Err(format!(
                            "the .npy header does not decode from the first {PEEK_INPUT} \
                             compressed bytes"
                        ))
                    }
                    r => r.map_err(|e| e.describe(None))?,
                };
                p.truncate(got);
                p
            };
            let h = super::parse_npy_header(&prefix)?;
            let shape = super::shape_text(&h.shape);
            let big_endian = T::accepts(&h.descr)
                .ok_or_else(|| format!("dtype `{}`, expected {}", h.descr, T::NAME))?;
            if h.shape.len() != dims.len() {
                return Err(format!(
                    "wrong rank: shape {shape} has {} axes, expected {}",
                    h.shape.len(),
                    dims.len()
                ));
            }
            let bytes = h
                .shape
                .iter()
                .try_fold(T::SIZE as u64, |acc, &d| acc.checked_mul(d))
                .filter(|&b| b <= MAX_ARRAY_BYTES)
                .ok_or_else(|| {
                    format!(
                        "the declared shape {shape} is larger than the maximum of \
                         {MAX_ARRAY_BYTES} bytes per array (`MAX_ARRAY_BYTES`)"
                    )
                })?;
            let expected: Vec<String> = dims
                .iter()
                .map(|d| match d {
                    Dim::Frames => n.to_string(),
                    Dim::Fixed(k) => k.to_string(),
                    Dim::Free => "*".into(),
                })
                .collect();
            for (i, (d, &got)) in dims.iter().zip(&h.shape).enumerate() {
                let want = match d {
                    Dim::Frames => n as u64,
                    Dim::Fixed(k) => *k as u64,
                    Dim::Free => continue,
                };
                if got == want {
                    continue;
                }
                return Err(if dims.len() == 1 {
                    format!("length {got}, expected {n} (one per frame)")
                } else if i == 0 {
                    format!(
                        "shape {shape}: {got} frames, but the manifest says {n} (expected {})",
                        expected.join("×")
                    )
                } else {
                    format!("shape {shape}, expected {}", expected.join("×"))
                });
            }
            let total = (h.data_offset as u64).checked_add(bytes);
            if total != Some(e) {
                return Err(format!(
                    "the .npy header declares shape {shape} ({bytes} bytes after a {}-byte \
                     header), but its zip entry holds {e} bytes (truncated or padded)",
                    h.data_offset
                ));
            }
            // Now the whole member, into exactly the declared size.
            let e_len =
                usize::try_from(e).map_err(|_| format!("{e} bytes do not fit in memory"))?;
            let out = if m.method == 0 {
                read_at(&mut self.file, m.data_offset, c)?
            } else {
                // A deflate stream of e bytes never needs more input than this (stored blocks
                // cost 5 bytes per 65,535); a longer one is read only that far.
                let cap = e.saturating_add(e / 64).saturating_add(65_536);
                let raw = read_at(&mut self.file, m.data_offset, c.min(cap))?;
                let mut out = vec![0u8; e_len];
                match inflate::inflate(&raw, &mut out, false) {
                    Ok(_) => {}
                    Err(inflate::Error::Truncated) if c > cap => {
                        return Err(format!(
                            "its {c} compressed bytes are more than a deflate stream of the {e} \
                             bytes it declares needs: refused (a zip bomb?)"
                        ))
                    }
                    Err(err) => return Err(err.describe(Some(e))),
                }
                out
            };
            if inflate::crc32(&out) != m.crc32 {
                return Err("CRC-32 mismatch: the member is corrupt".into());
            }
            let data = T::from_bytes(&out[h.data_offset..], big_endian);
            drop(out);
            let sh: Vec<usize> = h.shape.iter().map(|&d| d as usize).collect();
            let a = if h.fortran_order {
                Array::from_shape_vec(IxDyn(&sh).f(), data)
                    .map(|a| a.as_standard_layout().into_owned())
            } else {
                Array::from_shape_vec(IxDyn(&sh), data)
            };
            a.map(Some).map_err(|e| format!("shape {shape}: {e}"))
        }
    }
}

/// Inflate the raw-deflate stream `input` into `out`, stopping once `out` is full; returns how
/// many bytes were written (fewer when the stream ends first). Bounded by `out`, so a stream
/// that inflates to more than the caller allows costs no more than the caller's buffer.
pub(crate) fn inflate_prefix(input: &[u8], out: &mut [u8]) -> Result<usize, String> {
    inflate::inflate(input, out, true).map_err(|e| e.describe(None))
}

/// A bounded raw-deflate (RFC 1951) decoder: it writes into a caller's buffer and refuses any
/// output past its end, so that a stream inflating to more than declared costs no more than the
/// declared size.
mod inflate {
    #[derive(Debug, PartialEq)]
    pub(super) enum Error {
        /// The stream inflates to more than the buffer.
        TooLong,
        /// The stream ended after this many bytes, short of the buffer.
        TooShort(usize),
        /// The input ended inside the stream.
        Truncated,
        Corrupt(&'static str),
    }

    impl Error {
        /// The reason, for a message; `declared` is the member's declared size.
        pub fn describe(&self, declared: Option<u64>) -> String {
            match (self, declared) {
                (Error::TooLong, Some(e)) => format!(
                    "inflates to more than the {e} bytes its zip entry and .npy header declare: \
                     refused (a zip bomb?)"
                ),
                (Error::TooLong, None) => "inflates to more than declared (a zip bomb?)".into(),
                (Error::TooShort(n), Some(e)) => {
                    format!("inflates to only {n} of the {e} bytes declared (truncated)")
                }
                (Error::TooShort(n), None) => {
                    format!("inflates to only {n} bytes (truncated)")
                }
                (Error::Truncated, _) => "the deflate stream ends early (truncated)".into(),
                (Error::Corrupt(m), _) => format!("corrupt deflate stream: {m}"),
            }
        }
    }

    struct Bits<'a> {
        src: &'a [u8],
        pos: usize,
        buf: u64,
        cnt: u32,
    }

    impl Bits<'_> {
        #[inline]
        fn refill(&mut self) {
            while self.cnt <= 56 {
                let Some(&b) = self.src.get(self.pos) else {
                    break;
                };
                self.buf |= (b as u64) << self.cnt;
                self.pos += 1;
                self.cnt += 8;
            }
        }
        #[inline]
        fn bits(&mut self, n: u32) -> Result<u32, Error> {
            if self.cnt < n {
                self.refill();
                if self.cnt < n {
                    return Err(Error::Truncated);
                }
            }
            let v = (self.buf & ((1u64 << n) - 1)) as u32;
            self.buf >>= n;
            self.cnt -= n;
            Ok(v)
        }
    }

    const FAST: u32 = 10;

    /// A canonical Huffman code: a table of the codes up to FAST bits, and the counts and
    /// sorted symbols for the rest (decoded bit by bit, as zlib's `puff`).
    struct Huff {
        fast: [u16; 1 << FAST],
        count: [u16; 16],
        symbol: [u16; 288],
    }

    impl Huff {
        fn new(lengths: &[u8]) -> Result<Huff, Error> {
            let mut h = Huff {
                fast: [0; 1 << FAST],
                count: [0; 16],
                symbol: [0; 288],
            };
            for &l in lengths {
                h.count[l as usize] += 1;
            }
            h.count[0] = 0;
            let mut left: i32 = 1;
            for len in 1..16 {
                left = (left << 1) - h.count[len] as i32;
                if left < 0 {
                    return Err(Error::Corrupt("over-subscribed Huffman code"));
                }
            }
            let mut offs = [0u16; 16];
            for len in 1..15 {
                offs[len + 1] = offs[len] + h.count[len];
            }
            let mut next = [0u32; 16];
            let mut code = 0u32;
            for len in 1..16 {
                code = (code + h.count[len - 1] as u32) << 1;
                next[len] = code;
            }
            for (sym, &l) in lengths.iter().enumerate() {
                if l == 0 {
                    continue;
                }
                let l = l as usize;
                h.symbol[offs[l] as usize] = sym as u16;
                offs[l] += 1;
                let c = next[l];
                next[l] += 1;
                if l as u32 <= FAST {
                    let rev = (c.reverse_bits() >> (32 - l)) as usize;
                    let mut j = rev;
                    while j < 1 << FAST {
                        h.fast[j] = ((sym as u16) << 4) | l as u16;
                        j += 1 << l;
                    }
                }
            }
            Ok(h)
        }

        #[inline]
        fn decode(&self, b: &mut Bits) -> Result<u16, Error> {
            if b.cnt < 15 {
                b.refill();
            }
            let e = self.fast[(b.buf & ((1 << FAST) - 1)) as usize];
            if e != 0 {
                let len = (e & 15) as u32;
                if len > b.cnt {
                    return Err(Error::Truncated);
                }
                b.buf >>= len;
                b.cnt -= len;
                return Ok(e >> 4);
            }
            let (mut code, mut first, mut index) = (0i32, 0i32, 0i32);
            for len in 1..16u32 {
                if len > b.cnt {
                    return Err(Error::Truncated);
                }
                code |= ((b.buf >> (len - 1)) & 1) as i32;
                let count = self.count[len as usize] as i32;
                if code - first < count {
                    b.buf >>= len;
                    b.cnt -= len;
                    return Ok(self.symbol[(index + code - first) as usize]);
                }
                index += count;
                first = (first + count) << 1;
                code <<= 1;
            }
            Err(Error::Corrupt("invalid Huffman code"))
        }
    }

    const LBASE: [u16; 29] = [
        3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115,
        131, 163, 195, 227, 258,
    ];
    const LEXT: [u8; 29] = [
        0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
    ];
    const DBASE: [u16; 30] = [
        1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
        2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
    ];
    const DEXT: [u8; 30] = [
        0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12,
        13, 13,
    ];
    const ORDER: [usize; 19] = [
        16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15,
    ];

    /// Inflate `input` into `out`. With `prefix`, stop once `out` is full and return how much
    /// was written (less when the stream ends first); without, the stream must fill `out`
    /// exactly ([`Error::TooLong`] the moment it would write past the end).
    pub(super) fn inflate(input: &[u8], out: &mut [u8], prefix: bool) -> Result<usize, Error> {
        let mut b = Bits {
            src: input,
            pos: 0,
            buf: 0,
            cnt: 0,
        };
        let mut pos = 0usize;
        loop {
            let last = b.bits(1)?;
            match b.bits(2)? {
                0 => {
                    let skip = b.cnt % 8;
                    b.bits(skip)?;
                    let len = b.bits(16)? as usize;
                    let nlen = b.bits(16)? as usize;
                    if len != !nlen & 0xFFFF {
                        return Err(Error::Corrupt("stored block length check fails"));
                    }
                    // Give back the whole bytes still in the bit buffer.
                    b.pos -= (b.cnt / 8) as usize;
                    b.buf = 0;
                    b.cnt = 0;
                    let room = out.len() - pos;
                    let n = if len > room {
                        if !prefix {
                            return Err(Error::TooLong);
                        }
                        room
                    } else {
                        len
                    };
                    let src = b.src.get(b.pos..b.pos + n).ok_or(Error::Truncated)?;
                    out[pos..pos + n].copy_from_slice(src);
                    pos += n;
                    b.pos += n;
                    if n < len {
                        return Ok(pos);
                    }
                }
                1 => {
                    let mut l = [0u8; 288];
                    l[..144].fill(8);
                    l[144..256].fill(9);
                    l[256..280].fill(7);
                    l[280..].fill(8);
                    let lit = Huff::new(&l)?;
                    let dist = Huff::new(&[5u8; 30])?;
                    if codes(&mut b, out, &mut pos, &lit, &dist, prefix)? {
                        return Ok(pos);
                    }
                }
                2 => {
                    let nlen = b.bits(5)? as usize + 257;
                    let ndist = b.bits(5)? as usize + 1;
                    let ncode = b.bits(4)? as usize + 4;
                    if nlen > 286 || ndist > 30 {
                        return Err(Error::Corrupt("too many length or distance codes"));
                    }
                    let mut lengths = [0u8; 316];
                    for &k in &ORDER[..ncode] {
                        lengths[k] = b.bits(3)? as u8;
                    }
                    let lencode = Huff::new(&lengths[..19])?;
                    lengths = [0u8; 316];
                    let mut i = 0;
                    while i < nlen + ndist {
                        let sym = lencode.decode(&mut b)?;
                        let (v, rep) = match sym {
                            0..=15 => (sym as u8, 1),
                            16 => {
                                if i == 0 {
                                    return Err(Error::Corrupt("repeat with no first length"));
                                }
                                (lengths[i - 1], 3 + b.bits(2)? as usize)
                            }
                            17 => (0, 3 + b.bits(3)? as usize),
                            _ => (0, 11 + b.bits(7)? as usize),
                        };
                        if i + rep > nlen + ndist {
                            return Err(Error::Corrupt("too many code lengths"));
                        }
                        lengths[i..i + rep].fill(v);
                        i += rep;
                    }
                    if lengths[256] == 0 {
                        return Err(Error::Corrupt("no end-of-block code"));
                    }
                    let lit = Huff::new(&lengths[..nlen])?;
                    let dist = Huff::new(&lengths[nlen..nlen + ndist])?;
                    if codes(&mut b, out, &mut pos, &lit, &dist, prefix)? {
                        return Ok(pos);
                    }
                }
                _ => return Err(Error::Corrupt("invalid block type")),
            }
            if prefix && pos == out.len() {
                return Ok(pos);
            }
            if last == 1 {
                break;
            }
        }
        if !prefix && pos < out.len() {
            return Err(Error::TooShort(pos));
        }
        Ok(pos)
    }

    /// Decode one block's symbols up to its end; true when `prefix` and `out` is full.
    fn codes(
        b: &mut Bits,
        out: &mut [u8],
        pos: &mut usize,
        lit: &Huff,
        dist: &Huff,
        prefix: bool,
    ) -> Result<bool, Error> {
        loop {
            let sym = lit.decode(b)? as usize;
            if sym < 256 {
                if *pos == out.len() {
                    return if prefix {
                        Ok(true)
                    } else {
                        Err(Error::TooLong)
                    };
                }
                out[*pos] = sym as u8;
                *pos += 1;
            } else if sym == 256 {
                return Ok(false);
            } else {
                let s = sym - 257;
                if s >= 29 {
                    return Err(Error::Corrupt("invalid length code"));
                }
                let len = LBASE[s] as usize + b.bits(LEXT[s] as u32)? as usize;
                let ds = dist.decode(b)? as usize;
                if ds >= 30 {
                    return Err(Error::Corrupt("invalid distance code"));
                }
                let d = DBASE[ds] as usize + b.bits(DEXT[ds] as u32)? as usize;
                if d > *pos {
                    return Err(Error::Corrupt("distance too far back"));
                }
                let room = out.len() - *pos;
                let n = if len > room {
                    if !prefix {
                        return Err(Error::TooLong);
                    }
                    room
                } else {
                    len
                };
                let p = *pos;
                if d >= n {
                    out.copy_within(p - d..p - d + n, p);
                } else if d == 1 {
                    let v = out[p - 1];
                    out[p..p + n].fill(v);
                } else {
                    for k in p..p + n {
                        out[k] = out[k - d];
                    }
                }
                *pos += n;
                if n < len {
                    return Ok(true);
                }
            }
        }
    }

    const CRC_TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };

    /// The zip CRC-32 of `data`.
    pub(super) fn crc32(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &x in data {
            c = CRC_TABLE[((c ^ x as u32) & 0xFF) as usize] ^ (c >> 8);
        }
        !c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{MotionInfo, ParticipantInfo, Role};
    use ndarray::Array;

    fn manifest(n_frames: usize) -> Manifest {
        Manifest {
            format_version: FORMAT_VERSION,
            generator: "test".into(),
            source: String::new(),
            seed: Some(1),
            mat: MatGeometry::paper(),
            motions: vec![
                MotionInfo {
                    id: 0,
                    name: "a".into(),
                },
                MotionInfo {
                    id: 3,
                    name: "b".into(),
                },
            ],
            participants: vec![ParticipantInfo {
                id: 9,
                role: Role::Cv,
                sex: "F".into(),
                height_m: 1.6,
                weight_kg: 55.0,
                frames: n_frames,
                sha256: String::new(),
            }],
            params: toml::Table::new(),
        }
    }

    fn data(n: usize) -> ParticipantData {
        ParticipantData {
            id: 9,
            pressure: Array::from_shape_fn((n, 64, 27), |(f, r, c)| {
                ((f * 7 + r * 3 + c) % 101) as f32
            }),
            markers: Array::from_shape_fn((n, 10, 3), |(f, m, k)| 0.1 * (f + m + k) as f32),
            bed_angle_deg: Array::from_shape_fn(n, |f| if f % 2 == 0 { 0.0 } else { 60.0 }),
            posture: Array::from_shape_fn(n, |f| (f % 2) as u8),
            motion: Array::from_shape_fn(n, |f| if f < 2 { 0 } else { 3 }),
            subset: Array::from_shape_fn(n, |f| (f % 3) as u8),
            joints_true: Some(Array::zeros((n, 5, 3))),
            contact: Some(Array::ones((n, 16))),
        }
    }

    #[test]
    fn dataset_round_trip_is_exact_and_atomic() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        let m = Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        assert_eq!(m.participants[0].sha256.len(), 64);
        let ds = Dataset::load(&out).unwrap();
        assert_eq!(ds.participants, vec![data(4)]);
        assert_eq!(ds.manifest, m);
        // Same data, same bytes.
        let a = std::fs::read(out.join("p9.npz")).unwrap();
        assert!(matches!(
            Dataset::write(&out, &manifest(4), &[data(4)], false),
            Err(DataError::Exists { .. })
        ));
        Dataset::write(&out, &manifest(4), &[data(4)], true).unwrap();
        assert_eq!(a, std::fs::read(out.join("p9.npz")).unwrap());
        // Nothing but the dataset is left in the parent.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    fn expect_err(p: &ParticipantData, array: &str, what: &str) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        write_participant(&path, p).unwrap();
        let m = manifest(p.n_frames());
        let e = read_participant(&path, 9, &m.mat, &m).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("p9.npz") && text.contains(&format!("`{array}`")) && text.contains(what),
            "{text}"
        );
    }

    #[test]
    fn reader_names_the_file_and_array_that_is_wrong() {
        let mut p = data(3);
        p.pressure[[1, 2, 3]] = 150.0;
        expect_err(&p, "pressure", "outside");
        let mut p = data(3);
        p.pressure[[0, 0, 0]] = f32::NAN;
        expect_err(&p, "pressure", "outside");
        let mut p = data(3);
        p.pressure = Array::zeros((3, 64, 28));
        expect_err(&p, "pressure", "shape");
        let mut p = data(3);
        p.markers = Array::zeros((3, 9, 3));
        expect_err(&p, "markers", "shape");
        let mut p = data(3);
        p.posture[2] = 4;
        expect_err(&p, "posture", "code 4");
        let mut p = data(3);
        p.subset[0] = 9;
        expect_err(&p, "subset", "code 9");
        let mut p = data(3);
        p.motion[0] = 7;
        expect_err(&p, "motion", "not named");
        let mut p = data(3);
        p.bed_angle_deg = Array::zeros(2);
        expect_err(&p, "bed_angle_deg", "length 2");
        let mut p = data(3);
        p.bed_angle_deg[1] = 120.0;
        expect_err(&p, "bed_angle_deg", "outside");

        // A wrong dtype and a missing array.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        let p = data(2);
        {
            let mut w = NpzWriter::new(File::create(&path).unwrap());
            w.add_array("pressure", &p.pressure.mapv(|v| v as f64))
                .unwrap();
            w.add_array("markers", &p.markers).unwrap();
            w.finish().unwrap();
        }
        let m = manifest(2);
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("p9.npz") && e.contains("`pressure`") && e.contains("dtype"),
            "{e}"
        );
        {
            let mut w = NpzWriter::new(File::create(&path).unwrap());
            w.add_array("pressure", &p.pressure).unwrap();
            w.finish().unwrap();
        }
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`markers`") && e.contains("missing"), "{e}");
        std::fs::write(&path, b"garbage").unwrap();
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("p9.npz") && e.contains("npz"), "{e}");
    }

    #[test]
    fn frame_count_must_match_the_manifest() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        let text = std::fs::read_to_string(out.join("manifest.toml"))
            .unwrap()
            .replace("frames = 4", "frames = 5");
        std::fs::write(out.join("manifest.toml"), text).unwrap();
        let e = Dataset::load(&out).unwrap_err().to_string();
        assert!(e.contains("p9.npz") && e.contains("manifest says 5"), "{e}");
        std::fs::write(out.join("manifest.toml"), "format_version = 1\n").unwrap();
        let e = Dataset::load(&out).unwrap_err().to_string();
        assert!(e.contains("manifest.toml"), "{e}");
        assert!(matches!(
            Dataset::load(dir.path()),
            Err(DataError::NotADataset { .. })
        ));
    }

    #[test]
    fn numpy_loads_what_we_write() {
        if !crate::core::reference::available("numpy_loads_what_we_write", &["numpy"]) {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        write_participant(&path, &data(3)).unwrap();
        let script = format!(
            "import numpy as np\nz = np.load(r'{}')\nprint(sorted(z.files), z['pressure'].dtype, z['pressure'].shape, float(z['pressure'][2, 5, 7]), z['motion'].tolist(), z['contact'].dtype)",
            path.display()
        );
        let o = std::process::Command::new("python3")
            .args(["-c", &script])
            .env("OPENBLAS_CORETYPE", "Haswell")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).trim().to_string();
        let v = data(3).pressure[[2, 5, 7]];
        assert_eq!(
            text,
            format!("['bed_angle_deg', 'contact', 'joints_true', 'markers', 'motion', 'posture', 'pressure', 'subset'] float32 (3, 64, 27) {v:?} [0, 0, 3] uint8")
        );
    }

    thread_local! {
        /// Files hashed by `sha256_of` on this thread.
        pub(super) static HASHED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }
    fn hashed() -> usize {
        HASHED.with(|h| h.get())
    }

    fn names_in(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_kill_between_the_steps_of_write_leaves_a_loadable_dataset() {
        for stop in [
            SwapStep::OldMoved,
            SwapStep::NewInPlace,
            SwapStep::OldRemoved,
        ] {
            let dir = tempfile::tempdir().unwrap();
            let out = dir.path().join("ds");
            Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
            let new = dir.path().join("new");
            Dataset::write(&new, &manifest(3), &[data(3)], false).unwrap();
            // The process "dies" right after step `stop`.
            swap_into_place(&new, &out, &mut |s| s != stop).unwrap();
            let ds = Dataset::load(&out).unwrap_or_else(|e| panic!("killed after {stop:?}: {e}"));
            let want = if stop == SwapStep::OldMoved { 4 } else { 3 };
            assert_eq!(ds.participants[0].n_frames(), want, "killed after {stop:?}");
            // The next write cleans up what the kill left beside the dataset.
            Dataset::write(&out, &manifest(2), &[data(2)], true).unwrap();
            let _ = std::fs::remove_dir_all(&new); // never moved when killed after OldMoved
            assert_eq!(names_in(dir.path()), ["ds"], "killed after {stop:?}");
            assert_eq!(Dataset::load(&out).unwrap().participants[0].n_frames(), 2);
        }
    }

    #[test]
    fn write_removes_stale_old_datasets_and_nothing_that_is_not_one() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        Dataset::write(&out, &manifest(2), &[data(2)], false).unwrap();
        // A `.old-*` dataset whose removal was interrupted (its manifest goes last) …
        let stale = dir.path().join("ds.old-4000000");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join("manifest.toml"), "x").unwrap();
        std::fs::write(stale.join("p9.npz"), "partial").unwrap();
        // … and folders that are not datasets, or not named like one.
        let foreign = dir.path().join("ds.old-4000001");
        std::fs::create_dir(&foreign).unwrap();
        std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
        let other = dir.path().join("ds.old-x");
        std::fs::create_dir(&other).unwrap();
        std::fs::write(other.join("manifest.toml"), "x").unwrap();
        Dataset::write(&out, &manifest(3), &[data(3)], true).unwrap();
        assert!(!stale.exists());
        assert!(foreign.join("notes.txt").is_file());
        assert!(other.join("manifest.toml").is_file());
        // A folder that is not a dataset, or a file, is never replaced.
        let plain = dir.path().join("plain");
        std::fs::create_dir(&plain).unwrap();
        std::fs::write(plain.join("a.txt"), "a").unwrap();
        assert!(matches!(
            Dataset::write(&plain, &manifest(2), &[data(2)], true),
            Err(DataError::NotEmpty { .. })
        ));
        assert!(plain.join("a.txt").is_file());
        let file = dir.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(matches!(
            Dataset::write(&file, &manifest(2), &[data(2)], true),
            Err(DataError::NotAFolder { .. })
        ));
        // An empty folder is a fine target.
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        Dataset::write(&empty, &manifest(2), &[data(2)], false).unwrap();
        Dataset::load(&empty).unwrap();
    }

    #[test]
    fn the_verified_cache_skips_only_unchanged_files() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        // `write` leaves the folder as the data make it; the first load records what it verified.
        assert!(!out.join(VERIFIED_FILE).exists());
        let h0 = hashed();
        Dataset::load(&out).unwrap();
        assert_eq!(hashed(), h0 + 1);
        assert!(out.join(VERIFIED_FILE).is_file());
        Dataset::load(&out).unwrap();
        assert_eq!(hashed(), h0 + 1);
        Dataset::load_with(&out, HashCheck::Always).unwrap();
        assert_eq!(hashed(), h0 + 2);
        // A broken cache is ignored, and rewritten.
        std::fs::write(out.join(VERIFIED_FILE), "garbage").unwrap();
        Dataset::load(&out).unwrap();
        assert_eq!(hashed(), h0 + 3);
        Dataset::load(&out).unwrap();
        assert_eq!(hashed(), h0 + 3);
        // An entry recorded for another sha256 than the manifest's is not trusted.
        let text = std::fs::read_to_string(out.join(VERIFIED_FILE)).unwrap();
        let sha = Manifest::read(&out).unwrap().participants[0].sha256.clone();
        std::fs::write(out.join(VERIFIED_FILE), text.replace(&sha, &"0".repeat(64))).unwrap();
        Dataset::load(&out).unwrap();
        assert_eq!(hashed(), h0 + 4);
        // A file that changed size is re-hashed and refused, although its mtime was put back.
        let p9 = out.join("p9.npz");
        let mtime = std::fs::metadata(&p9).unwrap().modified().unwrap();
        let mut bytes = std::fs::read(&p9).unwrap();
        bytes.truncate(bytes.len() - 1);
        std::fs::write(&p9, &bytes).unwrap();
        File::options()
            .write(true)
            .open(&p9)
            .unwrap()
            .set_modified(mtime)
            .unwrap();
        let e = Dataset::load(&out).unwrap_err();
        assert!(matches!(e, DataError::Checksum { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("p9.npz") && text.contains(&sha), "{text}");
    }

    #[test]
    fn verify_lists_every_problem() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        assert!(Dataset::verify(&out).is_empty());
        let mut p = data(4);
        p.posture[1] = 7;
        p.subset[2] = 9;
        write_participant(&out.join("p9.npz"), &p).unwrap();
        std::fs::write(out.join("p12.npz"), "stray").unwrap();
        let v: Vec<String> = Dataset::verify(&out)
            .iter()
            .map(|e| e.to_string())
            .collect();
        assert_eq!(v.len(), 4, "{v:#?}");
        assert!(v[0].contains("sha256"), "{v:#?}");
        assert!(
            v[1].contains("`posture`") && v[1].contains("code 7"),
            "{v:#?}"
        );
        assert!(
            v[2].contains("`subset`") && v[2].contains("code 9"),
            "{v:#?}"
        );
        assert!(
            v[3].contains("p12.npz") && v[3].contains("does not list"),
            "{v:#?}"
        );
        // Load stops at the first.
        let e = Dataset::load(&out).unwrap_err().to_string();
        assert!(e.contains("sha256"), "{e}");
    }

    /// A bit writer for hand-made deflate streams.
    #[derive(Default)]
    struct BitW {
        out: Vec<u8>,
        acc: u64,
        n: u32,
    }
    impl BitW {
        fn put(&mut self, v: u64, n: u32) {
            self.acc |= v << self.n;
            self.n += n;
            while self.n >= 8 {
                self.out.push(self.acc as u8);
                self.acc >>= 8;
                self.n -= 8;
            }
        }
        /// A Huffman code, most significant bit first.
        fn code(&mut self, c: u32, len: u32) {
            self.put((c.reverse_bits() >> (32 - len)) as u64, len)
        }
        fn finish(mut self) -> Vec<u8> {
            if self.n > 0 {
                self.out.push(self.acc as u8);
            }
            self.out
        }
    }

    /// A final fixed-Huffman block of `1 + 258·matches` zeros.
    fn zeros_stream(matches: usize) -> Vec<u8> {
        let mut w = BitW::default();
        w.put(1, 1);
        w.put(1, 2);
        w.code(0x30, 8); // literal 0
        for _ in 0..matches {
            w.code(0xC5, 8); // length 258
            w.code(0, 5); // distance 1
        }
        w.code(0, 7); // end of block
        w.finish()
    }

    #[test]
    fn inflate_is_bounded_by_its_buffer() {
        use inflate::{inflate, Error};
        let s = zeros_stream(1000);
        let n = 1 + 258 * 1000;
        let mut out = vec![1u8; n];
        assert_eq!(inflate(&s, &mut out, false), Ok(n));
        assert!(out.iter().all(|v| *v == 0));
        let mut short = vec![0u8; n - 1];
        assert_eq!(inflate(&s, &mut short, false), Err(Error::TooLong));
        assert_eq!(inflate(&s, &mut short, true), Ok(n - 1));
        let mut long = vec![0u8; n + 1];
        assert_eq!(inflate(&s, &mut long, false), Err(Error::TooShort(n)));
        assert_eq!(
            inflate(&s[..s.len() / 2], &mut out, false),
            Err(Error::Truncated)
        );
        // A stored block, then a fixed one.
        let mut st = vec![0u8, 3, 0, !3, 0xFF, b'a', b'b', b'c'];
        st.extend(zeros_stream(0));
        let mut out = [9u8; 4];
        assert_eq!(inflate(&st, &mut out, false), Ok(4));
        assert_eq!(&out, b"abc\0");
        assert!(matches!(
            inflate(&[0x07], &mut out, false),
            Err(Error::Corrupt(_))
        ));
        assert_eq!(inflate::crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn npy_headers_parse_and_limits_hold() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let dict = b"{'descr': '<f4', 'fortran_order': False, 'shape': (3L, 64, 27), }   \n";
        b.extend((dict.len() as u16).to_le_bytes());
        b.extend(dict);
        let h = parse_npy_header(&b).unwrap();
        assert_eq!(h.shape, vec![3, 64, 27]);
        assert_eq!((h.descr.as_str(), h.fortran_order), ("<f4", false));
        assert_eq!(h.data_offset, b.len());
        for bad in [
            "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,), }\n",
            "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (3,), }\n",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), 'x': 1}\n",
            "{'descr': '<f4', 'fortran_order': False}\n",
        ] {
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend((bad.len() as u16).to_le_bytes());
            b.extend(bad.as_bytes());
            assert!(parse_npy_header(&b).is_err(), "{bad}");
        }
        let mut big = b"\x93NUMPY\x02\x00".to_vec();
        big.extend(u32::MAX.to_le_bytes());
        let e = parse_npy_header(&big).unwrap_err();
        assert!(e.contains("MAX_NPY_HEADER_BYTES"), "{e}");
    }

    #[test]
    fn mat_and_frame_limits_are_checked_products() {
        let mut m = manifest(4);
        m.mat.rows = usize::MAX / 2;
        m.mat.cols = 3;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("`mat.rows`") && e.contains("overflows"), "{e}");
        m.mat.rows = 2000;
        m.mat.cols = 1000;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("MAX_MAT_TAXELS"), "{e}");
        m.mat = MatGeometry::paper();
        m.mat.pad = usize::MAX / 2;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("`mat.pad`"), "{e}");
        m.mat.pad = 200;
        m.mat.rows = 1;
        m.mat.head_rest_rows = 0;
        m.mat.cols = 1_000_000;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("MAX_PADDED_TAXELS"), "{e}");
        m.mat = MatGeometry::paper();
        m.participants[0].frames = crate::data::MAX_FRAMES;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("MAX_ARRAY_BYTES"), "{e}");
        m.participants[0].frames = crate::data::MAX_FRAMES + 1;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("MAX_FRAMES"), "{e}");
    }

    #[test]
    fn reads_what_numpy_writes() {
        if !crate::core::reference::available("reads_what_numpy_writes", &["numpy"]) {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.npz"), dir.path().join("b.npz"));
        let script = format!(
            "import numpy as np\n\
             n = 3\n\
             f = (np.arange(n*64*27, dtype=np.float32) % 101).reshape(n, 64, 27)\n\
             m = np.asfortranarray(np.arange(n*10*3, dtype=np.float32).reshape(n, 10, 3) / 100)\n\
             kw = dict(pressure=f, markers=m, bed_angle_deg=np.zeros(n, np.float32), \
             posture=np.array([0, 1, 0], np.uint8), motion=np.array([0, 3, 3], np.uint8), \
             subset=np.zeros(n, np.uint8))\n\
             np.savez_compressed(r'{}', **kw)\n\
             np.savez(r'{}', **kw)\n",
            a.display(),
            b.display()
        );
        let o = std::process::Command::new("python3")
            .args(["-c", &script])
            .env("OPENBLAS_CORETYPE", "Haswell")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m = manifest(3);
        for path in [a, b] {
            let p = read_participant(&path, 9, &m.mat, &m).unwrap();
            assert_eq!(
                p.pressure[[2, 5, 7]],
                ((2 * 1728 + 5 * 27 + 7) % 101) as f32
            );
            assert_eq!(p.markers[[1, 2, 1]], (30 + 2 * 3 + 1) as f32 / 100.0);
            assert_eq!(p.motion.to_vec(), vec![0, 3, 3]);
            assert!(p.joints_true.is_none());
        }
    }
}
