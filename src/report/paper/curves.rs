//! The curve figures of the paper's report: the ConvNets' learning curves, the discard curves
//! of the MC-dropout model (§7.6) and the error-threshold curves (§8.3), each writing its files
//! and appending its section of the README. Section numbers are those of docs/original-code.md.
//! Units: mm.

use super::super::build::{figure_section, tables_of, Out};
use super::super::figures::{self, method_color, method_dashed, Axes, Band, Line};
use super::super::input::Row;
use super::super::tables::{convergence_of, Table1Line};
use super::super::ReportError;
use crate::eval::convergence;
use crate::eval::curves::{discard_curve, error_threshold_curve, N_DISCARD_THRESHOLDS};
use crate::eval::{errors, errors_and_stds, Method, Selection};
use plotters::style::RGBColor;
use std::fmt::Write as _;

/// The uncertainty-discard curve and its complement (§7.6) of the MC-dropout model `m`:
/// `discard_curve.csv`, `discard_curve.png|svg`, `discard_complement.png|svg` and their section.
pub(super) fn discard_curves(
    m: Method,
    row: &Row,
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let (e, sd) = errors_and_stds(&tables_of(row), Selection::main(None));
    let dc = discard_curve(&e, &sd, N_DISCARD_THRESHOLDS);
    let mut csv = String::from(
        "threshold_mm,kept_fraction,kept_mpjpe_mm,discarded_fraction,discarded_mpjpe_mm\n",
    );
    for i in 0..dc.threshold_mm.len() {
        let _ = writeln!(
            csv,
            "{},{},{},{},{}",
            dc.threshold_mm[i],
            dc.kept_fraction[i],
            dc.kept_mpjpe_mm[i],
            dc.discarded_fraction[i],
            dc.discarded_mpjpe_mm[i]
        );
    }
    out.write("discard_curve.csv", &csv)?;
    let max_tau = dc.threshold_mm.first().copied().unwrap_or(0.0);
    let x_max = if max_tau <= 300.0 { 300.0 } else { max_tau };
    let kept_max = dc.kept_mpjpe_mm.iter().copied().fold(0.0f64, f64::max);
    let disc_max = dc.discarded_mpjpe_mm.iter().copied().fold(0.0f64, f64::max);
    let _ = writeln!(
        s,
        "## Discarding joints with higher uncertainty (§7.6), model {}\n",
        m.label()
    );
    for (stem, frac, mpjpe, what, y2max) in [
        (
            "discard_curve",
            &dc.kept_fraction,
            &dc.kept_mpjpe_mm,
            "remaining",
            if kept_max <= 100.0 {
                100.0
            } else {
                1.1 * kept_max
            },
        ),
        (
            "discard_complement",
            &dc.discarded_fraction,
            &dc.discarded_mpjpe_mm,
            "discarded",
            if disc_max <= 500.0 {
                500.0
            } else {
                1.1 * disc_max
            },
        ),
    ] {
        let axes = Axes {
            title: format!(
                "{}: joints {what} vs MC-dropout std threshold {note}",
                m.label()
            ),
            x_desc: format!(
                "Std. dev. threshold (mm) for discarding data, V = MC dropout passes ({} joints)",
                dc.n
            ),
            x: (0.0, x_max),
            y_desc: format!("Fraction of joints {what}"),
            y: (0.0, 1.0),
            y2: Some((format!("MPJPE of {what} joints (mm)"), (0.0, y2max))),
            legend_upper: false,
            x_integers: false,
        };
        let pts = |v: &Vec<f64>| {
            dc.threshold_mm
                .iter()
                .copied()
                .zip(v.iter().copied())
                .collect::<Vec<_>>()
        };
        let l = vec![
            Line {
                label: format!("fraction {what}"),
                color: RGBColor(0, 128, 0),
                dashed: true,
                width: 4,
                points: pts(frac),
                secondary: false,
            },
            Line {
                label: format!("MPJPE {what}"),
                color: RGBColor(0, 0, 255),
                dashed: false,
                width: 4,
                points: pts(mpjpe),
                secondary: true,
            },
        ];
        out.figure(figures::lines(&out.stem(stem), (800, 450), &axes, &l)?);
        figure_section(s, &format!("Joints {what}"), stem, &format!("Fraction and MPJPE of the joints {what} against the std threshold τ ({} thresholds; data: [discard_curve.csv](discard_curve.csv)). {note}", N_DISCARD_THRESHOLDS));
    }
    Ok(())
}

/// The error-threshold curves (§8.3), every method that was run: `error_threshold.csv`,
/// `error_threshold.png|svg` (≤ threshold), `error_threshold_above.png|svg` (> threshold) and
/// their section.
pub(super) fn threshold_curves(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let mut csv = String::from("method,threshold_mm,within_fraction,above_fraction\n");
    let mut within = Vec::new();
    let mut above = Vec::new();
    for l in lines {
        let Some(r) = l.row.filter(|r| !r.folds.is_empty()) else {
            continue;
        };
        let e = errors(&tables_of(r), Selection::main(None));
        let tc = error_threshold_curve(&e, 300.0, 1.0);
        for i in 0..tc.threshold_mm.len() {
            let _ = writeln!(
                csv,
                "{},{},{},{}",
                l.method.label(),
                tc.threshold_mm[i],
                tc.within_fraction[i],
                tc.above_fraction[i]
            );
        }
        let mk = |v: &Vec<f64>| Line {
            label: l.method.label().to_string(),
            color: method_color(l.method),
            dashed: method_dashed(l.method),
            width: 2,
            points: tc
                .threshold_mm
                .iter()
                .copied()
                .zip(v.iter().copied())
                .collect(),
            secondary: false,
        };
        within.push(mk(&tc.within_fraction));
        above.push(mk(&tc.above_fraction));
    }
    out.write("error_threshold.csv", &csv)?;
    let _ = writeln!(s, "## Error-threshold curves (§8.3)\n");
    for (stem, ls, what) in [
        ("error_threshold", &within, "≤"),
        ("error_threshold_above", &above, ">"),
    ] {
        let axes = Axes {
            title: format!("Fraction of joints with error {what} threshold {note}"),
            x_desc: "Error threshold (mm)".into(),
            x: (0.0, 300.0),
            y_desc: format!("Fraction of joints, error {what} threshold"),
            y: (0.0, 1.0),
            y2: None,
            legend_upper: false,
            x_integers: false,
        };
        out.figure(figures::lines(&out.stem(stem), (800, 450), &axes, ls)?);
        figure_section(
            s,
            &format!("error {what} threshold"),
            stem,
            &format!("Main test set, both postures, every method that was run (data: [error_threshold.csv](error_threshold.csv)). {note}"),
        );
    }
    Ok(())
}

/// One epoch of a ConvNet row's learning curve over its folds.
struct CurvePoint {
    epoch: usize,
    /// Mean over folds of the held-out MPJPE (mm).
    mean: f64,
    /// Sample std over folds (NaN for one fold).
    sd: f64,
    folds: usize,
}

/// A ConvNet row's learning curve, for the epochs every fold recorded one.
fn learning_curve(r: &Row) -> Vec<CurvePoint> {
    let n = r.folds.len();
    let mut by_epoch: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    for f in &r.folds {
        for p in &f.record.loss_curve {
            if let Some(m) = p.test_mpjpe_mm {
                by_epoch.entry(p.epoch).or_default().push(m);
            }
        }
    }
    by_epoch
        .into_iter()
        .filter(|(_, v)| v.len() == n)
        .map(|(epoch, v)| {
            let mean = v.iter().sum::<f64>() / n as f64;
            let sd = if n > 1 {
                (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
            } else {
                f64::NAN
            };
            CurvePoint {
                epoch,
                mean,
                sd,
                folds: n,
            }
        })
        .collect()
}

/// The held-out MPJPE of each ConvNet after every epoch (dropout off; recorded for reporting,
/// never used to pick a model): the mean over folds with a band of ± one std over folds, the
/// convergence rule's verdict in the legend, and each baseline's Table I MPJPE as a horizontal
/// line.
pub(super) fn learning_curves(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let mut csv = String::from(
        "method,epoch,test_mpjpe_mm_fold_mean,test_mpjpe_mm_fold_std,folds,convergence,last_epochs_slope_mm_per_epoch\n",
    );
    let mut plot = Vec::new();
    let mut bands = Vec::new();
    let mut verdicts = Vec::new();
    let mut max_epoch = 0usize;
    for l in lines.iter().filter(|l| l.method.is_convnet()) {
        let Some(r) = l.row.filter(|r| !r.folds.is_empty()) else {
            continue;
        };
        let c = learning_curve(r);
        let conv = convergence_of(r);
        let (status, slope) = conv
            .as_ref()
            .map(|c| (c.status.label().to_string(), format!("{}", c.mean_slope)))
            .unwrap_or_default();
        for p in &c {
            let sd = if p.sd.is_finite() {
                format!("{}", p.sd)
            } else {
                String::new()
            };
            let _ = writeln!(
                csv,
                "{},{},{},{sd},{},{status},{slope}",
                l.method.label(),
                p.epoch,
                p.mean,
                p.folds
            );
            max_epoch = max_epoch.max(p.epoch);
        }
        if c.is_empty() {
            continue;
        }
        let label = match &conv {
            Some(v) => format!(
                "{}: {} ({:+.1} mm/epoch)",
                l.method.label(),
                v.status.label(),
                v.mean_slope
            ),
            None => l.method.label().to_string(),
        };
        if let Some(v) = &conv {
            verdicts.push(format!(
                "{} {} ({:+.2} mm/epoch)",
                l.method.label(),
                v.status.label(),
                v.mean_slope
            ));
        }
        bands.push(Band {
            color: method_color(l.method),
            points: c
                .iter()
                .map(|p| (p.epoch as f64, p.mean - p.sd, p.mean + p.sd))
                .collect(),
        });
        plot.push(Line {
            label,
            color: method_color(l.method),
            dashed: false,
            width: 2,
            points: c.iter().map(|p| (p.epoch as f64, p.mean)).collect(),
            secondary: false,
        });
    }
    if plot.is_empty() {
        return Ok(());
    }
    for l in lines.iter().filter(|l| l.method.is_baseline()) {
        if let Some(m) = l
            .scores
            .as_ref()
            .and_then(|s| s.overall.pooled)
            .map(|p| p.mean)
        {
            plot.push(Line {
                label: format!("{} (Table I)", l.method.label()),
                color: method_color(l.method),
                dashed: true,
                width: 1,
                points: vec![(1.0, m), (max_epoch as f64, m)],
                secondary: false,
            });
        }
    }
    let ys: Vec<f64> = plot
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .chain(
            bands
                .iter()
                .flat_map(|b| b.points.iter().flat_map(|p| [p.1, p.2])),
        )
        .filter(|y| y.is_finite())
        .collect();
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, 0f64), |(a, b), &y| (a.min(y), b.max(y)));
    out.write("learning_curve.csv", &csv)?;
    let _ = writeln!(
        s,
        "## Learning curves of the ConvNets
"
    );
    let axes = Axes {
        title: format!("Held-out MPJPE after each epoch {note}"),
        x_desc: "Epoch".into(),
        x: (1.0, (max_epoch as f64).max(2.0)),
        y_desc: "MPJPE on the fold's test frames (mm), dropout off".into(),
        y: ((lo * 0.9).max(0.0), hi * 1.05),
        y2: None,
        legend_upper: true,
        x_integers: true,
    };
    out.figure(figures::lines_with_bands(
        &out.stem("learning_curve"),
        (800, 450),
        &axes,
        &plot,
        &bands,
    )?);
    figure_section(
        s,
        "held-out MPJPE per epoch",
        "learning_curve",
        &format!("The mean over folds of each ConvNet's MPJPE on its fold's main test frames after every epoch, with dropout off (the MC-dropout estimate of Table I averages 25 passes instead), and a band of ± one std over folds; recorded for this figure only, never used to choose a model or an epoch. The convergence rule (docs/profiles.md: the least-squares slope over each fold's last {window} epochs, averaged over folds, within ±{tol} mm/epoch) gives: {verdicts}. Dashed: the baselines' Table I MPJPE. Data: [learning_curve.csv](learning_curve.csv). {note}",
            window = convergence::WINDOW,
            tol = convergence::TOLERANCE_MM_PER_EPOCH,
            verdicts = if verdicts.is_empty() { "no verdict (runs shorter than the window)".to_string() } else { verdicts.join("; ") }),
    );
    Ok(())
}
