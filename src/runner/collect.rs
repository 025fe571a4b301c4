//! Find and load the stored folds a report is drawn from (docs/data-format.md "Results
//! format"). Inputs are spec files (their current units are planned and looked up under the
//! results root) or results folders (scanned for `fold-*.json`). Every loaded fold is grouped into
//! a row: (spec name, sweep point label). Order is deterministic: rows in input order then point
//! order (specs) or sorted by (spec name, point) (folders); folds sorted by fold id.

use super::RunnerError;
use crate::eval::Method;
use crate::report::input::{Collected, Row};
use crate::results::{load_fold, scan_fold_records, FoldResult};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn method_of(f: &FoldResult) -> Option<Method> {
    Method::from_spec(&f.record.spec, &f.record.model_kind)
}

/// Collect the rows of `inputs` (spec files or results folders); specs' units are looked up
/// under `results_root`.
pub fn collect(inputs: &[PathBuf], results_root: &Path) -> Result<Collected, RunnerError> {
    let mut c = Collected::default();
    // Folds found by scanning folders, grouped by (spec name, point).
    let mut scanned: BTreeMap<(String, String), Vec<FoldResult>> = BTreeMap::new();
    for input in inputs {
        if !input.exists() {
            return Err(RunnerError::Data {
                path: input.clone(),
                msg: "no such file or folder".into(),
            });
        }
        if input.is_dir() {
            for json in scan_fold_records(input)? {
                match load_fold(&json) {
                    Ok(f) => scanned
                        .entry((f.record.spec_name.clone(), f.record.point.clone()))
                        .or_default()
                        .push(f),
                    Err(e) => c.missing.push(format!("unreadable: {e}")),
                }
            }
        } else {
            let spec = crate::spec::load(input)?;
            if spec.points.len() > 1 || spec.points.iter().any(|p| !p.label.is_empty()) {
                c.has_sweep = true;
            }
            match super::plan_specs(std::slice::from_ref(input), results_root) {
                Ok(units) => {
                    for point in &spec.points {
                        let mut folds: Vec<FoldResult> = Vec::new();
                        let of_point: Vec<&super::PlannedUnit> = units
                            .iter()
                            .filter(|u| u.point_label == point.label)
                            .collect();
                        let what = if point.label.is_empty() {
                            spec.name.clone()
                        } else {
                            format!("{} [{}]", spec.name, point.label)
                        };
                        if !of_point.is_empty() && of_point.iter().all(|u| !u.cached) {
                            // Nothing of this point ran: one line, not one per fold.
                            c.missing.push(format!(
                                "not run: {what} (0 of {} folds; run `bedpose run {}`)",
                                of_point.len(),
                                input.display()
                            ));
                        }
                        let partly = of_point.iter().any(|u| u.cached);
                        for u in of_point {
                            if !u.cached {
                                if partly {
                                    c.missing.push(format!(
                                        "not run: {what} fold {} (unit {}; run `bedpose run {}`)",
                                        u.fold_id,
                                        u.hash,
                                        input.display()
                                    ));
                                }
                                continue;
                            }
                            match load_fold(&u.record_path()) {
                                Ok(f) => folds.push(f),
                                Err(e) => c
                                    .missing
                                    .push(format!("unreadable: {what} fold {}: {e}", u.fold_id)),
                            }
                        }
                        folds.sort_by(|a, b| a.record.fold_id.cmp(&b.record.fold_id));
                        let method = Method::from_spec(&point.spec.to_json(), "");
                        c.rows.push(Row {
                            spec_name: spec.name.clone(),
                            point: point.label.clone(),
                            spec_path: Some(input.clone()),
                            method,
                            folds,
                        });
                    }
                }
                Err(e) => {
                    c.missing.push(format!(
                        "could not plan {} ({e}); looked for its results by name instead",
                        input.display()
                    ));
                    scan_spec(&mut c, input, &spec, results_root)?;
                }
            }
        }
    }
    for ((spec_name, point), mut folds) in scanned {
        if !point.is_empty() {
            c.has_sweep = true;
        }
        folds.sort_by(|a, b| {
            a.record
                .fold_id
                .cmp(&b.record.fold_id)
                .then(a.record.hash.cmp(&b.record.hash))
        });
        folds.dedup_by(|b, a| a.record.fold_id == b.record.fold_id);
        if c.rows
            .iter()
            .any(|r| r.spec_name == spec_name && r.point == point)
        {
            continue;
        }
        let method = folds.first().and_then(method_of);
        c.rows.push(Row {
            spec_name,
            point,
            spec_path: None,
            method,
            folds,
        });
    }
    Ok(c)
}

/// Without a plan (e.g. its dataset cannot be resolved): the spec's folds found under
/// `results_root/<name>/` whose resolved spec matches the current one.
fn scan_spec(
    c: &mut Collected,
    input: &Path,
    spec: &crate::spec::SpecFile,
    results_root: &Path,
) -> Result<(), RunnerError> {
    let dir = results_root.join(&spec.name);
    let jsons = if dir.is_dir() {
        scan_fold_records(&dir)?
    } else {
        Vec::new()
    };
    let mut found: Vec<FoldResult> = Vec::new();
    for json in jsons {
        match load_fold(&json) {
            Ok(f) => found.push(f),
            Err(e) => c.missing.push(format!("unreadable: {e}")),
        }
    }
    for point in &spec.points {
        let want = point.spec.identity_json();
        let mut folds: Vec<FoldResult> = Vec::new();
        for f in found
            .iter()
            .filter(|f| f.record.spec_name == spec.name && f.record.point == point.label)
        {
            if crate::spec::identity_of(f.record.spec.clone()) != want {
                c.missing.push(format!(
                    "stale: {} fold {} (unit {}) was run with another version of the spec; rerun `bedpose run {}`",
                    spec.name,
                    f.record.fold_id,
                    f.record.hash,
                    input.display()
                ));
                continue;
            }
            if !folds.iter().any(|g| g.record.fold_id == f.record.fold_id) {
                folds.push(f.clone());
            }
        }
        folds.sort_by(|a, b| a.record.fold_id.cmp(&b.record.fold_id));
        if folds.is_empty() {
            let what = if point.label.is_empty() {
                spec.name.clone()
            } else {
                format!("{} [{}]", spec.name, point.label)
            };
            c.missing.push(format!(
                "not run: {what} (no cached fold under {}; run `bedpose run {}`)",
                dir.display(),
                input.display()
            ));
        }
        let method = Method::from_spec(&point.spec.to_json(), "");
        c.rows.push(Row {
            spec_name: spec.name.clone(),
            point: point.label.clone(),
            spec_path: Some(input.to_path_buf()),
            method,
            folds,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::tests::{record, table};
    use std::path::PathBuf;

    fn write(dir: &Path, spec_name: &str, point: &str, fold: &str, kind: &str) {
        let mut r = record(fold);
        r.spec_name = spec_name.into();
        r.point = point.into();
        r.model_kind = kind.into();
        r.spec = serde_json::json!({"model": {"kind": kind}});
        let d = dir.join(spec_name).join("hash");
        std::fs::create_dir_all(&d).unwrap();
        table(1.0, 2, &["supine"])
            .write_parquet(&d.join(format!("fold-{fold}.parquet")))
            .unwrap();
        r.write(&d.join(format!("fold-{fold}.json"))).unwrap();
    }

    #[test]
    fn scans_folders_into_sorted_rows() {
        let tmp = tempfile::tempdir().unwrap();
        write(tmp.path(), "b", "", "p10", "ridge");
        write(tmp.path(), "b", "", "p09", "ridge");
        write(tmp.path(), "a", "", "p09", "knn");
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.rows.len(), 2);
        assert_eq!(c.rows[0].spec_name, "a");
        assert_eq!(c.rows[0].method, Some(Method::Knn));
        assert_eq!(c.rows[1].fold_ids(), vec!["p09", "p10"]);
        assert!(!c.has_sweep);
        assert_eq!(c.n_folds(), 3);
    }

    #[test]
    fn missing_parquet_is_reported_not_fatal() {
        let tmp = tempfile::tempdir().unwrap();
        write(tmp.path(), "a", "", "p09", "knn");
        std::fs::remove_file(tmp.path().join("a/hash/fold-p09.parquet")).unwrap();
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.n_folds(), 0);
        assert_eq!(c.missing.len(), 1);
        assert!(c.missing[0].contains("Parquet"), "{:?}", c.missing);
    }

    #[test]
    fn nonexistent_input_is_an_input_error() {
        let e = collect(&[PathBuf::from("/no/such/place")], Path::new("results")).unwrap_err();
        assert!(e.is_input());
    }
}
