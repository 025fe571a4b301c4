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
//!
//! The parts, by role:
//! - this file: [`ParticipantData`], [`Dataset`] (load, verify, write) and their small helpers;
//! - `verified`: the [`VERIFIED_FILE`] cache;
//! - `swap`: replacing a dataset folder atomically, and recovering from an interrupted write;
//! - `array`: the arrays of a participant file ([`write_participant`], [`read_participant`]);
//! - `npy`: the `.npy` header parser and element types;
//! - `zip`: the zip container reader (central directory, local headers, bounds);
//! - `weights`: [`read_f32_arrays`], the same bounded reader for trained weights and checkpoints;
//! - `inflate`: bounded raw-deflate inflation (`flate2`) and the CRC-32 (`crc32fast`).

mod array;
mod inflate;
mod npy;
mod swap;
mod verified;
mod weights;
mod zip;

pub use array::{read_participant, write_participant};
pub use weights::read_f32_arrays;
// Kept for `import_slp`'s MATLAB reader while it moves to `flate2` itself.
#[allow(unused_imports)]
pub(crate) use npy::parse_npy_header;
pub(crate) use swap::{recover_interrupted_write, SwapStep};

use super::manifest::{is_sha256_hex, Manifest, ParticipantInfo, FORMAT_VERSION};
use super::DataError;
#[cfg(doc)]
use super::{MAX_ARRAY_BYTES, MAX_NPZ_MEMBERS};
use array::read_checked;
use ndarray::{Array1, Array2, Array3};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use swap::swap_into_place;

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
    /// Optional, simulator only, where the labels are measured (third version): N×10×3 exact
    /// marker positions at the image's instant, beside the measured `markers`.
    pub markers_exact: Option<Array3<f32>>,
    /// Optional, simulator only, with `markers_exact`: N×10 label fault codes (0 none, 1 swapped
    /// with the other side's marker, 2 held at an earlier frame's value). Not for estimators.
    pub label_fault: Option<Array2<u8>>,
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
    /// interrupted [`Dataset::write`] moved aside.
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

    /// Write a dataset folder atomically: everything goes to a hidden staging folder beside it,
    /// which then replaces `dir` (see [`crate::core::replace`]: a kill at any point leaves the old
    /// or the new dataset loadable at `dir`). Fills in the per-file sha256 and frame counts of the
    /// manifest. It writes no [`VERIFIED_FILE`] (the same data give the same folder, byte for
    /// byte); the first load writes one.
    pub fn write(
        dir: &Path,
        manifest: &Manifest,
        participants: &[ParticipantData],
        force: bool,
    ) -> Result<Manifest, DataError> {
        Self::write_with_steps(dir, manifest, participants, force, &mut |_| true)
    }

    /// [`Dataset::write`], calling `step` at each step of the replacement; the write stops there
    /// when it returns false (a simulated kill).
    pub(crate) fn write_with_steps(
        dir: &Path,
        manifest: &Manifest,
        participants: &[ParticipantData],
        force: bool,
        step: &mut dyn FnMut(SwapStep) -> bool,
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
        let tmp = swap::stage(dir)?;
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
        swap_into_place(tmp, step)?;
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
    test_util::HASHED.with(|h| h.set(h.get() + 1));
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

#[cfg(test)]
/// What the tests of every part of the module share.
mod test_util {
    use super::*;
    use crate::data::{MatGeometry, MotionInfo, ParticipantInfo, Role};
    use ndarray::Array;

    pub(super) fn manifest(n_frames: usize) -> Manifest {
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

    pub(super) fn data(n: usize) -> ParticipantData {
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
            markers_exact: None,
            label_fault: None,
        }
    }

    thread_local! {
        /// Files hashed by `sha256_of` on this thread.
        pub(super) static HASHED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }
    pub(super) fn hashed() -> usize {
        HASHED.with(|h| h.get())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::MatGeometry;
    use test_util::{data, hashed, manifest};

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
}
