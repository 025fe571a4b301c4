//! What a ConvNet is and how it is trained, as one serialisable value ([`NetConfig`]): the head
//! (direct, or kinematic with constant or regressed lengths; docs/original-code.md §4.2–4.3),
//! dropout, MC passes, input channels; plus the burn device of a backend and the channel
//! selection of the network input (§3.1).

use super::kinematics::{RightWrist, N_KIN_OUT};
use super::loss::KinWeights;
use super::{Channels, DirectParams, KinematicParams, Lengths, LossKind};
use crate::models::ModelError;
use burn_tensor::Device;
use ndarray::{Array4, Axis};
use serde::Serialize;

/// What head the net has and how it is trained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Head {
    Direct {
        loss: LossKind,
    },
    Kinematic {
        lengths: Lengths,
        weights: KinWeightsSer,
        wrist: RightWrist,
    },
}

/// `KinWeights` in a serialisable form.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct KinWeightsSer {
    pub kind: LossKind,
    pub alpha: f64,
    pub beta: f64,
    pub torso_weight: f64,
}
impl From<KinWeightsSer> for KinWeights {
    fn from(w: KinWeightsSer) -> Self {
        KinWeights {
            kind: w.kind,
            alpha: w.alpha,
            beta: w.beta,
            torso_weight: w.torso_weight,
        }
    }
}

/// Everything about the network that training and estimation need.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NetConfig {
    pub head: Head,
    pub dropout: f64,
    pub mc_passes: usize,
    pub channels: Channels,
    /// The code's truncated loss (only the first rows of each batch from some epoch on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncated_loss: Option<super::TruncatedLoss>,
    /// Use the pretrain stage's weights as the initialisation.
    pub from_pretrain: bool,
}

impl NetConfig {
    pub fn direct(p: &DirectParams) -> Self {
        Self {
            head: Head::Direct { loss: p.loss },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            truncated_loss: None,
            from_pretrain: false,
        }
    }
    pub fn kinematic(p: &KinematicParams) -> Self {
        let weights = KinWeightsSer {
            kind: p.loss,
            alpha: p.alpha,
            beta: p.beta(),
            torso_weight: p.torso_weight,
        };
        Self {
            head: Head::Kinematic {
                lengths: p.lengths,
                weights,
                wrist: p.right_wrist,
            },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            truncated_loss: p.truncated_loss,
            from_pretrain: p.pretrain.enabled,
        }
    }
    /// The pre-training network: regressed lengths, the pretrain α and β.
    pub fn pretrain(p: &KinematicParams) -> Self {
        let weights = KinWeightsSer {
            kind: p.loss,
            alpha: p.pretrain.alpha,
            beta: p.pretrain.beta,
            torso_weight: p.torso_weight,
        };
        Self {
            head: Head::Kinematic {
                lengths: Lengths::Regressed,
                weights,
                wrist: p.right_wrist,
            },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            truncated_loss: None,
            from_pretrain: false,
        }
    }
    pub fn n_out(&self) -> usize {
        match self.head {
            Head::Direct { .. } => 30,
            Head::Kinematic { .. } => N_KIN_OUT,
        }
    }
    pub fn in_ch(&self) -> usize {
        self.channels.indices().len()
    }
    pub fn is_kinematic(&self) -> bool {
        matches!(self.head, Head::Kinematic { .. })
    }
}

/// Where the trunk (conv1 … conv4) runs: the project's CPU kernels ([`super::trunk`]) or burn's
/// ops on the backend's device ([`super::net`]). The linear layer, heads and losses are burn code
/// either way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrunkEngine {
    /// The CPU kernels, with burn's flex backend for the rest (the `flex` backend).
    Cpu,
    /// burn's own ops throughout (the GPU backends; also reachable on flex, for comparison).
    Burn,
}

impl TrunkEngine {
    pub fn for_backend(b: crate::models::Backend) -> Self {
        match b {
            crate::models::Backend::Flex => TrunkEngine::Cpu,
            _ => TrunkEngine::Burn,
        }
    }
}

/// The device of a backend.
pub fn device_for(b: crate::models::Backend) -> Result<Device, ModelError> {
    match b {
        crate::models::Backend::Flex => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        crate::models::Backend::Cuda => Ok(Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        crate::models::Backend::Wgpu => Ok(Device::wgpu(burn_tensor::DeviceKind::DefaultDevice)),
        #[allow(unreachable_patterns)]
        other => Err(ModelError::Backend {
            backend: format!("{other:?}").to_lowercase(),
        }),
    }
}

/// Select channels of an (N, 3, H, W) stack.
pub fn select_channels(x: &Array4<f32>, ch: Channels) -> Array4<f32> {
    let idx = ch.indices();
    if idx.len() == x.shape()[1] {
        return x.clone();
    }
    x.select(Axis(1), &idx)
}
