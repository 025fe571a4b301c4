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
    pub adam_reset_epoch: Option<usize>,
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
        if self.checkpoint_every == 0 {
            return Err(ParamError::new("checkpoint_every", "must be ≥ 1"));
        }
        Ok(())
    }
}
