//! `[train]` of a spec: the ConvNets' optimiser schedule and backend (docs/original-code.md §4.4).

use crate::core::ParamError;
use serde::{Deserialize, Serialize};

/// burn backend for the ConvNets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// burn's pure-Rust CPU backend (default; no system library).
    #[default]
    Flex,
    /// NVIDIA GPUs (cargo feature `cuda`).
    Cuda,
    /// Vulkan/Metal/DX12 GPUs (cargo feature `wgpu`).
    Wgpu,
}

/// What loss `train.weight_decay` is stated for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecayFor {
    PaperLoss,
    CodeLoss,
}

/// `[train]` of a spec (docs/original-code.md §4.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSpec {
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub backend: Backend,
    /// Reset Adam's moments before this epoch (the code's second Adam instance: 7); none by default.
    #[serde(deserialize_with = "crate::core::params::none_or")]
    pub adam_reset_epoch: Option<usize>,
    /// The code's 200 + 100 epoch schedule of the kinematic nets (docs/original-code.md §4.4):
    /// training is restarted from its own weights before this epoch (201 for the code's), with a
    /// fresh Adam whose `adam_reset_epoch` reset repeats at the same distance from it. None (the
    /// paper: one uninterrupted schedule) by default.
    #[serde(
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::core::params::none_or"
    )]
    pub restart_epoch: Option<usize>,
    /// Which loss `weight_decay` is meant for. `"paper_loss"` (default): as given. `"code_loss"`:
    /// the decay is scaled by the paper loss's ratio to the code's (10 for Eq. (1), 27·α for
    /// Eq. (2); 13.5 at α = 0.5), so that the paper's loss trains with the code's effective L2
    /// regularisation (docs/original-code.md §4.3). No effect with `model.loss = "code"`.
    #[serde(
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::core::params::none_or"
    )]
    pub weight_decay_for: Option<DecayFor>,
    /// Save a resumable checkpoint every this many epochs.
    pub checkpoint_every: usize,
}

impl Default for TrainSpec {
    fn default() -> Self {
        Self {
            epochs: 300,
            batch: 128,
            lr: 2e-5,
            weight_decay: 5e-4,
            backend: Backend::Flex,
            adam_reset_epoch: None,
            restart_epoch: None,
            weight_decay_for: None,
            checkpoint_every: 1,
        }
    }
}

impl TrainSpec {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.epochs == 0 {
            return Err(ParamError::new("epochs", "must be ≥ 1"));
        }
        if self.batch == 0 {
            return Err(ParamError::new("batch", "must be ≥ 1"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(ParamError::new("lr", "must be positive"));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(ParamError::new("weight_decay", "must be ≥ 0"));
        }
        if self.restart_epoch.is_some_and(|r| r < 2 || r > self.epochs) {
            return Err(ParamError::new(
                "restart_epoch",
                format!(
                    "must be between 2 and `epochs` ({}): the epoch before which training restarts",
                    self.epochs
                ),
            ));
        }
        if self.adam_reset_epoch == Some(0) {
            return Err(ParamError::new(
                "adam_reset_epoch",
                "must be ≥ 1 (epochs count from 1)",
            ));
        }
        if self.checkpoint_every == 0 {
            return Err(ParamError::new("checkpoint_every", "must be ≥ 1"));
        }
        Ok(())
    }
}
