//! `fold-<id>.json`: the unit's identity, what it ran on, where, and how it went
//! (docs/data-format.md "Results format").

use super::{LossPoint, McSamples, StoreError, Timings};
use crate::core::ParamError;
use crate::data::MatGeometry;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Upper bound on a unit record (`fold-<id>.json`) read from a results folder: the quick
/// profile's largest is about 0.4 MB (loss curve, showcase frames with their MC samples).
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Where and on what a unit ran.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub git_revision: String,
    pub git_dirty: bool,
    pub bedpose_version: String,
    /// name → version of the crates that decide results (burn, faer, linfa-nn, …).
    pub crate_versions: std::collections::BTreeMap<String, String>,
    pub host: String,
    pub threads: usize,
    pub started_utc: String,
    pub wall_seconds: f64,
    pub peak_rss_mb: f64,
}

/// A test frame drawn in the uncertainty figure: its image, truth, estimate and MC samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Showcase {
    pub participant: u32,
    pub frame: u32,
    pub posture: String,
    pub motion: String,
    /// rows × cols pressure image, row-major.
    pub pressure: Vec<f32>,
    pub rows: usize,
    pub cols: usize,
    pub gt_mm: Vec<[f32; 3]>,
    pub pred_mm: Vec<[f32; 3]>,
    /// Unlabelled joints of a kinematic model (names, positions in mm).
    pub extra_joint_names: Vec<String>,
    pub extra_pred_mm: Vec<[f32; 3]>,
    pub mc: Option<McSamples>,
}

/// `fold-<id>.json`: the unit's identity, what it ran on, and how it went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnitRecord {
    /// Content hash of the unit (the cache key).
    pub hash: String,
    pub spec_name: String,
    /// The sweep point's label ("" for a spec without a sweep), e.g. "model.k=5,augment.noise=false".
    pub point: String,
    pub fold_id: String,
    pub model_kind: String,
    /// "paper" | "quick" | … as the spec says; shown on every table and figure.
    pub profile: String,
    pub description: String,
    pub train_participants: Vec<u32>,
    pub test_participants: Vec<u32>,
    pub n_train_frames: usize,
    pub n_test_frames: usize,
    pub epochs: Option<usize>,
    pub seed: u64,
    pub dataset_hash: String,
    /// "simulated" | "recorded"
    pub dataset_kind: String,
    pub dataset_source: String,
    pub code_version: String,
    /// The spec point as resolved (all defaults filled in).
    pub spec: serde_json::Value,
    pub provenance: Provenance,
    pub loss_curve: Vec<LossPoint>,
    /// Fit (training) and prediction time of the fold.
    #[serde(default)]
    pub timings: Timings,
    pub info: serde_json::Map<String, serde_json::Value>,
    pub showcase: Vec<Showcase>,
}

impl UnitRecord {
    pub fn write(&self, path: &Path) -> Result<(), StoreError> {
        let io = |msg: String| StoreError::Io {
            path: path.to_path_buf(),
            msg,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(e.to_string()))?;
        crate::core::write_atomic(path, text.as_bytes()).map_err(|e| io(e.to_string()))
    }
    /// Read and check a record ([`Self::check`]); a file named `fold-<id>.json` must hold the
    /// record of fold `<id>`. Every failure names the file, and the key where one is at fault.
    pub fn read(path: &Path) -> Result<Self, StoreError> {
        let io = |msg: String| StoreError::Io {
            path: path.to_path_buf(),
            msg,
        };
        // A regular file's size is known before reading: one past the bound (a sparse file of
        // gigabytes, say) is refused at once.
        if let Ok(m) = std::fs::metadata(path) {
            if m.is_file() && m.len() > MAX_RECORD_BYTES {
                return Err(io(format!(
                    "{} bytes: larger than the limit MAX_RECORD_BYTES = {MAX_RECORD_BYTES} bytes",
                    m.len()
                )));
            }
        }
        let text = crate::core::fs::read_text_limited(path, MAX_RECORD_BYTES, "MAX_RECORD_BYTES")
            .map_err(|e| io(e.to_string()))?;
        let mut r: UnitRecord = serde_json::from_str(&text).map_err(|e| io(e.to_string()))?;
        if r.timings == Timings::default() {
            r.timings = legacy_timings(&r.info);
        }
        let key = |e: ParamError| StoreError::Key {
            path: path.to_path_buf(),
            key: e.key,
            msg: e.reason,
        };
        r.check().map_err(key)?;
        let named = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("fold-"))
            .and_then(|n| n.strip_suffix(".json"));
        if let Some(id) = named.filter(|id| *id != r.fold_id) {
            return Err(key(ParamError::new(
                "fold_id",
                format!(
                    "`{}` is not the fold this file is named after (`{id}`)",
                    r.fold_id
                ),
            )));
        }
        Ok(r)
    }

    /// Check what the readers of a record size their work by, before any of it is used: every
    /// showcase frame's image must fit the mat geometry's bounds (`data::MatGeometry::validate`
    /// on its rows × cols with the paper's padding, as the figures draw it) and hold exactly
    /// rows × cols values. The key is dotted from the record's top level.
    pub fn check(&self) -> Result<(), ParamError> {
        for (i, s) in self.showcase.iter().enumerate() {
            // The figures draw it with the paper's padding; its head rest is not drawn.
            let mat = MatGeometry {
                rows: s.rows,
                cols: s.cols,
                head_rest_rows: 0,
                ..MatGeometry::paper()
            };
            mat.validate().map_err(|e| {
                // The padding is the figures', not the record's: blame the longer side.
                let field = match e.key.as_str() {
                    "rows" | "cols" => e.key.clone(),
                    _ if s.rows > s.cols => "rows".to_string(),
                    _ => "cols".to_string(),
                };
                ParamError::new(format!("showcase[{i}].{field}"), e.reason)
            })?;
            let n = s.rows * s.cols;
            if s.pressure.len() != n {
                return Err(ParamError::new(
                    format!("showcase[{i}].pressure"),
                    format!(
                        "{} values for a {}×{} image (expected {n})",
                        s.pressure.len(),
                        s.rows,
                        s.cols
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Records written before timings were typed kept them in `info`, under the ConvNets'
/// (`train_seconds`, `predict_seconds`) or the baselines' (`fit_s`, `predict_s`) names.
fn legacy_timings(info: &serde_json::Map<String, serde_json::Value>) -> Timings {
    let first = |keys: [&str; 2]| {
        keys.iter()
            .find_map(|k| info.get(*k).and_then(|v| v.as_f64()))
    };
    Timings {
        fit_s: first(["train_seconds", "fit_s"]),
        predict_s: first(["predict_seconds", "predict_s"]),
    }
}
