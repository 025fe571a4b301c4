//! Publishing a finished work folder: its file manifest written last (stray temporaries
//! removed first), then the rename into place, which never deletes a finished folder (one that
//! verifies is kept, one that does not is moved aside to `<dir>.bad-<n>/`).

use super::{io_err, Reporter, UnitError};
use crate::results::{UnitManifest, Unverified};
use crate::runner::plan::sibling;
use std::path::{Path, PathBuf};

/// What [`publish`] did.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Published {
    /// The work folder is now the finished folder.
    New,
    /// A finished folder that verifies was already in place (another process finished first):
    /// kept, and the work folder discarded.
    KeptExisting,
}

/// The first `<dir><tag><n>` (n = 1, 2, …) that does not exist.
fn free_sibling(dir: &Path, tag: &str) -> PathBuf {
    (1u64..)
        .map(|n| sibling(dir, &format!("{tag}{n}")))
        .find(|p| std::fs::symlink_metadata(p).is_err())
        .unwrap_or_else(|| sibling(dir, tag))
}

/// Move a finished work folder into place: `dir` appears whole. Never deletes a finished
/// folder: one already at `dir` that verifies (`check`) is kept and `partial` discarded; one that
/// does not verify is moved aside to `<dir>.bad-<n>` first.
pub(super) fn publish(
    partial: &Path,
    dir: &Path,
    check: &dyn Fn(&Path) -> Result<(), Unverified>,
    rep: &Reporter,
    label: &str,
) -> Result<Published, UnitError> {
    for _ in 0..3 {
        if std::fs::symlink_metadata(dir).is_ok() {
            match check(dir) {
                Ok(()) => {
                    if let Err(e) = std::fs::remove_dir_all(partial) {
                        rep.log(&format!(
                            "{label}: could not remove {}: {e}",
                            partial.display()
                        ));
                    }
                    return Ok(Published::KeptExisting);
                }
                Err(why) => {
                    let aside = free_sibling(dir, ".bad-");
                    std::fs::rename(dir, &aside).map_err(io_err(dir))?;
                    rep.log(&format!(
                        "{label}: {} did not verify ({why}); moved it to {}",
                        dir.display(),
                        aside.display()
                    ));
                }
            }
        }
        match std::fs::rename(partial, dir) {
            Ok(()) => {
                if let Some(parent) = dir.parent() {
                    crate::core::fs::sync_dir(parent);
                }
                return Ok(Published::New);
            }
            // A folder appeared at `dir` meanwhile: look at it again.
            Err(e)
                if matches!(e.raw_os_error(), Some(libc::ENOTEMPTY) | Some(libc::EEXIST))
                    && std::fs::symlink_metadata(dir).is_ok() => {}
            Err(e) => {
                return Err(UnitError::Io {
                    path: dir.to_path_buf(),
                    source: e,
                })
            }
        }
    }
    Err(UnitError::Io {
        path: dir.to_path_buf(),
        source: std::io::Error::other("another folder keeps appearing in its place"),
    })
}

/// Remove temporary files a killed atomic write left in a work folder (`.tmp*`, as
/// `tempfile` names them), so that they are not published.
fn remove_stray_temporaries(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        let is_tmp = e
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(".tmp"));
        match e.file_type() {
            Ok(t) if t.is_dir() => remove_stray_temporaries(&p),
            Ok(t) if t.is_file() && is_tmp => {
                let _ = std::fs::remove_file(&p);
            }
            _ => {}
        }
    }
}

/// Write the file manifest of a finished work folder (last, just before publishing).
pub(super) fn seal(partial: &Path, kind: &str, hash: &str) -> Result<(), UnitError> {
    remove_stray_temporaries(partial);
    UnitManifest::of_folder(partial, kind, hash, &crate::runner::code_version())?.write(partial)?;
    Ok(())
}
