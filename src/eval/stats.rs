//! Descriptive statistics and t-tests (docs/original-code.md §7.4–§7.5): Student's and Welch's
//! unpaired t-tests as `scipy.stats.ttest_ind(a, b, equal_var=True/False)` computes them, and a
//! paired t-test over folds (for ablations). t, the degrees of freedom (Welch–Satterthwaite for
//! Welch) and the two-sided p are computed here; the p-value comes from statrs' Student t CDF.
//! Units: whatever the inputs carry (mm in this crate).

use super::EvalError;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mean, standard deviation and count of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    /// Population std (ddof = 0, `numpy.std`'s default), as the original reported per-joint stds.
    pub std: f64,
}

impl Summary {
    /// `None` for an empty sample.
    pub fn of(x: &[f64]) -> Option<Self> {
        if x.is_empty() {
            return None;
        }
        let m = mean(x);
        let var = x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64;
        Some(Self {
            n: x.len(),
            mean: m,
            std: var.sqrt(),
        })
    }
}

/// Arithmetic mean (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample variance (ddof = 1); NaN for fewer than two values.
pub fn var_sample(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64
}

/// Sample standard deviation (ddof = 1); NaN for fewer than two values.
pub fn std_sample(x: &[f64]) -> f64 {
    var_sample(x).sqrt()
}

/// Which unpaired test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TestKind {
    /// Pooled variance (`equal_var=True`).
    Student,
    /// Unequal variances, Welch–Satterthwaite df (`equal_var=False`).
    Welch,
    /// Paired: one-sample t on the differences.
    Paired,
}

impl TestKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Student => "Student",
            Self::Welch => "Welch",
            Self::Paired => "paired",
        }
    }
}

/// The result of a t-test of a against b (t > 0 when mean(a) > mean(b)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TTest {
    pub kind: TestKind,
    pub t: f64,
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    pub n_a: usize,
    pub n_b: usize,
    pub mean_a: f64,
    pub mean_b: f64,
}

/// Two-sided p of a t statistic with `df` degrees of freedom: 2·F(−|t|).
pub fn two_sided_p(t: f64, df: f64) -> Result<f64, EvalError> {
    if t.is_nan() {
        return Ok(f64::NAN);
    }
    let dist = StudentsT::new(0.0, 1.0, df).map_err(|e| EvalError::Stats {
        what: format!("Student t with df = {df}"),
        msg: e.to_string(),
    })?;
    Ok((2.0 * dist.cdf(-t.abs())).min(1.0))
}

fn check(name: &str, x: &[f64], min_n: usize) -> Result<(), EvalError> {
    if x.len() < min_n {
        return Err(EvalError::TooFew {
            what: name.to_string(),
            n: x.len(),
            need: min_n,
        });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(EvalError::Stats {
            what: name.to_string(),
            msg: format!("value {} at index {i} is not finite", x[i]),
        });
    }
    Ok(())
}

/// Student's unpaired t-test with pooled variance (scipy `ttest_ind(a, b, equal_var=True)`).
pub fn student_t(a: &[f64], b: &[f64]) -> Result<TTest, EvalError> {
    check("sample a", a, 2)?;
    check("sample b", b, 2)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, mb) = (mean(a), mean(b));
    let (va, vb) = (var_sample(a), var_sample(b));
    let df = na + nb - 2.0;
    let sp2 = ((na - 1.0) * va + (nb - 1.0) * vb) / df;
    let se = (sp2 * (1.0 / na + 1.0 / nb)).sqrt();
    let t = (ma - mb) / se;
    Ok(TTest {
        kind: TestKind::Student,
        t,
        df,
        p: two_sided_p(t, df)?,
        n_a: a.len(),
        n_b: b.len(),
        mean_a: ma,
        mean_b: mb,
    })
}

/// Welch's unpaired t-test (scipy `ttest_ind(a, b, equal_var=False)`), Welch–Satterthwaite df.
pub fn welch_t(a: &[f64], b: &[f64]) -> Result<TTest, EvalError> {
    check("sample a", a, 2)?;
    check("sample b", b, 2)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, mb) = (mean(a), mean(b));
    let (qa, qb) = (var_sample(a) / na, var_sample(b) / nb);
    let t = (ma - mb) / (qa + qb).sqrt();
    let df = (qa + qb).powi(2) / (qa * qa / (na - 1.0) + qb * qb / (nb - 1.0));
    Ok(TTest {
        kind: TestKind::Welch,
        t,
        df,
        p: two_sided_p(t, df)?,
        n_a: a.len(),
        n_b: b.len(),
        mean_a: ma,
        mean_b: mb,
    })
}

/// Paired t-test of a against b (scipy `ttest_rel(a, b)`): a one-sample t on a − b, df = n − 1.
pub fn paired_t(a: &[f64], b: &[f64]) -> Result<TTest, EvalError> {
    if a.len() != b.len() {
        return Err(EvalError::Stats {
            what: "paired t-test".into(),
            msg: format!("samples differ in length ({} vs {})", a.len(), b.len()),
        });
    }
    check("sample a", a, 2)?;
    check("sample b", b, 2)?;
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let n = d.len() as f64;
    let t = mean(&d) / (var_sample(&d) / n).sqrt();
    let df = n - 1.0;
    Ok(TTest {
        kind: TestKind::Paired,
        t,
        df,
        p: two_sided_p(t, df)?,
        n_a: a.len(),
        n_b: b.len(),
        mean_a: mean(a),
        mean_b: mean(b),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
    }

    #[test]
    fn summary_uses_population_std() {
        let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(s.n, 4);
        assert!(close(s.mean, 2.5, 1e-15));
        assert!(close(s.std, 1.25f64.sqrt(), 1e-15));
        assert!(Summary::of(&[]).is_none());
    }

    /// Two-sided p of Student's t with 5 degrees of freedom in closed form, independent of statrs:
    /// for odd ν, P(|T| < t) = (2/π)·(θ + sin θ·(cos θ + (2/3)·cos³θ)) with θ = atan(t/√5)
    /// (Abramowitz & Stegun 26.7.3 for ν = 5). scipy gives 0.09811182125573019 for the samples
    /// below (`scipy.stats.ttest_ind([1,2,3,4], [3,5,7]).pvalue`, SciPy 1.17.1, computed once).
    fn p_df5(t: f64) -> f64 {
        let th = (t.abs() / 5f64.sqrt()).atan();
        let c = th.cos();
        1.0 - 2.0 / std::f64::consts::PI * (th + th.sin() * (c + 2.0 / 3.0 * c.powi(3)))
    }

    #[test]
    fn student_by_hand() {
        // a = 1,2,3,4 (mean 2.5, var 5/3); b = 3,5,7 (mean 5, var 4).
        // sp² = (3·5/3 + 2·4)/5 = 13/5; se = sqrt(13/5 · (1/4 + 1/3)) = sqrt(91/60).
        let r = student_t(&[1.0, 2.0, 3.0, 4.0], &[3.0, 5.0, 7.0]).unwrap();
        let t = -2.5 / (91.0f64 / 60.0).sqrt();
        assert!(close(r.t, t, 1e-14), "{}", r.t);
        assert_eq!(r.df, 5.0);
        assert_eq!((r.n_a, r.n_b, r.mean_a, r.mean_b), (4, 3, 2.5, 5.0));
        let p = p_df5(t);
        assert!((p - 0.09811182125573019).abs() < 1e-12, "closed form {p}");
        assert!((r.p - p).abs() < 1e-9, "p {} vs closed form {p}", r.p);
    }

    #[test]
    fn welch_by_hand() {
        // qa = (5/3)/4 = 5/12, qb = 4/3; t = -2.5/sqrt(21/12); df = (21/12)² / ((5/12)²/3 + (4/3)²/2).
        let r = welch_t(&[1.0, 2.0, 3.0, 4.0], &[3.0, 5.0, 7.0]).unwrap();
        let (qa, qb) = (5.0f64 / 12.0, 4.0f64 / 3.0);
        assert!(close(r.t, -2.5 / (qa + qb).sqrt(), 1e-14));
        let df = (qa + qb).powi(2) / (qa * qa / 3.0 + qb * qb / 2.0);
        assert!(close(r.df, df, 1e-14));
    }

    #[test]
    fn p_of_known_quantiles() {
        // t = 2.228138851986 is the 97.5 % quantile at df = 10 → p = 0.05.
        assert!(close(
            two_sided_p(2.228138851986, 10.0).unwrap(),
            0.05,
            1e-9
        ));
        // df = 1 is the Cauchy distribution: P(|T| > 1) = 0.5 exactly.
        assert!(close(two_sided_p(-1.0, 1.0).unwrap(), 0.5, 1e-12));
        assert_eq!(two_sided_p(0.0, 7.0).unwrap(), 1.0);
    }

    #[test]
    fn paired_is_one_sample_on_differences() {
        let a = [10.0, 12.0, 9.0, 14.0, 11.0];
        let b = [9.0, 11.5, 9.5, 12.0, 10.0];
        let r = paired_t(&a, &b).unwrap();
        let d = [1.0, 0.5, -0.5, 2.0, 1.0];
        let t = mean(&d) / (var_sample(&d) / 5.0).sqrt();
        assert!(close(r.t, t, 1e-14));
        assert_eq!(r.df, 4.0);
        // statrs' own one-sample test gives the same p.
        let (_, p) = statrs::stats_tests::ttest_onesample::ttest_onesample(
            d.to_vec(),
            0.0,
            statrs::stats_tests::Alternative::TwoSided,
            statrs::stats_tests::NaNPolicy::Error,
        )
        .unwrap();
        assert!(close(r.p, p, 1e-12), "{} vs {p}", r.p);
        assert!(paired_t(&a, &b[..4]).is_err());
    }

    #[test]
    fn too_few_or_not_finite_is_an_error() {
        assert!(matches!(
            student_t(&[1.0], &[1.0, 2.0]),
            Err(EvalError::TooFew { .. })
        ));
        assert!(welch_t(&[1.0, f64::NAN], &[1.0, 2.0]).is_err());
    }

    #[test]
    fn sign_follows_a_minus_b() {
        let r = welch_t(&[5.0, 6.0, 7.0], &[1.0, 2.0, 3.5]).unwrap();
        assert!(r.t > 0.0 && r.mean_a > r.mean_b && r.p < 0.05);
    }

    /// Student, Welch and paired t against scipy.stats (`ttest_ind`, `ttest_rel`) on the same
    /// arrays; skipped when scipy is not importable.
    #[test]
    fn matches_scipy() {
        if !crate::core::reference::available("matches_scipy", &["scipy"]) {
            return;
        }
        // Uneven samples with unequal variances and sizes.
        let a: Vec<f64> = (0..37)
            .map(|i| 70.0 + ((i * 37 % 23) as f64) * 1.7 - (i % 5) as f64)
            .collect();
        let b: Vec<f64> = (0..37)
            .map(|i| 74.0 + ((i * 11 % 31) as f64) * 2.9)
            .collect();
        let b_short = &b[..29];
        let code = format!(
            "import json, scipy.stats as st\na={a:?}\nb={b:?}\nc=b[:29]\nr=[st.ttest_ind(a,c,equal_var=True), st.ttest_ind(a,c,equal_var=False), st.ttest_rel(a,b)]\nprint(json.dumps([[float(x.statistic), float(x.df), float(x.pvalue)] for x in r]))"
        );
        let want: Vec<[f64; 3]> =
            serde_json::from_str(crate::core::reference::run(&code, &[]).trim()).unwrap();
        let got = [
            student_t(&a, b_short).unwrap(),
            welch_t(&a, b_short).unwrap(),
            paired_t(&a, &b).unwrap(),
        ];
        for (g, w) in got.iter().zip(&want) {
            assert!(
                close(g.t, w[0], 1e-10),
                "{:?} t {} vs {}",
                g.kind,
                g.t,
                w[0]
            );
            assert!(
                close(g.df, w[1], 1e-10),
                "{:?} df {} vs {}",
                g.kind,
                g.df,
                w[1]
            );
            assert!(close(g.p, w[2], 1e-8), "{:?} p {} vs {}", g.kind, g.p, w[2]);
        }
    }
}
