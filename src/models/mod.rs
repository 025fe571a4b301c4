//! The models of the harness behind one trait, `PoseModel`: the runner hands each fold's frames
//! to `run_fold` and stores what comes back. Models never read or write result files themselves;
//! they may use `ModelContext::work_dir` for checkpoints and trained weights.
//!
//! Units: inputs in metres (markers) and sensor units (pressure); outputs in millimetres.

pub mod baseline;
pub mod convnet;
pub mod external;
pub mod kernel_ridge;
pub mod knn;
pub mod mean_pose;
pub mod ridge;
pub mod train_spec;

use crate::data::{Frames, MatGeometry};
use crate::features::augment::AugmentSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
pub use train_spec::{Backend, DecayFor, LrSchedule, TrainSpec};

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
    /// Predictions made outside the harness, read from files.
    Predictions(external::PredictionsParams),
    /// An outside program run on each fold's frames.
    Command(external::CommandParams),
}

impl ModelSpec {
    pub const KINDS: [&'static str; 8] = [
        "mean_pose",
        "knn",
        "ridge",
        "kernel_ridge",
        "direct",
        "kinematic",
        "predictions",
        "command",
    ];
    pub fn kind(&self) -> &'static str {
        match self {
            Self::MeanPose(_) => "mean_pose",
            Self::Knn(_) => "knn",
            Self::Ridge(_) => "ridge",
            Self::KernelRidge(_) => "kernel_ridge",
            Self::Direct(_) => "direct",
            Self::Kinematic(_) => "kinematic",
            Self::Predictions(_) => "predictions",
            Self::Command(_) => "command",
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
            Self::Predictions(p) => p.validate(),
            Self::Command(p) => p.validate(),
        }
    }
    /// Hash the files the model names into its `sha256` list (the unit hash then covers their
    /// content); a pinned hash that does not match, or a file that cannot be read, is an error
    /// keyed relative to `[model]`.
    pub fn resolve_files(&mut self) -> Result<(), ParamError> {
        match self {
            Self::Predictions(p) => {
                external::resolve_hashes(&p.files, &mut p.sha256, "files", "sha256")
            }
            Self::Command(p) => {
                external::resolve_hashes(&p.files, &mut p.sha256, "files", "sha256")
            }
            _ => Ok(()),
        }
    }
    /// Build the model.
    pub fn build(&self) -> Box<dyn PoseModel> {
        match self {
            Self::MeanPose(p) => Box::new(mean_pose::MeanPose::new(p.clone())),
            Self::Knn(p) => Box::new(baseline::HogBaseline(knn::Knn { params: p.clone() })),
            Self::Ridge(p) => Box::new(baseline::HogBaseline(ridge::Ridge { params: p.clone() })),
            Self::KernelRidge(p) => Box::new(baseline::HogBaseline(kernel_ridge::KernelRidge {
                params: p.clone(),
            })),
            Self::Direct(p) => Box::new(convnet::DirectNet::new(p.clone())),
            Self::Kinematic(p) => Box::new(convnet::KinematicNet::new(p.clone())),
            Self::Predictions(p) => Box::new(external::FromPredictions { params: p.clone() }),
            Self::Command(p) => Box::new(external::CommandModel { params: p.clone() }),
        }
    }
}

pub use crate::core::ParamError;
pub use crate::core::{NoProgress, Progress};

/// Why a model could not finish a fold or a stage.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The fold's frames cannot be used as given (none, too few, wrong sizes): bad input.
    #[error("{0}")]
    Data(String),
    /// A solver or a network produced no usable numbers.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A checkpoint or weights file could not be read or written.
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    /// A checkpoint or weights file could not be encoded.
    #[error("encoding {what}: {source}")]
    Encode {
        what: &'static str,
        source: serde_json::Error,
    },
    /// The spec asks for a burn backend this binary was built without: bad input.
    #[error("backend {backend} is not compiled in (build with `--features {backend}`)")]
    Backend { backend: String },
    /// A nearest-neighbour index failed.
    #[error("nearest-neighbour search: {0}")]
    Search(String),
    /// The model needs its stage's output and the stage has not run.
    #[error("{0}")]
    NoStage(&'static str),
    /// An outside program (`kind = "command"`) failed, hung or answered with a bad file.
    #[error("outside command: {0}")]
    Command(String),
    /// The user stopped the run (after a checkpoint).
    #[error("interrupted")]
    Interrupted,
}

impl ModelError {
    /// Bad input (the spec or the data) rather than a failure while running.
    pub fn is_input(&self) -> bool {
        matches!(self, Self::Data(_) | Self::Backend { .. })
    }
}

/// Everything a model gets besides the frames.
pub struct ModelContext<'a> {
    /// The spec's seed; split it with `crate::core::seed::rng(seed, "init" | "augment" | "mc" | …)`.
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
    /// A folder shared by every unit that differs from this one only in evaluation-only keys
    /// ([`PoseModel::evaluation_only_keys`]): trained weights found there are used instead of
    /// training again, and weights trained here are left there for the others. The runner holds
    /// its lock while the unit runs. None: train in `work_dir` alone.
    pub trained_dir: Option<&'a Path>,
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

pub use crate::results::{FoldOutput, LossPoint, McSamples};

pub trait PoseModel: Send + Sync {
    /// The stage this model needs before its folds, if any.
    fn stage(&self, _ctx_train: &TrainSpec) -> Option<StageSpec> {
        None
    }
    /// Run the stage on `frames` (the design participants), writing its output to `ctx.work_dir`.
    fn run_stage(
        &self,
        _frames: &Frames,
        _ctx: &ModelContext,
    ) -> Result<serde_json::Map<String, serde_json::Value>, ModelError> {
        Err(ModelError::NoStage("this model has no stage"))
    }
    /// Fit on `fold.train` and predict `fold.test`.
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError>;
    /// Keys of `[model]` that change only how a trained model is evaluated, never what it
    /// learns (the ConvNets' `mc_passes`): units that differ only in them train once and share
    /// the weights through [`ModelContext::trained_dir`].
    fn evaluation_only_keys(&self) -> &'static [&'static str] {
        &[]
    }
}
