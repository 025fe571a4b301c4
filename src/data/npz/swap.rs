//! Replacing a dataset folder atomically, and finishing or undoing what an interrupted write
//! left: the crate's one folder replacement ([`crate::core::replace`]), with datasets as the kind
//! of folder it may move aside and remove (a folder holding `manifest.toml`, or an empty one).
//! Only folders that a replacement made and marked with its token are ever renamed or removed.

use crate::core::replace::{self, FolderKind, Staging};
use crate::data::DataError;
use std::path::Path;

pub(crate) use crate::core::replace::Step as SwapStep;

/// What a dataset write may replace and remove: a dataset folder or an empty folder.
pub(crate) const DATASET_FOLDER: FolderKind = FolderKind {
    marker: "manifest.toml",
    what: "dataset",
};

fn write_error(e: replace::ReplaceError) -> DataError {
    if e.refused {
        // The folder changed since the writer checked it: refused as the check refuses it.
        return DataError::NotEmpty { path: e.path };
    }
    DataError::Write {
        path: e.path,
        source: e.source,
    }
}

/// Finish or undo what an interrupted [`Dataset::write`](super::Dataset::write) of `dir` left
/// (see [`crate::core::replace`]): a dataset moved aside is put back when `dir` is missing, a
/// stale staging folder removed. A writer that is still running gets a moment to finish first.
pub(crate) fn recover_interrupted_write(dir: &Path) {
    replace::recover(dir, DATASET_FOLDER);
}

/// The staging folder of a write of `dir`: a hidden sibling, marked as this write's own.
pub(crate) fn stage(dir: &Path) -> Result<Staging, DataError> {
    Staging::new(dir, DATASET_FOLDER).map_err(write_error)
}

/// Replace `dir` (a dataset folder, an empty folder, or nothing) by the filled `staging` folder.
/// `hook` is called after each step and stops the swap when it returns false (the tests'
/// simulated kill).
pub(crate) fn swap_into_place(
    staging: Staging,
    hook: &mut dyn FnMut(SwapStep) -> bool,
) -> Result<(), DataError> {
    staging.replace(hook).map_err(write_error)
}

#[cfg(test)]
mod tests {
    use super::SwapStep;
    use crate::data::npz::test_util::{data, manifest};
    use crate::data::npz::Dataset;
    use crate::data::DataError;
    use std::path::Path;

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
            SwapStep::Staged,
            SwapStep::OldMoved,
            SwapStep::NewInPlace,
            SwapStep::OldRemoved,
        ] {
            let dir = tempfile::tempdir().unwrap();
            let out = dir.path().join("ds");
            Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
            // The process "dies" right after step `stop`.
            Dataset::write_with_steps(&out, &manifest(3), &[data(3)], true, &mut |s| s != stop)
                .unwrap();
            let ds = Dataset::load(&out).unwrap_or_else(|e| panic!("killed after {stop:?}: {e}"));
            let want = match stop {
                SwapStep::Staged | SwapStep::OldMoved => 4,
                SwapStep::NewInPlace | SwapStep::OldRemoved => 3,
            };
            assert_eq!(ds.participants[0].n_frames(), want, "killed after {stop:?}");
            // The next write cleans up what the kill left beside the dataset.
            Dataset::write(&out, &manifest(2), &[data(2)], true).unwrap();
            assert_eq!(names_in(dir.path()), ["ds"], "killed after {stop:?}");
            assert_eq!(names_in(&out), ["manifest.toml", "p9.npz"], "{stop:?}");
            assert_eq!(Dataset::load(&out).unwrap().participants[0].n_frames(), 2);
        }
    }

    #[test]
    fn write_touches_no_folder_that_it_did_not_make_and_mark() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        // Folders of the user's, named as the dataset writer once named what it moved aside,
        // or as it names its staging and old folders now, but without its token.
        let mut theirs = Vec::new();
        for name in [
            "ds.old-20240101",
            "ds.old-5",
            ".ds.bedpose-old-1-0",
            ".ds.bedpose-stage-1-0",
        ] {
            let p = dir.path().join(name);
            std::fs::create_dir(&p).unwrap();
            std::fs::write(p.join("manifest.toml"), "x").unwrap();
            std::fs::write(p.join("notes.txt"), name).unwrap();
            theirs.push(p);
        }
        let check = |theirs: &[std::path::PathBuf]| {
            for p in theirs {
                assert_eq!(
                    std::fs::read_to_string(p.join("manifest.toml")).unwrap(),
                    "x"
                );
                assert!(p.join("notes.txt").is_file(), "{p:?}");
            }
        };
        // `ds` missing: nothing is renamed to it.
        assert!(!Dataset::is_dataset_folder(&out));
        assert!(!out.exists());
        Dataset::write(&out, &manifest(2), &[data(2)], false).unwrap();
        Dataset::write(&out, &manifest(3), &[data(3)], true).unwrap();
        check(&theirs);
        assert_eq!(Dataset::load(&out).unwrap().participants[0].n_frames(), 3);
        assert_eq!(names_in(dir.path()).len(), theirs.len() + 1);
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
        check(&theirs);
    }
}
