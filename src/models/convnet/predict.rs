//! One frame's estimate from a trained ConvNet unit (`bedpose predict`): the MC-dropout mean with
//! its per-joint uncertainty (docs/original-code.md §4.5; paper §IV-D).
//!
//! A unit folder holds the trained `weights.npz` (and `const_lengths.json` for the
//! constant-length kinematic net); the unit's `fold-<id>.json` record, in the folder or given
//! explicitly, holds the resolved spec whose `[model]` gives the network's parameters. The frame's
//! network input is built as in a fold (`features::preprocess::network_input`, then the spec's
//! channels) and estimated on flex with the masks of the `mc/0` stream of the seed.
//!
//! Units: millimetres out.

use super::config::{device_for, select_channels, NetConfig, TrunkEngine};
use super::kinematics::{EXTRA_JOINT_NAMES, N_LINKS};
use super::{mc, net, CONST_LENGTHS_FILE, WEIGHTS_FILE};
use crate::data::{DataError, Dataset, FrameFilter, Frames};
use crate::features::preprocess::network_input;
use crate::models::{Backend, ModelError, ModelSpec, NoProgress};
use crate::results::{StoreError, UnitRecord};
use std::path::{Path, PathBuf};

/// Why one frame could not be estimated. Each variant names the file (or the frame) and the
/// reason; [`PredictError::is_input`] tells bad input from a failure while estimating.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// The unit folder has no trained weights (not a ConvNet unit, or not trained yet); bad input.
    #[error("{}: no trained weights (is this a ConvNet unit folder?)", path.display())]
    NoWeights { path: PathBuf },
    /// No record was named and no `fold-*.json` lies in the unit folder or its parent; bad input.
    #[error("{}: no fold-*.json record here or in the parent folder; name the unit's record", dir.display())]
    NoRecord { dir: PathBuf },
    /// No record was named and several `fold-*.json` lie in one folder; bad input.
    #[error("{}: several fold-*.json records; name the one to use", dir.display())]
    SeveralRecords { dir: PathBuf },
    /// The record cannot be read (the message names the file).
    #[error(transparent)]
    Record(#[from] StoreError),
    /// The record's `spec.model` is not a model spec; bad input.
    #[error("{}: spec.model: {reason}", path.display())]
    Spec { path: PathBuf, reason: String },
    /// The record's model is not one of the ConvNets; bad input.
    #[error("{}: model kind `{kind}` is not a ConvNet", path.display())]
    NotConvNet { path: PathBuf, kind: &'static str },
    /// Zero MC-dropout passes asked for; bad input.
    #[error("MC-dropout passes must be ≥ 1")]
    NoPasses,
    /// The participant's frames cannot be gathered from the dataset.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The participant has no frame of this index; bad input.
    #[error("participant {participant} has no frame {frame}")]
    NoFrame { participant: u32, frame: u32 },
    /// The weights file does not load as this network's (`reason` names the file); bad input.
    #[error("{reason}")]
    Weights { path: PathBuf, reason: String },
    /// The constant link lengths of the unit cannot be read or are not 17 numbers; bad input.
    #[error("{}: {reason}", path.display())]
    ConstLengths { path: PathBuf, reason: String },
    /// The estimate itself failed (the backend, non-finite numbers).
    #[error(transparent)]
    Model(#[from] ModelError),
}

impl PredictError {
    /// Bad input (a folder, a record, a file of the unit, the dataset or the frame asked for)
    /// rather than a failure while estimating.
    pub fn is_input(&self) -> bool {
        match self {
            Self::Record(e) => e.is_input(),
            Self::Data(e) => e.is_input(),
            Self::Model(e) => e.is_input(),
            Self::NoWeights { .. }
            | Self::NoRecord { .. }
            | Self::SeveralRecords { .. }
            | Self::Spec { .. }
            | Self::NotConvNet { .. }
            | Self::NoPasses
            | Self::NoFrame { .. }
            | Self::Weights { .. }
            | Self::ConstLengths { .. } => true,
        }
    }
}

/// The record of the unit in `unit`: the only `fold-*.json` in the folder, else the only one in
/// its parent.
pub fn find_record(unit: &Path) -> Result<PathBuf, PredictError> {
    for dir in [Some(unit), unit.parent()].into_iter().flatten() {
        let Ok(rd) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut c: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("fold-") && n.ends_with(".json"))
            })
            .collect();
        c.sort();
        if c.len() == 1 {
            return Ok(c.remove(0));
        }
        if c.len() > 1 {
            return Err(PredictError::SeveralRecords {
                dir: dir.to_path_buf(),
            });
        }
    }
    Err(PredictError::NoRecord {
        dir: unit.to_path_buf(),
    })
}

/// A trained ConvNet unit, opened: its record and the network its spec describes.
pub struct TrainedUnit {
    pub dir: PathBuf,
    pub record_path: PathBuf,
    pub record: UnitRecord,
    pub model: ModelSpec,
    pub cfg: NetConfig,
}

/// Which frame to estimate, and how.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameQuery {
    pub participant: u32,
    /// Frame index in the participant's file.
    pub frame: u32,
    /// MC-dropout passes; `None`: the spec's `mc_passes`.
    pub passes: Option<usize>,
    /// Seed of the MC-dropout masks; `None`: the unit's seed.
    pub seed: Option<u64>,
}

/// One frame's estimate, in millimetres, joints in `data::MARKER_NAMES` order.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePrediction {
    /// The passes and the seed used.
    pub passes: usize,
    pub seed: u64,
    /// MC-dropout mean, 10 joints.
    pub pred_mm: Vec<[f32; 3]>,
    /// ‖(σx, σy, σz)‖ per joint.
    pub std_mm: Vec<f32>,
    /// The frame's markers.
    pub gt_mm: Vec<[f32; 3]>,
    /// Euclidean error per joint.
    pub error_mm: Vec<f32>,
    /// The kinematic net's unlabelled joints (`kinematics::EXTRA_JOINT_NAMES` order).
    pub extra_pred_mm: Option<Vec<[f32; 3]>>,
}

impl TrainedUnit {
    /// Open the unit in `unit_dir` with its record (`None`: see [`find_record`]).
    pub fn open(unit_dir: &Path, record: Option<&Path>) -> Result<Self, PredictError> {
        let wpath = unit_dir.join(WEIGHTS_FILE);
        if !wpath.exists() {
            return Err(PredictError::NoWeights { path: wpath });
        }
        let rpath = match record {
            Some(r) => r.to_path_buf(),
            None => find_record(unit_dir)?,
        };
        let rec = UnitRecord::read(&rpath)?;
        let model: ModelSpec = serde_json::from_value(
            rec.spec.get("model").cloned().unwrap_or_default(),
        )
        .map_err(|e| PredictError::Spec {
            path: rpath.clone(),
            reason: e.to_string(),
        })?;
        let cfg = match &model {
            ModelSpec::Direct(p) => NetConfig::direct(p),
            ModelSpec::Kinematic(p) => NetConfig::kinematic(p),
            other => {
                return Err(PredictError::NotConvNet {
                    path: rpath,
                    kind: other.kind(),
                })
            }
        };
        Ok(Self {
            dir: unit_dir.to_path_buf(),
            record_path: rpath,
            record: rec,
            model,
            cfg,
        })
    }

    /// MC-dropout estimate of one frame of `dataset` (main and uncertainty-set frames alike).
    pub fn predict_frame(
        &self,
        dataset: &Dataset,
        q: &FrameQuery,
    ) -> Result<FramePrediction, PredictError> {
        let cfg = &self.cfg;
        let passes = q.passes.unwrap_or(cfg.mc_passes);
        if passes == 0 {
            return Err(PredictError::NoPasses);
        }
        let mat = dataset.manifest.mat;
        let all = Frames::gather(
            dataset,
            &[q.participant],
            FrameFilter {
                stride: 1,
                main: true,
                uncertainty_sets: true,
            },
        )?;
        let pos =
            all.frame_index
                .iter()
                .position(|&f| f == q.frame)
                .ok_or(PredictError::NoFrame {
                    participant: q.participant,
                    frame: q.frame,
                })?;
        let one = all.select(&[pos]);
        let flat = net::flat_features(2 * mat.rows, 2 * mat.cols);
        let wpath = self.dir.join(WEIGHTS_FILE);
        let w =
            net::Weights::load_npz(&wpath, cfg.in_ch(), cfg.n_out(), flat).map_err(|reason| {
                PredictError::Weights {
                    path: wpath.clone(),
                    reason,
                }
            })?;
        let const_lengths = self.const_lengths()?;
        let x = select_channels(&network_input(&one, &mat), cfg.channels);
        let seed = q.seed.unwrap_or(self.record.seed);
        let dev = device_for(Backend::Flex)?;
        let r = mc::mc_estimate(
            cfg,
            &w,
            &x,
            const_lengths.as_ref(),
            passes,
            seed,
            &[],
            &dev,
            TrunkEngine::Cpu,
            &NoProgress,
        )?;
        let gt_mm: Vec<[f32; 3]> = (0..10)
            .map(|j| {
                [
                    one.markers_m[[0, j, 0]] * 1000.0,
                    one.markers_m[[0, j, 1]] * 1000.0,
                    one.markers_m[[0, j, 2]] * 1000.0,
                ]
            })
            .collect();
        let pred_mm: Vec<[f32; 3]> = (0..10)
            .map(|j| {
                [
                    r.mean_mm[[0, j, 0]],
                    r.mean_mm[[0, j, 1]],
                    r.mean_mm[[0, j, 2]],
                ]
            })
            .collect();
        let error_mm: Vec<f32> = pred_mm
            .iter()
            .zip(&gt_mm)
            .map(|(p, g)| {
                ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2) + (p[2] - g[2]).powi(2)).sqrt()
            })
            .collect();
        let extra_pred_mm = r.extra_mean_mm.as_ref().map(|e| {
            (0..EXTRA_JOINT_NAMES.len())
                .map(|j| [e[[0, j, 0]], e[[0, j, 1]], e[[0, j, 2]]])
                .collect()
        });
        Ok(FramePrediction {
            passes,
            seed,
            pred_mm,
            std_mm: r.std_mm.row(0).to_vec(),
            gt_mm,
            error_mm,
            extra_pred_mm,
        })
    }

    /// The constant-length net's link lengths, if the unit has them.
    fn const_lengths(&self) -> Result<Option<[f32; N_LINKS]>, PredictError> {
        let f = self.dir.join(CONST_LENGTHS_FILE);
        if !f.exists() {
            return Ok(None);
        }
        let bad = |reason: String| PredictError::ConstLengths {
            path: f.clone(),
            reason,
        };
        let txt = std::fs::read(&f).map_err(|e| bad(e.to_string()))?;
        let v: Vec<f32> = serde_json::from_slice(&txt).map_err(|e| bad(e.to_string()))?;
        let arr: [f32; N_LINKS] = v
            .try_into()
            .map_err(|_| bad(format!("expected {N_LINKS} lengths")))?;
        Ok(Some(arr))
    }
}

/// Open the unit in `unit_dir` (record: `None` to find it, see [`find_record`]) and estimate one
/// frame of `dataset`.
pub fn predict_frame(
    unit_dir: &Path,
    record: Option<&Path>,
    dataset: &Dataset,
    q: &FrameQuery,
) -> Result<FramePrediction, PredictError> {
    TrainedUnit::open(unit_dir, record)?.predict_frame(dataset, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_weights_or_records_is_bad_input() {
        let d = tempfile::tempdir().unwrap();
        let e = TrainedUnit::open(d.path(), None).err().expect("no weights");
        assert!(
            matches!(e, PredictError::NoWeights { .. }) && e.is_input(),
            "{e}"
        );
        assert!(e.to_string().contains("weights.npz"), "{e}");
        let unit = d.path().join("unit");
        std::fs::create_dir(&unit).unwrap();
        let e = find_record(&unit).unwrap_err();
        assert!(
            matches!(e, PredictError::NoRecord { .. }) && e.is_input(),
            "{e}"
        );
        for n in ["fold-a.json", "fold-b.json"] {
            std::fs::write(d.path().join(n), "{}").unwrap();
        }
        let e = find_record(&unit).unwrap_err();
        assert!(matches!(e, PredictError::SeveralRecords { .. }), "{e}");
        std::fs::write(unit.join("fold-c.json"), "{}").unwrap();
        assert_eq!(find_record(&unit).unwrap(), unit.join("fold-c.json"));
    }
}
