//! Participant-level inference: the tests a reviewer can trust beside the paper's own (paper §V;
//! docs/original-code.md §7.4). The paper compares methods with unpaired t-tests over the pooled
//! (image, joint) errors, which treats every error as independent; the errors of one person are
//! strongly correlated, so those tests count thousands of observations where the study has a
//! handful of held-out people. Here the unit of inference is the held-out participant (fold):
//!
//! - [`compare_paired`]: two methods run on the same folds; the per-fold paired difference of
//!   MPJPE, its mean, a 95 % CI (Student t over folds), a participant-level bootstrap CI
//!   (held-out participants resampled with replacement), the paired t, df and p, and the minimum
//!   detectable difference;
//! - [`clustered_difference`]: where both methods predicted the same frames, the frame-paired
//!   difference with a cluster-robust (CR1) standard error, clustered by participant, so that the
//!   interval comes from the variability between participants, not the frame count;
//! - [`bootstrap_pooled_ci`]: a method's MPJPE with a 95 % participant-bootstrap interval (the
//!   participants resampled, the frames inside each kept as they are);
//! - [`mdd`]: the minimum detectable difference at α = 0.05 and 80 % power of a paired design with
//!   `n` folds, by the normal approximation with Student t quantiles,
//!   MDD = (t₁₋α/₂,ₙ₋₁ + t_power,ₙ₋₁) · s / √n, where s is the standard deviation of the per-fold
//!   differences (with seed replicates, of the per-fold seed means). It is slightly optimistic
//!   against the exact noncentral-t answer for very few folds;
//! - [`seed_replicates`]: several seeds per fold, averaged within the fold for the paired test,
//!   with the seed variance component reported beside the fold variance;
//! - [`Verdict`]: `reproduced`, `contradicted` or `inconclusive (MDD x mm)` from the 95 % t
//!   interval: a directional finding is reproduced when the interval excludes zero on the paper's
//!   side, contradicted when it excludes zero on the other side; an equivalence finding is
//!   reproduced when the interval lies inside ±margin, contradicted when it lies wholly outside.
//!
//! The bootstrap intervals are expanded percentile intervals (`percentile_interval`), which hold
//! their coverage with a few dozen participants. The verdicts use the t interval all the same:
//! with three folds a bootstrap has only ten distinct resamples and cannot reach beyond the
//! folds' own range, so it is reported beside, never decided on.
//! Units: mm.

use super::stats::{mean, var_sample};
use super::EvalError;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// The significance level of every interval and test here (95 % intervals).
pub const ALPHA: f64 = 0.05;
/// The power the minimum detectable difference is computed for.
pub const POWER: f64 = 0.8;
/// The equivalence margin of the report's equivalence findings, mm.
pub const EQUIVALENCE_MARGIN_MM: f64 = 5.0;

/// How to bootstrap: the number of resamples and the seed of their ChaCha8 stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Bootstrap {
    pub resamples: usize,
    pub seed: u64,
}

impl Default for Bootstrap {
    /// 2,000 resamples, seed 2018: what the report uses.
    fn default() -> Self {
        Self {
            resamples: 2000,
            seed: 2018,
        }
    }
}

/// A closed interval, mm; NaN ends where it cannot be computed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    pub const NAN: Interval = Interval {
        lo: f64::NAN,
        hi: f64::NAN,
    };
    pub fn is_finite(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }
    /// Whether zero lies inside (a NaN interval contains everything: nothing is excluded).
    pub fn contains(&self, x: f64) -> bool {
        (self.lo.is_nan() || self.lo <= x) && (self.hi.is_nan() || self.hi >= x)
    }
}

fn students_t(df: f64) -> Result<StudentsT, EvalError> {
    StudentsT::new(0.0, 1.0, df).map_err(|e| EvalError::Stats {
        what: format!("Student t with df = {df}"),
        msg: e.to_string(),
    })
}

/// The `p` quantile of Student's t with `df` degrees of freedom (`scipy.stats.t.ppf(p, df)`).
pub fn t_quantile(p: f64, df: f64) -> Result<f64, EvalError> {
    Ok(students_t(df)?.inverse_cdf(p))
}

/// The linear-interpolation quantile of sorted values (`numpy.quantile`'s default); NaN if empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let (i, f) = (h.floor() as usize, h - h.floor());
    if i + 1 >= sorted.len() {
        sorted[sorted.len() - 1]
    } else {
        sorted[i] + f * (sorted[i + 1] - sorted[i])
    }
}

/// The expanded percentile interval of bootstrap statistics over `n` resampled units (NaN
/// statistics left out): the quantiles α′/2 and 1 − α′/2 with α′/2 = Φ(−√(n/(n−1)) · t₁₋α/₂,ₙ₋₁)
/// (Hesterberg, "What teachers should know about the bootstrap", 2015), which undoes the plain
/// percentile interval's narrowness with few units (its spread is that of a divisor-n variance
/// and a normal quantile). With 30 units that is the 1.9 % and 98.1 % quantiles; with three, the
/// extremes.
fn percentile_interval(mut stats: Vec<f64>, n: usize) -> Result<Interval, EvalError> {
    stats.retain(|x| x.is_finite());
    if stats.is_empty() || n < 2 {
        return Ok(Interval::NAN);
    }
    stats.sort_by(f64::total_cmp);
    let nf = n as f64;
    let z = (nf / (nf - 1.0)).sqrt() * t_quantile(1.0 - ALPHA / 2.0, nf - 1.0)?;
    let tail = statrs::distribution::Normal::new(0.0, 1.0)
        .map_err(|e| EvalError::Stats {
            what: "standard normal".into(),
            msg: e.to_string(),
        })?
        .cdf(-z);
    Ok(Interval {
        lo: quantile_sorted(&stats, tail),
        hi: quantile_sorted(&stats, 1.0 - tail),
    })
}

/// `boot.resamples` draws of `n` unit indices with replacement, each passed to `stat`.
fn resample(n: usize, boot: Bootstrap, mut stat: impl FnMut(&[usize]) -> f64) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(boot.seed);
    let mut idx = vec![0usize; n];
    (0..boot.resamples)
        .map(|_| {
            for i in idx.iter_mut() {
                *i = rng.gen_range(0..n);
            }
            stat(&idx)
        })
        .collect()
}

/// The participant-bootstrap 95 % interval (expanded percentile) of the mean of per-participant
/// values (each value one participant's, e.g. its paired MPJPE difference). NaN with fewer than
/// two values.
pub fn bootstrap_mean_ci(x: &[f64], boot: Bootstrap) -> Result<Interval, EvalError> {
    percentile_interval(
        resample(x.len(), boot, |idx| {
            idx.iter().map(|&i| x[i]).sum::<f64>() / idx.len() as f64
        }),
        x.len(),
    )
}

/// One participant's (fold's) errors, summarised: their sum (mm) and count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FoldSum {
    pub sum: f64,
    pub n: usize,
}

impl FoldSum {
    pub fn of(errors: &[f64]) -> Self {
        Self {
            sum: errors.iter().sum(),
            n: errors.len(),
        }
    }
    pub fn mean(&self) -> f64 {
        self.sum / self.n as f64
    }
}

/// The pooled MPJPE (all errors of all participants averaged, Table I's number) and its 95 %
/// participant-bootstrap interval: participants resampled with replacement, the errors inside
/// each kept as they are, the pooled mean recomputed; the expanded percentile interval (NaN with
/// fewer than two participants). Participants without errors are ignored.
pub fn bootstrap_pooled_ci(folds: &[FoldSum], boot: Bootstrap) -> (f64, Interval) {
    let f: Vec<FoldSum> = folds.iter().copied().filter(|f| f.n > 0).collect();
    if f.is_empty() {
        return (f64::NAN, Interval::NAN);
    }
    let pooled = f.iter().map(|x| x.sum).sum::<f64>() / f.iter().map(|x| x.n).sum::<usize>() as f64;
    let stats = resample(f.len(), boot, |idx| {
        let (s, n) = idx
            .iter()
            .fold((0.0, 0usize), |(s, n), &i| (s + f[i].sum, n + f[i].n));
        s / n as f64
    });
    // The interval's quantiles come from Student t with df ≥ 1, which cannot fail.
    let ci = percentile_interval(stats, f.len()).unwrap_or(Interval::NAN);
    (pooled, ci)
}

/// The Student t 95 % interval of a mean with standard error `se` and `df` degrees of freedom.
fn t_interval(m: f64, se: f64, df: f64) -> Result<Interval, EvalError> {
    if df.is_nan() || df < 1.0 || !se.is_finite() {
        return Ok(Interval::NAN);
    }
    let q = t_quantile(1.0 - ALPHA / 2.0, df)?;
    Ok(Interval {
        lo: m - q * se,
        hi: m + q * se,
    })
}

/// The minimum detectable difference (mm) of a paired design with `n` units whose differences
/// have standard deviation `sd`, at two-sided level `alpha` and the given `power`: the normal
/// approximation with Student t quantiles, (t₁₋α/₂,ₙ₋₁ + t_power,ₙ₋₁) · sd / √n. NaN for n < 2
/// or a non-finite sd.
pub fn mdd(sd: f64, n: usize, alpha: f64, power: f64) -> Result<f64, EvalError> {
    if n < 2 || !sd.is_finite() {
        return Ok(f64::NAN);
    }
    let df = (n - 1) as f64;
    Ok((t_quantile(1.0 - alpha / 2.0, df)? + t_quantile(power, df)?) * sd / (n as f64).sqrt())
}

/// The MDD (mm) of a study with `n_folds` folds and `n_seeds` seeds per fold, from the between-
/// fold variance of the paired difference and the within-fold (seed) variance: the per-fold seed
/// mean then varies with `fold_var + seed_var / n_seeds`. For planning how many folds or seeds a
/// difference needs.
pub fn mdd_design(
    fold_var: f64,
    seed_var: f64,
    n_folds: usize,
    n_seeds: usize,
) -> Result<f64, EvalError> {
    let k = n_seeds.max(1) as f64;
    let seed_part = if seed_var.is_finite() { seed_var } else { 0.0 };
    mdd(
        (fold_var.max(0.0) + seed_part / k).sqrt(),
        n_folds,
        ALPHA,
        POWER,
    )
}

/// The participant-level comparison of two methods (or one per-participant difference).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedComparison {
    /// Per-fold difference a − b (mm), in fold order (seed means where there are seeds).
    pub diffs: Vec<f64>,
    pub folds: usize,
    /// Seeds per fold (the fewest any fold had); 1 without replicates.
    pub seeds: usize,
    /// Mean of the per-fold differences, mm.
    pub mean_diff: f64,
    /// Sample std (ddof 1) of the per-fold differences, mm.
    pub sd_diff: f64,
    /// Student t 95 % interval over folds.
    pub ci_t: Interval,
    /// Participant-bootstrap 95 % percentile interval (reported beside, never decided on).
    pub ci_boot: Interval,
    /// One-sample t on the differences (`scipy.stats.ttest_rel(a, b)`), df = folds − 1.
    pub t: f64,
    pub df: f64,
    /// Two-sided p.
    pub p: f64,
    /// Minimum detectable difference at α = 0.05, power 0.8, mm.
    pub mdd: f64,
    /// With seed replicates: the variance of the per-fold differences between seeds (pooled
    /// within folds), mm²; NaN without replicates.
    pub seed_var: f64,
}

/// The comparison of per-fold differences `d` (one per held-out participant). Errors with no
/// value or a non-finite one; with one fold everything but the mean is NaN.
pub fn compare_differences(d: &[f64], boot: Bootstrap) -> Result<PairedComparison, EvalError> {
    if d.is_empty() {
        return Err(EvalError::TooFew {
            what: "paired comparison".into(),
            n: 0,
            need: 1,
        });
    }
    if let Some(i) = d.iter().position(|v| !v.is_finite()) {
        return Err(EvalError::Stats {
            what: "paired comparison".into(),
            msg: format!("difference {} of fold {i} is not finite", d[i]),
        });
    }
    let n = d.len();
    let m = mean(d);
    let sd = var_sample(d).sqrt();
    let df = (n as f64) - 1.0;
    let se = sd / (n as f64).sqrt();
    let (t, p) = if n < 2 {
        (f64::NAN, f64::NAN)
    } else {
        let t = if se == 0.0 {
            if m == 0.0 {
                0.0
            } else {
                m.signum() * f64::INFINITY
            }
        } else {
            m / se
        };
        (t, super::stats::two_sided_p(t, df)?)
    };
    Ok(PairedComparison {
        diffs: d.to_vec(),
        folds: n,
        seeds: 1,
        mean_diff: m,
        sd_diff: sd,
        ci_t: t_interval(m, se, df)?,
        ci_boot: bootstrap_mean_ci(d, boot)?,
        t,
        df: if n < 2 { f64::NAN } else { df },
        p,
        mdd: mdd(sd, n, ALPHA, POWER)?,
        seed_var: f64::NAN,
    })
}

/// Method a against method b on the same folds: `a[i]`, `b[i]` the MPJPE of fold i.
pub fn compare_paired(
    a: &[f64],
    b: &[f64],
    boot: Bootstrap,
) -> Result<PairedComparison, EvalError> {
    if a.len() != b.len() {
        return Err(EvalError::Stats {
            what: "paired comparison".into(),
            msg: format!("the methods have {} and {} folds", a.len(), b.len()),
        });
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    compare_differences(&d, boot)
}

/// Seed replicates of one quantity: `values[fold][seed]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedReplicates {
    /// The mean over seeds of each fold: what the paired test uses.
    pub fold_means: Vec<f64>,
    /// The fewest seeds any fold has.
    pub seeds: usize,
    /// Sample variance (ddof 1) of the fold means, mm²: fold (participant) variance plus the
    /// seed variance divided by the seed count.
    pub fold_var: f64,
    /// The within-fold variance between seeds, pooled over folds (ddof 1 in each), mm²; NaN
    /// when no fold has two seeds.
    pub seed_var: f64,
    /// The between-fold component, `fold_var − seed_var / seeds`, floored at 0, mm².
    pub between_var: f64,
}

/// Average the seeds within each fold and split the variance into its fold and seed parts.
/// Folds without a value are left out.
pub fn seed_replicates(values: &[Vec<f64>]) -> SeedReplicates {
    let folds: Vec<&Vec<f64>> = values.iter().filter(|v| !v.is_empty()).collect();
    let fold_means: Vec<f64> = folds.iter().map(|v| mean(v)).collect();
    let seeds = folds.iter().map(|v| v.len()).min().unwrap_or(0);
    let (mut ss, mut dof) = (0.0, 0usize);
    for v in &folds {
        if v.len() >= 2 {
            ss += var_sample(v) * (v.len() - 1) as f64;
            dof += v.len() - 1;
        }
    }
    let seed_var = if dof == 0 { f64::NAN } else { ss / dof as f64 };
    let fold_var = var_sample(&fold_means);
    let between_var = if seed_var.is_finite() {
        (fold_var - seed_var / seeds.max(1) as f64).max(0.0)
    } else {
        fold_var
    };
    SeedReplicates {
        fold_means,
        seeds,
        fold_var,
        seed_var,
        between_var,
    }
}

/// Method a against b with seed replicates: `a[fold][seed]`, `b[fold][seed]` the MPJPEs. The
/// paired test runs on the per-fold seed means of the difference; the MDD is that of the design
/// run (these folds, these seeds), and `seed_var` the seed component of the difference.
pub fn compare_replicated(
    a: &[Vec<f64>],
    b: &[Vec<f64>],
    boot: Bootstrap,
) -> Result<PairedComparison, EvalError> {
    if a.len() != b.len() {
        return Err(EvalError::Stats {
            what: "paired comparison".into(),
            msg: format!("the methods have {} and {} folds", a.len(), b.len()),
        });
    }
    // Per fold, the seed mean of a minus that of b; the seed variance of the difference is the
    // sum of the two methods' seed variances over their seed counts, scaled back to one seed.
    let ra = seed_replicates(a);
    let rb = seed_replicates(b);
    let d: Vec<f64> = ra
        .fold_means
        .iter()
        .zip(&rb.fold_means)
        .map(|(x, y)| x - y)
        .collect();
    let mut c = compare_differences(&d, boot)?;
    c.seeds = ra.seeds.min(rb.seeds).max(1);
    c.seed_var = match (ra.seed_var.is_finite(), rb.seed_var.is_finite()) {
        (true, true) => ra.seed_var + rb.seed_var,
        (true, false) => ra.seed_var,
        (false, true) => rb.seed_var,
        (false, false) => f64::NAN,
    };
    Ok(c)
}

/// The frame-paired difference of two methods, clustered by participant.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClusteredDifference {
    /// Participants (clusters).
    pub clusters: usize,
    /// Paired (frame, joint) differences.
    pub n: usize,
    /// Mean of all paired differences, mm.
    pub mean_diff: f64,
    /// Cluster-robust (CR1) standard error, mm.
    pub se: f64,
    pub ci: Interval,
    pub t: f64,
    /// clusters − 1.
    pub df: f64,
    pub p: f64,
}

/// The mean of the frame-paired differences `clusters[g]` (participant g's differences a − b of
/// the same (frame, joint)s) with the cluster-robust variance
/// V = G/(G−1) · Σ_g (Σ_{i∈g} (d_i − d̄))² / N², a t reference with G − 1 degrees of freedom. With
/// equal cluster sizes this is the paired t over the participants' mean differences.
pub fn clustered_difference(clusters: &[Vec<f64>]) -> Result<ClusteredDifference, EvalError> {
    let cl: Vec<&Vec<f64>> = clusters.iter().filter(|c| !c.is_empty()).collect();
    let n: usize = cl.iter().map(|c| c.len()).sum();
    if cl.is_empty() {
        return Err(EvalError::TooFew {
            what: "clustered difference".into(),
            n: 0,
            need: 1,
        });
    }
    if cl.iter().flat_map(|c| c.iter()).any(|v| !v.is_finite()) {
        return Err(EvalError::Stats {
            what: "clustered difference".into(),
            msg: "a difference is not finite".into(),
        });
    }
    let g = cl.len() as f64;
    let m = cl.iter().flat_map(|c| c.iter()).sum::<f64>() / n as f64;
    let (se, df) = if cl.len() < 2 {
        (f64::NAN, f64::NAN)
    } else {
        let s: f64 = cl
            .iter()
            .map(|c| c.iter().map(|d| d - m).sum::<f64>().powi(2))
            .sum();
        ((g / (g - 1.0) * s).sqrt() / n as f64, g - 1.0)
    };
    let t = if se.is_finite() && se > 0.0 {
        m / se
    } else {
        f64::NAN
    };
    Ok(ClusteredDifference {
        clusters: cl.len(),
        n,
        mean_diff: m,
        se,
        ci: if df.is_finite() {
            t_interval(m, se, df)?
        } else {
            Interval::NAN
        },
        t,
        df,
        p: if t.is_finite() {
            super::stats::two_sided_p(t, df)?
        } else {
            f64::NAN
        },
    })
}

/// What a finding of the paper came to on these results.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The 95 % interval lies on the paper's side (inside the margin, for an equivalence).
    Reproduced,
    /// The 95 % interval lies on the other side (wholly outside the margin).
    Contradicted,
    /// Neither: the study could not tell; `mdd_mm` is the smallest difference it could detect.
    Inconclusive { mdd_mm: f64 },
}

impl Verdict {
    /// `reproduced`, `contradicted`, `inconclusive (MDD 21.3 mm)`.
    pub fn text(&self) -> String {
        match self {
            Self::Reproduced => "reproduced".into(),
            Self::Contradicted => "contradicted".into(),
            Self::Inconclusive { mdd_mm } if mdd_mm.is_finite() => {
                format!("inconclusive (MDD {mdd_mm:.1} mm)")
            }
            Self::Inconclusive { .. } => "inconclusive (too few folds for an interval)".into(),
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text())
    }
}

/// The verdict on a directional finding about a difference: `paper_negative` when the paper says
/// the difference is below zero (method a has the smaller error). Decided on the 95 % interval.
pub fn directional_verdict(ci: Interval, paper_negative: bool, mdd_mm: f64) -> Verdict {
    if !ci.is_finite() {
        return Verdict::Inconclusive { mdd_mm };
    }
    let (paper_side, other_side) = if paper_negative {
        (ci.hi < 0.0, ci.lo > 0.0)
    } else {
        (ci.lo > 0.0, ci.hi < 0.0)
    };
    if paper_side {
        Verdict::Reproduced
    } else if other_side {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive { mdd_mm }
    }
}

/// The verdict on an equivalence finding (the difference is within ±`margin` mm): reproduced
/// when the 95 % interval lies inside (−margin, margin), contradicted when it lies wholly outside.
pub fn equivalence_verdict(ci: Interval, margin: f64, mdd_mm: f64) -> Verdict {
    if !ci.is_finite() {
        Verdict::Inconclusive { mdd_mm }
    } else if ci.lo > -margin && ci.hi < margin {
        Verdict::Reproduced
    } else if ci.lo >= margin || ci.hi <= -margin {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive { mdd_mm }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
    }

    const BOOT: Bootstrap = Bootstrap {
        resamples: 500,
        seed: 7,
    };

    #[test]
    fn quantiles_by_hand() {
        // df = 1 is the Cauchy distribution: the 97.5 % quantile is tan(0.475π).
        let q = t_quantile(0.975, 1.0).unwrap();
        assert!(close(q, (0.475 * std::f64::consts::PI).tan(), 1e-7), "{q}");
        assert!(close(
            t_quantile(0.975, 10.0).unwrap(),
            2.228138851986,
            1e-7
        ));
        assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 1.0), 4.0);
        assert!(quantile_sorted(&[], 0.5).is_nan());
    }

    /// The folds' paired t, its interval, the t quantiles and the MDD against scipy
    /// (`scipy.stats.ttest_rel`, `scipy.stats.t.ppf`) on fixed data; skipped without scipy.
    #[test]
    fn matches_scipy() {
        if !crate::core::reference::available("inference_matches_scipy", &["scipy"]) {
            return;
        }
        let a = [81.3, 95.2, 77.9, 102.4, 88.0];
        let b = [70.1, 90.7, 79.3, 85.2, 80.4];
        let code = format!(
            "import json, numpy as np, scipy.stats as st\na=np.array({a:?})\nb=np.array({b:?})\nd=a-b\nr=st.ttest_rel(a,b)\nn=len(d)\nse=d.std(ddof=1)/np.sqrt(n)\nq=st.t.ppf(0.975,n-1)\nmdd=(q+st.t.ppf(0.8,n-1))*d.std(ddof=1)/np.sqrt(n)\nprint(json.dumps([float(r.statistic), float(r.df), float(r.pvalue), float(d.mean()-q*se), float(d.mean()+q*se), float(mdd), float(st.t.ppf(0.975,2)), float(st.t.ppf(0.8,2))]))"
        );
        let w: Vec<f64> =
            serde_json::from_str(crate::core::reference::run(&code, &[]).trim()).unwrap();
        let c = compare_paired(&a, &b, BOOT).unwrap();
        assert!(close(c.t, w[0], 1e-10), "t {} vs {}", c.t, w[0]);
        assert!(close(c.df, w[1], 1e-12));
        assert!(close(c.p, w[2], 1e-8), "p {} vs {}", c.p, w[2]);
        assert!(close(c.ci_t.lo, w[3], 1e-7), "lo {} vs {}", c.ci_t.lo, w[3]);
        assert!(close(c.ci_t.hi, w[4], 1e-7), "hi {} vs {}", c.ci_t.hi, w[4]);
        assert!(close(c.mdd, w[5], 1e-7), "mdd {} vs {}", c.mdd, w[5]);
        assert!(close(t_quantile(0.975, 2.0).unwrap(), w[6], 1e-7));
        assert!(close(t_quantile(0.8, 2.0).unwrap(), w[7], 1e-7));
    }

    #[test]
    fn three_folds_as_the_report_has() {
        // Differences 10, 20, 15.9: mean 15.3, sd 5.05, t(2) = 5.25.
        let c = compare_differences(&[10.0, 20.0, 15.9], BOOT).unwrap();
        assert_eq!((c.folds, c.df), (3, 2.0));
        assert!(close(c.mean_diff, 45.9 / 3.0, 1e-12));
        let se = c.sd_diff / 3f64.sqrt();
        let q = t_quantile(0.975, 2.0).unwrap();
        assert!(close(c.ci_t.lo, c.mean_diff - q * se, 1e-12));
        // The bootstrap of three values stays between their extremes, inside the t interval.
        assert!(c.ci_boot.lo >= 10.0 && c.ci_boot.hi <= 20.0);
        assert!(c.ci_t.lo < c.ci_boot.lo && c.ci_t.hi > c.ci_boot.hi);
        // One fold: a mean, nothing else.
        let one = compare_differences(&[4.0], BOOT).unwrap();
        assert!(one.t.is_nan() && !one.ci_t.is_finite() && one.mdd.is_nan());
        assert!(compare_differences(&[], BOOT).is_err());
        assert!(compare_paired(&[1.0, 2.0], &[1.0], BOOT).is_err());
    }

    #[test]
    fn folds_pointing_both_ways_are_inconclusive_and_a_large_consistent_gap_is_reproduced() {
        let mixed = compare_differences(&[12.0, -9.0, 4.0, -6.0], BOOT).unwrap();
        let v = directional_verdict(mixed.ci_t, true, mixed.mdd);
        assert!(matches!(v, Verdict::Inconclusive { .. }), "{v}");
        assert!(v.text().starts_with("inconclusive (MDD ") && v.text().ends_with(" mm)"));
        // a is 30 mm worse in every fold, give or take 2: the paper said a is better.
        let big = compare_differences(&[-31.0, -29.0, -30.5, -28.0], BOOT).unwrap();
        assert_eq!(
            directional_verdict(big.ci_t, true, big.mdd),
            Verdict::Reproduced
        );
        assert_eq!(
            directional_verdict(big.ci_t, false, big.mdd),
            Verdict::Contradicted
        );
        assert!(big.p < 1e-4);
    }

    #[test]
    fn equivalence_needs_the_interval_inside_the_margin() {
        let near = compare_differences(&[0.3, -0.4, 0.1, 0.2], BOOT).unwrap();
        assert_eq!(
            equivalence_verdict(near.ci_t, EQUIVALENCE_MARGIN_MM, near.mdd),
            Verdict::Reproduced
        );
        let wide = compare_differences(&[3.0, -6.0, 9.0], BOOT).unwrap();
        assert!(matches!(
            equivalence_verdict(wide.ci_t, EQUIVALENCE_MARGIN_MM, wide.mdd),
            Verdict::Inconclusive { .. }
        ));
        let far = compare_differences(&[20.0, 21.0, 19.5], BOOT).unwrap();
        assert_eq!(
            equivalence_verdict(far.ci_t, EQUIVALENCE_MARGIN_MM, far.mdd),
            Verdict::Contradicted
        );
    }

    #[test]
    fn the_mdd_shrinks_with_more_folds_and_seeds() {
        let m: Vec<f64> = [2, 3, 5, 10, 17]
            .iter()
            .map(|&n| mdd_design(100.0, 0.0, n, 1).unwrap())
            .collect();
        assert!(m.windows(2).all(|w| w[1] < w[0]), "{m:?}");
        // Large n: the normal approximation (1.96 + 0.84)·σ/√n.
        let big = mdd(10.0, 10_000, ALPHA, POWER).unwrap();
        assert!((big - 2.8016 * 10.0 / 100.0).abs() < 1e-3, "{big}");
        // Seeds reduce only the seed part.
        let one = mdd_design(25.0, 100.0, 3, 1).unwrap();
        let four = mdd_design(25.0, 100.0, 3, 4).unwrap();
        let inf = mdd_design(25.0, 0.0, 3, 1).unwrap();
        assert!(one > four && four > inf);
        assert!(mdd(5.0, 1, ALPHA, POWER).unwrap().is_nan());
    }

    #[test]
    fn seed_variance_is_split_from_fold_variance() {
        // Fold means 11, 21, 31 (var 100); within-fold seed var 1 (values ±1 around the mean).
        let v = vec![
            vec![10.0, 12.0, 11.0],
            vec![20.0, 22.0, 21.0],
            vec![30.0, 32.0, 31.0],
        ];
        let r = seed_replicates(&v);
        assert_eq!(r.fold_means, vec![11.0, 21.0, 31.0]);
        assert_eq!(r.seeds, 3);
        assert!(close(r.fold_var, 100.0, 1e-12));
        assert!(close(r.seed_var, 1.0, 1e-12));
        assert!(close(r.between_var, 100.0 - 1.0 / 3.0, 1e-12));
        // The paired test on replicates is the paired test on the seed means.
        let b = vec![vec![1.0, 1.0], vec![2.0, 4.0], vec![3.0, 3.0]];
        let c = compare_replicated(&v, &b, BOOT).unwrap();
        let direct = compare_paired(&[11.0, 21.0, 31.0], &[1.0, 3.0, 3.0], BOOT).unwrap();
        assert!(close(c.t, direct.t, 1e-12) && c.seeds == 2);
        assert!(c.seed_var > 1.0);
        let single = seed_replicates(&[vec![1.0], vec![3.0]]);
        assert!(single.seed_var.is_nan() && close(single.between_var, 2.0, 1e-12));
    }

    #[test]
    fn clustered_difference_counts_participants_not_frames() {
        // Equal cluster sizes: the paired t over the cluster means, however many frames.
        let cl: Vec<Vec<f64>> = [4.0, 9.0, -1.0]
            .iter()
            .map(|&m| {
                (0..500)
                    .map(|i| m + if i % 2 == 0 { 3.0 } else { -3.0 })
                    .collect()
            })
            .collect();
        let c = clustered_difference(&cl).unwrap();
        let means = compare_differences(&[4.0, 9.0, -1.0], BOOT).unwrap();
        assert_eq!((c.clusters, c.n, c.df), (3, 1500, 2.0));
        assert!(close(c.t, means.t, 1e-9), "{} vs {}", c.t, means.t);
        assert!(close(c.ci.lo, means.ci_t.lo, 1e-9));
        assert!(close(c.p, means.p, 1e-9));
        // An unpaired-frames view would call this certain; the clusters say it is not.
        assert!(c.ci.contains(0.0));
        assert!(clustered_difference(&[]).is_err());
        assert!(clustered_difference(&[vec![1.0, 2.0]])
            .unwrap()
            .ci
            .lo
            .is_nan());
    }

    /// Coverage of the participant-bootstrap interval of a pooled MPJPE over simulated studies
    /// with a known answer: 30 participants, each with its own offset (sd 10 mm) and 20–60
    /// frames of errors around it (sd 20 mm); the population MPJPE is 80 mm. The 95 % interval
    /// must cover it in 93–97 % of 1,000 studies (400 resamples each).
    #[test]
    fn participant_bootstrap_covers_95_percent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let person = Normal::new(0.0, 10.0).unwrap();
        let frame = Normal::new(0.0, 20.0).unwrap();
        let studies = 1000;
        let mut covered = 0;
        for s in 0..studies {
            let folds: Vec<FoldSum> = (0..30)
                .map(|_| {
                    let u = person.sample(&mut rng);
                    let n = rng.gen_range(20..=60);
                    let e: Vec<f64> = (0..n).map(|_| 80.0 + u + frame.sample(&mut rng)).collect();
                    FoldSum::of(&e)
                })
                .collect();
            let (_, ci) = bootstrap_pooled_ci(
                &folds,
                Bootstrap {
                    resamples: 400,
                    seed: s,
                },
            );
            covered += usize::from(ci.contains(80.0));
        }
        let cov = covered as f64 / studies as f64;
        assert!((0.93..=0.97).contains(&cov), "coverage {cov}");
    }

    #[test]
    fn bootstrap_is_seeded_and_a_pooled_mean_weights_frames() {
        let f = [
            FoldSum { sum: 100.0, n: 10 },
            FoldSum { sum: 600.0, n: 30 },
            FoldSum { sum: 0.0, n: 0 },
        ];
        let (m, ci) = bootstrap_pooled_ci(&f, BOOT);
        assert!(close(m, 700.0 / 40.0, 1e-12));
        assert_eq!(bootstrap_pooled_ci(&f, BOOT).1, ci);
        assert!(ci.lo >= 10.0 && ci.hi <= 20.0 && ci.lo < ci.hi);
        assert!(bootstrap_pooled_ci(&[], BOOT).0.is_nan());
    }
}
