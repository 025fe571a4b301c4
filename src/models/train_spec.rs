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

/// `train.lr_schedule`: how the learning rate changes over the epochs, `lr` being its peak. The
/// paper trains at one constant rate (§IV-C); a decaying schedule lets a short budget end
/// converged instead of oscillating at the constant rate's noise floor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// `lr` throughout (the paper's).
    #[default]
    Constant,
    /// Epoch e ≤ `warmup_epochs` trains at `lr`·e/(warmup_epochs + 1); then a half cosine from
    /// `lr` (the first epoch after the warm-up) to `min_lr_frac`·`lr` (the last epoch).
    Cosine {
        #[serde(default)]
        warmup_epochs: usize,
        #[serde(default)]
        min_lr_frac: f64,
    },
    /// `lr`·`factor`^⌊(e − 1)/`every`⌋: the rate drops by `factor` every `every` epochs.
    Step { every: usize, factor: f64 },
}

impl LrSchedule {
    pub fn is_constant(&self) -> bool {
        *self == Self::Constant
    }
    /// The factor on `lr` in epoch `e` (1-based) of `epochs`; exactly 1 for `Constant`.
    pub fn factor(&self, e: usize, epochs: usize) -> f64 {
        match *self {
            Self::Constant => 1.0,
            Self::Cosine {
                warmup_epochs: w,
                min_lr_frac: m,
            } => {
                if e <= w {
                    return e as f64 / (w + 1) as f64;
                }
                let n = epochs.saturating_sub(w);
                let t = if n > 1 {
                    (e - w - 1) as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                m + (1.0 - m) * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos())
            }
            Self::Step { every, factor } => factor.powi(((e.max(1) - 1) / every.max(1)) as i32),
        }
    }
    fn validate(&self, epochs: usize) -> Result<(), ParamError> {
        match *self {
            Self::Constant => Ok(()),
            Self::Cosine {
                warmup_epochs,
                min_lr_frac,
            } => {
                if warmup_epochs >= epochs {
                    return Err(ParamError::new(
                        "lr_schedule.warmup_epochs",
                        format!("must be less than `epochs` ({epochs})"),
                    ));
                }
                if !(0.0..=1.0).contains(&min_lr_frac) {
                    return Err(ParamError::new(
                        "lr_schedule.min_lr_frac",
                        "must be in [0, 1] (a share of `lr`)",
                    ));
                }
                Ok(())
            }
            Self::Step { every, factor } => {
                if every == 0 {
                    return Err(ParamError::new("lr_schedule.every", "must be ≥ 1"));
                }
                if !(factor > 0.0 && factor <= 1.0) {
                    return Err(ParamError::new(
                        "lr_schedule.factor",
                        "must be in (0, 1] (the rate only drops)",
                    ));
                }
                Ok(())
            }
        }
    }
}

/// Upper bound on `train.epoch_subsets`: a k past the frames of a participant leaves epochs
/// without that participant's frames; 1000 is far past any useful cut.
pub const MAX_EPOCH_SUBSETS: usize = 1000;

fn is_one(v: &usize) -> bool {
    *v == 1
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
    /// How the learning rate changes over the epochs ([`LrSchedule`]); constant by default (and
    /// then not serialised, so that the hashes of existing units do not change).
    #[serde(skip_serializing_if = "LrSchedule::is_constant")]
    pub lr_schedule: LrSchedule,
    /// k: each epoch trains on a different 1/k of every training participant's frames, so that
    /// k consecutive epochs see every frame once (`convnet::batching::epoch_frames`): the work
    /// of an epoch is cut, not the data. 1 (every frame every epoch, the paper's) by default.
    #[serde(skip_serializing_if = "is_one")]
    pub epoch_subsets: usize,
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
            lr_schedule: LrSchedule::Constant,
            epoch_subsets: 1,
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
        if self.epoch_subsets == 0 || self.epoch_subsets > MAX_EPOCH_SUBSETS {
            return Err(ParamError::new(
                "epoch_subsets",
                format!("must be between 1 and {MAX_EPOCH_SUBSETS} (`MAX_EPOCH_SUBSETS`)"),
            ));
        }
        self.lr_schedule.validate(self.epochs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_have_their_documented_shape() {
        assert_eq!(LrSchedule::Constant.factor(7, 12), 1.0);
        let c = LrSchedule::Cosine {
            warmup_epochs: 1,
            min_lr_frac: 0.1,
        };
        let f: Vec<f64> = (1..=5).map(|e| c.factor(e, 5)).collect();
        assert_eq!(f[0], 0.5, "warm-up");
        assert_eq!(f[1], 1.0, "the peak right after it");
        assert!((f[4] - 0.1).abs() < 1e-12, "the floor at the last epoch");
        assert!(f[1] > f[2] && f[2] > f[3] && f[3] > f[4], "{f:?}");
        assert!(
            (f[2] - (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI / 3.0).cos()))).abs() < 1e-12
        );
        let s = LrSchedule::Step {
            every: 4,
            factor: 0.5,
        };
        assert_eq!(
            (1..=9).map(|e| s.factor(e, 9)).collect::<Vec<_>>(),
            [1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.25]
        );
    }

    #[test]
    fn the_defaults_serialise_as_before_and_bad_values_are_named() {
        let v = serde_json::to_value(TrainSpec::default()).unwrap();
        assert!(
            v.get("lr_schedule").is_none() && v.get("epoch_subsets").is_none(),
            "{v}"
        );
        let t: TrainSpec = toml::from_str(
            "epochs = 12\nlr_schedule = { kind = \"cosine\", warmup_epochs = 1 }\nepoch_subsets = 4",
        )
        .unwrap();
        assert_eq!(
            t.lr_schedule,
            LrSchedule::Cosine {
                warmup_epochs: 1,
                min_lr_frac: 0.0
            }
        );
        assert!(t.validate().is_ok());
        let v = serde_json::to_value(&t).unwrap();
        assert_eq!(v["lr_schedule"]["kind"], "cosine");
        assert_eq!(v["epoch_subsets"], 4);
        for (text, key) in [
            (
                "epochs = 3\nlr_schedule = { kind = \"cosine\", warmup_epochs = 3 }",
                "lr_schedule.warmup_epochs",
            ),
            (
                "lr_schedule = { kind = \"cosine\", min_lr_frac = 2.0 }",
                "lr_schedule.min_lr_frac",
            ),
            (
                "lr_schedule = { kind = \"step\", every = 0, factor = 0.5 }",
                "lr_schedule.every",
            ),
            (
                "lr_schedule = { kind = \"step\", every = 2, factor = 1.5 }",
                "lr_schedule.factor",
            ),
            ("epoch_subsets = 0", "epoch_subsets"),
        ] {
            let t: TrainSpec = toml::from_str(text).unwrap();
            assert_eq!(t.validate().unwrap_err().key, key, "{text}");
        }
        assert!(
            toml::from_str::<TrainSpec>("lr_schedule = { kind = \"cosine\", warmup = 1 }").is_err()
        );
    }
}
