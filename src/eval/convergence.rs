//! Whether a ConvNet's training had converged when its budget ended, by a stated rule: per fold,
//! the least-squares slope of the held-out MPJPE (dropout off, recorded after every epoch) over
//! the last [`WINDOW`] epochs; over folds, the mean of those slopes. A mean slope within
//! ±[`TOLERANCE_MM_PER_EPOCH`] is `converged`; steeper downward is `still improving`, steeper
//! upward `getting worse`. The held-out curve is only ever reported, never used to stop or to
//! choose a model, so the rule judges a budget, not a model selection.

use super::stats::Summary;

/// The epochs the slope is fitted over (the last ones of each fold's run).
pub const WINDOW: usize = 4;
/// |mean slope| at or under this many mm per epoch counts as converged.
pub const TOLERANCE_MM_PER_EPOCH: f64 = 1.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Converged,
    StillImproving,
    GettingWorse,
}

impl Status {
    pub fn label(self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::StillImproving => "still improving",
            Self::GettingWorse => "getting worse",
        }
    }
}

/// The rule applied to one method's folds.
#[derive(Clone, Debug, PartialEq)]
pub struct Convergence {
    pub status: Status,
    /// Mean over folds of the last-[`WINDOW`]-epoch slope (mm per epoch).
    pub mean_slope: f64,
    /// The slope of each fold, in the order given.
    pub fold_slopes: Vec<f64>,
    /// Mean over folds of the held-out MPJPE after the last epoch (dropout off).
    pub last_epoch_mm: Summary,
}

/// Least-squares slope of y on x; None for fewer than two points or no spread in x.
pub fn slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The rule over folds, each given as its (epoch, held-out MPJPE in mm) curve. None when a fold
/// has fewer than [`WINDOW`] recorded epochs (too short a run, or results without the curve).
pub fn assess(folds: &[Vec<(usize, f64)>]) -> Option<Convergence> {
    if folds.is_empty() {
        return None;
    }
    let mut fold_slopes = Vec::with_capacity(folds.len());
    let mut last = Vec::with_capacity(folds.len());
    for curve in folds {
        let mut c = curve.clone();
        c.sort_by_key(|p| p.0);
        if c.len() < WINDOW {
            return None;
        }
        let tail: Vec<(f64, f64)> = c[c.len() - WINDOW..]
            .iter()
            .map(|&(e, m)| (e as f64, m))
            .collect();
        fold_slopes.push(slope(&tail)?);
        last.push(tail[WINDOW - 1].1);
    }
    let mean_slope = fold_slopes.iter().sum::<f64>() / fold_slopes.len() as f64;
    let status = if mean_slope.abs() <= TOLERANCE_MM_PER_EPOCH {
        Status::Converged
    } else if mean_slope < 0.0 {
        Status::StillImproving
    } else {
        Status::GettingWorse
    };
    Some(Convergence {
        status,
        mean_slope,
        fold_slopes,
        last_epoch_mm: Summary::of(&last)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(ys: &[f64]) -> Vec<(usize, f64)> {
        ys.iter().enumerate().map(|(i, &y)| (i + 1, y)).collect()
    }

    #[test]
    fn slope_is_least_squares() {
        assert_eq!(slope(&[(1.0, 3.0), (2.0, 5.0), (3.0, 7.0)]), Some(2.0));
        // y = 10 − x with noise that cancels: the fit keeps −1.
        let s = slope(&[(1.0, 9.5), (2.0, 7.5), (3.0, 6.5), (4.0, 6.5)]).unwrap();
        assert!((s - (-1.0)).abs() < 1e-12, "{s}");
        assert_eq!(slope(&[(1.0, 3.0)]), None);
        assert_eq!(slope(&[(2.0, 3.0), (2.0, 5.0)]), None);
    }

    #[test]
    fn the_rule_uses_the_last_four_epochs_and_the_fold_mean() {
        // Steep early, flat in the last four epochs: converged, whatever came before.
        let flat = curve(&[140.0, 110.0, 90.0, 80.0, 80.5, 79.8, 80.2, 79.9]);
        let c = assess(&[flat.clone(), flat.clone()]).unwrap();
        assert_eq!(c.status, Status::Converged);
        assert!(c.mean_slope.abs() < 0.3);
        assert!((c.last_epoch_mm.mean - 79.9).abs() < 1e-12);
        // −2 mm per epoch at the end: still improving.
        let falling = curve(&[100.0, 98.0, 96.0, 94.0, 92.0]);
        let c = assess(&[falling]).unwrap();
        assert_eq!(c.status, Status::StillImproving);
        assert!((c.mean_slope + 2.0).abs() < 1e-12);
        // One fold at −3, another at +0.5: the mean (−1.25) decides.
        let a = curve(&[50.0, 47.0, 44.0, 41.0]);
        let b = curve(&[40.0, 40.5, 41.0, 41.5]);
        let c = assess(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(c.status, Status::StillImproving);
        assert_eq!(c.fold_slopes, vec![-3.0, 0.5]);
        // Rising: getting worse; the exact tolerance counts as converged.
        assert_eq!(assess(&[b]).unwrap().status, Status::Converged);
        let rising = curve(&[40.0, 42.0, 44.0, 46.0]);
        assert_eq!(assess(&[rising]).unwrap().status, Status::GettingWorse);
        let edge = curve(&[40.0, 39.0, 38.0, 37.0]);
        assert_eq!(assess(&[edge]).unwrap().status, Status::Converged);
        // Too short a run, or no folds: no verdict.
        assert_eq!(assess(&[curve(&[1.0, 2.0, 3.0])]), None);
        assert_eq!(assess(&[]), None);
        // The order of the points does not matter.
        let mut shuffled = a.clone();
        shuffled.reverse();
        assert_eq!(assess(&[shuffled]), assess(&[a]));
    }
}
