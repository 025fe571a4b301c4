//! What a model returns for one fold, before it is stored: predictions and MC-dropout
//! uncertainty in millimetres, the samples kept for the figures, the loss curve, and notes.

use ndarray::{Array2, Array3};
use serde::{Deserialize, Serialize};

/// Per-epoch training record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    pub epoch: usize,
    /// Mean training loss over the epoch (the loss's own units; metres for the ConvNets).
    pub train_loss: f64,
    pub seconds: f64,
    /// MPJPE (mm) on the fold's main test frames after this epoch, dropout off: a learning curve
    /// for the report only; no model is ever selected by it. None where not computed (the
    /// baselines, the pre-training stage, results of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_mpjpe_mm: Option<f64>,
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
    /// The same predictions unrounded, where they came from outside in f64 (a predictions file):
    /// the stored table then keeps them exactly.
    pub exact_pred_mm: Option<Array3<f64>>,
    /// N×10 MC-dropout uncertainty (norm of the per-axis std), millimetres; None for baselines.
    pub std_mm: Option<Array2<f32>>,
    /// Unlabelled joints estimated by a kinematic model: names and N×K×3 millimetres.
    pub extra_joints: Option<(Vec<String>, Array3<f32>)>,
    pub mc_samples: Vec<McSamples>,
    pub loss_curve: Vec<LossPoint>,
    /// How long fitting (or training) and predicting took.
    pub timings: Timings,
    /// Anything else worth recording (solver info, parameter counts, feature times).
    pub info: serde_json::Map<String, serde_json::Value>,
}

/// Seconds a fold spent fitting (training, for the ConvNets) and predicting its test frames;
/// None where a model did not measure it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    pub fit_s: Option<f64>,
    pub predict_s: Option<f64>,
}
