//! The paper's report (inputs without a sweep): one function per artefact, each writing its files
//! and appending its section of the README, in the order the page shows them: the findings
//! checked, Table I (paper §V, Table I), the ConvNets' learning curves, the per-joint figures (§8.2), the t-tests (§7.4), the
//! uncertainty test (§7.5), the discard curves (§7.6), a pressure map per posture with the
//! estimate and its MC samples (§8.7, paper Fig. 7), the error-threshold curves (§8.3) and
//! `summary.json`. Section numbers are those of docs/original-code.md. Units: mm.

use super::build::{figure_section, table_section, tables_of, Out};
use super::figures::{self, method_color, method_dashed, Axes, BarSeries, Line};
use super::input::{Collected, Row};
use super::tables::{self, method_rows, Table1Line, TestLine};
use super::ReportError;
use crate::data::{Posture, MARKER_LABELS, MARKER_NAMES};
use crate::eval::curves::{discard_curve, error_threshold_curve, N_DISCARD_THRESHOLDS};
use crate::eval::paper_numbers::{
    PAPER_SEATED_MEAN_MM, PAPER_SEATED_STD_MM, PAPER_SUPINE_MEAN_MM, PAPER_SUPINE_STD_MM,
};
use crate::eval::uncertainty::uncertainty_test;
use crate::eval::{errors, errors_and_stds, per_joint, Method, Selection};
use plotters::style::RGBColor;
use std::fmt::Write as _;

/// Every artefact of the paper's report; returns the README's body. `note` (the provenance
/// note) goes on every table and figure.
pub(super) fn paper_report(
    c: &Collected,
    note: &str,
    out: &mut Out,
) -> Result<String, ReportError> {
    let lines = method_rows(&c.rows);
    let mut s = String::new();
    // The findings lead the page; they write no file.
    s.push_str(&findings(&lines, note));
    table_i(&lines, note, out, &mut s)?;
    learning_curves(&lines, note, out, &mut s)?;
    per_joint_figures(&lines, note, out, &mut s)?;
    let tests = significance_tests(&lines, note, out, &mut s)?;
    // Uncertainty test and discard curves: from the MC-dropout model.
    match uncertainty_row(&lines) {
        Some((m, row)) => {
            uncertainty_test_table(m, row, note, out, &mut s)?;
            discard_curves(m, row, note, out, &mut s)?;
        }
        None => {
            let _ = writeln!(
                s,
                "## Uncertainty (§7.5, §7.6)\n\nNot computed: no ConvNet results with MC-dropout stds were found.\n"
            );
        }
    }
    pressure_maps(&lines, note, out, &mut s)?;
    threshold_curves(&lines, note, out, &mut s)?;
    summary_json(&lines, &tests, note, out)?;
    Ok(s)
}

/// The row whose figure-specific data we draw: STVL first (the original's choice), then the other
/// ConvNets, then anything with MC stds.
pub(super) fn uncertainty_row<'a>(lines: &[Table1Line<'a>]) -> Option<(Method, &'a Row)> {
    let has_std = |r: &Row| {
        r.folds
            .iter()
            .any(|f| f.table.std_mm.iter().any(|s| s.is_some()))
    };
    for m in [
        Method::KinRegr,
        Method::Direct,
        Method::KinConst,
        Method::Knn,
        Method::Lrr,
        Method::Krr,
        Method::MeanPose,
    ] {
        if let Some(r) = lines
            .iter()
            .find(|l| l.method == m)
            .and_then(|l| l.row)
            .filter(|r| has_std(r))
        {
            return Some((m, r));
        }
    }
    None
}

/// The row whose stored showcase frames the pressure maps show: the MC-dropout model if there is
/// one, else the best-placed method with stored showcases.
fn showcase_row<'a>(lines: &[Table1Line<'a>]) -> Option<(Method, &'a Row)> {
    uncertainty_row(lines).or_else(|| {
        [
            Method::KinRegr,
            Method::Direct,
            Method::KinConst,
            Method::Krr,
            Method::Knn,
            Method::Lrr,
            Method::MeanPose,
        ]
        .into_iter()
        .find_map(|m| {
            lines
                .iter()
                .find(|l| l.method == m)
                .and_then(|l| l.row)
                .filter(|r| r.folds.iter().any(|f| !f.record.showcase.is_empty()))
                .map(|r| (m, r))
        })
    })
}

/// Table I (paper §V, Table I; §7.3): `table1.md|tex|csv` and its section.
fn table_i(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    // Under an evaluation protocol (an imported public dataset) the paper's numbers, made on its
    // own recorded study, are not a comparison: the columns stay empty.
    let t1 = tables::table1_with(lines, note, !note.contains(", protocol "));
    out.table("table1", &t1)?;
    table_section(s, "Table I: MPJPE", "table1", &t1);
    Ok(())
}

/// The per-joint error figures (§8.2), one per posture, every method that was run, and their
/// numbers with the paper's in `per_joint.csv`.
fn per_joint_figures(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let _ = writeln!(s, "## Per-joint error (docs/original-code.md §8.2)\n");
    let mut csv =
        String::from("method,posture,joint,n,mean_mm,std_mm,paper_mean_mm,paper_std_mm\n");
    for (posture, paper_mean, paper_std, name) in [
        (
            Posture::Supine,
            &PAPER_SUPINE_MEAN_MM,
            &PAPER_SUPINE_STD_MM,
            "Supine",
        ),
        (
            Posture::Seated,
            &PAPER_SEATED_MEAN_MM,
            &PAPER_SEATED_STD_MM,
            "Seated",
        ),
    ] {
        let mut series = Vec::new();
        for l in lines {
            let pj = l
                .row
                .filter(|r| !r.folds.is_empty())
                .map(|r| per_joint(&tables_of(r), Some(posture)));
            for j in 0..MARKER_NAMES.len() {
                let sj = pj.as_ref().and_then(|p| p[j]);
                let (pm, ps) = l
                    .method
                    .paper_index()
                    .map(|i| (paper_mean[i][j].to_string(), paper_std[i][j].to_string()))
                    .unwrap_or_default();
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{pm},{ps}",
                    l.method.label(),
                    posture.name(),
                    MARKER_NAMES[j],
                    sj.map(|x| x.n).unwrap_or(0),
                    sj.map(|x| x.mean.to_string()).unwrap_or_default(),
                    sj.map(|x| x.std.to_string()).unwrap_or_default()
                );
            }
            if let Some(pj) = pj {
                series.push(BarSeries {
                    label: l.method.label().to_string(),
                    color: method_color(l.method),
                    mean: pj
                        .iter()
                        .map(|x| x.map(|x| x.mean).unwrap_or(f64::NAN))
                        .collect(),
                    std: pj
                        .iter()
                        .map(|x| x.map(|x| x.std).unwrap_or(f64::NAN))
                        .collect(),
                });
            }
        }
        let stem = format!("per_joint_{}", posture.name());
        let groups: Vec<String> = MARKER_LABELS.iter().map(|s| s.to_string()).collect();
        let title = format!("{name} posture: per-joint error {note}");
        out.figure(figures::grouped_bars(
            &out.stem(&stem),
            (1100, 400),
            &title,
            &format!("{name} posture joint position error (mm)"),
            &groups,
            &series,
            true,
            false,
        )?);
        figure_section(
            s,
            name,
            &stem,
            &format!(
                "Mean and std (bars) of the per-joint error, {} test images, every method that was run. {note}",
                posture.name()
            ),
        );
    }
    out.write("per_joint.csv", &csv)?;
    let _ = writeln!(
        s,
        "Numbers (with the paper's): [per_joint.csv](per_joint.csv)\n"
    );
    Ok(())
}

/// The t-tests between methods (§7.4): `significance.md|tex|csv` and its section when any test
/// could be run; returns the tests (for `summary.json`).
fn significance_tests(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<Vec<TestLine>, ReportError> {
    let tests = tables::significance(lines);
    if !tests.is_empty() {
        let t = tables::significance_table(&tests, note);
        out.table("significance", &t)?;
        table_section(s, "Significance tests (§7.4)", "significance", &t);
    }
    Ok(tests)
}

/// The uncertainty test (§7.5) of the MC-dropout model `m` (its row `row`):
/// `uncertainty_test.md|tex|csv` and its section, or a note when there are no leg-in-the-air /
/// leg-on-the-mat test frames.
fn uncertainty_test_table(
    m: Method,
    row: &Row,
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let urows = uncertainty_test(&tables_of(row));
    if urows.iter().any(|r| r.air.is_some() || r.mat.is_some()) {
        let t = tables::uncertainty_table(&urows, m, note);
        out.table("uncertainty_test", &t)?;
        table_section(s, "Uncertainty test (§7.5)", "uncertainty_test", &t);
    } else {
        let _ = writeln!(
            s,
            "## Uncertainty test (§7.5)\n\nNot computed: the {} results have no leg-in-the-air / leg-on-the-mat test frames.\n",
            m.label()
        );
    }
    Ok(())
}

/// The uncertainty-discard curve and its complement (§7.6) of the MC-dropout model `m`:
/// `discard_curve.csv`, `discard_curve.png|svg`, `discard_complement.png|svg` and their section.
fn discard_curves(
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

/// Pressure maps with the estimate (and its MC samples), one per posture (paper Fig. 7; §8.7):
/// `pressure_<posture>.png|svg` from the showcase row's stored frames, and their section.
fn pressure_maps(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let Some((m, row)) = showcase_row(lines) else {
        return Ok(());
    };
    let mut drawn = Vec::new();
    for posture in [Posture::Supine, Posture::Seated] {
        let ok = |x: &&crate::results::Showcase| {
            x.posture == posture.name() && x.pressure.len() == x.rows * x.cols && x.rows > 0
        };
        let all = || row.folds.iter().flat_map(|f| f.record.showcase.iter());
        let sc = all()
            .filter(ok)
            .find(|x| x.mc.is_some())
            .or_else(|| all().find(ok));
        if let Some(sc) = sc {
            let stem = format!("pressure_{}", posture.name());
            let title = format!(
                "{}: p{} frame {} ({})",
                m.label(),
                sc.participant,
                sc.frame,
                posture.name()
            );
            out.figure(figures::showcase(&out.stem(&stem), sc, &title)?);
            drawn.push((stem, sc.participant, sc.frame, posture, sc.mc.is_some()));
        }
    }
    if !drawn.is_empty() {
        let _ = writeln!(
            s,
            "## Pressure maps with the estimate and its MC-dropout samples (paper Fig. 7)\n"
        );
        for (stem, p, f, posture, mc) in drawn {
            let cloud = if mc {
                ", MC-dropout samples (orange)"
            } else {
                " (this model stores no MC-dropout samples)"
            };
            figure_section(s, posture.name(), &stem, &format!("{} estimate (yellow, with skeleton), ground truth (green){cloud} over the pressure image of participant {p}, frame {f}; colormap bwr 0–100. {note}", m.label()));
        }
    }
    Ok(())
}

/// The error-threshold curves (§8.3), every method that was run: `error_threshold.csv`,
/// `error_threshold.png|svg` (≤ threshold), `error_threshold_above.png|svg` (> threshold) and
/// their section.
fn threshold_curves(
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

/// A ConvNet row's learning curve: (epoch, mean over folds of the held-out MPJPE in mm, folds),
/// for the epochs every fold recorded one.
pub(super) fn learning_curve(r: &Row) -> Vec<(usize, f64, usize)> {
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
        .map(|(e, v)| (e, v.iter().sum::<f64>() / n as f64, n))
        .collect()
}

/// The held-out MPJPE of each ConvNet after every epoch (dropout off; recorded for reporting,
/// never used to pick a model), with each baseline's Table I MPJPE as a horizontal line.
fn learning_curves(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<(), ReportError> {
    let mut csv = String::from("method,epoch,test_mpjpe_mm_fold_mean,folds\n");
    let mut plot = Vec::new();
    let mut max_epoch = 0usize;
    for l in lines.iter().filter(|l| l.method.is_convnet()) {
        let Some(r) = l.row.filter(|r| !r.folds.is_empty()) else {
            continue;
        };
        let c = learning_curve(r);
        for (e, m, n) in &c {
            let _ = writeln!(csv, "{},{e},{m},{n}", l.method.label());
            max_epoch = max_epoch.max(*e);
        }
        if !c.is_empty() {
            plot.push(Line {
                label: l.method.label().to_string(),
                color: method_color(l.method),
                dashed: false,
                width: 2,
                points: c.iter().map(|&(e, m, _)| (e as f64, m)).collect(),
                secondary: false,
            });
        }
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
    out.figure(figures::lines(
        &out.stem("learning_curve"),
        (800, 450),
        &axes,
        &plot,
    )?);
    figure_section(
        s,
        "held-out MPJPE per epoch",
        "learning_curve",
        &format!("The mean over folds of each ConvNet's MPJPE on its fold's main test frames after every epoch, with dropout off (the MC-dropout estimate of Table I averages 25 passes instead); recorded for this figure only, never used to choose a model or an epoch. Dashed: the baselines' Table I MPJPE. Data: [learning_curve.csv](learning_curve.csv). {note}"),
    );
    Ok(())
}

/// All numbers as JSON, for scripts: `summary.json` (no README section).
fn summary_json(
    lines: &[Table1Line],
    tests: &[TestLine],
    note: &str,
    out: &mut Out,
) -> Result<(), ReportError> {
    let json = serde_json::json!({
        "provenance_note": note,
        "methods": lines.iter().map(|l| serde_json::json!({
            "method": l.method.label(),
            "spec": l.row.map(|r| r.spec_name.clone()),
            "scores": l.scores,
        })).collect::<Vec<_>>(),
        "tests": tests.iter().map(|t| serde_json::json!({"a": t.a.label(), "b": t.b.label(), "posture": t.posture.map(|p| p.name()), "test": t.test})).collect::<Vec<_>>(),
    });
    out.write(
        "summary.json",
        &serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
}

/// The paper's qualitative findings, checked against these results (computed, never asserted):
/// the ConvNets ahead of the baselines, regressed link lengths ahead of constant ones, and
/// higher MC-dropout uncertainty for a leg in the air than on the mat (§7.5).
fn findings(lines: &[Table1Line], note: &str) -> String {
    let overall = |m: Method| -> Option<f64> {
        lines
            .iter()
            .find(|l| l.method == m)
            .and_then(|l| l.scores.as_ref())
            .and_then(|s| s.overall.pooled)
            .map(|p| p.mean)
    };
    let best = |ms: &[Method]| -> Option<(Method, f64)> {
        ms.iter()
            .filter_map(|&m| overall(m).map(|v| (m, v)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let verdict = |ok: bool| {
        if ok {
            "**reproduced**"
        } else {
            "**not reproduced**"
        }
    };
    let mut s = format!("## Findings of the paper, checked on these results\n\nComputed from the tables below. {note}\n\n");
    let convnets = [Method::Direct, Method::KinConst, Method::KinRegr];
    let baselines = [Method::Knn, Method::Lrr, Method::Krr];
    match (best(&convnets), best(&baselines)) {
        (Some((mc, vc)), Some((mb, vb))) => {
            let _ = writeln!(s, "- The ConvNets are more accurate than the baselines: {} (best ConvNet, {}: {vc:.1} mm overall; best baseline, {}: {vb:.1} mm).", verdict(vc < vb), mc.label(), mb.label());
        }
        _ => s.push_str(
            "- The ConvNets against the baselines: not checked (one side was not run).\n",
        ),
    }
    match (overall(Method::KinRegr), overall(Method::KinConst)) {
        (Some(r), Some(c)) => {
            let _ = writeln!(s, "- Regressed link lengths beat constant ones: {} (regressed {r:.1} mm, constant {c:.1} mm overall).", verdict(r < c));
        }
        _ => s.push_str(
            "- Regressed against constant link lengths: not checked (one was not run).\n",
        ),
    }
    match uncertainty_row(lines) {
        Some((m, row)) => {
            let urows = uncertainty_test(&tables_of(row));
            let pooled: Vec<&crate::eval::uncertainty::UncertaintyRow> = urows.iter().filter(|r| r.side == "both").collect();
            let tested: Vec<String> = pooled
                .iter()
                .filter_map(|r| r.welch.as_ref().map(|w| format!("{} t = {:.2}, p = {}", r.joint, w.t, if w.p < 1e-3 { format!("{:.1e}", w.p) } else { format!("{:.3}", w.p) })))
                .collect();
            if tested.is_empty() {
                s.push_str("- Higher uncertainty for a leg in the air: not checked (no leg-in-the-air / leg-on-the-mat test frames).\n");
            } else {
                let ok = pooled.iter().filter_map(|r| r.welch.as_ref()).all(|w| w.t > 0.0 && w.p < 0.05);
                let _ = writeln!(s, "- A leg in the air has a higher MC-dropout std than a leg on the mat (Welch, both sides pooled, p < 0.05 for knee and ankle): {} ({}; model: {}).", verdict(ok), tested.join("; "), m.label());
            }
        }
        None => s.push_str("- Higher uncertainty for a leg in the air: not checked (no ConvNet with MC dropout was run).\n"),
    }
    for l in lines.iter().filter(|l| l.method.is_convnet()) {
        let c = l.row.map(learning_curve).unwrap_or_default();
        if let [.., (_, before, _), (e, last, _)] = c[..] {
            if last < before {
                let _ = writeln!(s, "- {}: still improving at epoch {e} (held-out MPJPE {before:.1} → {last:.1} mm over the last epoch): the ranking may change with more training.", l.method.label());
            } else {
                let _ = writeln!(s, "- {}: no longer improving at epoch {e} (held-out MPJPE {before:.1} → {last:.1} mm over the last epoch).", l.method.label());
            }
        }
    }
    s.push_str("\nA finding that does not reproduce is reported as such; the simulator is not tuned to the paper's numbers.\n\n");
    s
}
