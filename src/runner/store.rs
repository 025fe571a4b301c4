//! The results format (design.md "Results format"): per fold, `fold-<id>.parquet` with one row
//! per (test image, joint) and `fold-<id>.json` with the unit's record. Everything in a report is
//! computed from these two files. Writes are atomic (temporary file, then rename).

use crate::data::{Frames, Manifest, Posture, Subset, MARKER_NAMES, N_MARKERS};
use crate::models::{FoldOutput, LossPoint, McSamples};
use polars::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    #[error("{path}: column `{column}`: {msg}")]
    Column { path: PathBuf, column: String, msg: String },
}

/// The rows of one fold's Parquet file, column by column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PredictionTable {
    pub participant: Vec<u32>,
    pub frame: Vec<u32>,
    /// "supine" | "seated"
    pub posture: Vec<String>,
    /// "main" | "leg_air" | "leg_mat"
    pub subset: Vec<String>,
    /// motion name from the manifest
    pub motion: Vec<String>,
    /// marker name (`MARKER_NAMES`)
    pub joint: Vec<String>,
    pub joint_index: Vec<u32>,
    pub gt_mm: Vec<[f64; 3]>,
    pub pred_mm: Vec<[f64; 3]>,
    /// MC-dropout std norm, mm (None for models without MC dropout).
    pub std_mm: Vec<Option<f64>>,
    /// ‖pred − gt‖, mm.
    pub error_mm: Vec<f64>,
}

impl PredictionTable {
    pub fn len(&self) -> usize {
        self.error_mm.len()
    }
    pub fn is_empty(&self) -> bool {
        self.error_mm.is_empty()
    }

    /// Rows for a fold's test frames and a model's output.
    pub fn from_output(test: &Frames, out: &FoldOutput, manifest: &Manifest) -> Self {
        let n = test.len();
        let mut t = PredictionTable::default();
        for i in 0..n {
            for j in 0..N_MARKERS {
                let gt = [0, 1, 2].map(|a| test.markers_m[[i, j, a]] as f64 * 1000.0);
                let pr = [0, 1, 2].map(|a| out.pred_mm[[i, j, a]] as f64);
                let err = ((gt[0] - pr[0]).powi(2) + (gt[1] - pr[1]).powi(2) + (gt[2] - pr[2]).powi(2)).sqrt();
                t.participant.push(test.participant[i]);
                t.frame.push(test.frame_index[i]);
                t.posture.push(Posture::from_code(test.posture[i]).map(|p| p.name()).unwrap_or("unknown").to_string());
                t.subset.push(Subset::from_code(test.subset[i]).map(|s| s.name()).unwrap_or("unknown").to_string());
                t.motion.push(manifest.motion_name(test.motion[i]).to_string());
                t.joint.push(MARKER_NAMES[j].to_string());
                t.joint_index.push(j as u32);
                t.gt_mm.push(gt);
                t.pred_mm.push(pr);
                t.std_mm.push(out.std_mm.as_ref().map(|s| s[[i, j]] as f64));
                t.error_mm.push(err);
            }
        }
        t
    }

    fn to_frame(&self) -> PolarsResult<DataFrame> {
        let axis = |v: &Vec<[f64; 3]>, a: usize| v.iter().map(|x| x[a]).collect::<Vec<f64>>();
        DataFrame::new(
            self.len(),
            vec![
                Column::new("participant".into(), &self.participant),
                Column::new("frame".into(), &self.frame),
                Column::new("posture".into(), &self.posture),
                Column::new("subset".into(), &self.subset),
                Column::new("motion".into(), &self.motion),
                Column::new("joint".into(), &self.joint),
                Column::new("joint_index".into(), &self.joint_index),
                Column::new("gt_x_mm".into(), axis(&self.gt_mm, 0)),
                Column::new("gt_y_mm".into(), axis(&self.gt_mm, 1)),
                Column::new("gt_z_mm".into(), axis(&self.gt_mm, 2)),
                Column::new("pred_x_mm".into(), axis(&self.pred_mm, 0)),
                Column::new("pred_y_mm".into(), axis(&self.pred_mm, 1)),
                Column::new("pred_z_mm".into(), axis(&self.pred_mm, 2)),
                Column::new("std_mm".into(), &self.std_mm),
                Column::new("error_mm".into(), &self.error_mm),
            ],
        )
    }

    /// Write atomically to `path`.
    pub fn write_parquet(&self, path: &Path) -> Result<(), StoreError> {
        let io = |msg: String| StoreError::Io { path: path.to_path_buf(), msg };
        let mut df = self.to_frame().map_err(|e| io(e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| io(e.to_string()))?;
        ParquetWriter::new(tmp.as_file_mut()).finish(&mut df).map_err(|e| io(e.to_string()))?;
        tmp.as_file().sync_all().map_err(|e| io(e.to_string()))?;
        tmp.persist(path).map_err(|e| io(e.to_string()))?;
        Ok(())
    }

    pub fn read_parquet(path: &Path) -> Result<Self, StoreError> {
        let io = |msg: String| StoreError::Io { path: path.to_path_buf(), msg };
        let file = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
        let df = ParquetReader::new(file).finish().map_err(|e| io(e.to_string()))?;
        let col = |name: &str| -> Result<&Column, StoreError> {
            df.column(name).map_err(|e| StoreError::Column { path: path.to_path_buf(), column: name.into(), msg: e.to_string() })
        };
        let bad = |name: &str, e: PolarsError| StoreError::Column { path: path.to_path_buf(), column: name.into(), msg: e.to_string() };
        let u32s = |name: &str| -> Result<Vec<u32>, StoreError> {
            Ok(col(name)?.u32().map_err(|e| bad(name, e))?.iter().map(|v| v.unwrap_or(0)).collect())
        };
        let f64s = |name: &str| -> Result<Vec<Option<f64>>, StoreError> {
            Ok(col(name)?.f64().map_err(|e| bad(name, e))?.iter().collect())
        };
        let strs = |name: &str| -> Result<Vec<String>, StoreError> {
            Ok(col(name)?.str().map_err(|e| bad(name, e))?.iter().map(|v: Option<&str>| v.unwrap_or("").to_string()).collect())
        };
        let xyz = |p: &str| -> Result<Vec<[f64; 3]>, StoreError> {
            let x = f64s(&format!("{p}_x_mm"))?;
            let y = f64s(&format!("{p}_y_mm"))?;
            let z = f64s(&format!("{p}_z_mm"))?;
            Ok((0..x.len()).map(|i| [x[i].unwrap_or(f64::NAN), y[i].unwrap_or(f64::NAN), z[i].unwrap_or(f64::NAN)]).collect())
        };
        Ok(PredictionTable {
            participant: u32s("participant")?,
            frame: u32s("frame")?,
            posture: strs("posture")?,
            subset: strs("subset")?,
            motion: strs("motion")?,
            joint: strs("joint")?,
            joint_index: u32s("joint_index")?,
            gt_mm: xyz("gt")?,
            pred_mm: xyz("pred")?,
            std_mm: f64s("std_mm")?,
            error_mm: f64s("error_mm")?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect(),
        })
    }
}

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
    pub info: serde_json::Map<String, serde_json::Value>,
    pub showcase: Vec<Showcase>,
}

impl UnitRecord {
    pub fn write(&self, path: &Path) -> Result<(), StoreError> {
        let io = |msg: String| StoreError::Io { path: path.to_path_buf(), msg };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(e.to_string()))?;
        write_atomic(path, text.as_bytes()).map_err(|e| io(e.to_string()))
    }
    pub fn read(path: &Path) -> Result<Self, StoreError> {
        let io = |msg: String| StoreError::Io { path: path.to_path_buf(), msg };
        let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| io(e.to_string()))
    }
}

/// Write `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    // tempfile creates 0600; results and figures are meant to be read by others too.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> PredictionTable {
        PredictionTable {
            participant: vec![9, 9],
            frame: vec![0, 1],
            posture: vec!["supine".into(), "seated".into()],
            subset: vec!["main".into(), "leg_air".into()],
            motion: vec!["arm_sweep_r".into(), "leg_air_l".into()],
            joint: vec!["head".into(), "chest".into()],
            joint_index: vec![0, 1],
            gt_mm: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]],
            pred_mm: vec![[1.5, 2.0, 3.0], [4.0, 5.0, 7.0]],
            std_mm: vec![None, Some(3.25)],
            error_mm: vec![0.5, 0.5],
        }
    }

    #[test]
    fn parquet_round_trip_and_atomic_overwrite() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("fold-a.parquet");
        let t = table();
        t.write_parquet(&p).unwrap();
        assert_eq!(PredictionTable::read_parquet(&p).unwrap(), t);
        let mut t2 = t.clone();
        t2.error_mm = vec![1.0, 2.0];
        t2.write_parquet(&p).unwrap();
        assert_eq!(PredictionTable::read_parquet(&p).unwrap(), t2);
        // Only the file itself is left: no temporary files.
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
        let e = PredictionTable::read_parquet(&d.path().join("nope.parquet")).unwrap_err().to_string();
        assert!(e.contains("nope.parquet"), "{e}");
    }

    #[test]
    fn record_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/fold-a.json");
        let r = UnitRecord {
            hash: "0123456789abcdef".into(),
            spec_name: "quick/knn".into(),
            point: "".into(),
            fold_id: "p9".into(),
            model_kind: "knn".into(),
            profile: "quick".into(),
            description: "".into(),
            train_participants: vec![10, 11],
            test_participants: vec![9],
            n_train_frames: 10,
            n_test_frames: 5,
            epochs: None,
            seed: 1,
            dataset_hash: "abc".into(),
            dataset_kind: "simulated".into(),
            dataset_source: "preset tiny".into(),
            code_version: "0.1.0+epoch1".into(),
            spec: serde_json::json!({"seed": 1}),
            provenance: Provenance::default(),
            loss_curve: vec![LossPoint { epoch: 1, train_loss: 0.5, seconds: 1.0 }],
            info: Default::default(),
            showcase: vec![],
        };
        r.write(&p).unwrap();
        assert_eq!(UnitRecord::read(&p).unwrap(), r);
        write_atomic(&p, b"not json").unwrap();
        assert!(UnitRecord::read(&p).is_err());
    }
}
