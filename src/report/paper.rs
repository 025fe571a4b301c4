//! The paper's report (inputs without a sweep): one function per artefact, each writing its files
//! and appending its section of the README, in the order the page shows them: the findings
//! tested per held-out participant (`findings.md|csv`), Table I (paper §V, Table I), the
//! ConvNets' learning curves, the per-joint figures (§8.2), the t-tests (§7.4), the uncertainty
//! test (§7.5), the discard curves (§7.6), a pressure map per posture with the estimate and its
//! MC samples (§8.7, paper Fig. 7), the error-threshold curves (§8.3) and `summary.json`. The
//! three curve figures (learning, discard, error-threshold) are drawn in `curves`. Section
//! numbers are those of docs/original-code.md. Units: mm.

use super::build::{figure_section, table_section, tables_of, Out};
use super::figures::{self, method_color, BarSeries};
use super::input::{Collected, Row};
use super::tables::{self, method_rows, Table1Line, TestLine};
use super::ReportError;
use crate::data::{Posture, MARKER_LABELS, MARKER_NAMES};
use crate::eval::convergence;
use crate::eval::paper_numbers::{
    PAPER_SEATED_MEAN_MM, PAPER_SEATED_STD_MM, PAPER_SUPINE_MEAN_MM, PAPER_SUPINE_STD_MM,
};
use crate::eval::uncertainty::uncertainty_test;
use crate::eval::{per_joint, Method};
use std::fmt::Write as _;

mod curves;

use curves::{discard_curves, learning_curves, threshold_curves};

/// Every artefact of the paper's report; returns the README's body. `note` (the provenance
/// note) goes on every table and figure.
pub(super) fn paper_report(
    c: &Collected,
    note: &str,
    out: &mut Out,
) -> Result<String, ReportError> {
    let lines = method_rows(&c.rows);
    let mut s = String::new();
    // The findings lead the page.
    let found = findings(&lines, note, out, &mut s)?;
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
    summary_json(&lines, &tests, &found, note, out)?;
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
        table_section(
            s,
            "The paper's significance tests (§7.4): unpaired, over pooled errors",
            "significance",
            &t,
        );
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

/// All numbers as JSON, for scripts: `summary.json` (no README section).
fn summary_json(
    lines: &[Table1Line],
    tests: &[TestLine],
    found: &[tables::findings::FindingLine],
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
        "findings": found.iter().map(|l| serde_json::json!({
            "finding": l.finding,
            "method_a": l.method_a,
            "method_b": l.method_b,
            "subset": l.subset,
            "paired": l.paired,
            "clustered": l.clustered,
            "verdict": l.verdict.text(),
        })).collect::<Vec<_>>(),
        "tests": tests.iter().map(|t| serde_json::json!({"a": t.a.label(), "b": t.b.label(), "posture": t.posture.map(|p| p.name()), "test": t.test})).collect::<Vec<_>>(),
    });
    out.write(
        "summary.json",
        &serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
}

/// The paper's findings, tested at the participant level (`tables::findings`):
/// `findings.md|tex|csv` and the README's leading section, which states every computed verdict
/// and no other; then whether each ConvNet was still improving when its budget ended.
fn findings(
    lines: &[Table1Line],
    note: &str,
    out: &mut Out,
    s: &mut String,
) -> Result<Vec<tables::findings::FindingLine>, ReportError> {
    let f = tables::findings::findings(lines, uncertainty_row(lines), tables::findings::BOOTSTRAP);
    let _ = writeln!(s, "## Findings of the paper, tested per held-out participant

The unit of inference is the held-out participant (fold): for each finding, the difference a − b of each fold (seeds averaged within a fold), its mean and 95 % t interval over folds, the paired t and the minimum detectable difference (MDD: α = 0.05, 80 % power). A finding is **reproduced** when the interval lies on the paper's side of zero (for the equivalence of the Direct and the regressed-length ConvNet: inside ±{:.0} mm), **contradicted** when it lies on the other side (wholly outside), and **inconclusive** otherwise. All numbers, with the participant-bootstrap intervals and the frame-paired differences clustered by participant: [findings.md](findings.md), [findings.csv](findings.csv). {note}
", crate::eval::inference::EQUIVALENCE_MARGIN_MM);
    if f.is_empty() {
        s.push_str(
            "No finding could be tested: no pair of the paper's methods was run on shared folds.

",
        );
    } else {
        let t = tables::findings::findings_table(&f, note);
        out.table("findings", &t)?;
    }
    // One bullet per (finding, a, b), its verdict in every subset tested.
    let mut i = 0;
    while i < f.len() {
        let l = &f[i];
        let mut j = i;
        let mut parts = Vec::new();
        while j < f.len()
            && f[j].finding == l.finding
            && f[j].method_a == l.method_a
            && f[j].method_b == l.method_b
        {
            let x = &f[j];
            let p = &x.paired;
            let stat = if p.t.is_finite() {
                format!(", t({:.0}) = {:.2}, p = {}", p.df, p.t, fmt_p(p.p))
            } else {
                String::new()
            };
            parts.push(format!(
                "{}: Δ = {:+.1} mm [{:.1}, {:.1}]{stat}, {} fold(s), **{}**",
                x.subset,
                p.mean_diff,
                p.ci_t.lo,
                p.ci_t.hi,
                p.folds,
                x.verdict.text()
            ));
            j += 1;
        }
        let _ = writeln!(
            s,
            "- ({}) {} ({} − {}): {}.",
            l.number,
            l.claim,
            l.method_a,
            l.method_b,
            parts.join("; ")
        );
        i = j;
    }
    let tested: std::collections::BTreeSet<u8> = f.iter().map(|l| l.number).collect();
    for (n, what) in [
        (1, "the ConvNets against the baselines (a ConvNet or a baseline was not run)"),
        (2, "regressed against constant link lengths (one was not run)"),
        (3, "the Direct ConvNet against the regressed-length kinematic ConvNet (one was not run)"),
        (4, "a leg in the air against a leg on the mat (no ConvNet with MC-dropout stds and leg-in-the-air / leg-on-the-mat test frames)"),
        (5, "the gain of discarding uncertain joints (no ConvNet with MC-dropout stds)"),
    ] {
        if !tested.contains(&n) {
            let _ = writeln!(s, "- ({n}) Not tested: {what}.");
        }
    }
    // Whether each ConvNet had converged when its budget ended: the stated rule
    // (`eval::convergence`) over the last epochs of every fold, not one epoch's change.
    for l in lines.iter().filter(|l| l.method.is_convnet()) {
        let Some(c) = l.row.and_then(tables::convergence_of) else {
            continue;
        };
        let consequence = match c.status {
            convergence::Status::Converged => "",
            convergence::Status::StillImproving => ": the ranking may change with more training",
            convergence::Status::GettingWorse => ": its held-out error rose at the end of the run",
        };
        let _ = writeln!(
            s,
            "- {}: {} (held-out MPJPE, dropout off, {:.1} mm after the last epoch; slope over the last {} epochs {:+.2} mm/epoch, mean over {} folds; the rule: within ±{} mm/epoch){consequence}.",
            l.method.label(),
            c.status.label(),
            c.last_epoch_mm.mean,
            convergence::WINDOW,
            c.mean_slope,
            c.fold_slopes.len(),
            convergence::TOLERANCE_MM_PER_EPOCH,
        );
    }
    s.push_str("\nA finding that does not reproduce is reported as such; the simulator is not tuned to the paper's numbers. The paper's own tests (unpaired, over pooled errors) stay below under \"The paper's significance tests\".\n\n");
    Ok(f)
}

/// A p-value as the tables print it.
fn fmt_p(p: f64) -> String {
    if !p.is_finite() {
        "—".into()
    } else if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}
