//! The files of an SLP tree: which subject folders and frame files there are, and the bounded
//! reading of one file (through [`npy::read_bounded`], which opens only regular files), with
//! its sha256 for the manifest and the check that it lies outside `--out`.

use super::canonical;
use super::{content, npy, ImportError, POSES};
use std::path::{Path, PathBuf};

/// Most names that are not frames or subjects reported one by one per folder; the rest are
/// counted in one warning.
pub const MAX_IGNORED_LISTED: usize = 10;

/// `--out` and its canonical form, which no source file may lie in.
pub type Forbidden<'a> = Option<(&'a Path, &'a Path)>;

pub fn check_outside(path: &Path, forbidden: Forbidden) -> Result<(), ImportError> {
    if let Some((out, out_canon)) = forbidden {
        if canonical(path).is_some_and(|p| p.starts_with(out_canon)) {
            return Err(ImportError::SourceInsideOut {
                src: path.to_path_buf(),
                out: out.to_path_buf(),
            });
        }
    }
    Ok(())
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

/// The bytes of `path` (at most `limit`), checked to lie outside `--out`.
pub fn read_file(
    path: &Path,
    limit: u64,
    limit_name: &str,
    forbidden: Forbidden,
) -> Result<Vec<u8>, ImportError> {
    check_outside(path, forbidden)?;
    npy::read_bounded(path, limit, limit_name).map_err(|m| content(path, m))
}

/// Read `path` with the `.npy` reader; returns the array and the file's sha256. Values are not
/// checked here: each caller checks the elements it uses (a NaN where nothing reads it is no
/// reason to refuse a file).
pub fn read_npy(path: &Path, forbidden: Forbidden) -> Result<(npy::NpyArray, String), ImportError> {
    let bytes = read_file(
        path,
        npy::MAX_NPY_FILE_BYTES,
        "MAX_NPY_FILE_BYTES",
        forbidden,
    )?;
    let sha = sha256_hex(&bytes);
    let a = npy::parse(&bytes).map_err(|m| content(path, m))?;
    Ok((a, sha))
}

pub fn want_shape(
    path: &Path,
    what: &str,
    a: &npy::NpyArray,
    ok: bool,
    expected: &str,
) -> Result<(), ImportError> {
    if ok {
        Ok(())
    } else {
        Err(content(
            path,
            format!("{what}: shape {:?}, expected {expected}", a.shape),
        ))
    }
}

fn read_dir(dir: &Path) -> Result<std::fs::ReadDir, ImportError> {
    std::fs::read_dir(dir).map_err(|source| ImportError::Io {
        path: dir.to_path_buf(),
        source,
    })
}

/// Warnings for ignored names of one folder: the first few, then a count.
struct Ignored<'a> {
    warnings: &'a mut Vec<String>,
    dir: &'a Path,
    n: usize,
}

impl Ignored<'_> {
    fn push(&mut self, msg: String) {
        self.n += 1;
        if self.n <= MAX_IGNORED_LISTED {
            self.warnings.push(msg);
        }
    }
    fn finish(self) {
        if self.n > MAX_IGNORED_LISTED {
            self.warnings.push(format!(
                "{}: {} more names ignored",
                self.dir.display(),
                self.n - MAX_IGNORED_LISTED
            ));
        }
    }
}

/// The subject folders (`00001` … five digits) of the danaLab folder, sorted.
pub fn subject_folders(
    dana: &Path,
    max_subject: u32,
    warnings: &mut Vec<String>,
) -> Result<Vec<(u32, PathBuf)>, ImportError> {
    let mut ignored = Ignored {
        warnings,
        dir: dana,
        n: 0,
    };
    let mut out = Vec::new();
    for e in read_dir(dana)?.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !e.path().is_dir() {
            continue;
        }
        if name.len() == 5 && name.bytes().all(|b| b.is_ascii_digit()) {
            match name.parse::<u32>() {
                Ok(id) if (1..=max_subject).contains(&id) => out.push((id, e.path())),
                _ => ignored.push(format!(
                    "{}: subject 0 does not exist, ignored",
                    e.path().display()
                )),
            }
        } else {
            ignored.push(format!(
                "{}: not a five-digit subject folder, ignored",
                e.path().display()
            ));
        }
    }
    ignored.finish();
    out.sort();
    Ok(out)
}

/// The frame numbers of a `PMarray/<cover>` folder (`000001.npy` …), sorted; other names are
/// reported as warnings.
pub fn frame_files(
    dir: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<(usize, PathBuf)>, ImportError> {
    let mut ignored = Ignored {
        warnings,
        dir,
        n: 0,
    };
    let mut out = Vec::new();
    for e in read_dir(dir)?.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let num = name
            .strip_suffix(".npy")
            .filter(|s| s.len() == 6 && s.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|s| s.parse::<usize>().ok());
        match num {
            Some(n) if (1..=POSES).contains(&n) => out.push((n, e.path())),
            Some(n) => {
                return Err(content(
                    &e.path(),
                    format!("frame number {n} is outside SLP's poses 1–{POSES}"),
                ))
            }
            None => ignored.push(format!(
                "{}: not a <000001…000045>.npy frame, ignored",
                e.path().display()
            )),
        }
    }
    ignored.finish();
    out.sort();
    Ok(out)
}
