//! `fold-<id>.json`: the unit's identity, what it ran on, where, and how it went
//! (docs/data-format.md "Results format").

use super::{LossPoint, McSamples, StoreError, Timings};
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
    pub fn read(path: &Path) -> Result<Self, StoreError> {
        let io = |msg: String| StoreError::Io {
            path: path.to_path_buf(),
            msg,
        };
        let text = crate::core::fs::read_text_limited(path, MAX_RECORD_BYTES, "MAX_RECORD_BYTES")
            .map_err(|e| io(e.to_string()))?;
        let mut r: UnitRecord = serde_json::from_str(&text).map_err(|e| io(e.to_string()))?;
        if r.timings == Timings::default() {
            r.timings = legacy_timings(&r.info);
        }
        Ok(r)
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
