//! Find and load the stored folds a report is drawn from (docs/data-format.md "Results
//! format"). Inputs are spec files (their current units are planned and looked up under the
//! results root) or results folders (scanned for `fold-*.json`). Every loaded fold is grouped into
//! a row: (spec name, sweep point label). Order is deterministic: rows in input order then point
//! order (specs) or sorted by (spec name, point) (folders); folds sorted by fold id.
//!
//! A scan never enters work folders (`<hash>.partial/`, `<hash>.bad-<n>/`, temporary or hidden
//! ones). A unit folder with a file manifest (`unit.json`) must verify, or it is listed as
//! "unverified" and left out; one without (written before manifests existed) is read as it is.
//! Several units for the same (spec, point, fold) compete: if exactly one of them was written by
//! this code version ([`super::code_version`]) it is chosen, and `missing` says so; otherwise the
//! report refuses (bad input) naming the fold and the competing folders with their code versions.
//!
//! No stored fold is trusted as it lies: its record is checked on reading
//! (`results::UnitRecord::read`: sizes, showcase images within the mat bounds, the fold id of
//! its file name) and its stored spec against a spec's bounds ([`crate::spec::check_stored`]);
//! a fold that fails is listed as unreadable, naming the file and the key, and left out.

use super::RunnerError;
use crate::eval::Method;
use crate::report::input::{Collected, Row};
use crate::results::{scan_fold_records, verify_folder, FoldResult, StoreError, MANIFEST_FILE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Load one fold ([`crate::results::load_fold`]) and check its stored spec against a spec's
/// bounds; the error names the record and the key.
fn load_fold(json: &Path) -> Result<FoldResult, StoreError> {
    let f = crate::results::load_fold(json)?;
    crate::spec::check_stored(&f.record.spec).map_err(|e| StoreError::Key {
        path: json.to_path_buf(),
        key: if e.key.is_empty() {
            "spec".into()
        } else {
            format!("spec.{}", e.key)
        },
        msg: e.reason,
    })?;
    Ok(f)
}

/// A fold found by scanning: where it was found (the input) and its unit folder.
struct Found {
    input: PathBuf,
    dir: PathBuf,
    fold: FoldResult,
}

/// Load every fold stored under `dir` (outside work folders); a unit folder with a manifest must
/// verify against it.
fn scan_folder(input: &Path, dir: &Path, c: &mut Collected) -> Result<Vec<Found>, RunnerError> {
    let mut out = Vec::new();
    for json in scan_fold_records(dir)? {
        let unit_dir = json.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mut expect_hash = None;
        if unit_dir.join(MANIFEST_FILE).exists() {
            let name = |ext: &str| {
                json.with_extension(ext)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            };
            let (js, pq) = (name("json"), name("parquet"));
            match verify_folder(&unit_dir, None, &[&js, &pq]) {
                Ok(m) => expect_hash = Some(m.hash),
                Err(why) => {
                    c.missing.push(format!(
                        "unverified: {}: {why}; not reported",
                        unit_dir.display()
                    ));
                    continue;
                }
            }
        }
        match load_fold(&json) {
            Ok(f) => {
                if let Some(h) = expect_hash.filter(|h| *h != f.record.hash) {
                    c.missing.push(format!(
                        "unverified: {}: {MANIFEST_FILE} names unit {h}, the record unit {}; not reported",
                        unit_dir.display(),
                        f.record.hash
                    ));
                    continue;
                }
                out.push(Found {
                    input: input.to_path_buf(),
                    dir: unit_dir,
                    fold: f,
                })
            }
            Err(e) => c.missing.push(format!("unreadable: {e}")),
        }
    }
    Ok(out)
}

fn point_name(spec: &str, point: &str) -> String {
    if point.is_empty() {
        spec.to_string()
    } else {
        format!("{spec} [{point}]")
    }
}

/// One fold per (spec, point, fold id). Competing units: the one written by this code version if
/// it is the only one (noted in `c.missing`), else a bad-input error naming them all.
fn resolve(found: Vec<Found>, c: &mut Collected) -> Result<Vec<FoldResult>, RunnerError> {
    let mut groups: BTreeMap<(String, String, String), Vec<Found>> = BTreeMap::new();
    for f in found {
        let r = &f.fold.record;
        let g = groups
            .entry((r.spec_name.clone(), r.point.clone(), r.fold_id.clone()))
            .or_default();
        // The same folder reached twice (an input given twice, or nested inputs).
        if !g.iter().any(|h| h.dir == f.dir) {
            g.push(f);
        }
    }
    let current = super::code_version();
    let mut out = Vec::new();
    for ((spec, point, fold), mut g) in groups {
        if g.len() == 1 {
            out.extend(g.pop().map(|f| f.fold));
            continue;
        }
        g.sort_by(|a, b| a.dir.cmp(&b.dir));
        let list = |g: &[Found]| {
            g.iter()
                .map(|f| format!("{} (code {})", f.dir.display(), f.fold.record.code_version))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let what = point_name(&spec, &point);
        let matching: Vec<usize> = (0..g.len())
            .filter(|&i| g[i].fold.record.code_version == current)
            .collect();
        if let [i] = matching[..] {
            let chosen = g.remove(i);
            c.missing.push(format!(
                "chose {} for {what} fold {fold}: of {} competing units it alone has this code version ({current}); ignored {}",
                chosen.dir.display(),
                g.len() + 1,
                list(&g)
            ));
            out.push(chosen.fold);
            continue;
        }
        return Err(RunnerError::Data {
            path: g[0].input.clone(),
            msg: format!(
                "{what} fold {fold} has {} competing units: {}; {} this code version ({current}); keep one of them (move the others away) or report the spec file, which picks its current units by hash",
                g.len(),
                list(&g),
                if matching.is_empty() {
                    "none of them has"
                } else {
                    "more than one has"
                }
            ),
        });
    }
    Ok(out)
}

fn method_of(f: &FoldResult) -> Option<Method> {
    Method::from_spec(&f.record.spec, &f.record.model_kind)
}

/// Collect the rows of `inputs` (spec files or results folders); specs' units are looked up
/// under `results_root`.
pub fn collect(inputs: &[PathBuf], results_root: &Path) -> Result<Collected, RunnerError> {
    let mut c = Collected::default();
    // Folds found by scanning folders.
    let mut found: Vec<Found> = Vec::new();
    for input in inputs {
        if !input.exists() {
            return Err(RunnerError::Data {
                path: input.clone(),
                msg: "no such file or folder".into(),
            });
        }
        if input.is_dir() {
            let name = input
                .canonicalize()
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .unwrap_or_default();
            // Only the unit work folders: a results folder may well be called `.tmpXYZ`.
            if name.ends_with(".partial") || name.contains(".bad-") {
                return Err(RunnerError::Data {
                    path: input.clone(),
                    msg: "a work folder (an unfinished unit, or one moved aside), not results; give the results folder or a spec".into(),
                });
            }
            found.extend(scan_folder(input, input, &mut c)?);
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
                                match u.cache_check() {
                                    Ok(()) | Err(crate::results::Unverified::Absent) => {}
                                    Err(why) => c.missing.push(format!(
                                        "unverified: {what} fold {} (unit {}): {why}; `bedpose run {}` recomputes it",
                                        u.fold_id,
                                        u.hash,
                                        input.display()
                                    )),
                                }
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
    let mut scanned: BTreeMap<(String, String), Vec<FoldResult>> = BTreeMap::new();
    for f in resolve(found, &mut c)? {
        scanned
            .entry((f.record.spec_name.clone(), f.record.point.clone()))
            .or_default()
            .push(f);
    }
    for ((spec_name, point), mut folds) in scanned {
        if !point.is_empty() {
            c.has_sweep = true;
        }
        folds.sort_by(|a, b| a.record.fold_id.cmp(&b.record.fold_id));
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
    let mut found: Vec<Found> = if dir.is_dir() {
        scan_folder(&dir, &dir, c)?
    } else {
        Vec::new()
    };
    for point in &spec.points {
        let want = point.spec.identity_json();
        let mut current: Vec<Found> = Vec::new();
        for f in std::mem::take(&mut found) {
            let r = &f.fold.record;
            if r.spec_name != spec.name || r.point != point.label {
                found.push(f);
                continue;
            }
            if crate::spec::identity_of(r.spec.clone()) != want {
                c.missing.push(format!(
                    "stale: {} fold {} (unit {}) was run with another version of the spec; rerun `bedpose run {}`",
                    spec.name,
                    r.fold_id,
                    r.hash,
                    input.display()
                ));
                continue;
            }
            current.push(f);
        }
        let mut folds = resolve(current, c)?;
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
        write_in(dir, spec_name, "hash", point, fold, kind, "");
    }

    /// A fold in `dir/<spec_name>/<folder>/`, written by code version `code`; returns the folder.
    fn write_in(
        dir: &Path,
        spec_name: &str,
        folder: &str,
        point: &str,
        fold: &str,
        kind: &str,
        code: &str,
    ) -> PathBuf {
        let mut r = record(fold);
        r.spec_name = spec_name.into();
        r.point = point.into();
        r.model_kind = kind.into();
        r.code_version = code.into();
        r.hash = folder.into();
        r.spec = serde_json::json!({"model": {"kind": kind}});
        let d = dir.join(spec_name).join(folder);
        std::fs::create_dir_all(&d).unwrap();
        table(1.0, 2, &["supine"])
            .write_parquet(&d.join(format!("fold-{fold}.parquet")))
            .unwrap();
        r.write(&d.join(format!("fold-{fold}.json"))).unwrap();
        d
    }

    #[test]
    fn competing_units_for_one_fold_are_refused_naming_them() {
        let tmp = tempfile::tempdir().unwrap();
        let a = write_in(tmp.path(), "s", "aaaa", "", "p9", "knn", "0.0.1+epoch0");
        let b = write_in(tmp.path(), "s", "bbbb", "", "p9", "knn", "0.0.2+epoch0");
        write_in(tmp.path(), "s", "cccc", "", "p10", "knn", "0.0.2+epoch0");
        let e = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap_err();
        assert!(e.is_input());
        let m = e.to_string();
        for want in [
            "s fold p9 has 2 competing units",
            &format!("{} (code 0.0.1+epoch0)", a.display()),
            &format!("{} (code 0.0.2+epoch0)", b.display()),
        ] {
            assert!(m.contains(want), "{want} in {m}");
        }
        // One of them by this code version: chosen, and said so.
        let cur = super::super::code_version();
        write_in(tmp.path(), "s", "bbbb", "", "p9", "knn", &cur);
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.rows.len(), 1);
        assert_eq!(c.rows[0].fold_ids(), vec!["p10", "p9"]);
        let p9 = c.rows[0]
            .folds
            .iter()
            .find(|f| f.record.fold_id == "p9")
            .unwrap();
        assert_eq!(p9.record.hash, "bbbb");
        assert!(
            c.missing.len() == 1
                && c.missing[0].contains(&format!("chose {}", b.display()))
                && c.missing[0].contains(&a.display().to_string()),
            "{:?}",
            c.missing
        );
    }

    #[test]
    fn partial_folders_are_ignored_and_manifests_checked() {
        let tmp = tempfile::tempdir().unwrap();
        let done = write_in(tmp.path(), "s", "aaaa", "", "p9", "knn", "");
        let partial = write_in(tmp.path(), "s", "bbbb.partial", "", "p9", "knn", "");
        write_in(tmp.path(), "s", "cccc.bad-1", "", "p9", "knn", "");
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.n_folds(), 1);
        assert!(c.missing.is_empty(), "{:?}", c.missing);
        let e = collect(&[partial], tmp.path()).unwrap_err();
        assert!(e.is_input() && e.to_string().contains("work folder"), "{e}");
        // With a manifest the folder must verify.
        crate::results::UnitManifest::of_folder(&done, "unit", "aaaa", "v")
            .unwrap()
            .write(&done)
            .unwrap();
        assert_eq!(
            collect(&[tmp.path().to_path_buf()], tmp.path())
                .unwrap()
                .n_folds(),
            1
        );
        let pq = done.join("fold-p9.parquet");
        let bytes = std::fs::read(&pq).unwrap();
        std::fs::write(&pq, &bytes[..bytes.len() / 2]).unwrap();
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.n_folds(), 0);
        assert!(
            c.missing.len() == 1
                && c.missing[0].contains("unverified")
                && c.missing[0].contains("fold-p9.parquet: size mismatch"),
            "{:?}",
            c.missing
        );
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
    fn a_stored_spec_beyond_the_spec_bounds_is_unreadable_naming_the_key() {
        let tmp = tempfile::tempdir().unwrap();
        write(tmp.path(), "a", "", "p09", "knn");
        let d = write_in(tmp.path(), "b", "hash", "", "p10", "knn", "");
        let json = d.join("fold-p10.json");
        let mut r = crate::results::UnitRecord::read(&json).unwrap();
        r.spec = serde_json::json!({"model": {"kind": "knn", "k": 1_000_000_000_000u64}});
        r.write(&json).unwrap();
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert_eq!(c.n_folds(), 1);
        assert!(
            c.missing.len() == 1
                && c.missing[0].contains("fold-p10.json")
                && c.missing[0].contains("key `spec.model.k`")
                && c.missing[0].contains("MAX_KNN_K"),
            "{:?}",
            c.missing
        );
        r.spec =
            serde_json::json!({"model": {"kind": "knn"}, "train": {"batch": 1_000_000_000u64}});
        r.write(&json).unwrap();
        let c = collect(&[tmp.path().to_path_buf()], tmp.path()).unwrap();
        assert!(
            c.missing.len() == 1 && c.missing[0].contains("key `spec.train.batch`"),
            "{:?}",
            c.missing
        );
    }

    #[test]
    fn a_resolved_spec_as_stored_passes_the_bounds() {
        let tmp = tempfile::tempdir().unwrap();
        for model in [
            "kind = \"kinematic\"\nlengths = \"constant\"",
            "kind = \"direct\"",
            "kind = \"knn\"",
        ] {
            let p = tmp.path().join("s.toml");
            std::fs::write(
                &p,
                format!("[data]\nsimulate = {{ preset = \"tiny\" }}\ntrain_stride = 8\n[model]\n{model}\n[train]\nepochs = 2\n"),
            )
            .unwrap();
            let spec = crate::spec::load(&p).unwrap();
            let json = spec.points[0].spec.to_json();
            assert_eq!(crate::spec::check_stored(&json), Ok(()), "{model}");
            let mut bad = json.clone();
            bad["data"]["train_stride"] = 0.into();
            let e = crate::spec::check_stored(&bad).unwrap_err();
            assert_eq!(e.key, "data.train_stride", "{e}");
        }
    }

    #[test]
    fn nonexistent_input_is_an_input_error() {
        let e = collect(&[PathBuf::from("/no/such/place")], Path::new("results")).unwrap_err();
        assert!(e.is_input());
    }
}
