//! What a report is drawn from: the loaded folds grouped into rows, one row per (spec, sweep
//! point), in a deterministic order. The runner finds and loads them (it knows the specs and the
//! cache); the report only renders.

use crate::eval::Method;
use crate::results::FoldResult;
use std::path::PathBuf;

/// One row of a report: the folds of one (spec, sweep point).
#[derive(Clone, Debug)]
pub struct Row {
    pub spec_name: String,
    /// Sweep point label; "" without a sweep.
    pub point: String,
    /// The spec file it came from (None when found by scanning a folder).
    pub spec_path: Option<PathBuf>,
    /// Table I's method, from the resolved spec (None if the spec is not one of them).
    pub method: Option<Method>,
    pub folds: Vec<FoldResult>,
}

impl Row {
    /// The sweep point's label, or the spec name without a sweep.
    pub fn label(&self) -> String {
        if self.point.is_empty() {
            self.spec_name.clone()
        } else {
            self.point.clone()
        }
    }
    pub fn fold_refs(&self) -> Vec<&FoldResult> {
        self.folds.iter().collect()
    }
    pub fn fold_ids(&self) -> Vec<String> {
        self.folds
            .iter()
            .map(|f| f.record.fold_id.clone())
            .collect()
    }
}

/// Everything found for a report.
#[derive(Clone, Debug, Default)]
pub struct Collected {
    /// Rows in a deterministic order; a row with no folds is "not run".
    pub rows: Vec<Row>,
    /// Human-readable notes about units that are missing, stale or unreadable.
    pub missing: Vec<String>,
    /// Whether any input was a spec with a sweep (or a folder with labelled points).
    pub has_sweep: bool,
}

impl Collected {
    pub fn n_folds(&self) -> usize {
        self.rows.iter().map(|r| r.folds.len()).sum()
    }
    pub fn all_folds(&self) -> impl Iterator<Item = &FoldResult> {
        self.rows.iter().flat_map(|r| r.folds.iter())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::{Collected, Row};
    use crate::eval::Method;
    use crate::results::{load_fold, scan_fold_records, FoldResult};
    use std::collections::BTreeMap;
    use std::path::Path;

    /// Every fold stored under `dir`, grouped into rows by (spec name, point) in sorted order,
    /// folds sorted by fold id (one per fold id), as a report over a results folder sees them.
    pub(crate) fn collected_from(dir: &Path) -> Collected {
        let mut c = Collected::default();
        let mut grouped: BTreeMap<(String, String), Vec<FoldResult>> = BTreeMap::new();
        for json in scan_fold_records(dir).expect("a readable results folder") {
            match load_fold(&json) {
                Ok(f) => grouped
                    .entry((f.record.spec_name.clone(), f.record.point.clone()))
                    .or_default()
                    .push(f),
                Err(e) => c.missing.push(format!("unreadable: {e}")),
            }
        }
        for ((spec_name, point), mut folds) in grouped {
            c.has_sweep |= !point.is_empty();
            folds.sort_by(|a, b| {
                a.record
                    .fold_id
                    .cmp(&b.record.fold_id)
                    .then(a.record.hash.cmp(&b.record.hash))
            });
            folds.dedup_by(|b, a| a.record.fold_id == b.record.fold_id);
            let method = folds
                .first()
                .and_then(|f| Method::from_spec(&f.record.spec, &f.record.model_kind));
            c.rows.push(Row {
                spec_name,
                point,
                spec_path: None,
                method,
                folds,
            });
        }
        c
    }
}
