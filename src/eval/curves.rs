//! The curves of docs/original-code.md §7.6 and §8.3.
//! - Uncertainty discard (§7.6, `dropout_std_threshold`): for 200 thresholds τ from max(s) down to
//!   0, keep the joints with MC std s ≤ τ; fraction kept (relative to the count at the largest τ)
//!   and MPJPE of the kept ones (0 when none is kept). Its complement: the joints with s ≥ τ.
//! - Error threshold (§8.3, `error_threshold`): fraction of joints with error ≤ threshold, and
//!   the complement (error > threshold), for thresholds 0…300 mm.
//!
//! Units: millimetres throughout.

use serde::Serialize;

/// §7.6: the number of thresholds the original used.
pub const N_DISCARD_THRESHOLDS: usize = 200;

/// The uncertainty-discard curve and its complement, one entry per threshold (largest first).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiscardCurve {
    /// τ, mm, from max(s) down to 0.
    pub threshold_mm: Vec<f64>,
    /// Fraction of joints with s ≤ τ.
    pub kept_fraction: Vec<f64>,
    /// MPJPE of the joints with s ≤ τ (0 where none is kept, as the original).
    pub kept_mpjpe_mm: Vec<f64>,
    /// Fraction of joints with s ≥ τ.
    pub discarded_fraction: Vec<f64>,
    /// MPJPE of the joints with s ≥ τ (0 where none is discarded).
    pub discarded_mpjpe_mm: Vec<f64>,
    /// Joints that entered the curve (finite error and std).
    pub n: usize,
}

/// §7.6 on per-(image, joint) errors `error_mm` and MC stds `std_mm` (same length; pairs with a
/// non-finite value are left out). `n_thresholds` ≥ 2 values evenly spaced from max(s) to 0.
pub fn discard_curve(error_mm: &[f64], std_mm: &[f64], n_thresholds: usize) -> DiscardCurve {
    let mut pairs: Vec<(f64, f64)> = error_mm
        .iter()
        .zip(std_mm)
        .filter(|(e, s)| e.is_finite() && s.is_finite())
        .map(|(&e, &s)| (s, e))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let n = pairs.len();
    // prefix[i] = sum of the errors of the i smallest stds.
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for (_, e) in &pairs {
        let last = *prefix.last().unwrap_or(&0.0);
        prefix.push(last + e);
    }
    let total = prefix[n];
    let max_s = pairs.last().map(|p| p.0).unwrap_or(0.0);
    let m = n_thresholds.max(2);
    let mut c = DiscardCurve {
        threshold_mm: vec![],
        kept_fraction: vec![],
        kept_mpjpe_mm: vec![],
        discarded_fraction: vec![],
        discarded_mpjpe_mm: vec![],
        n,
    };
    for i in 0..m {
        // np.linspace(max, 0, m): exact at both ends.
        let tau = if i == m - 1 {
            0.0
        } else {
            max_s - max_s * i as f64 / (m - 1) as f64
        };
        let kept = pairs.partition_point(|p| p.0 <= tau);
        let below = pairs.partition_point(|p| p.0 < tau);
        let disc = n - below;
        let frac = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        c.threshold_mm.push(tau);
        c.kept_fraction.push(frac(kept));
        c.kept_mpjpe_mm.push(if kept == 0 {
            0.0
        } else {
            prefix[kept] / kept as f64
        });
        c.discarded_fraction.push(frac(disc));
        c.discarded_mpjpe_mm.push(if disc == 0 {
            0.0
        } else {
            (total - prefix[below]) / disc as f64
        });
    }
    c
}

/// The error-threshold curve (§8.3).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ThresholdCurve {
    pub threshold_mm: Vec<f64>,
    /// Fraction of joints with error ≤ threshold.
    pub within_fraction: Vec<f64>,
    /// Fraction of joints with error > threshold.
    pub above_fraction: Vec<f64>,
    pub n: usize,
}

/// Thresholds 0, step, 2·step, … up to `max_mm` (inclusive); non-finite errors are left out.
pub fn error_threshold_curve(error_mm: &[f64], max_mm: f64, step_mm: f64) -> ThresholdCurve {
    let mut e: Vec<f64> = error_mm.iter().copied().filter(|v| v.is_finite()).collect();
    e.sort_by(|a, b| a.total_cmp(b));
    let n = e.len();
    let steps = if step_mm > 0.0 && max_mm >= 0.0 {
        (max_mm / step_mm).round() as usize
    } else {
        0
    };
    let mut c = ThresholdCurve {
        threshold_mm: vec![],
        within_fraction: vec![],
        above_fraction: vec![],
        n,
    };
    for i in 0..=steps {
        let th = i as f64 * step_mm;
        let k = e.partition_point(|&v| v <= th);
        let f = if n == 0 { 0.0 } else { k as f64 / n as f64 };
        c.threshold_mm.push(th);
        c.within_fraction.push(f);
        c.above_fraction.push(if n == 0 { 0.0 } else { 1.0 - f });
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discard_endpoints() {
        let e = [10.0, 20.0, 30.0, 40.0, 50.0];
        let s = [0.0, 1.0, 2.0, 3.0, 0.0];
        let c = discard_curve(&e, &s, N_DISCARD_THRESHOLDS);
        assert_eq!(c.threshold_mm.len(), 200);
        assert_eq!(c.threshold_mm[0], 3.0);
        assert_eq!(*c.threshold_mm.last().unwrap(), 0.0);
        // τ = max keeps everything: MPJPE of all.
        assert_eq!(c.kept_fraction[0], 1.0);
        assert!((c.kept_mpjpe_mm[0] - 30.0).abs() < 1e-12);
        // τ = 0 keeps only std = 0 (errors 10 and 50).
        assert!((c.kept_fraction[199] - 0.4).abs() < 1e-15);
        assert!((c.kept_mpjpe_mm[199] - 30.0).abs() < 1e-12);
        // Complement: at τ = max only the largest std is discarded; at τ = 0 everything.
        assert!((c.discarded_fraction[0] - 0.2).abs() < 1e-15);
        assert!((c.discarded_mpjpe_mm[0] - 40.0).abs() < 1e-12);
        assert_eq!(c.discarded_fraction[199], 1.0);
        // Monotone: fewer joints kept as τ falls.
        assert!(c.kept_fraction.windows(2).all(|w| w[0] >= w[1]));
    }

    #[test]
    fn discard_mid_threshold_matches_direct_count() {
        let e: Vec<f64> = (0..50).map(|i| (i * 7 % 13) as f64).collect();
        let s: Vec<f64> = (0..50).map(|i| (i * 3 % 11) as f64 * 0.5).collect();
        let c = discard_curve(&e, &s, 11);
        for (k, &tau) in c.threshold_mm.iter().enumerate() {
            let kept: Vec<f64> = e
                .iter()
                .zip(&s)
                .filter(|(_, &v)| v <= tau)
                .map(|(&x, _)| x)
                .collect();
            assert!((c.kept_fraction[k] - kept.len() as f64 / 50.0).abs() < 1e-15);
            let m = if kept.is_empty() {
                0.0
            } else {
                kept.iter().sum::<f64>() / kept.len() as f64
            };
            assert!((c.kept_mpjpe_mm[k] - m).abs() < 1e-9);
        }
    }

    #[test]
    fn discard_of_nothing_is_zero() {
        let c = discard_curve(&[], &[], 5);
        assert_eq!(c.n, 0);
        assert!(c.kept_fraction.iter().all(|&f| f == 0.0));
    }

    #[test]
    fn threshold_curve_counts() {
        let c = error_threshold_curve(&[5.0, 10.0, 15.0, 400.0], 300.0, 5.0);
        assert_eq!(c.threshold_mm.len(), 61);
        assert_eq!(c.within_fraction[0], 0.0);
        assert_eq!(c.within_fraction[1], 0.25);
        assert_eq!(c.within_fraction[2], 0.5);
        assert_eq!(*c.within_fraction.last().unwrap(), 0.75);
        assert_eq!(*c.above_fraction.last().unwrap(), 0.25);
    }
}
