//! Loading stored folds: a `fold-<id>.json` record with its sibling `fold-<id>.parquet` table,
//! and finding every record under a folder (in sorted order, so reports are deterministic).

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

/// Every `fold-*.json` under `dir`, sorted by path.
pub fn scan_fold_records(dir: &Path) -> Result<Vec<PathBuf>, StoreError> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(d)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out)?;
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
    walk(dir, &mut out).map_err(|e| StoreError::Io {
        path: dir.to_path_buf(),
        msg: e.to_string(),
    })?;
    Ok(out)
}
