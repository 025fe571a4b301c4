//! The paper's ConvNets (paper §IV-B/C, docs/original-code.md §4–§5): the Direct ConvNet (30
//! outputs plus the fixed per-joint offset, §4.2) and the Kinematic ConvNet (40 outputs through
//! the forward kinematics of §5, with constant or regressed link lengths, §4.3), trained with
//! Adam + L2 weight decay (§4.4), estimated with Monte Carlo dropout (§4.5).
//!
//! - [`config`]: [`NetConfig`] (head, dropout, passes, channels), the backend's device.
//! - [`net`]: the trunk of §4.1 as functional burn ops (the GPU backends); weights as `.npz`.
//! - [`trunk`], [`kernels`]: the same trunk on the CPU in the project's own kernels (im2col +
//!   GEMM convolutions, fused ReLU + dropout, max-pool), forward and backward (the flex backend).
//! - [`head`]: the direct and kinematic heads on the trunk's outputs and the batch loss.
//! - [`kinematics`]: angle decoding and clamps (§5.2), links (§5.3), FK (§5.4), link GT (§5.5).
//! - [`loss`]: the paper's Eq. (2) (α, β) and the original code's 27-term mean (torso weight).
//! - [`batching`]: the prepared training set, augmented batches (§3.2), host → tensor.
//! - [`optimiser`]: Adam with L2 weight decay in PyTorch 0.3's semantics (§4.4).
//! - [`checkpoint`]: checkpoints for resume and the finished-training marker.
//! - [`train`]: the training loop, the pretrain stage and a fold.
//! - [`mc`]: MC-dropout estimation with the deterministic prefix computed once per image.
//! - [`predict`]: one frame's estimate from a trained unit's folder (`bedpose predict`).
//!
//! Determinism: initialisation, shuffling and augmentation are drawn on the host from
//! `crate::core::seed` streams, and each step's dropout masks are a hash of a key drawn from such
//! a stream ([`kernels::Dropout`]); flex gives bit-identical predictions for 1 and 2 threads and
//! after an interrupted-and-resumed training (tests in [`train`] and [`trunk`]).
//!
//! Units: inputs as `features::preprocess::network_input`; network outputs and losses in metres;
//! everything returned to the runner in millimetres.

pub mod batching;
pub mod checkpoint;
pub mod config;
pub mod head;
pub mod kernels;
pub mod kinematics;
pub mod loss;
pub mod mc;
pub mod net;
pub mod optimiser;
pub mod parity;
pub mod predict;
pub mod train;
pub mod trunk;

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel, StageSpec};
use crate::models::TrainSpec;
pub use batching::{make_batch, t2, t3, t4, TrainSet};
pub use config::{device_for, select_channels, Head, KinWeightsSer, NetConfig};
pub use head::{apply_head, batch_loss, HeadOut};
pub use kinematics::RightWrist;
pub use optimiser::Adam;
pub use predict::{predict_frame, FramePrediction, FrameQuery, PredictError, TrainedUnit};
use serde::{Deserialize, Serialize};

/// Input channels of the network (§3.1): the ablation can drop the Sobel and height channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Channels {
    /// Pressure, Sobel magnitude, bed height (the paper's 3 channels).
    #[default]
    All,
    /// Pressure only.
    Pressure,
    /// Pressure and Sobel.
    PressureSobel,
    /// Pressure and bed height.
    PressureHeight,
}
impl Channels {
    /// Indices into the 3-channel stack.
    pub fn indices(self) -> Vec<usize> {
        match self {
            Channels::All => vec![0, 1, 2],
            Channels::Pressure => vec![0],
            Channels::PressureSobel => vec![0, 1],
            Channels::PressureHeight => vec![0, 2],
        }
    }
}

/// The kinematic loss: the paper's Eq. (2) or the released code's 27-term mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    /// Paper: direct Σ_j‖·‖ (Eq. 1); kinematic ‖s₁ − ŝ₁‖ + α Σ_{j≥2}‖·‖ + β Σ|ℓ − ℓ̂| (Eq. 2); batch mean.
    #[default]
    Paper,
    /// Code: direct mean over the N×10 joint errors; kinematic (w_T e_T + Σ₉ e_j + Σ₁₇|Δℓ|)/27, batch mean.
    Code,
}

/// How the kinematic FK gets its link lengths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Lengths {
    /// Network outputs plus the §5.3 offsets ("regr. len.").
    #[default]
    Regressed,
    /// The fold's training-set mean of the §5.5 ground truth ("const. len.").
    Constant,
}

fn check_unit(key: &str, v: f64) -> Result<(), ParamError> {
    if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
        return Err(ParamError::new(key, "must be in [0, 1]"));
    }
    Ok(())
}
fn check_dropout(v: f64) -> Result<(), ParamError> {
    if !(v.is_finite() && (0.0..1.0).contains(&v)) {
        return Err(ParamError::new("dropout", "must be in [0, 1)"));
    }
    Ok(())
}
/// Upper bound on `mc_passes` (V, the MC-dropout passes per test image; the paper's 25): every
/// pass runs the network's head once per image and is stored; 1000 is 40 times the paper's.
pub const MAX_MC_PASSES: usize = 1000;
/// Upper bound on `pretrain.epochs` (the paper pre-trains for 10): 10⁵ is generous, a typo such
/// as 10¹² fails at load time instead of running for ever.
pub const MAX_PRETRAIN_EPOCHS: usize = 100_000;
/// Upper bound on `pretrain.stride` (keep every n-th design frame; 1 by default). A stride past
/// the design set's frame count keeps one frame; 10⁶ is more than any study's frames.
pub const MAX_PRETRAIN_STRIDE: usize = 1_000_000;

fn check_mc(v: usize) -> Result<(), ParamError> {
    if v == 0 {
        return Err(ParamError::new("mc_passes", "must be ≥ 1"));
    }
    if v > MAX_MC_PASSES {
        return Err(ParamError::new(
            "mc_passes",
            format!("{v} is more than allowed (at most {MAX_MC_PASSES}, `MAX_MC_PASSES`)"),
        ));
    }
    Ok(())
}

/// `[model] kind = "direct"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DirectParams {
    pub loss: LossKind,
    /// Drop probability after every conv (§4.1).
    pub dropout: f64,
    /// V, the MC-dropout passes at test time (§4.5).
    pub mc_passes: usize,
    pub channels: Channels,
}
impl Default for DirectParams {
    fn default() -> Self {
        Self {
            loss: LossKind::Paper,
            dropout: 0.1,
            mc_passes: 25,
            channels: Channels::All,
        }
    }
}
impl DirectParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        check_dropout(self.dropout)?;
        check_mc(self.mc_passes)
    }
}

/// `[model.pretrain]`: the paper's pre-training of the kinematic networks (§IV-C; §4.6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainParams {
    pub enabled: bool,
    pub epochs: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub alpha: f64,
    pub beta: f64,
    /// Keep every n-th main-set frame of the design participants (the stage gets all of them:
    /// `[data] train_stride` applies to the folds only).
    pub stride: usize,
}
impl Default for PretrainParams {
    fn default() -> Self {
        Self {
            enabled: true,
            epochs: 10,
            lr: 2e-5,
            weight_decay: 5e-4,
            alpha: 0.5,
            beta: 0.5,
            stride: 1,
        }
    }
}

/// `[model] kind = "kinematic"`.
/// The released code's loss truncation (its "anglesCL" network, docs/original-code.md §4.3): from
/// epoch `from_epoch` (1-based) on, only the first `rows` samples of each batch enter the loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruncatedLoss {
    pub from_epoch: usize,
    pub rows: usize,
}

impl TruncatedLoss {
    /// How many rows of a batch of `n` enter the loss in epoch `epoch` (1-based).
    pub fn rows_at(self, epoch: usize, n: usize) -> usize {
        if epoch >= self.from_epoch {
            self.rows.min(n)
        } else {
            n
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicParams {
    pub lengths: Lengths,
    pub loss: LossKind,
    /// Eq. (2) weight of the non-root joints.
    pub alpha: f64,
    /// Eq. (2) weight of the link lengths; default 0 for constant lengths, 0.5 for regressed.
    pub beta: Option<f64>,
    /// The code loss's torso weight w_T (2 in `503b844d5`, the final runs used 4 for 300 calls).
    pub torso_weight: f64,
    pub right_wrist: RightWrist,
    pub dropout: f64,
    pub mc_passes: usize,
    pub channels: Channels,
    pub pretrain: PretrainParams,
    /// The code's truncated loss; none (the paper: the whole batch) by default.
    #[serde(
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::core::params::none_or"
    )]
    pub truncated_loss: Option<TruncatedLoss>,
}
impl Default for KinematicParams {
    fn default() -> Self {
        Self {
            lengths: Lengths::Regressed,
            loss: LossKind::Paper,
            alpha: 0.5,
            beta: None,
            torso_weight: 2.0,
            right_wrist: RightWrist::Intended,
            dropout: 0.1,
            mc_passes: 25,
            channels: Channels::All,
            pretrain: PretrainParams::default(),
            truncated_loss: None,
        }
    }
}
impl KinematicParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        check_unit("alpha", self.alpha)?;
        if let Some(b) = self.beta {
            check_unit("beta", b)?;
        }
        if !(self.torso_weight.is_finite() && self.torso_weight >= 0.0) {
            return Err(ParamError::new("torso_weight", "must be ≥ 0"));
        }
        check_dropout(self.dropout)?;
        check_mc(self.mc_passes)?;
        if let Some(t) = self.truncated_loss {
            if t.from_epoch == 0 {
                return Err(ParamError::new(
                    "truncated_loss.from_epoch",
                    "must be ≥ 1 (epochs count from 1)",
                ));
            }
            if t.rows == 0 {
                return Err(ParamError::new("truncated_loss.rows", "must be ≥ 1"));
            }
        }
        let p = &self.pretrain;
        if p.epochs == 0 {
            return Err(ParamError::new("pretrain.epochs", "must be ≥ 1"));
        }
        if p.epochs > MAX_PRETRAIN_EPOCHS {
            return Err(ParamError::new(
                "pretrain.epochs",
                format!(
                    "{} is more than allowed (at most {MAX_PRETRAIN_EPOCHS}, `MAX_PRETRAIN_EPOCHS`)",
                    p.epochs
                ),
            ));
        }
        if !(p.lr.is_finite() && p.lr > 0.0) {
            return Err(ParamError::new("pretrain.lr", "must be positive"));
        }
        if !(p.weight_decay.is_finite() && p.weight_decay >= 0.0) {
            return Err(ParamError::new("pretrain.weight_decay", "must be ≥ 0"));
        }
        check_unit("pretrain.alpha", p.alpha)?;
        check_unit("pretrain.beta", p.beta)?;
        if p.stride == 0 {
            return Err(ParamError::new("pretrain.stride", "must be ≥ 1"));
        }
        if p.stride > MAX_PRETRAIN_STRIDE {
            return Err(ParamError::new(
                "pretrain.stride",
                format!(
                    "{} is more than allowed (at most {MAX_PRETRAIN_STRIDE}, `MAX_PRETRAIN_STRIDE`)",
                    p.stride
                ),
            ));
        }
        Ok(())
    }
    /// β as used: the given value, else 0 for constant lengths and 0.5 for regressed (§IV-C).
    pub fn beta(&self) -> f64 {
        self.beta.unwrap_or(match self.lengths {
            Lengths::Constant => 0.0,
            Lengths::Regressed => 0.5,
        })
    }
}

/// File name of the pretrained weights in the stage folder.
pub const PRETRAINED_FILE: &str = "pretrained.npz";
/// File name of the trained weights in the unit's work folder.
pub const WEIGHTS_FILE: &str = "weights.npz";
/// File name of the constant-length net's link lengths (JSON, 17 numbers in metres) in the
/// unit's work folder.
pub const CONST_LENGTHS_FILE: &str = "const_lengths.json";

pub struct DirectNet {
    pub params: DirectParams,
}
impl DirectNet {
    pub fn new(params: DirectParams) -> Self {
        Self { params }
    }
}
impl PoseModel for DirectNet {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let cfg = NetConfig::direct(&self.params);
        train::run_fold(&cfg, fold, ctx)
    }
    fn evaluation_only_keys(&self) -> &'static [&'static str] {
        EVALUATION_ONLY_KEYS
    }
}

/// `mc_passes` (V) only sets how many dropout masks the test frames see.
pub(super) const EVALUATION_ONLY_KEYS: &[&str] = &["mc_passes"];

pub struct KinematicNet {
    pub params: KinematicParams,
}
impl KinematicNet {
    pub fn new(params: KinematicParams) -> Self {
        Self { params }
    }
}
impl PoseModel for KinematicNet {
    fn stage(&self, train_spec: &TrainSpec) -> Option<StageSpec> {
        if !self.params.pretrain.enabled {
            return None;
        }
        let p = &self.params;
        let identity = serde_json::json!({
            "what": "kinematic pretrain",
            "version": 1,
            "pretrain": p.pretrain,
            "loss": p.loss,
            "torso_weight": p.torso_weight,
            "right_wrist": p.right_wrist,
            "dropout": p.dropout,
            "channels": p.channels,
            "batch": train_spec.batch,
            "backend": train_spec.backend,
        });
        Some(StageSpec {
            name: "pretrain".into(),
            identity,
        })
    }
    fn run_stage(
        &self,
        frames: &crate::data::Frames,
        ctx: &ModelContext,
    ) -> Result<serde_json::Map<String, serde_json::Value>, ModelError> {
        let cfg = NetConfig::pretrain(&self.params);
        train::run_pretrain(&cfg, &self.params.pretrain, frames, ctx)
    }
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let cfg = NetConfig::kinematic(&self.params);
        train::run_fold(&cfg, fold, ctx)
    }
    fn evaluation_only_keys(&self) -> &'static [&'static str] {
        EVALUATION_ONLY_KEYS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_validate_and_reject() {
        assert!(DirectParams::default().validate().is_ok());
        assert!(KinematicParams::default().validate().is_ok());
        let e = DirectParams {
            dropout: 1.0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "dropout");
        let e = KinematicParams {
            beta: Some(2.0),
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "beta");
        let mut k = KinematicParams::default();
        k.pretrain.epochs = 0;
        assert_eq!(k.validate().unwrap_err().key, "pretrain.epochs");
        assert_eq!(
            KinematicParams {
                mc_passes: 0,
                ..Default::default()
            }
            .validate()
            .unwrap_err()
            .key,
            "mc_passes"
        );
        assert_eq!(KinematicParams::default().beta(), 0.5);
        assert_eq!(
            KinematicParams {
                lengths: Lengths::Constant,
                ..Default::default()
            }
            .beta(),
            0.0
        );
        let t: Result<KinematicParams, _> = toml::from_str("lenghts = \"constant\"");
        assert!(t.is_err());
        let t: KinematicParams = toml::from_str(
            "lengths = \"constant\"\nright_wrist = \"original\"\n[pretrain]\nepochs = 2",
        )
        .unwrap();
        assert_eq!(t.lengths, Lengths::Constant);
        assert_eq!(t.right_wrist, RightWrist::Original);
        assert_eq!(t.pretrain.epochs, 2);
    }
}
