//! The "no learning" floor: predict the training set's mean pose for the test frame's posture
//! (supine / seated; the overall mean where the training set lacks that posture). Not in the
//! paper; a sanity baseline for the tables. Un-augmented markers; output in
//! millimetres.

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use crate::data::N_MARKERS;
use ndarray::{Array2, Array3, Axis};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct MeanPoseParams {
    /// One mean for all postures instead of one per posture.
    pub pooled: bool,
}

impl MeanPoseParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct MeanPose {
    pub params: MeanPoseParams,
}

impl MeanPose {
    pub fn new(params: MeanPoseParams) -> Self {
        Self { params }
    }
}

/// Mean 10×3 pose (mm) over the training frames `idx`.
fn mean_of(markers_m: &Array3<f32>, idx: &[usize]) -> Array2<f64> {
    let mut acc = Array2::<f64>::zeros((N_MARKERS, 3));
    for &i in idx {
        acc += &markers_m.index_axis(Axis(0), i).mapv(|v| v as f64 * 1000.0);
    }
    acc / idx.len().max(1) as f64
}

impl PoseModel for MeanPose {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let tr = fold.train;
        if tr.is_empty() {
            return Err(ModelError::Data("the fold has no training frames".into()));
        }
        ctx.progress.phase("fit", 1);
        let all: Vec<usize> = (0..tr.len()).collect();
        let overall = mean_of(&tr.markers_m, &all);
        let per_posture = |code: u8| -> Array2<f64> {
            let idx: Vec<usize> = (0..tr.len()).filter(|&i| tr.posture[i] == code).collect();
            if self.params.pooled || idx.is_empty() {
                overall.clone()
            } else {
                mean_of(&tr.markers_m, &idx)
            }
        };
        let means = [per_posture(0), per_posture(1)];
        ctx.progress.inc(1);
        let te = fold.test;
        let mut pred = Array3::<f32>::zeros((te.len(), N_MARKERS, 3));
        for i in 0..te.len() {
            let m = match te.posture[i] {
                0 => &means[0],
                1 => &means[1],
                _ => &overall,
            };
            pred.index_axis_mut(Axis(0), i)
                .assign(&m.mapv(|v| v as f32));
        }
        let mut info = serde_json::Map::new();
        info.insert("n_train".into(), tr.len().into());
        Ok(FoldOutput {
            pred_mm: pred,
            info,
            ..FoldOutput::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::NoProgress;
    use crate::data::{Frames, MatGeometry};
    use crate::features::augment::AugmentSpec;
    use crate::models::TrainSpec;
    use ndarray::Array1;

    fn frames(postures: &[u8], value: impl Fn(usize) -> f32) -> Frames {
        let n = postures.len();
        Frames {
            pressure: Array3::zeros((n, 2, 2)),
            markers_m: Array3::from_shape_fn((n, N_MARKERS, 3), |(i, _, _)| value(i)),
            posture: Array1::from(postures.to_vec()),
            ..Frames::default()
        }
    }

    #[test]
    fn predicts_the_mean_of_the_test_frames_posture() {
        let train = frames(&[0, 0, 1], |i| [0.1, 0.3, 1.0][i]);
        let test = frames(&[1, 0], |_| 0.0);
        let (mat, aug, tr) = (
            MatGeometry::paper(),
            AugmentSpec::none(),
            TrainSpec::default(),
        );
        let dir = std::env::temp_dir();
        let ctx = ModelContext {
            seed: 1,
            mat: &mat,
            augment: &aug,
            train: &tr,
            work_dir: &dir,
            threads: 1,
            progress: &NoProgress,
            stage_dir: None,
            showcase: &[],
            trained_dir: None,
        };
        let out = MeanPose::new(MeanPoseParams::default())
            .run_fold(
                &FoldInput {
                    train: &train,
                    test: &test,
                },
                &ctx,
            )
            .expect("fold");
        assert_eq!(out.pred_mm.dim(), (2, N_MARKERS, 3));
        assert!((out.pred_mm[[0, 3, 1]] - 1000.0).abs() < 1e-3);
        assert!((out.pred_mm[[1, 3, 1]] - 200.0).abs() < 1e-3);
        let pooled = MeanPose::new(MeanPoseParams { pooled: true })
            .run_fold(
                &FoldInput {
                    train: &train,
                    test: &test,
                },
                &ctx,
            )
            .expect("fold");
        assert!((pooled.pred_mm[[0, 0, 0]] - 466.6667).abs() < 1e-2);
    }
}
