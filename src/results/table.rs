//! The rows of one fold's Parquet file (`fold-<id>.parquet`): one row per (test image, joint)
//! with the truth, the prediction and the error in millimetres (docs/data-format.md "Results
//! format"). Posture and subset are typed here and stored as their names.

use super::{FoldOutput, StoreError};
use crate::data::{Frames, Manifest, Posture, Subset, MARKER_NAMES, N_MARKERS};
use polars::prelude::*;
use std::path::Path;

/// Upper bound on a fold's Parquet file read from a results folder: ten rows per test frame
/// take about 0.6 kB, so 256 MiB holds some 400,000 test frames, 200 times the paper's largest
/// fold.
pub const MAX_TABLE_BYTES: u64 = 256 << 20;

/// The rows of one fold's Parquet file, column by column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PredictionTable {
    pub participant: Vec<u32>,
    pub frame: Vec<u32>,
    /// Stored as "supine" | "seated".
    pub posture: Vec<Posture>,
    /// Stored as "main" | "leg_air" | "leg_mat".
    pub subset: Vec<Subset>,
    /// motion name from the manifest
    pub motion: Vec<String>,
    /// marker name (`MARKER_NAMES`)
    pub joint: Vec<String>,
    pub joint_index: Vec<u32>,
    pub gt_mm: Vec<[f64; 3]>,
    pub pred_mm: Vec<[f64; 3]>,
    /// MC-dropout std norm, mm (None for models without MC dropout).
    pub std_mm: Vec<Option<f64>>,
    /// ‖pred − gt‖, mm (in x and y only on a dataset whose labels are 2D, `labels.dims = 2`).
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
    pub fn from_output(
        test: &Frames,
        out: &FoldOutput,
        manifest: &Manifest,
    ) -> Result<Self, StoreError> {
        let n = test.len();
        // A dataset whose labels lie in the mat plane (`labels.dims = 2`) is scored in x and y.
        let dims = manifest.label_dims();
        let mut t = PredictionTable::default();
        for i in 0..n {
            for j in 0..N_MARKERS {
                let gt = [0, 1, 2].map(|a| test.markers_m[[i, j, a]] as f64 * 1000.0);
                let pr = [0, 1, 2].map(|a| match &out.exact_pred_mm {
                    Some(e) => e[[i, j, a]],
                    None => out.pred_mm[[i, j, a]] as f64,
                });
                let err = (0..dims)
                    .map(|a| (gt[a] - pr[a]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                t.participant.push(test.participant[i]);
                t.frame.push(test.frame_index[i]);
                t.posture
                    .push(Posture::from_code(test.posture[i]).ok_or(StoreError::Code {
                        what: "posture",
                        code: test.posture[i],
                    })?);
                t.subset
                    .push(Subset::from_code(test.subset[i]).ok_or(StoreError::Code {
                        what: "subset",
                        code: test.subset[i],
                    })?);
                t.motion
                    .push(manifest.motion_name(test.motion[i]).to_string());
                t.joint.push(MARKER_NAMES[j].to_string());
                t.joint_index.push(j as u32);
                t.gt_mm.push(gt);
                t.pred_mm.push(pr);
                t.std_mm.push(out.std_mm.as_ref().map(|s| s[[i, j]] as f64));
                t.error_mm.push(err);
            }
        }
        Ok(t)
    }

    fn to_frame(&self) -> PolarsResult<DataFrame> {
        let axis = |v: &Vec<[f64; 3]>, a: usize| v.iter().map(|x| x[a]).collect::<Vec<f64>>();
        let posture: Vec<&str> = self.posture.iter().map(|p| p.name()).collect();
        let subset: Vec<&str> = self.subset.iter().map(|s| s.name()).collect();
        DataFrame::new(
            self.len(),
            vec![
                Column::new("participant".into(), &self.participant),
                Column::new("frame".into(), &self.frame),
                Column::new("posture".into(), &posture),
                Column::new("subset".into(), &subset),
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
        let io = |msg: String| StoreError::Io {
            path: path.to_path_buf(),
            msg,
        };
        let mut df = self.to_frame().map_err(|e| io(e.to_string()))?;
        crate::core::fs::write_atomic_with(path, |f| {
            ParquetWriter::new(f)
                .finish(&mut df)
                .map(|_| ())
                .map_err(std::io::Error::other)
        })
        .map_err(|e| io(e.to_string()))
    }

    pub fn read_parquet(path: &Path) -> Result<Self, StoreError> {
        let io = |msg: String| StoreError::Io {
            path: path.to_path_buf(),
            msg,
        };
        let file = crate::core::fs::open_regular(path).map_err(|e| io(e.to_string()))?;
        let bytes = file.metadata().map_err(|e| io(e.to_string()))?.len();
        if bytes > MAX_TABLE_BYTES {
            return Err(io(format!(
                "{bytes} bytes: larger than the limit MAX_TABLE_BYTES = {MAX_TABLE_BYTES} bytes"
            )));
        }
        let df = ParquetReader::new(file)
            .finish()
            .map_err(|e| io(e.to_string()))?;
        let col = |name: &str| -> Result<&Column, StoreError> {
            df.column(name).map_err(|e| StoreError::Column {
                path: path.to_path_buf(),
                column: name.into(),
                msg: e.to_string(),
            })
        };
        let bad = |name: &str, e: PolarsError| StoreError::Column {
            path: path.to_path_buf(),
            column: name.into(),
            msg: e.to_string(),
        };
        let u32s = |name: &str| -> Result<Vec<u32>, StoreError> {
            Ok(col(name)?
                .u32()
                .map_err(|e| bad(name, e))?
                .iter()
                .map(|v| v.unwrap_or(0))
                .collect())
        };
        let f64s = |name: &str| -> Result<Vec<Option<f64>>, StoreError> {
            Ok(col(name)?.f64().map_err(|e| bad(name, e))?.iter().collect())
        };
        let strs = |name: &str| -> Result<Vec<String>, StoreError> {
            Ok(col(name)?
                .str()
                .map_err(|e| bad(name, e))?
                .iter()
                .map(|v: Option<&str>| v.unwrap_or("").to_string())
                .collect())
        };
        let parsed =
            |name: &str, parse: &dyn Fn(&str) -> bool| -> Result<Vec<String>, StoreError> {
                let v = strs(name)?;
                if let Some(bad_value) = v.iter().find(|x| !parse(x)) {
                    return Err(StoreError::Column {
                        path: path.to_path_buf(),
                        column: name.into(),
                        msg: format!("unknown value `{bad_value}`"),
                    });
                }
                Ok(v)
            };
        let xyz = |p: &str| -> Result<Vec<[f64; 3]>, StoreError> {
            let x = f64s(&format!("{p}_x_mm"))?;
            let y = f64s(&format!("{p}_y_mm"))?;
            let z = f64s(&format!("{p}_z_mm"))?;
            Ok((0..x.len())
                .map(|i| {
                    [
                        x[i].unwrap_or(f64::NAN),
                        y[i].unwrap_or(f64::NAN),
                        z[i].unwrap_or(f64::NAN),
                    ]
                })
                .collect())
        };
        Ok(PredictionTable {
            participant: u32s("participant")?,
            frame: u32s("frame")?,
            posture: parsed("posture", &|x| Posture::from_name(x).is_some())?
                .iter()
                .filter_map(|x| Posture::from_name(x))
                .collect(),
            subset: parsed("subset", &|x| Subset::from_name(x).is_some())?
                .iter()
                .filter_map(|x| Subset::from_name(x))
                .collect(),
            motion: strs("motion")?,
            joint: strs("joint")?,
            joint_index: u32s("joint_index")?,
            gt_mm: xyz("gt")?,
            pred_mm: xyz("pred")?,
            std_mm: f64s("std_mm")?,
            error_mm: f64s("error_mm")?
                .into_iter()
                .map(|v| v.unwrap_or(f64::NAN))
                .collect(),
        })
    }
}
