//! The ablation report (any input with a sweep): one row per (spec, sweep point), one function
//! per artefact, each writing its files and appending its section of the README: the table (Δ
//! against a baseline row, the spread over shared folds, a paired t-test over shared folds with
//! the 95 % interval of the fold-paired Δ and its minimum detectable difference), the
//! bar figure, the time per row, and the uncertainty-discard curves of the rows with MC-dropout
//! stds (docs/original-code.md §7.6). Units: mm, seconds.

use super::build::{figure_section, table_section, tables_of, Out, ReportOptions};
use super::figures::{self, Axes, BarSeries, Line};
use super::input::{Collected, Row};
use super::tables::{self, AblationLine};
use super::ReportError;
use crate::eval::curves::{discard_curve, N_DISCARD_THRESHOLDS};
use crate::eval::{errors_and_stds, Selection};
use plotters::style::RGBColor;
use std::fmt::Write as _;

/// Every artefact of the ablation report; returns the README's body. `note` (the provenance
/// note) goes on every table and figure.
pub(super) fn ablation_report(
    c: &Collected,
    note: &str,
    opts: &ReportOptions,
    out: &mut Out,
) -> Result<String, ReportError> {
    let baseline = baseline_row(c, opts)?;
    let lines = tables::ablation(&c.rows, baseline);
    let mut s = String::new();
    ablation_table(&lines, note, out, &mut s)?;
    let groups: Vec<String> = lines
        .iter()
        .map(|l| {
            if l.label.is_empty() {
                l.spec_name.clone()
            } else {
                l.label.clone()
            }
        })
        .collect();
    ablation_bars(&lines, &groups, baseline, note, out, &mut s)?;
    ablation_timing(c, &groups, note, out, &mut s)?;
    ablation_discard(c, &groups, note, out, &mut s)?;
    Ok(s)
}

/// The index of the baseline row: `--baseline` (a row label, sweep point label or spec name), by
/// default the first row.
fn baseline_row(c: &Collected, opts: &ReportOptions) -> Result<usize, ReportError> {
    match &opts.baseline {
        Some(b) => c
            .rows
            .iter()
            .position(|r| r.label() == *b || r.point == *b || r.spec_name == *b)
            .ok_or_else(|| ReportError::Input {
                path: opts.inputs.first().cloned().unwrap_or_default(),
                msg: format!(
                    "--baseline `{b}` is none of the rows: {}",
                    c.rows
                        .iter()
                        .map(|r| r.label())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        None => Ok(0),
    }
}

/// The ablation table: `ablation.md|tex|csv` and its section.
fn ablation_table(
    lines: &[AblationLine],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let t = tables::ablation_table(lines, note);
    out.table("ablation", &t)?;
    table_section(s, "Ablation table", "ablation", &t);
    Ok(())
}

/// The overall MPJPE of each row as bars (std of the per-fold MPJPEs): `ablation_bars.png|svg`
/// and its section.
fn ablation_bars(
    lines: &[AblationLine],
    groups: &[String],
    baseline: usize,
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let series = vec![BarSeries {
        label: "overall MPJPE (± std over folds)".into(),
        color: RGBColor(0, 0, 255),
        mean: lines
            .iter()
            .map(|l| {
                l.scores
                    .as_ref()
                    .and_then(|s| s.overall.pooled)
                    .map(|p| p.mean)
                    .unwrap_or(f64::NAN)
            })
            .collect(),
        std: lines
            .iter()
            .map(|l| {
                l.scores
                    .as_ref()
                    .map(|s| s.overall.fold_std)
                    .unwrap_or(f64::NAN)
            })
            .collect(),
    }];
    // Wide enough that the longest point label fits under its bar (~7 px a character).
    let longest = groups.iter().map(|g| g.chars().count()).max().unwrap_or(0) as u32;
    let width = (200 + (7 * longest).max(120) * groups.len() as u32).clamp(600, 4000);
    out.figure(figures::grouped_bars(
        &out.stem("ablation_bars"),
        (width, 420),
        &format!("MPJPE per sweep point {note}"),
        "MPJPE, both postures (mm)",
        groups,
        &series,
        false,
        true,
    )?);
    figure_section(
        s,
        "MPJPE per row",
        "ablation_bars",
        &format!(
            "Overall MPJPE of each row (bars: std of the per-fold MPJPEs); baseline: {}. {note}",
            groups.get(baseline).cloned().unwrap_or_default()
        ),
    );
    Ok(())
}

/// Per row: training (fit) and prediction time as the units recorded them (`timings`), per
/// test frame, mean over folds: `ablation_timing.md|csv` and its section. Answers "what does V
/// (or a bigger mat) cost", next to what it buys.
fn ablation_timing(
    c: &Collected,
    groups: &[String],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let secs = |r: &Row,
                of: fn(&crate::results::Timings) -> Option<f64>,
                per_frame: bool|
     -> Option<f64> {
        let v: Vec<f64> = r
            .folds
            .iter()
            .filter_map(|f| {
                let x = of(&f.record.timings)?;
                Some(if per_frame {
                    x / (f.record.n_test_frames.max(1) as f64)
                } else {
                    x
                })
            })
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let fmt = |x: Option<f64>, scale: f64, digits: usize| {
        x.map(|x| format!("{:.*}", digits, x * scale))
            .unwrap_or_else(|| "–".into())
    };
    let wall = |r: &Row| -> Option<f64> {
        let v: Vec<f64> = r
            .folds
            .iter()
            .map(|f| f.record.provenance.wall_seconds)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut md = String::from("| row | folds | unit wall (s per fold) | train / fit (s per fold) | predict (s per fold) | predict (ms per test frame) |\n|---|---|---|---|---|---|\n");
    let mut csv =
        String::from("row,folds,wall_seconds,train_seconds,predict_seconds,predict_ms_per_frame\n");
    for (r, g) in c.rows.iter().zip(groups) {
        let train = secs(r, |t| t.fit_s, false);
        let pred = secs(r, |t| t.predict_s, false);
        let per = secs(r, |t| t.predict_s, true);
        let _ = writeln!(
            md,
            "| {g} | {} | {} | {} | {} | {} |",
            r.folds.len(),
            fmt(wall(r), 1.0, 1),
            fmt(train, 1.0, 1),
            fmt(pred, 1.0, 1),
            fmt(per, 1000.0, 2)
        );
        let _ = writeln!(
            csv,
            "\"{g}\",{},{},{},{},{}",
            r.folds.len(),
            fmt(wall(r), 1.0, 3),
            fmt(train, 1.0, 3),
            fmt(pred, 1.0, 3),
            fmt(per, 1000.0, 4)
        );
    }
    out.write("ablation_timing.md", &md)?;
    out.write("ablation_timing.csv", &csv)?;
    let _ = writeln!(s, "## Time per row\n\nWall time recorded by each unit, mean over its folds (2-core CPU unless the provenance says otherwise). {note}\n\n{md}");
    Ok(())
}

/// The uncertainty-discard curve (§7.6) of every row that has MC-dropout stds, overlaid:
/// `ablation_discard.csv`, `ablation_discard.png|svg` and its section (nothing without such a
/// row).
fn ablation_discard(
    c: &Collected,
    groups: &[String],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    const COLORS: [RGBColor; 8] = [
        RGBColor(0, 0, 255),
        RGBColor(255, 0, 0),
        RGBColor(0, 128, 0),
        RGBColor(255, 140, 0),
        RGBColor(128, 0, 128),
        RGBColor(0, 160, 160),
        RGBColor(120, 120, 120),
        RGBColor(0, 0, 0),
    ];
    let mut lines = Vec::new();
    let mut csv = String::from("row,threshold_mm,kept_fraction,kept_mpjpe_mm\n");
    let mut y2max: f64 = 100.0;
    for (i, (r, g)) in c.rows.iter().zip(groups).enumerate() {
        let tabs = tables_of(r);
        let (e, sd) = errors_and_stds(&tabs, Selection::main(None));
        if e.is_empty() {
            continue;
        }
        let dc = discard_curve(&e, &sd, N_DISCARD_THRESHOLDS);
        for k in 0..dc.threshold_mm.len() {
            let _ = writeln!(
                csv,
                "\"{g}\",{},{},{}",
                dc.threshold_mm[k], dc.kept_fraction[k], dc.kept_mpjpe_mm[k]
            );
        }
        y2max = y2max.max(
            1.1 * dc
                .kept_mpjpe_mm
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .fold(0.0f64, f64::max),
        );
        let color = COLORS[i % COLORS.len()];
        let pts = |v: &Vec<f64>| {
            dc.threshold_mm
                .iter()
                .copied()
                .zip(v.iter().copied())
                .filter(|p| p.1.is_finite())
                .collect::<Vec<_>>()
        };
        lines.push(Line {
            label: format!("{g}: fraction kept"),
            color,
            dashed: true,
            width: 2,
            points: pts(&dc.kept_fraction),
            secondary: false,
        });
        lines.push(Line {
            label: format!("{g}: MPJPE kept"),
            color,
            dashed: false,
            width: 2,
            points: pts(&dc.kept_mpjpe_mm),
            secondary: true,
        });
    }
    if lines.is_empty() {
        return Ok(());
    }
    out.write("ablation_discard.csv", &csv)?;
    let x_max = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max)
        .max(1.0);
    let axes = Axes {
        title: format!("Joints kept vs MC-dropout std threshold, per row {note}"),
        x_desc: "Std. dev. threshold (mm) for discarding joints".into(),
        x: (0.0, x_max),
        y_desc: "Fraction of joints kept (dashed)".into(),
        y: (0.0, 1.0),
        y2: Some(("MPJPE of kept joints, mm (solid)".into(), (0.0, y2max))),
        legend_upper: false,
        x_integers: false,
    };
    out.figure(figures::lines(
        &out.stem("ablation_discard"),
        (900, 500),
        &axes,
        &lines,
    )?);
    figure_section(s, "Uncertainty-discard curves per row (§7.6)", "ablation_discard", &format!("Fraction (dashed) and MPJPE (solid) of the joints kept against the std threshold, one colour per row (data: [ablation_discard.csv](ablation_discard.csv)). {note}"));
    Ok(())
}
