//! The three classical baselines of the paper (paper §IV-B; docs/original-code.md §6) share one
//! fold: HOG features of the 2×-upsampled pressure image, the training images augmented once
//! each, a regressor fitted to the 30 marker coordinates in millimetres, and the test images
//! predicted. [`HogBaseline`] is that fold, generic over the regressor ([`Regressor`], a
//! fit/predict pair in the manner of linfa's `Fit`/`Predict`); KNN, ridge and kernel ridge
//! implement only their fit and predict.

use super::{FoldInput, FoldOutput, ModelContext, ModelError, PoseModel};
use crate::data::N_MARKERS;
use crate::features::baseline::{baseline_augment, hog_set, HogSet};
use crate::features::hog::HogParams;
use crate::results::Timings;
use ndarray::{Array2, Array3};
use std::time::Instant;

/// A regressor from HOG features (N × F) to marker coordinates (N × 30, mm).
pub trait Regressor: Send + Sync {
    type Fitted: Fitted;
    /// The HOG parameters of its features.
    fn hog(&self) -> &HogParams;
    /// Fit on the training features `x` (taken by value: kernel ridge factors in place) and
    /// targets `y_mm`. Runs on the current thread pool.
    fn fit(&self, x: Array2<f64>, y_mm: &Array2<f64>) -> Result<Self::Fitted, ModelError>;
}

/// A fitted regressor.
pub trait Fitted {
    /// Predict N × 30 marker coordinates (mm) for the features `q`.
    fn predict(&self, q: &Array2<f64>) -> Result<Array2<f64>, ModelError>;
    /// Facts worth recording with the unit (the solver's form, γ, memory).
    fn describe(&self, _info: &mut serde_json::Map<String, serde_json::Value>) {}
}

/// A HOG baseline: the shared fold around a regressor.
pub struct HogBaseline<R>(pub R);

impl<R: Regressor> PoseModel for HogBaseline<R> {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let t0 = Instant::now();
        let (train, test) = fold_sets(fold, ctx, self.0.hog())?;
        let features_s = t0.elapsed().as_secs_f64();
        let (n_train, n_features) = train.x.dim();
        ctx.progress.phase("fit", 1);
        let t1 = Instant::now();
        let fitted = self.0.fit(train.x, &train.y_mm)?;
        let fit_s = t1.elapsed().as_secs_f64();
        ctx.progress.inc(1);
        ctx.progress.phase("predict", 1);
        let t2 = Instant::now();
        let pred = fitted.predict(&test.x)?;
        let predict_s = t2.elapsed().as_secs_f64();
        ctx.progress.inc(1);
        if pred.dim() != (test.x.nrows(), N_MARKERS * 3) {
            return Err(ModelError::Numerical(format!(
                "the regressor returned {:?} predictions for {} test frames",
                pred.dim(),
                test.x.nrows()
            )));
        }
        let mut info = serde_json::Map::new();
        info.insert("n_train".into(), n_train.into());
        info.insert("n_features".into(), n_features.into());
        fitted.describe(&mut info);
        info.insert("features_s".into(), features_s.into());
        let timings = Timings {
            fit_s: Some(fit_s),
            predict_s: Some(predict_s),
        };
        Ok(FoldOutput {
            pred_mm: to_pred_mm(&pred),
            timings,
            info,
            ..FoldOutput::default()
        })
    }
}

/// Turn N×30 predictions (mm) into N×10×3 f32.
pub fn to_pred_mm(y: &Array2<f64>) -> Array3<f32> {
    let n = y.nrows();
    Array3::from_shape_fn((n, N_MARKERS, 3), |(i, j, k)| y[[i, j * 3 + k]] as f32)
}

/// The training set (augmented once per image with `baseline_augment(ctx.augment)` and the
/// spec's seed) and the test set (as recorded) of one fold.
pub fn fold_sets(
    fold: &FoldInput,
    ctx: &ModelContext,
    hog: &HogParams,
) -> Result<(HogSet, HogSet), ModelError> {
    if fold.train.is_empty() {
        return Err(ModelError::Data("the fold has no training frames".into()));
    }
    let aug = baseline_augment(ctx.augment);
    let train = hog_set(
        fold.train,
        ctx.mat,
        hog,
        Some((&aug, ctx.seed)),
        ctx.progress,
    );
    let test = hog_set(fold.test, ctx.mat, hog, None, ctx.progress);
    if train.x.ncols() == 0 {
        return Err(ModelError::Data(format!(
            "HOG with {}-pixel cells gives no features on a {}×{} image",
            hog.cell,
            2 * ctx.mat.rows,
            2 * ctx.mat.cols
        )));
    }
    Ok((train, test))
}
