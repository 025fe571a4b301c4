//! Kernel ridge regression on HOG (docs/original-code.md §6, "KRR"): scikit-learn's
//! `KernelRidge(alpha=0.4, kernel='rbf')`, γ = 1/n_features by default (gamma=None), no
//! intercept, exact solve: (K + αI) A = y by Cholesky (faer), prediction K(x*, X)·A. The RBF
//! kernel is computed as sklearn does, exp(−γ·max(0, ‖x‖² − 2x·x′ + ‖x′‖²)), with an exact zero
//! distance on the training diagonal.
//!
//! Memory: one n×n f64 kernel, factorised in place (no second copy): 8·n² bytes, 1.9 GB for one
//! paper fold's ~15,500 training images, plus the n×3328 f64 features (0.41 GB) and the
//! n_test×n test kernel. scikit-learn peaks at 6.3 GB on the same problem
//!. Targets and predictions in millimetres.

use super::baseline::{Fitted, Regressor};
use super::ridge::{a_b, a_bt, as_faer, spd_solve_in_place, standard, to_ndarray};
use super::{ModelError, ParamError};
use crate::features::hog::HogParams;
use faer::{Mat, Par};
use ndarray::{Array1, Array2};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KernelRidgeParams {
    /// Ridge penalty added to the kernel's diagonal (sklearn `alpha`); the paper's 0.4.
    pub alpha: f64,
    /// RBF γ; absent: 1/n_features (sklearn's gamma=None), 1/3328 on the paper's HOG.
    pub gamma: Option<f64>,
    pub hog: HogParams,
}

impl Default for KernelRidgeParams {
    fn default() -> Self {
        Self {
            alpha: 0.4,
            gamma: None,
            hog: HogParams::default(),
        }
    }
}

impl KernelRidgeParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(ParamError::new("alpha", "must be positive"));
        }
        if let Some(g) = self.gamma {
            if !(g.is_finite() && g > 0.0) {
                return Err(ParamError::new("gamma", "must be positive"));
            }
        }
        self.hog.validate()
    }
}

fn row_sq_norms(x: &Array2<f64>) -> Array1<f64> {
    x.rows()
        .into_iter()
        .map(|r| r.iter().map(|v| v * v).sum())
        .collect()
}

/// RBF kernel between the rows of `a` and `b`: `exp(−γ‖a_i − b_j‖²)` with the squared distance
/// from the norms trick, `‖a_i‖² − 2 a_i·b_j + ‖b_j‖²`, the dot products as one GEMM.
fn rbf(a: &Array2<f64>, b: &Array2<f64>, gamma: f64, par: Par) -> Mat<f64> {
    let na = row_sq_norms(a);
    let nb = row_sq_norms(b);
    let mut k = a_bt(as_faer(a), as_faer(b), par);
    exp_in_place(
        &mut k,
        gamma,
        |i, j, v| (na[i] - 2.0 * v + nb[j]).max(0.0),
        false,
    );
    k
}

/// The training kernel `K(x, x)`, lower triangle only (what the Cholesky factorisation reads):
/// half the GEMM and half the exponentials of the full matrix; the diagonal is exactly 1.
fn rbf_lower(x: &Array2<f64>, gamma: f64, par: Par) -> Mat<f64> {
    use faer::linalg::matmul::triangular::{matmul, BlockStructure};
    let nx = row_sq_norms(x);
    let n = x.nrows();
    let mut k = Mat::<f64>::zeros(n, n);
    let xf = as_faer(x);
    matmul(
        k.as_mut(),
        BlockStructure::TriangularLower,
        faer::Accum::Replace,
        xf,
        BlockStructure::Rectangular,
        xf.transpose(),
        BlockStructure::Rectangular,
        1.0,
        par,
    );
    exp_in_place(
        &mut k,
        gamma,
        |i, j, v| {
            if i == j {
                0.0
            } else {
                (nx[i] - 2.0 * v + nx[j]).max(0.0)
            }
        },
        true,
    );
    k
}

/// `k[i, j] ← exp(−γ · d2(i, j, k[i, j]))`, columns in parallel; `lower`: only `i ≥ j`.
fn exp_in_place(
    k: &mut Mat<f64>,
    gamma: f64,
    d2: impl Fn(usize, usize, f64) -> f64 + Sync,
    lower: bool,
) {
    use rayon::prelude::*;
    let cols: Vec<_> = k.col_iter_mut().collect();
    cols.into_par_iter().enumerate().for_each(|(j, col)| {
        crate::core::simd::clear_upper_state();
        let from = if lower { j } else { 0 };
        for (i, v) in col.iter_mut().enumerate().skip(from) {
            *v = (-gamma * d2(i, j, *v)).exp();
        }
    });
}

/// A fitted kernel ridge.
pub struct KernelRidgeFit {
    pub x_train: Array2<f64>,
    /// n_train × n_outputs dual coefficients.
    pub dual: Mat<f64>,
    pub gamma: f64,
}

/// sklearn `KernelRidge(alpha, kernel='rbf', gamma).fit(x, y)`.
pub fn fit_kernel_ridge(
    x: Array2<f64>,
    y: &Array2<f64>,
    alpha: f64,
    gamma: Option<f64>,
    par: Par,
) -> Result<KernelRidgeFit, ModelError> {
    let (n, d) = x.dim();
    if n == 0 || y.nrows() != n {
        return Err(ModelError::Data(format!(
            "kernel ridge: {n} samples against {} targets",
            y.nrows()
        )));
    }
    let gamma = gamma.unwrap_or(1.0 / d.max(1) as f64);
    let x = standard(x);
    let y = standard(y.clone());
    let k = rbf_lower(&x, gamma, par);
    let dual = spd_solve_in_place(k, alpha, as_faer(&y), par, "kernel ridge")?;
    Ok(KernelRidgeFit {
        x_train: x,
        dual,
        gamma,
    })
}

impl KernelRidgeFit {
    pub fn n_train(&self) -> usize {
        self.x_train.nrows()
    }
    pub fn predict(&self, x: &Array2<f64>, par: Par) -> Array2<f64> {
        if x.nrows() == 0 {
            return Array2::zeros((0, self.dual.ncols()));
        }
        let x = standard(x.clone());
        let kt = rbf(&x, &self.x_train, self.gamma, par);
        to_ndarray(a_b(kt.as_ref(), self.dual.as_ref(), par).as_ref())
    }
}

/// Kernel ridge regression (RBF) as a HOG baseline.
pub struct KernelRidge {
    pub params: KernelRidgeParams,
}

impl Regressor for KernelRidge {
    type Fitted = KernelRidgeFit;
    fn hog(&self) -> &HogParams {
        &self.params.hog
    }
    fn fit(&self, x: Array2<f64>, y_mm: &Array2<f64>) -> Result<KernelRidgeFit, ModelError> {
        fit_kernel_ridge(
            x,
            y_mm,
            self.params.alpha,
            self.params.gamma,
            Par::rayon(rayon::current_num_threads()),
        )
    }
}

impl Fitted for KernelRidgeFit {
    fn predict(&self, q: &Array2<f64>) -> Result<Array2<f64>, ModelError> {
        Ok(KernelRidgeFit::predict(
            self,
            q,
            Par::rayon(rayon::current_num_threads()),
        ))
    }
    fn describe(&self, info: &mut serde_json::Map<String, serde_json::Value>) {
        let n = self.n_train();
        info.insert("gamma".into(), self.gamma.into());
        info.insert("kernel_bytes".into(), (8 * n * n).into());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ridge::tests::random_problem;

    #[test]
    fn solves_the_regularised_kernel_system() {
        let (x, y, xt) = random_problem(30, 8, 3, 4, 5);
        let fit = fit_kernel_ridge(x.clone(), &y, 0.4, None, Par::Seq).expect("fit");
        assert!((fit.gamma - 1.0 / 8.0).abs() < 1e-15);
        // Direct: K_ij = exp(−γ‖xi − xj‖²); (K + αI)·A = y.
        let k = Array2::from_shape_fn((30, 30), |(i, j)| {
            let d2: f64 = x
                .row(i)
                .iter()
                .zip(x.row(j).iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            (-fit.gamma * d2).exp()
        });
        let a = to_ndarray(fit.dual.as_ref());
        let lhs = k.dot(&a) + 0.4 * &a;
        for (u, v) in lhs.iter().zip(y.iter()) {
            assert!((u - v).abs() < 1e-8 * (1.0 + v.abs()), "{u} vs {v}");
        }
        // Predicting a training point reproduces K·A there.
        let p = fit.predict(&x.slice(ndarray::s![0..2, ..]).to_owned(), Par::Seq);
        let want = k.slice(ndarray::s![0..2, ..]).dot(&a);
        for (u, v) in p.iter().zip(want.iter()) {
            assert!((u - v).abs() < 1e-8 * (1.0 + v.abs()));
        }
        assert_eq!(fit.predict(&xt, Par::Seq).dim(), (4, 3));
    }
}
