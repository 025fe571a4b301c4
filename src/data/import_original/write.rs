//! Writing an import: `--out` checked, the source read, the dataset staged and swapped into place.

use super::error::ImportError;
use super::folder::{canonical, read_folder_outside, Imported};
use crate::data::npz::SwapStep;
use crate::data::{DataError, Dataset, Manifest, ParticipantData};
use std::path::Path;

/// Read `src` completely, then write the dataset to `out`. Returns what was written.
pub fn import(
    src: &Path,
    out: &Path,
    force: bool,
    log: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    import_with_stages(src, out, force, log, &mut |_| {})
}

/// The points of [`import_with_stages`] at which `stage` is called, in order:
/// every source file read and checked (nothing written yet), the new dataset complete in its
/// staging folder, the new dataset at `--out` (the old one, if any, not yet removed).
pub const STAGES: [&str; 3] = ["read", "written", "swapped"];

/// [`import`], calling `stage` at each point of [`STAGES`] (the binary uses it as a test hook).
///
/// `--out` is replaced as [`Dataset::write`] replaces a dataset folder (the crate's one folder
/// replacement, [`crate::core::replace`]): the new dataset is written into a hidden staging
/// folder beside `--out` that carries this run's token, the old dataset is renamed aside to the
/// name the token gives, the new one renamed to `--out`, then the old one removed. A kill at any
/// point leaves the old or the new dataset at `--out` (a kill between the two renames leaves
/// `--out` missing until the next import, load or write puts the old one back), and what it
/// left beside `--out` is finished or removed by the next run; only folders that a token marks
/// as made by this program are touched.
///
/// The source is never deleted: a source folder inside `--out` is refused before anything is
/// read, a source file that links into `--out` before it is read.
pub fn import_with_stages(
    src: &Path,
    out: &Path,
    force: bool,
    log: &mut dyn FnMut(&str),
    stage: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    import_staged(src, out, force, stage, |forbidden| {
        read_folder_outside(src, forbidden, log)
    })
}

/// What an importer read and checked, ready to be written: the manifest and the participants.
pub(crate) trait Staged {
    fn dataset(&mut self) -> (&mut Manifest, &[ParticipantData]);
}

impl Staged for Imported {
    fn dataset(&mut self) -> (&mut Manifest, &[ParticipantData]) {
        (&mut self.manifest, &self.participants)
    }
}

/// The write half of [`import_with_stages`], shared by the importers: check `--out`, call
/// `read` (with `--out` and its canonical form, which no source file may lie in), then write the
/// dataset by staging and swap as documented there, calling `stage` at each of [`STAGES`].
pub(crate) fn import_staged<T: Staged>(
    src: &Path,
    out: &Path,
    force: bool,
    stage: &mut dyn FnMut(&str),
    read: impl FnOnce(Option<(&Path, &Path)>) -> Result<T, ImportError>,
) -> Result<T, ImportError> {
    // First, so that a dataset an interrupted run left aside is back before --out is judged.
    crate::data::npz::recover_interrupted_write(out);
    // `None` when --out's parent does not exist yet: then nothing can lie inside it.
    let out_canon = canonical(out);
    if let (Some(oc), Ok(sc)) = (&out_canon, src.canonicalize()) {
        if sc.starts_with(oc) {
            return Err(ImportError::SourceInsideOut {
                src: src.to_path_buf(),
                out: out.to_path_buf(),
            });
        }
    }
    // Fail before reading hundreds of megabytes if the output cannot be written anyway.
    if out.join("manifest.toml").exists() && !force {
        return Err(DataError::Exists {
            path: out.to_path_buf(),
        }
        .into());
    }
    if out.exists() && !out.is_dir() {
        return Err(ImportError::Folder {
            path: out.to_path_buf(),
            msg: "exists and is not a folder: not overwritten".into(),
        });
    }
    if !out.join("manifest.toml").exists()
        && out
            .read_dir()
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        return Err(ImportError::Folder {
            path: out.to_path_buf(),
            msg: "exists, is not empty and is not a dataset: not overwritten".into(),
        });
    }
    let forbidden = out_canon.as_deref().map(|c| (out, c));
    let mut imp = read(forbidden)?;
    stage("read");
    if out.file_name().is_none() {
        return Err(ImportError::Folder {
            path: out.to_path_buf(),
            msg: "--out must end in a folder name".into(),
        });
    }
    let (manifest, participants) = imp.dataset();
    *manifest = Dataset::write_with_steps(out, manifest, participants, force, &mut |step| {
        match step {
            SwapStep::Staged => stage("written"),
            SwapStep::NewInPlace => stage("swapped"),
            SwapStep::OldMoved | SwapStep::OldRemoved => {}
        }
        true
    })?;
    Ok(imp)
}
