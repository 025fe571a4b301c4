//! `bedpose evaluate`: predictions made outside the harness, scored under a spec's protocol (its
//! data, folds and test frames) as units of their own (docs/external.md). The spec of the
//! evaluation is written beside the results, its model `kind = "predictions"`, so that
//! `bedpose report` shows the method beside the built-in ones; its unit hash covers the files'
//! sha256 and the protocol.

use super::collect::collect;
use super::exec::{run_specs, RunOptions, RunSummary};
use super::plan::{plan_specs, PlannedUnit};
use super::RunnerError;
use crate::data::{Dataset, Frames, Posture, MARKER_NAMES};
use crate::eval::{per_joint, scores, Scores};
use crate::models::external::Predictions;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// What an evaluation found.
pub struct Evaluation {
    pub name: String,
    /// The spec written for it (`kind = "predictions"`).
    pub spec_path: PathBuf,
    pub summary: RunSummary,
    /// Table I's numbers over the folds that ran.
    pub scores: Option<Scores>,
    /// The JSON of `--json`.
    pub json: serde_json::Value,
    /// Rows of frames outside every fold's test frames (not scored).
    pub unscored_rows: usize,
}

/// The default name of an evaluation: `outside-<stem of the first file>`, made a valid name.
pub fn default_name(files: &[PathBuf]) -> String {
    let stem = files
        .first()
        .and_then(|f| f.file_stem())
        .and_then(|s| s.to_str())
        .unwrap_or("predictions");
    let clean: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    format!("outside-{clean}")
}

/// The spec of an evaluation: `spec`'s sections (includes merged) with its model replaced by the
/// predictions files and its name by `name`. A spec with a sweep is refused: one point, one
/// protocol.
pub fn derive_spec(spec: &Path, files: &[PathBuf], name: &str) -> Result<String, RunnerError> {
    let mut t = crate::spec::merged_table(spec)?;
    if t.contains_key("sweep") {
        return Err(RunnerError::Spec(crate::spec::SpecError::key(
            spec,
            "sweep",
            "`bedpose evaluate` scores predictions under one protocol: give a spec without a sweep",
        )));
    }
    if !crate::spec::valid_name(name) {
        return Err(RunnerError::Data {
            path: spec.to_path_buf(),
            msg: format!(
                "`--name {name}`: use A–Z, a–z, 0–9, `-`, `_`, `.` (and `/` between parts)"
            ),
        });
    }
    let shown: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    let mut model = toml::Table::new();
    model.insert("kind".into(), "predictions".into());
    model.insert(
        "files".into(),
        toml::Value::Array(shown.iter().map(|s| s.clone().into()).collect()),
    );
    t.insert("model".into(), toml::Value::Table(model));
    t.insert("name".into(), name.into());
    t.insert(
        "description".into(),
        format!(
            "Outside predictions ({}) scored under the data, folds and test frames of {}",
            shown.join(", "),
            spec.display()
        )
        .into(),
    );
    let body = toml::to_string(&t).map_err(|e| RunnerError::io(spec, e))?;
    Ok(format!(
        "# Written by `bedpose evaluate`: outside predictions as a method of their own.\n# Report it beside others with `bedpose report <their specs> <this file>`.\n{body}"
    ))
}

/// Every row names a frame of the dataset, and every test frame of every pending unit is
/// predicted. Returns how many rows lie outside every unit's test frames.
pub fn check_against(
    p: &Predictions,
    ds: &Dataset,
    dir: &Path,
    units: &[PlannedUnit],
) -> Result<usize, RunnerError> {
    let bad = |r: &crate::models::external::table::PredRow, column: &str, msg: String| {
        RunnerError::Predictions(format!("{}, column `{column}`: {msg}", p.place(r)))
    };
    for r in &p.rows {
        match ds.participant(r.participant) {
            None => {
                return Err(bad(
                    r,
                    "participant",
                    format!(
                        "participant {} is not in the dataset {}",
                        r.participant,
                        dir.display()
                    ),
                ))
            }
            Some(d) if r.frame as usize >= d.n_frames() => {
                return Err(bad(
                    r,
                    "frame",
                    format!(
                        "frame {} is not in the dataset: participant {} has frames 0 to {}",
                        r.frame,
                        r.participant,
                        d.n_frames().saturating_sub(1)
                    ),
                ))
            }
            Some(_) => {}
        }
    }
    let mut tested: HashSet<(u32, u32)> = HashSet::new();
    for u in units {
        let test =
            Frames::gather(ds, &u.test, u.test_filter()).map_err(|e| RunnerError::io(dir, e))?;
        p.for_frames(&test, false)
            .map_err(|e| RunnerError::Predictions(format!("fold {}: {}", u.fold_id, e.0)))?;
        for i in 0..test.len() {
            tested.insert((test.participant[i], test.frame_index[i]));
        }
    }
    Ok(p.rows
        .iter()
        .filter(|r| !tested.contains(&(r.participant, r.frame)))
        .count())
}

/// Score `files` under `spec`: write the evaluation's spec to `spec_out`, check the files
/// against its dataset and folds, run (or find cached) its units, and compute Table I's numbers.
pub fn evaluate(
    spec: &Path,
    files: &[PathBuf],
    name: &str,
    spec_out: &Path,
    opts: &RunOptions,
) -> Result<Evaluation, RunnerError> {
    let p = Predictions::read(files).map_err(|e| RunnerError::Predictions(e.0))?;
    let text = derive_spec(spec, files, name)?;
    if let Some(dir) = spec_out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| RunnerError::io(dir, e))?;
    }
    crate::core::write_atomic(spec_out, text.as_bytes())
        .map_err(|e| RunnerError::io(spec_out, e))?;
    let specs = [spec_out.to_path_buf()];
    let units = plan_specs(&specs, &opts.results_root)?;
    if units.iter().any(|u| !u.cached) {
        run_specs(
            &specs,
            &RunOptions {
                prepare_only: true,
                ..opts.clone()
            },
        )?;
    }
    let mut unscored_rows = 0;
    if let Some(u) = units.first() {
        if Dataset::is_dataset_folder(&u.data.dir) {
            let ds = Dataset::load(&u.data.dir).map_err(|e| RunnerError::Data {
                path: u.data.dir.clone(),
                msg: e.to_string(),
            })?;
            unscored_rows = check_against(&p, &ds, &u.data.dir, &units)?;
        }
    }
    let summary = run_specs(&specs, opts)?;
    let collected = collect(&specs, &opts.results_root)?;
    let folds: Vec<_> = collected.all_folds().collect();
    let scored = (!folds.is_empty()).then(|| scores(&folds));
    let json = evaluation_json(
        name,
        spec,
        spec_out,
        &p,
        &folds,
        scored.as_ref(),
        unscored_rows,
    );
    Ok(Evaluation {
        name: name.to_string(),
        spec_path: spec_out.to_path_buf(),
        summary,
        scores: scored,
        json,
        unscored_rows,
    })
}

fn evaluation_json(
    name: &str,
    spec: &Path,
    spec_out: &Path,
    p: &Predictions,
    folds: &[&crate::results::FoldResult],
    s: Option<&Scores>,
    unscored_rows: usize,
) -> serde_json::Value {
    let pooled = |m: Option<&crate::eval::Mpjpe>| m.and_then(|m| m.pooled).map(|x| x.mean);
    let tables: Vec<_> = folds.iter().map(|f| &f.table).collect();
    let joints = |posture: Option<Posture>| {
        let pj = per_joint(&tables, posture);
        let mut m = serde_json::Map::new();
        for (j, v) in pj.iter().enumerate() {
            m.insert(
                MARKER_NAMES[j].to_string(),
                v.map(|x| serde_json::json!(x.mean))
                    .unwrap_or(serde_json::Value::Null),
            );
        }
        serde_json::Value::Object(m)
    };
    let per_fold: serde_json::Map<String, serde_json::Value> = s
        .map(|s| {
            s.overall
                .per_fold
                .iter()
                .map(|(f, v)| (f.clone(), serde_json::json!(v)))
                .collect()
        })
        .unwrap_or_default();
    serde_json::json!({
        "name": name,
        "spec": spec.display().to_string(),
        "evaluation_spec": spec_out.display().to_string(),
        "files": p.files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
        "folds": folds.len(),
        "units": folds.iter().map(|f| f.record.hash.clone()).collect::<Vec<_>>(),
        "overall_mpjpe_mm": pooled(s.map(|s| &s.overall)),
        "supine_mpjpe_mm": pooled(s.map(|s| &s.supine)),
        "seated_mpjpe_mm": pooled(s.map(|s| &s.seated)),
        "per_fold_overall_mpjpe_mm": per_fold,
        "per_joint_mm": {
            "overall": joints(None),
            "supine": joints(Some(Posture::Supine)),
            "seated": joints(Some(Posture::Seated)),
        },
        "unscored_rows": unscored_rows,
    })
}
