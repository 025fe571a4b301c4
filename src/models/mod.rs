//! The models of the harness behind one trait, `PoseModel`: the runner hands each fold's frames
//! to `run_fold` and stores what comes back. Models never read or write result files themselves;
//! they may use `ModelContext::work_dir` for checkpoints and trained weights.
//!
//! Units: inputs in metres (markers) and sensor units (pressure); outputs in millimetres.

pub mod mean_pose;
pub mod knn;
pub mod ridge;
pub mod kernel_ridge;
pub mod convnet;
pub mod bench_baselines;

use crate::data::{Frames, MatGeometry};
use crate::features::augment::AugmentSpec;
use crate::spec::TrainSpec;
use ndarray::{Array2, Array3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[model]` of a spec: the kind and that kind's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModelSpec {
    /// The "no learning" floor: the training set's mean pose per posture.
    MeanPose(mean_pose::MeanPoseParams),
    Knn(knn::KnnParams),
    Ridge(ridge::RidgeParams),
    KernelRidge(kernel_ridge::KernelRidgeParams),
    Direct(convnet::DirectParams),
    Kinematic(convnet::KinematicParams),
}

impl ModelSpec {
    pub const KINDS: [&'static str; 6] = ["mean_pose", "knn", "ridge", "kernel_ridge", "direct", "kinematic"];
    pub fn kind(&self) -> &'static str {
        match self {
            Self::MeanPose(_) => "mean_pose",
            Self::Knn(_) => "knn",
            Self::Ridge(_) => "ridge",
            Self::KernelRidge(_) => "kernel_ridge",
            Self::Direct(_) => "direct",
            Self::Kinematic(_) => "kinematic",
        }
    }
    /// Check every value; the error names the key (relative to `[model]`) and the reason.
    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Self::MeanPose(p) => p.validate(),
            Self::Knn(p) => p.validate(),
            Self::Ridge(p) => p.validate(),
            Self::KernelRidge(p) => p.validate(),
            Self::Direct(p) => p.validate(),
            Self::Kinematic(p) => p.validate(),
        }
    }
    /// Build the model.
    pub fn build(&self) -> Box<dyn PoseModel> {
        match self {
            Self::MeanPose(p) => Box::new(mean_pose::MeanPose::new(p.clone())),
            Self::Knn(p) => Box::new(knn::Knn::new(p.clone())),
            Self::Ridge(p) => Box::new(ridge::Ridge::new(p.clone())),
            Self::KernelRidge(p) => Box::new(kernel_ridge::KernelRidge::new(p.clone())),
            Self::Direct(p) => Box::new(convnet::DirectNet::new(p.clone())),
            Self::Kinematic(p) => Box::new(convnet::KinematicNet::new(p.clone())),
        }
    }
}

/// A bad parameter value: `key` is relative to the table it lives in (e.g. `k`, `pretrain.epochs`).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    pub key: String,
    pub reason: String,
}
impl ParamError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { key: key.into(), reason: reason.into() }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{0}")]
    Data(String),
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    #[error("interrupted")]
    Interrupted,
    #[error("{0}")]
    Other(String),
}

/// Progress of a long unit: the runner draws it as a bar on a terminal or as log lines.
pub trait Progress: Sync {
    /// Start a phase ("fit", "epoch 3/10", "predict") of `len` steps.
    fn phase(&self, name: &str, len: u64);
    fn inc(&self, n: u64);
    /// Has the user asked to stop (SIGINT)? Long loops check this between steps and return
    /// `ModelError::Interrupted` after saving a checkpoint.
    fn cancelled(&self) -> bool {
        false
    }
}

/// A `Progress` that shows nothing (tests, library use).
pub struct NoProgress;
impl Progress for NoProgress {
    fn phase(&self, _: &str, _: u64) {}
    fn inc(&self, _: u64) {}
}

/// Everything a model gets besides the frames.
pub struct ModelContext<'a> {
    /// The spec's seed; split it with `crate::seed::rng(seed, "init" | "augment" | "mc" | …)`.
    pub seed: u64,
    pub mat: &'a MatGeometry,
    pub augment: &'a AugmentSpec,
    pub train: &'a TrainSpec,
    /// A folder that belongs to this unit alone and survives an interruption (checkpoints,
    /// trained weights). Files written here end up in the unit's result folder.
    pub work_dir: &'a Path,
    /// Threads this unit may use (the runner divides the cores between parallel units).
    pub threads: usize,
    pub progress: &'a dyn Progress,
    /// The output folder of this model's stage (`PoseModel::stage`), once it has run.
    pub stage_dir: Option<&'a Path>,
    /// Test-frame indices for which the model should keep its MC samples (for the figures).
    pub showcase: &'a [usize],
}

/// The frames of one fold.
pub struct FoldInput<'a> {
    pub train: &'a Frames,
    pub test: &'a Frames,
}

/// A stage that must run once before the folds and is cached like a unit (the kinematic
/// networks' pre-training on the design participants).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageSpec {
    /// Short name used in the cache path, e.g. "pretrain".
    pub name: String,
    /// Everything that decides the stage's result, for its hash.
    pub identity: serde_json::Value,
}

/// Per-epoch training record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    pub epoch: usize,
    /// Mean training loss over the epoch (the loss's own units; metres for the ConvNets).
    pub train_loss: f64,
    pub seconds: f64,
}

/// MC-dropout samples of one test frame, for the uncertainty figure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct McSamples {
    /// Index into the fold's test frames.
    pub test_index: usize,
    /// Names of the joints in `samples_mm` (the 10 markers, then unlabelled ones if any).
    pub joint_names: Vec<String>,
    /// V × J × 3, millimetres.
    pub samples_mm: Vec<Vec<[f32; 3]>>,
}

/// What a model returns for one fold.
#[derive(Clone, Debug, Default)]
pub struct FoldOutput {
    /// N×10×3 predicted markers (MC mean for the ConvNets), millimetres.
    pub pred_mm: Array3<f32>,
    /// N×10 MC-dropout uncertainty (norm of the per-axis std), millimetres; None for baselines.
    pub std_mm: Option<Array2<f32>>,
    /// Unlabelled joints estimated by a kinematic model: names and N×K×3 millimetres.
    pub extra_joints: Option<(Vec<String>, Array3<f32>)>,
    pub mc_samples: Vec<McSamples>,
    pub loss_curve: Vec<LossPoint>,
    /// Anything else worth recording (fit times, solver info, parameter counts).
    pub info: serde_json::Map<String, serde_json::Value>,
}

pub trait PoseModel: Send + Sync {
    /// The stage this model needs before its folds, if any.
    fn stage(&self, _ctx_train: &TrainSpec) -> Option<StageSpec> {
        None
    }
    /// Run the stage on `frames` (the design participants), writing its output to `ctx.work_dir`.
    fn run_stage(&self, _frames: &Frames, _ctx: &ModelContext) -> Result<serde_json::Map<String, serde_json::Value>, ModelError> {
        Err(ModelError::Other("this model has no stage".into()))
    }
    /// Fit on `fold.train` and predict `fold.test`.
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError>;
}
