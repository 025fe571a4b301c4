//! One frame's estimate from a trained ConvNet unit (`bedpose predict`): the MC-dropout mean with
//! its per-joint uncertainty (docs/original-code.md §4.5; paper §IV-D).
//!
//! A unit folder holds the trained `weights.npz` (and `const_lengths.json` for the
//! constant-length kinematic net); the unit's `fold-<id>.json` record, in the folder or given
//! explicitly, holds the resolved spec whose `[model]` gives the network's parameters. The frame's
//! network input is built as in a fold (`features::preprocess::network_input`, then the spec's
//! channels) and estimated on flex with the masks of the `mc/0` stream of the seed.
//!
//! Nothing of the unit is trusted as it lies: the record is read and checked
//! (`results::UnitRecord::read`), its model settings must pass the same bounds as a spec's
//! (`ModelSpec::validate`, e.g. `MAX_MC_PASSES`), and every file of the unit is opened only if
//! it is a regular file and read up to a stated size. A unit file that cannot be used is bad
//! input naming the file.
//!
//! Units: millimetres out.

use super::config::{device_for, select_channels, Head, NetConfig, TrunkEngine};
use super::kinematics::{EXTRA_JOINT_NAMES, N_LINKS};
use super::{mc, net, Lengths, CONST_LENGTHS_FILE, MAX_MC_PASSES, WEIGHTS_FILE};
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
    /// The record's `spec.model` is not a model spec, or one of its values is out of the
    /// spec's bounds (`key` is dotted from the record's top level); bad input.
    #[error("{}: key `{key}`: {reason}", path.display())]
    Spec {
        path: PathBuf,
        key: String,
        reason: String,
    },
    /// The record's model is not one of the ConvNets; bad input.
    #[error("{}: model kind `{kind}` is not a ConvNet", path.display())]
    NotConvNet { path: PathBuf, kind: &'static str },
    /// Zero MC-dropout passes asked for; bad input.
    #[error("MC-dropout passes must be ≥ 1")]
    NoPasses,
    /// More MC-dropout passes asked for than a spec may set; bad input.
    #[error("MC-dropout passes: {passes} is more than allowed (at most {MAX_MC_PASSES}, `MAX_MC_PASSES`)")]
    TooManyPasses { passes: usize },
    /// The participant's frames cannot be gathered from the dataset.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The participant has no frame of this index; bad input.
    #[error("participant {participant} has no frame {frame}")]
    NoFrame { participant: u32, frame: u32 },
    /// The weights file does not load as this network's, or gives no finite estimate (`reason`
    /// names the file); bad input.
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
            | Self::TooManyPasses { .. }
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
        match std::fs::metadata(&wpath) {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(PredictError::NoWeights { path: wpath })
            }
            // A folder that cannot be entered (a link loop, no permission): say why.
            Err(e) => {
                return Err(PredictError::Weights {
                    reason: format!("{}: {e}", wpath.display()),
                    path: wpath,
                })
            }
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
            key: "spec.model".into(),
            reason: e.to_string(),
        })?;
        // The same bounds as a spec's `[model]` (the loader calls the same check), so that a
        // record cannot ask for what a spec may not (e.g. 10⁹ MC-dropout passes).
        model.validate().map_err(|e| PredictError::Spec {
            path: rpath.clone(),
            key: if e.key.is_empty() {
                "spec.model".into()
            } else {
                format!("spec.model.{}", e.key)
            },
            reason: e.reason,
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
        if passes > MAX_MC_PASSES {
            return Err(PredictError::TooManyPasses { passes });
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
        // The trunk (a 7×7 stride-2 convolution, a 3×3 stride-2 pool, three 3×3 convolutions)
        // needs 29 pixels a side of the 2× upsampled image: 15 taxels.
        if mat.rows < 15 || mat.cols < 15 {
            return Err(ModelError::Data(format!(
                "the dataset's {}×{} mat is too small for the ConvNet (at least 15×15 taxels)",
                mat.rows, mat.cols
            ))
            .into());
        }
        let flat = net::flat_features(2 * mat.rows, 2 * mat.cols);
        let wpath = self.dir.join(WEIGHTS_FILE);
        let wbad = |reason: String| PredictError::Weights {
            path: wpath.clone(),
            reason: format!("{}: {reason}", wpath.display()),
        };
        let wfile = crate::core::fs::open_regular(&wpath).map_err(|e| wbad(e.to_string()))?;
        let wbytes = wfile.metadata().map_err(|e| wbad(e.to_string()))?.len();
        if wbytes > MAX_WEIGHTS_BYTES {
            return Err(wbad(format!(
                "{wbytes} bytes: larger than the limit MAX_WEIGHTS_BYTES = {MAX_WEIGHTS_BYTES} bytes"
            )));
        }
        drop(wfile);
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
        )
        .map_err(|e| match e {
            // The frame and the link lengths are checked finite when read: what is left to give
            // a non-finite estimate is the weights (finite but overflowing, say).
            ModelError::Numerical(msg) => PredictError::Weights {
                reason: format!(
                    "{}: the network gives no finite estimate of frame {} with these weights ({msg})",
                    wpath.display(),
                    q.frame
                ),
                path: wpath.clone(),
            },
            other => other.into(),
        })?;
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

    /// The constant-length net's link lengths: required of a constant-length kinematic unit
    /// (without them its estimate would silently use the regressed lengths), read by no other.
    fn const_lengths(&self) -> Result<Option<[f32; N_LINKS]>, PredictError> {
        let constant = matches!(
            self.cfg.head,
            Head::Kinematic {
                lengths: Lengths::Constant,
                ..
            }
        );
        if !constant {
            return Ok(None);
        }
        read_const_lengths(&self.dir.join(CONST_LENGTHS_FILE)).map(Some)
    }
}

/// Upper bound on a unit's `weights.npz`: the paper's network on its 64×27 mat holds about
/// 1.4 M parameters (5.6 MB); 256 MiB leaves room for a mat 40 times the paper's.
pub const MAX_WEIGHTS_BYTES: u64 = 256 << 20;

/// Upper bound on a unit's `const_lengths.json` (17 numbers, a few hundred bytes).
pub const MAX_CONST_LENGTHS_BYTES: u64 = 64 << 10;

/// The 17 link lengths of `path` (metres): a regular file of at most
/// [`MAX_CONST_LENGTHS_BYTES`] holding a JSON list of 17 finite positive numbers.
fn read_const_lengths(path: &Path) -> Result<[f32; N_LINKS], PredictError> {
    let bad = |reason: String| PredictError::ConstLengths {
        path: path.to_path_buf(),
        reason,
    };
    let txt =
        crate::core::fs::read_limited(path, MAX_CONST_LENGTHS_BYTES, "MAX_CONST_LENGTHS_BYTES")
            .map_err(|e| bad(e.to_string()))?;
    let v: Vec<f32> = serde_json::from_slice(&txt).map_err(|e| bad(e.to_string()))?;
    let arr: [f32; N_LINKS] = v
        .try_into()
        .map_err(|v: Vec<f32>| bad(format!("expected {N_LINKS} lengths, got {}", v.len())))?;
    if let Some(i) = arr.iter().position(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(bad(format!(
            "length {i} is {}: a link length must be a positive number of metres",
            arr[i]
        )));
    }
    Ok(arr)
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

    /// A unit folder with placeholder weights and a record whose `spec.model` is `model`.
    fn unit_with_model(dir: &Path, model: serde_json::Value) -> PathBuf {
        let unit = dir.join("unit");
        std::fs::create_dir_all(&unit).unwrap();
        std::fs::write(unit.join(WEIGHTS_FILE), b"").unwrap();
        let rec = serde_json::json!({
            "hash": "h", "spec_name": "s", "point": "", "fold_id": "p4", "model_kind": "direct",
            "profile": "quick", "description": "", "train_participants": [], "test_participants": [4],
            "n_train_frames": 0, "n_test_frames": 0, "epochs": 1, "seed": 7, "dataset_hash": "",
            "dataset_kind": "simulated", "dataset_source": "", "code_version": "",
            "spec": {"model": model}, "provenance": crate::results::Provenance::default(),
            "loss_curve": [], "info": {}, "showcase": []
        });
        std::fs::write(unit.join("fold-p4.json"), rec.to_string()).unwrap();
        unit
    }

    #[test]
    fn a_record_beyond_the_spec_bounds_is_bad_input_naming_the_key() {
        let d = tempfile::tempdir().unwrap();
        let unit = unit_with_model(d.path(), serde_json::json!({"kind": "direct"}));
        assert!(TrainedUnit::open(&unit, None).is_ok());
        for (model, key, why) in [
            (
                serde_json::json!({"kind": "direct", "mc_passes": 1_000_000_000u64}),
                "spec.model.mc_passes",
                "MAX_MC_PASSES",
            ),
            (
                serde_json::json!({"kind": "direct", "mc_passes": 0}),
                "spec.model.mc_passes",
                "≥ 1",
            ),
            (
                serde_json::json!({"kind": "direct", "mc_passes": -3}),
                "spec.model",
                "-3",
            ),
            (
                serde_json::json!({"kind": "kinematic", "dropout": 2.0}),
                "spec.model.dropout",
                "[0, 1)",
            ),
        ] {
            let unit = unit_with_model(d.path(), model);
            let e = TrainedUnit::open(&unit, None).err().expect("refused");
            assert!(e.is_input(), "{e}");
            let e = e.to_string();
            assert!(
                e.contains("fold-p4.json")
                    && e.contains(&format!("key `{key}`"))
                    && e.contains(why),
                "{key}: {e}"
            );
        }
    }

    #[test]
    fn const_lengths_must_be_a_small_regular_file_of_17_positive_lengths() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join(CONST_LENGTHS_FILE);
        let ok: Vec<f32> = (1..=N_LINKS).map(|i| i as f32 * 0.01).collect();
        std::fs::write(&f, serde_json::to_vec(&ok).unwrap()).unwrap();
        assert_eq!(read_const_lengths(&f).unwrap().to_vec(), ok);
        let fifo = d.path().join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
        let zero = d.path().join("zero");
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        let big = d.path().join("big");
        std::fs::write(&big, vec![b' '; MAX_CONST_LENGTHS_BYTES as usize + 1]).unwrap();
        let mut neg = ok.clone();
        neg[3] = -0.1;
        let neg_f = d.path().join("neg");
        std::fs::write(&neg_f, serde_json::to_vec(&neg).unwrap()).unwrap();
        let short = d.path().join("short");
        std::fs::write(&short, b"[0.1, 0.2]").unwrap();
        let missing = d.path().join("missing");
        for (p, why) in [
            (fifo.as_path(), "not a regular file"),
            (zero.as_path(), "not a regular file"),
            (big.as_path(), "MAX_CONST_LENGTHS_BYTES"),
            (neg_f.as_path(), "length 3 is -0.1"),
            (short.as_path(), "expected 17 lengths, got 2"),
            (missing.as_path(), "No such file"),
        ] {
            let e = read_const_lengths(p).unwrap_err();
            assert!(e.is_input());
            let e = e.to_string();
            assert!(
                e.contains(&p.display().to_string()) && e.contains(why),
                "{e}"
            );
        }
    }
}
