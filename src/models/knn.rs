//! K-nearest-neighbour regression on HOG (original-method.md §6, "KNN"): scikit-learn's
//! `KNeighborsRegressor(n_neighbors=10, weights='distance', metric='minkowski', p=2)`:
//! Euclidean distance on the 3328 HOG features, prediction Σ wᵢyᵢ / Σ wᵢ with wᵢ = 1/dᵢ; a query
//! at distance 0 from some training points takes the plain mean of those points (sklearn's rule).
//! The neighbour search is linfa-nn's (rust-stack-notes.md §5; linear search is the fastest at
//! this dimension). Targets and predictions in millimetres.

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use crate::features::baseline::{fold_sets, to_pred_mm, with_pool};
use crate::features::hog::HogParams;
use linfa_nn::{distance::L2Dist, CommonNearestNeighbour, NearestNeighbour};
use ndarray::{Array2, ArrayView1};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// sklearn `weights`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnnWeights {
    /// 1/distance (the paper's).
    #[default]
    Distance,
    Uniform,
}

/// The linfa-nn index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnnSearch {
    #[default]
    Linear,
    BallTree,
    KdTree,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KnnParams {
    /// Neighbours (sklearn `n_neighbors`); the paper's 10.
    pub k: usize,
    pub weights: KnnWeights,
    pub search: KnnSearch,
    pub hog: HogParams,
}

impl Default for KnnParams {
    fn default() -> Self {
        Self { k: 10, weights: KnnWeights::Distance, search: KnnSearch::Linear, hog: HogParams::default() }
    }
}

impl KnnParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.k == 0 {
            return Err(ParamError::new("k", "must be ≥ 1"));
        }
        self.hog.validate()
    }
}

/// Fit (index) `x`/`y` and predict `q`: N_q × n_outputs. Runs on the current rayon pool.
pub fn knn_predict(x: &Array2<f64>, y: &Array2<f64>, q: &Array2<f64>, k: usize, weights: KnnWeights, search: KnnSearch) -> Result<Array2<f64>, ModelError> {
    let n = x.nrows();
    if k > n {
        return Err(ModelError::Data(format!("knn: k = {k} neighbours but only {n} training samples")));
    }
    if q.ncols() != x.ncols() {
        return Err(ModelError::Data(format!("knn: queries have {} features, training {}", q.ncols(), x.ncols())));
    }
    let algo = match search {
        KnnSearch::Linear => CommonNearestNeighbour::LinearSearch,
        KnnSearch::BallTree => CommonNearestNeighbour::BallTree,
        KnnSearch::KdTree => CommonNearestNeighbour::KdTree,
    };
    let index = algo.from_batch(x, L2Dist).map_err(|e| ModelError::Other(format!("knn index: {e}")))?;
    let m = y.ncols();
    let rows: Vec<Result<Vec<f64>, ModelError>> = (0..q.nrows())
        .into_par_iter()
        .map(|i| {
            let qi = q.row(i);
            let nb = index.k_nearest(qi, k).map_err(|e| ModelError::Other(format!("knn query {i}: {e}")))?;
            let dist = |p: &ArrayView1<f64>| -> f64 { p.iter().zip(qi.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt() };
            let ds: Vec<(f64, usize)> = nb.iter().map(|(p, j)| (dist(p), *j)).collect();
            let w: Vec<f64> = match weights {
                KnnWeights::Uniform => vec![1.0; ds.len()],
                KnnWeights::Distance => {
                    if ds.iter().any(|(d, _)| *d == 0.0) {
                        ds.iter().map(|(d, _)| if *d == 0.0 { 1.0 } else { 0.0 }).collect()
                    } else {
                        ds.iter().map(|(d, _)| 1.0 / d).collect()
                    }
                }
            };
            let sw: f64 = w.iter().sum();
            let mut out = vec![0.0; m];
            for (wi, (_, j)) in w.iter().zip(ds.iter()) {
                for (o, yv) in out.iter_mut().zip(y.row(*j).iter()) {
                    *o += wi * yv;
                }
            }
            for o in out.iter_mut() {
                *o /= sw;
            }
            Ok(out)
        })
        .collect();
    let mut pred = Array2::zeros((q.nrows(), m));
    for (i, r) in rows.into_iter().enumerate() {
        pred.row_mut(i).assign(&ArrayView1::from(&r?));
    }
    Ok(pred)
}

pub struct Knn {
    pub params: KnnParams,
}

impl Knn {
    pub fn new(params: KnnParams) -> Self {
        Self { params }
    }
}

impl PoseModel for Knn {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let p = &self.params;
        with_pool(ctx.threads, || {
            let t0 = Instant::now();
            let (train, test) = fold_sets(fold, ctx, &p.hog)?;
            let t_feat = t0.elapsed().as_secs_f64();
            ctx.progress.phase("predict", 1);
            let t1 = Instant::now();
            let pred = knn_predict(&train.x, &train.y_mm, &test.x, p.k, p.weights, p.search)?;
            let t_pred = t1.elapsed().as_secs_f64();
            ctx.progress.inc(1);
            let mut info = serde_json::Map::new();
            info.insert("n_train".into(), train.x.nrows().into());
            info.insert("n_features".into(), train.x.ncols().into());
            info.insert("features_s".into(), t_feat.into());
            info.insert("predict_s".into(), t_pred.into());
            Ok(FoldOutput { pred_mm: to_pred_mm(&pred), info, ..FoldOutput::default() })
        })?
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ridge::tests::random_problem;

    #[test]
    fn matches_a_brute_force_distance_weighted_mean() {
        let (x, y, q) = random_problem(60, 6, 3, 7, 9);
        let got = knn_predict(&x, &y, &q, 10, KnnWeights::Distance, KnnSearch::Linear).expect("knn");
        for i in 0..q.nrows() {
            let mut d: Vec<(f64, usize)> = (0..x.nrows())
                .map(|j| (x.row(j).iter().zip(q.row(i).iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(), j))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            let sw: f64 = d[..10].iter().map(|(dd, _)| 1.0 / dd).sum();
            for o in 0..3 {
                let want: f64 = d[..10].iter().map(|(dd, j)| y[[*j, o]] / dd).sum::<f64>() / sw;
                assert!((got[[i, o]] - want).abs() < 1e-9 * (1.0 + want.abs()));
            }
        }
        // The trees find the same neighbours.
        let bt = knn_predict(&x, &y, &q, 10, KnnWeights::Distance, KnnSearch::BallTree).expect("ball tree");
        for (a, b) in bt.iter().zip(got.iter()) {
            assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()));
        }
    }

    #[test]
    fn an_exact_match_returns_its_target() {
        let (x, y, _) = random_problem(20, 4, 2, 1, 3);
        let q = x.slice(ndarray::s![3..4, ..]).to_owned();
        let got = knn_predict(&x, &y, &q, 5, KnnWeights::Distance, KnnSearch::Linear).expect("knn");
        assert!((got[[0, 0]] - y[[3, 0]]).abs() < 1e-12);
        assert!(knn_predict(&x, &y, &q, 21, KnnWeights::Distance, KnnSearch::Linear).is_err());
    }
    /// The baselines' specs in experiments/ parse, validate and carry the paper's settings.
    #[test]
    fn baseline_specs_parse() {
        use crate::models::ModelSpec;
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
        for profile in ["paper", "quick"] {
            for kind in ["knn", "ridge", "kernel_ridge"] {
                let path = root.join(profile).join(format!("{kind}.toml"));
                let f = crate::spec::load(&path).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(f.points.len(), 1);
                let s = &f.points[0].spec;
                assert_eq!(s.model.kind(), kind);
                assert!(!s.augment.scale && s.augment.flip && s.augment.shift, "{}", path.display());
                assert_eq!(s.data.train_stride, if profile == "quick" { 4 } else { 1 });
                match &s.model {
                    ModelSpec::Knn(p) => assert_eq!(p.k, 10),
                    ModelSpec::Ridge(p) => assert_eq!(p.alpha, 0.7),
                    ModelSpec::KernelRidge(p) => assert_eq!((p.alpha, p.gamma), (0.4, None)),
                    other => panic!("unexpected model {other:?}"),
                }
            }
        }
    }
}
