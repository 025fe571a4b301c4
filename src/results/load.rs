//! Loading stored folds: a `fold-<id>.json` record with its sibling `fold-<id>.parquet` table,
//! and finding every record under a folder (in sorted order, so reports are deterministic).
//! The search never enters work folders: `<hash>.partial/` (a unit in progress),
//! `<hash>.bad-<n>/` (a damaged unit moved aside), temporary `*.tmp*` folders, or hidden ones.

use super::{PredictionTable, StoreError, UnitRecord};
use std::path::{Path, PathBuf};

/// One stored fold: its record and its prediction table.
#[derive(Clone, Debug)]
pub struct FoldResult {
    pub record: UnitRecord,
    pub table: PredictionTable,
}

/// Load one fold from its `fold-<id>.json`; the Parquet file is its sibling.
pub fn load_fold(json: &Path) -> Result<FoldResult, StoreError> {
    let record = UnitRecord::read(json)?;
    let parquet = json.with_extension("parquet");
    if !parquet.is_file() {
        return Err(StoreError::MissingTable { path: parquet });
    }
    let table = PredictionTable::read_parquet(&parquet)?;
    Ok(FoldResult { record, table })
}

/// Is `name` the name of a folder that holds no finished unit (a work folder, a damaged unit
/// moved aside, a temporary or hidden folder)?
pub fn is_work_folder(name: &str) -> bool {
    name.starts_with('.')
        || name.ends_with(".partial")
        || name.contains(".bad-")
        || name.contains(".tmp")
}

/// Every `fold-*.json` under `dir`, sorted by path, outside work folders ([`is_work_folder`]).
/// A folder reached twice (through a link to a folder above it, or two links to one folder) is
/// entered once, so that a link loop ends the walk instead of growing it without end.
pub fn scan_fold_records(dir: &Path) -> Result<Vec<PathBuf>, StoreError> {
    use std::collections::BTreeSet;
    use std::os::unix::fs::MetadataExt;
    fn walk(
        d: &Path,
        seen: &mut BTreeSet<(u64, u64)>,
        out: &mut Vec<PathBuf>,
    ) -> std::io::Result<()> {
        let m = std::fs::metadata(d)?;
        if !seen.insert((m.dev(), m.ino())) {
            return Ok(());
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(d)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or(".");
                if !is_work_folder(name) {
                    walk(&p, seen, out)?;
                }
            } else if p
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("fold-") && n.ends_with(".json"))
            {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, &mut BTreeSet::new(), &mut out).map_err(|e| StoreError::Io {
        path: dir.to_path_buf(),
        msg: e.to_string(),
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn work_folders_are_not_scanned() {
        let d = tempfile::tempdir().unwrap();
        for sub in [
            "s/0123",
            "s/0123.partial",
            "s/0123.bad-1",
            "s/checkpoint.tmp-3",
            "s/.hidden",
        ] {
            std::fs::create_dir_all(d.path().join(sub)).unwrap();
            std::fs::write(d.path().join(sub).join("fold-p9.json"), b"{}").unwrap();
        }
        let found = scan_fold_records(d.path()).unwrap();
        assert_eq!(found, vec![d.path().join("s/0123/fold-p9.json")]);
    }

    #[test]
    fn link_loops_are_entered_once() {
        let d = tempfile::tempdir().unwrap();
        let unit = d.path().join("s/0123");
        std::fs::create_dir_all(&unit).unwrap();
        std::fs::write(unit.join("fold-p9.json"), b"{}").unwrap();
        // Two links up from every level: without the visited set, 2^depth paths.
        for (at, name) in [
            (d.path(), "a"),
            (d.path(), "b"),
            (&unit, "up"),
            (&unit, "up2"),
        ] {
            std::os::unix::fs::symlink(d.path(), at.join(name)).unwrap();
        }
        std::os::unix::fs::symlink("self", d.path().join("self")).unwrap();
        let found = scan_fold_records(d.path()).unwrap();
        assert_eq!(found.len(), 1, "{found:?}");
    }
}
