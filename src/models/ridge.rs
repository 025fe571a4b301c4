//! Linear ridge regression on HOG (docs/original-code.md §6, "LRR"): scikit-learn's
//! `Ridge(alpha=0.7)` with its defaults: intercept (X and y centred), all 30 outputs at once,
//! solver "cholesky": the primal (XᵀX + αI) W = Xᵀy when n_samples ≥ n_features, else the dual
//! (XXᵀ + αI) A = y, W = XᵀA. Dense solves with faer. Targets and
//! predictions in millimetres.
//!
//! Also the dense helpers the kernel ridge shares: Gram products and an in-place Cholesky solve.

use super::baseline::{Fitted, Regressor};
use super::{ModelError, ParamError};
use crate::features::hog::HogParams;
use faer::{Accum, Mat, MatRef, Par};
use ndarray::{Array1, Array2, Axis};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RidgeParams {
    /// L2 penalty (sklearn `alpha`); the paper's 0.7.
    pub alpha: f64,
    /// Fit an intercept (sklearn default True).
    pub fit_intercept: bool,
    pub hog: HogParams,
}

impl Default for RidgeParams {
    fn default() -> Self {
        Self {
            alpha: 0.7,
            fit_intercept: true,
            hog: HogParams::default(),
        }
    }
}

impl RidgeParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(ParamError::new("alpha", "must be positive"));
        }
        self.hog.validate()
    }
}

/// `a` in standard (row-major, contiguous) layout, copying only if it is not.
pub(crate) fn standard(a: Array2<f64>) -> Array2<f64> {
    if a.is_standard_layout() {
        a
    } else {
        a.as_standard_layout().to_owned()
    }
}

/// A standard-layout ndarray as a faer view (see `standard`).
pub(crate) fn as_faer(a: &Array2<f64>) -> MatRef<'_, f64> {
    let (r, c) = a.dim();
    let s = a
        .as_slice()
        .expect("as_faer needs a standard-layout array (call `standard` first)");
    MatRef::from_row_major_slice(s, r, c)
}

/// A faer matrix back into a row-major ndarray.
pub(crate) fn to_ndarray(m: MatRef<'_, f64>) -> Array2<f64> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)])
}

/// `a · bᵀ` (rows of a against rows of b).
pub(crate) fn a_bt(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.nrows());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b.transpose(), 1.0, par);
    out
}

/// `aᵀ · b`.
pub(crate) fn at_b(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.ncols(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a.transpose(), b, 1.0, par);
    out
}

/// `a · b`.
pub(crate) fn a_b(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, par);
    out
}

/// Solve (A + αI) X = B for symmetric positive definite A, overwriting A with its Cholesky
/// factor (no second n×n copy) and returning X. `what` names the system in errors.
pub(crate) fn spd_solve_in_place(
    mut a: Mat<f64>,
    alpha: f64,
    b: MatRef<'_, f64>,
    par: Par,
    what: &str,
) -> Result<Mat<f64>, ModelError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt;
    let n = a.nrows();
    for i in 0..n {
        a[(i, i)] += alpha;
    }
    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default());
    let mut buf = MemBuffer::new(req);
    llt::factor::cholesky_in_place(
        a.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|e| {
        ModelError::Numerical(format!(
            "{what}: Cholesky of the {n}×{n} system failed ({e:?})"
        ))
    })?;
    let mut x = b.to_owned();
    let req = llt::solve::solve_in_place_scratch::<f64>(n, x.ncols(), par);
    let mut buf = MemBuffer::new(req);
    llt::solve::solve_in_place(a.as_ref(), x.as_mut(), par, MemStack::new(&mut buf));
    if x.col_iter().any(|c| c.iter().any(|v| !v.is_finite())) {
        return Err(ModelError::Numerical(format!(
            "{what}: the solution is not finite"
        )));
    }
    Ok(x)
}

/// A fitted multi-output ridge: y = X·W + b.
#[derive(Clone, Debug)]
pub struct RidgeFit {
    /// n_features × n_outputs.
    pub w: Array2<f64>,
    pub intercept: Array1<f64>,
    /// "primal" or "dual".
    pub form: &'static str,
}

/// sklearn `Ridge(alpha, fit_intercept).fit(x, y)` with the Cholesky solver.
pub fn fit_ridge(
    x: &Array2<f64>,
    y: &Array2<f64>,
    alpha: f64,
    fit_intercept: bool,
    par: Par,
) -> Result<RidgeFit, ModelError> {
    let (n, d) = x.dim();
    if n == 0 || y.nrows() != n {
        return Err(ModelError::Data(format!(
            "ridge: {n} samples against {} targets",
            y.nrows()
        )));
    }
    let (xm, ym) = if fit_intercept {
        (
            x.mean_axis(Axis(0)).expect("n > 0"),
            y.mean_axis(Axis(0)).expect("n > 0"),
        )
    } else {
        (Array1::zeros(d), Array1::zeros(y.ncols()))
    };
    let xc = standard(x - &xm.view().insert_axis(Axis(0)));
    let yc = standard(y - &ym.view().insert_axis(Axis(0)));
    let (xf, yf) = (as_faer(&xc), as_faer(&yc));
    let (w, form) = if d > n {
        let k = a_bt(xf, xf, par);
        let dual = spd_solve_in_place(k, alpha, yf, par, "ridge (dual)")?;
        (to_ndarray(at_b(xf, dual.as_ref(), par).as_ref()), "dual")
    } else {
        let g = at_b(xf, xf, par);
        let xty = at_b(xf, yf, par);
        (
            to_ndarray(spd_solve_in_place(g, alpha, xty.as_ref(), par, "ridge (primal)")?.as_ref()),
            "primal",
        )
    };
    let intercept = &ym - &xm.dot(&w);
    Ok(RidgeFit { w, intercept, form })
}

impl RidgeFit {
    pub fn predict(&self, x: &Array2<f64>) -> Array2<f64> {
        x.dot(&self.w) + self.intercept.view().insert_axis(Axis(0))
    }
}

/// Ridge regression as a HOG baseline.
pub struct Ridge {
    pub params: RidgeParams,
}

impl Regressor for Ridge {
    type Fitted = RidgeFit;
    fn hog(&self) -> &HogParams {
        &self.params.hog
    }
    fn fit(&self, x: Array2<f64>, y_mm: &Array2<f64>) -> Result<RidgeFit, ModelError> {
        fit_ridge(
            &x,
            y_mm,
            self.params.alpha,
            self.params.fit_intercept,
            Par::rayon(rayon::current_num_threads()),
        )
    }
}

impl Fitted for RidgeFit {
    fn predict(&self, q: &Array2<f64>) -> Result<Array2<f64>, ModelError> {
        Ok(RidgeFit::predict(self, q))
    }
    fn describe(&self, info: &mut serde_json::Map<String, serde_json::Value>) {
        info.insert("solve".into(), self.form.into());
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    pub(crate) fn random_problem(
        n: usize,
        d: usize,
        m: usize,
        nt: usize,
        seed: u64,
    ) -> (Array2<f64>, Array2<f64>, Array2<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let x = Array2::from_shape_fn((n, d), |_| rng.gen_range(0.0..1.0));
        let w = Array2::from_shape_fn((d, m), |_| rng.gen_range(-1.0..1.0));
        let y = x.dot(&w).mapv(|v: f64| 100.0 * v.sin())
            + Array2::from_shape_fn((n, m), |_| rng.gen_range(-5.0..5.0f64));
        let xt = Array2::from_shape_fn((nt, d), |_| rng.gen_range(0.0..1.0));
        (x, y, xt)
    }

    #[test]
    fn primal_and_dual_agree_and_solve_the_normal_equations() {
        let (x, y, xt) = random_problem(40, 25, 3, 5, 1);
        let p = fit_ridge(&x, &y, 0.7, true, Par::Seq).expect("fit");
        assert_eq!(p.form, "primal");
        // Normal equations on the centred data: (XcᵀXc + αI) W = Xcᵀyc.
        let xm = x.mean_axis(Axis(0)).expect("mean");
        let ym = y.mean_axis(Axis(0)).expect("mean");
        let xc = &x - &xm.view().insert_axis(Axis(0));
        let yc = &y - &ym.view().insert_axis(Axis(0));
        let lhs = xc.t().dot(&xc).dot(&p.w) + 0.7 * &p.w;
        let rhs = xc.t().dot(&yc);
        for (a, b) in lhs.iter().zip(rhs.iter()) {
            assert!((a - b).abs() < 1e-8 * (1.0 + b.abs()));
        }
        // Fewer samples than features: the dual must give the same predictions as the primal.
        let (x2, y2, xt2) = random_problem(15, 25, 3, 5, 2);
        let dual = fit_ridge(&x2, &y2, 0.7, true, Par::Seq).expect("fit");
        assert_eq!(dual.form, "dual");
        let xm = x2.mean_axis(Axis(0)).expect("mean");
        let xc = &x2 - &xm.view().insert_axis(Axis(0));
        let g = xc.t().dot(&xc) + Array2::<f64>::eye(25) * 0.7;
        let ym = y2.mean_axis(Axis(0)).expect("mean");
        let yc = &y2 - &ym.view().insert_axis(Axis(0));
        let primal_w = to_ndarray(
            spd_solve_in_place(
                Mat::from_fn(25, 25, |i, j| g[[i, j]] - if i == j { 0.7 } else { 0.0 }),
                0.7,
                as_faer(&xc.t().dot(&yc).as_standard_layout().to_owned()),
                Par::Seq,
                "t",
            )
            .expect("solve")
            .as_ref(),
        );
        for (a, b) in primal_w.iter().zip(dual.w.iter()) {
            assert!((a - b).abs() < 1e-8 * (1.0 + a.abs()), "{a} vs {b}");
        }
        assert_eq!(p.predict(&xt).dim(), (5, 3));
        let _ = xt2;
    }

    #[test]
    fn bad_alpha_is_rejected() {
        assert!(RidgeParams {
            alpha: 0.0,
            ..RidgeParams::default()
        }
        .validate()
        .is_err());
        assert!(RidgeParams::default().validate().is_ok());
    }
}
