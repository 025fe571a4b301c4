//! K-nearest-neighbour regression on HOG (docs/original-code.md §6, "KNN"): scikit-learn's
//! `KNeighborsRegressor(n_neighbors=10, weights='distance', metric='minkowski', p=2)`:
//! Euclidean distance on the 3328 HOG features, prediction Σ wᵢyᵢ / Σ wᵢ with wᵢ = 1/dᵢ; a query
//! at distance 0 from some training points takes the plain mean of those points (sklearn's rule).
//! The neighbour search (`search`): `brute` (default), an exact brute-force search like
//! scikit-learn's `algorithm='brute'`: squared distances ‖q‖² − 2q·x + ‖x‖² by faer GEMM in
//! chunks of queries, the k smallest selected, then their distances recomputed directly; or
//! linfa-nn's `linear`, `ball_tree`, `kd_tree` indexes. All are exact and
//! the tests check that they agree; linfa-nn's linear search took 72 s for one quick-profile fold
//! (530 queries × 3,870 × 3,328) where the GEMM search takes about a second, hence the default.
//! Targets and predictions in millimetres.

use super::baseline::{Fitted, Regressor};
use super::ridge::{a_bt, as_faer, standard};
use super::{ModelError, ParamError};
use crate::features::hog::HogParams;
use faer::Par;
use linfa_nn::{distance::L2Dist, CommonNearestNeighbour, NearestNeighbour};
use ndarray::{Array2, ArrayView1};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// sklearn `weights`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnnWeights {
    /// 1/distance (the paper's).
    #[default]
    Distance,
    Uniform,
}

/// The neighbour search: brute force by GEMM, or a linfa-nn index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnnSearch {
    #[default]
    Brute,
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
        Self {
            k: 10,
            weights: KnnWeights::Distance,
            search: KnnSearch::Brute,
            hog: HogParams::default(),
        }
    }
}

/// Upper bound on `model.k` (neighbours per query; the paper's 10). Each query keeps k
/// (distance, index) pairs and the search selects k of every training row's distances; more
/// than 10⁴ neighbours is a mean over most of a fold's training set, and a typo such as 10¹⁸
/// fails here at load time.
pub const MAX_KNN_K: usize = 10_000;

impl KnnParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.k == 0 {
            return Err(ParamError::new("k", "must be ≥ 1"));
        }
        if self.k > MAX_KNN_K {
            return Err(ParamError::new(
                "k",
                format!(
                    "{} is more than allowed (at most {MAX_KNN_K}, `MAX_KNN_K`)",
                    self.k
                ),
            ));
        }
        self.hog.validate()
    }
}

/// The k nearest training rows of every query, as (distance, index) sorted by distance (then
/// index), by GEMM in chunks of queries. Runs on the current rayon pool.
pub fn brute_neighbours(
    x: &Array2<f64>,
    q: &Array2<f64>,
    k: usize,
    par: Par,
) -> Vec<Vec<(f64, usize)>> {
    let x = standard(x.clone());
    let xn: Vec<f64> = x.rows().into_iter().map(|r| r.dot(&r)).collect();
    let n = x.nrows();
    let mut out = Vec::with_capacity(q.nrows());
    const CHUNK: usize = 256;
    let mut start = 0;
    while start < q.nrows() {
        let end = (start + CHUNK).min(q.nrows());
        let qc = standard(q.slice(ndarray::s![start..end, ..]).to_owned());
        let g = a_bt(as_faer(&qc), as_faer(&x), par);
        let rows: Vec<Vec<(f64, usize)>> = (0..qc.nrows())
            .into_par_iter()
            .map(|i| {
                let qi = qc.row(i);
                let qn = qi.dot(&qi);
                let mut d2: Vec<(f64, usize)> = (0..n)
                    .map(|j| ((qn - 2.0 * g[(i, j)] + xn[j]).max(0.0), j))
                    .collect();
                let cmp =
                    |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
                if k < n {
                    d2.select_nth_unstable_by(k - 1, cmp);
                    d2.truncate(k);
                }
                // Exact distances for the chosen few.
                let mut nb: Vec<(f64, usize)> = d2
                    .iter()
                    .map(|&(_, j)| {
                        (
                            x.row(j)
                                .iter()
                                .zip(qi.iter())
                                .map(|(a, b)| (a - b) * (a - b))
                                .sum::<f64>()
                                .sqrt(),
                            j,
                        )
                    })
                    .collect();
                nb.sort_by(cmp);
                nb
            })
            .collect();
        out.extend(rows);
        start = end;
    }
    out
}

/// The k nearest training rows of every query with a linfa-nn index.
fn linfa_neighbours(
    x: &Array2<f64>,
    q: &Array2<f64>,
    k: usize,
    search: KnnSearch,
) -> Result<Vec<Vec<(f64, usize)>>, ModelError> {
    let algo = match search {
        KnnSearch::BallTree => CommonNearestNeighbour::BallTree,
        KnnSearch::KdTree => CommonNearestNeighbour::KdTree,
        _ => CommonNearestNeighbour::LinearSearch,
    };
    let index = algo
        .from_batch(x, L2Dist)
        .map_err(|e| ModelError::Search(format!("index: {e}")))?;
    (0..q.nrows())
        .into_par_iter()
        .map(|i| {
            let qi = q.row(i);
            let nb = index
                .k_nearest(qi, k)
                .map_err(|e| ModelError::Search(format!("query {i}: {e}")))?;
            let dist = |p: &ArrayView1<f64>| -> f64 {
                p.iter()
                    .zip(qi.iter())
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt()
            };
            Ok(nb.iter().map(|(p, j)| (dist(p), *j)).collect())
        })
        .collect()
}

/// Fit (index) `x`/`y` and predict `q`: N_q × n_outputs. Runs on the current rayon pool.
pub fn knn_predict(
    x: &Array2<f64>,
    y: &Array2<f64>,
    q: &Array2<f64>,
    k: usize,
    weights: KnnWeights,
    search: KnnSearch,
) -> Result<Array2<f64>, ModelError> {
    let n = x.nrows();
    if k > n {
        return Err(ModelError::Data(format!(
            "knn: k = {k} neighbours but only {n} training samples"
        )));
    }
    if q.ncols() != x.ncols() {
        return Err(ModelError::Data(format!(
            "knn: queries have {} features, training {}",
            q.ncols(),
            x.ncols()
        )));
    }
    let m = y.ncols();
    let mut pred = Array2::zeros((q.nrows(), m));
    if q.nrows() == 0 {
        return Ok(pred);
    }
    let neighbours = match search {
        KnnSearch::Brute => brute_neighbours(x, q, k, Par::rayon(rayon::current_num_threads())),
        other => linfa_neighbours(x, q, k, other)?,
    };
    for (i, ds) in neighbours.iter().enumerate() {
        let w: Vec<f64> = match weights {
            KnnWeights::Uniform => vec![1.0; ds.len()],
            KnnWeights::Distance => {
                if ds.iter().any(|(d, _)| *d == 0.0) {
                    ds.iter()
                        .map(|(d, _)| if *d == 0.0 { 1.0 } else { 0.0 })
                        .collect()
                } else {
                    ds.iter().map(|(d, _)| 1.0 / d).collect()
                }
            }
        };
        let sw: f64 = w.iter().sum();
        let mut row = pred.row_mut(i);
        for (wi, (_, j)) in w.iter().zip(ds.iter()) {
            for (o, yv) in row.iter_mut().zip(y.row(*j).iter()) {
                *o += wi * yv;
            }
        }
        row.mapv_inplace(|v| v / sw);
    }
    Ok(pred)
}

pub struct Knn {
    pub params: KnnParams,
}

/// KNN "fits" by keeping the training set.
pub struct KnnFit {
    x: Array2<f64>,
    y_mm: Array2<f64>,
    params: KnnParams,
}

impl Regressor for Knn {
    type Fitted = KnnFit;
    fn hog(&self) -> &HogParams {
        &self.params.hog
    }
    fn fit(&self, x: Array2<f64>, y_mm: &Array2<f64>) -> Result<KnnFit, ModelError> {
        Ok(KnnFit {
            x,
            y_mm: y_mm.clone(),
            params: self.params.clone(),
        })
    }
}

impl Fitted for KnnFit {
    fn predict(&self, q: &Array2<f64>) -> Result<Array2<f64>, ModelError> {
        let p = &self.params;
        knn_predict(&self.x, &self.y_mm, q, p.k, p.weights, p.search)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ridge::tests::random_problem;

    #[test]
    fn matches_a_brute_force_distance_weighted_mean() {
        let (x, y, q) = random_problem(60, 6, 3, 7, 9);
        let got = knn_predict(&x, &y, &q, 10, KnnWeights::Distance, KnnSearch::Brute).expect("knn");
        for i in 0..q.nrows() {
            let mut d: Vec<(f64, usize)> = (0..x.nrows())
                .map(|j| {
                    (
                        x.row(j)
                            .iter()
                            .zip(q.row(i).iter())
                            .map(|(a, b)| (a - b) * (a - b))
                            .sum::<f64>()
                            .sqrt(),
                        j,
                    )
                })
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            let sw: f64 = d[..10].iter().map(|(dd, _)| 1.0 / dd).sum();
            for o in 0..3 {
                let want: f64 = d[..10].iter().map(|(dd, j)| y[[*j, o]] / dd).sum::<f64>() / sw;
                assert!((got[[i, o]] - want).abs() < 1e-9 * (1.0 + want.abs()));
            }
        }
        // linfa-nn's indexes find the same neighbours.
        for s in [KnnSearch::Linear, KnnSearch::BallTree, KnnSearch::KdTree] {
            let other = knn_predict(&x, &y, &q, 10, KnnWeights::Distance, s).expect("linfa-nn");
            for (a, b) in other.iter().zip(got.iter()) {
                assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{s:?}");
            }
        }
    }

    #[test]
    fn an_exact_match_returns_its_target() {
        let (x, y, _) = random_problem(20, 4, 2, 1, 3);
        let q = x.slice(ndarray::s![3..4, ..]).to_owned();
        for s in [KnnSearch::Brute, KnnSearch::Linear] {
            let got = knn_predict(&x, &y, &q, 5, KnnWeights::Distance, s).expect("knn");
            assert!((got[[0, 0]] - y[[3, 0]]).abs() < 1e-12, "{s:?}");
        }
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
                assert!(
                    !s.augment.scale && s.augment.flip && s.augment.shift,
                    "{}",
                    path.display()
                );
                // Every training frame, as the paper: the quick profile cuts epochs, not data.
                assert_eq!(s.data.train_stride, 1, "{}", path.display());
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
