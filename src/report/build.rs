//! `bedpose report`: the whole output folder from stored fold results (issue 7; ablations,
//! issue 8). Two kinds of report:
//! - the paper's (inputs without a sweep): Table I (§7.3), the per-joint figures (§8.2), the
//!   t-tests (§7.4), the uncertainty test (§7.5), the discard curves (§7.6), the error-threshold
//!   curves (§8.3), a pressure map per posture with the estimate and its MC samples (§8.7);
//! - an ablation (any input with a sweep): one row per (spec, sweep point), Δ against a baseline
//!   row, the spread over shared folds, a paired t-test over shared folds, and a bar figure.
//! Both write a README.md that embeds everything and states the data, profile, epochs, folds and
//! code revision the numbers come from. Units: mm.

use super::collect::{collect, Collected, Row};
use super::figures::{self, method_color, method_dashed, Axes, BarSeries, Line};
use super::tables::{self, method_rows, Table, Table1Line};
use super::ReportError;
use crate::data::{Posture, MARKER_LABELS, MARKER_NAMES};
use crate::eval::curves::{discard_curve, error_threshold_curve, N_DISCARD_THRESHOLDS};
use crate::eval::paper_numbers::{PAPER_SEATED_MEAN_MM, PAPER_SEATED_STD_MM, PAPER_SUPINE_MEAN_MM, PAPER_SUPINE_STD_MM};
use crate::eval::uncertainty::uncertainty_test;
use crate::eval::{errors, errors_and_stds, per_joint, Method, Selection};
use crate::runner::store::{write_atomic, PredictionTable};
use plotters::style::RGBColor;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::PathBuf;

/// What to report and where.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Spec files or results folders.
    pub inputs: Vec<PathBuf>,
    pub out: PathBuf,
    /// Where specs' results live (`results/` by default).
    pub results_root: PathBuf,
    /// Ablation baseline: a row label (sweep point label or spec name); default the first row.
    pub baseline: Option<String>,
}

/// What `build` wrote.
#[derive(Clone, Debug, Default)]
pub struct ReportSummary {
    pub files: Vec<PathBuf>,
    /// Units that were missing, stale or unreadable (also listed in the README).
    pub missing: Vec<String>,
    pub n_folds: usize,
    pub ablation: bool,
}

/// Where the numbers came from: shown on every table, figure and in the README.
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    pub data: Vec<String>,
    pub profiles: Vec<String>,
    pub epochs: Vec<String>,
    pub revisions: Vec<String>,
    pub cut_down: bool,
    /// The short note for titles and captions.
    pub note: String,
}

pub fn provenance(c: &Collected) -> Provenance {
    let mut data = BTreeSet::new();
    let mut profiles = BTreeSet::new();
    let mut epochs = BTreeSet::new();
    let mut revisions = BTreeSet::new();
    for f in c.all_folds() {
        let r = &f.record;
        let kind = if r.dataset_kind.is_empty() {
            "unknown data".to_string()
        } else {
            r.dataset_kind.clone()
        };
        data.insert(if r.dataset_source.is_empty() {
            kind
        } else {
            format!("{kind} ({})", r.dataset_source)
        });
        profiles.insert(if r.profile.is_empty() {
            "unnamed".to_string()
        } else {
            r.profile.clone()
        });
        if let Some(e) = r.epochs {
            epochs.insert(e);
        }
        let rev = if r.provenance.git_revision.is_empty() {
            r.code_version.clone()
        } else {
            r.provenance.git_revision.clone()
        };
        let rev = if rev.is_empty() { "unknown".to_string() } else { rev };
        revisions.insert(if r.provenance.git_dirty { format!("{rev} (dirty)") } else { rev });
    }
    let cut_down = profiles.iter().any(|p| p != "paper");
    let profiles: Vec<String> = profiles.into_iter().collect();
    let epochs: Vec<String> = epochs.into_iter().map(|e| e.to_string()).collect();
    let data: Vec<String> = data.into_iter().collect();
    let simulated = data.iter().any(|d| d.starts_with("simulated"));
    let mut note = format!(
        "[{}, profile {}",
        if simulated { "simulated" } else { "recorded" },
        profiles.join("/")
    );
    if cut_down {
        note.push_str(" (cut-down)");
    }
    if !epochs.is_empty() {
        let _ = write!(note, ", epochs {}", epochs.join("/"));
    }
    note.push(']');
    Provenance {
        data,
        profiles,
        epochs,
        revisions: revisions.into_iter().collect(),
        cut_down,
        note,
    }
}

struct Out {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl Out {
    fn write(&mut self, name: &str, text: &str) -> Result<(), ReportError> {
        let p = self.dir.join(name);
        write_atomic(&p, text.as_bytes()).map_err(|e| ReportError::Write {
            path: p.clone(),
            msg: e.to_string(),
        })?;
        self.files.push(p);
        Ok(())
    }
    /// `<stem>.md`, `.tex`, `.csv`.
    fn table(&mut self, stem: &str, t: &Table) -> Result<(), ReportError> {
        self.write(&format!("{stem}.md"), &t.to_markdown())?;
        self.write(&format!("{stem}.tex"), &t.to_latex(&format!("tab:{stem}")))?;
        self.write(&format!("{stem}.csv"), &t.to_csv())
    }
    fn figure(&mut self, files: Vec<PathBuf>) {
        self.files.extend(files);
    }
    fn stem(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// Build the report folder.
pub fn build(opts: &ReportOptions) -> Result<ReportSummary, ReportError> {
    let c = collect(&opts.inputs, &opts.results_root)?;
    if c.n_folds() == 0 {
        let mut msg = String::from("no stored fold results to report (run `bedpose run <spec>` first)");
        for m in c.missing.iter().take(10) {
            let _ = write!(msg, "\n  {m}");
        }
        let path = PathBuf::from(opts.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "));
        return Err(ReportError::Input { path, msg });
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| ReportError::Write {
        path: opts.out.clone(),
        msg: e.to_string(),
    })?;
    let prov = provenance(&c);
    let mut out = Out {
        dir: opts.out.clone(),
        files: Vec::new(),
    };
    let body = if c.has_sweep {
        ablation_report(&c, &prov, opts, &mut out)?
    } else {
        paper_report(&c, &prov, &mut out)?
    };
    let readme = readme(&c, &prov, &body, opts);
    out.write("README.md", &readme)?;
    Ok(ReportSummary {
        files: out.files,
        missing: c.missing.clone(),
        n_folds: c.n_folds(),
        ablation: c.has_sweep,
    })
}

fn readme(c: &Collected, prov: &Provenance, body: &str, opts: &ReportOptions) -> String {
    let mut s = String::new();
    let title = if c.has_sweep {
        "Ablation report"
    } else {
        "Clever et al. (IROS 2018), regenerated"
    };
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Generated by `bedpose report {}` from stored fold results only (nothing was trained to make this page).\n",
        opts.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" ")
    );
    if prov.cut_down {
        let _ = writeln!(
            s,
            "> **Cut-down profile ({}):** these numbers are NOT the paper's setting; compare trends, not values.\n",
            prov.profiles.join(", ")
        );
    }
    let _ = writeln!(s, "| | |\n|---|---|");
    let _ = writeln!(s, "| Data | {} |", prov.data.join("; "));
    let _ = writeln!(s, "| Profile | {} |", prov.profiles.join(", "));
    let _ = writeln!(
        s,
        "| Epochs | {} |",
        if prov.epochs.is_empty() {
            "— (no trained model)".to_string()
        } else {
            prov.epochs.join(", ")
        }
    );
    let _ = writeln!(s, "| Folds run | {} in all |", c.n_folds());
    let _ = writeln!(s, "| Code revision | {} |\n", prov.revisions.join(", "));
    let _ = writeln!(s, "## Units reported\n\n| Row | Spec | Folds run | Fold ids |\n|---|---|---:|---|");
    for r in &c.rows {
        let ids = r.fold_ids();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            r.method.map(|m| m.label().to_string()).unwrap_or_else(|| r.label()),
            r.spec_name,
            r.folds.len(),
            if ids.is_empty() { "not run".to_string() } else { ids.join(", ") }
        );
    }
    s.push('\n');
    if !c.missing.is_empty() {
        let _ = writeln!(s, "## Missing units\n");
        for m in &c.missing {
            let _ = writeln!(s, "- {m}");
        }
        s.push('\n');
    }
    s.push_str(body);
    s
}

fn table_section(s: &mut String, heading: &str, stem: &str, t: &Table) {
    let _ = writeln!(
        s,
        "## {heading}\n\n{}\n(also as [{stem}.tex]({stem}.tex) and [{stem}.csv]({stem}.csv))\n",
        t.to_markdown()
    );
}

fn figure_section(s: &mut String, heading: &str, stem: &str, caption: &str) {
    let _ = writeln!(s, "### {heading}\n\n![{caption}]({stem}.png)\n\n{caption} ([SVG]({stem}.svg))\n");
}

/// The row whose figure-specific data we draw: STVL first (the original's choice), then the other
/// ConvNets, then anything with MC stds.
fn uncertainty_row<'a>(lines: &[Table1Line<'a>]) -> Option<(Method, &'a Row)> {
    let has_std = |r: &Row| r.folds.iter().any(|f| f.table.std_mm.iter().any(|s| s.is_some()));
    for m in [
        Method::KinRegr,
        Method::Direct,
        Method::KinConst,
        Method::Knn,
        Method::Lrr,
        Method::Krr,
        Method::MeanPose,
    ] {
        if let Some(r) = lines.iter().find(|l| l.method == m).and_then(|l| l.row).filter(|r| has_std(r)) {
            return Some((m, r));
        }
    }
    None
}

fn tables_of(r: &Row) -> Vec<&PredictionTable> {
    r.folds.iter().map(|f| &f.table).collect()
}

fn paper_report(c: &Collected, prov: &Provenance, out: &mut Out) -> Result<String, ReportError> {
    let note = &prov.note;
    let lines = method_rows(&c.rows);
    let mut s = String::new();

    // Table I.
    let t1 = tables::table1(&lines, note);
    out.table("table1", &t1)?;
    s.push_str(&findings(&lines, note));
    table_section(&mut s, "Table I: MPJPE", "table1", &t1);

    // Per-joint error figures and their numbers.
    let _ = writeln!(s, "## Per-joint error (original-method.md §8.2)\n");
    let mut csv = String::from("method,posture,joint,n,mean_mm,std_mm,paper_mean_mm,paper_std_mm\n");
    for (posture, paper_mean, paper_std, name) in [
        (Posture::Supine, &PAPER_SUPINE_MEAN_MM, &PAPER_SUPINE_STD_MM, "Supine"),
        (Posture::Seated, &PAPER_SEATED_MEAN_MM, &PAPER_SEATED_STD_MM, "Seated"),
    ] {
        let mut series = Vec::new();
        for l in &lines {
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
                    mean: pj.iter().map(|x| x.map(|x| x.mean).unwrap_or(f64::NAN)).collect(),
                    std: pj.iter().map(|x| x.map(|x| x.std).unwrap_or(f64::NAN)).collect(),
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
            &mut s,
            &format!("{name}"),
            &stem,
            &format!(
                "Mean and std (bars) of the per-joint error, {} test images, every method that was run. {note}",
                posture.name()
            ),
        );
    }
    out.write("per_joint.csv", &csv)?;
    let _ = writeln!(s, "Numbers (with the paper's): [per_joint.csv](per_joint.csv)\n");

    // Significance tests.
    let tests = tables::significance(&lines);
    if !tests.is_empty() {
        let t = tables::significance_table(&tests, note);
        out.table("significance", &t)?;
        table_section(&mut s, "Significance tests (§7.4)", "significance", &t);
    }

    // Uncertainty test, discard curves, pressure maps: from the MC-dropout model.
    if let Some((m, row)) = uncertainty_row(&lines) {
        let tabs = tables_of(row);
        let urows = uncertainty_test(&tabs);
        if urows.iter().any(|r| r.air.is_some() || r.mat.is_some()) {
            let t = tables::uncertainty_table(&urows, m, note);
            out.table("uncertainty_test", &t)?;
            table_section(&mut s, "Uncertainty test (§7.5)", "uncertainty_test", &t);
        } else {
            let _ = writeln!(
                s,
                "## Uncertainty test (§7.5)\n\nNot computed: the {} results have no leg-in-the-air / leg-on-the-mat test frames.\n",
                m.label()
            );
        }
        let (e, sd) = errors_and_stds(&tabs, Selection::main(None));
        let dc = discard_curve(&e, &sd, N_DISCARD_THRESHOLDS);
        let mut csv = String::from("threshold_mm,kept_fraction,kept_mpjpe_mm,discarded_fraction,discarded_mpjpe_mm\n");
        for i in 0..dc.threshold_mm.len() {
            let _ = writeln!(
                csv,
                "{},{},{},{},{}",
                dc.threshold_mm[i], dc.kept_fraction[i], dc.kept_mpjpe_mm[i], dc.discarded_fraction[i], dc.discarded_mpjpe_mm[i]
            );
        }
        out.write("discard_curve.csv", &csv)?;
        let max_tau = dc.threshold_mm.first().copied().unwrap_or(0.0);
        let x_max = if max_tau <= 300.0 { 300.0 } else { max_tau };
        let kept_max = dc.kept_mpjpe_mm.iter().copied().fold(0.0f64, f64::max);
        let disc_max = dc.discarded_mpjpe_mm.iter().copied().fold(0.0f64, f64::max);
        let _ = writeln!(s, "## Discarding joints with higher uncertainty (§7.6), model {}\n", m.label());
        for (stem, frac, mpjpe, what, y2max) in [
            (
                "discard_curve",
                &dc.kept_fraction,
                &dc.kept_mpjpe_mm,
                "remaining",
                if kept_max <= 100.0 { 100.0 } else { 1.1 * kept_max },
            ),
            (
                "discard_complement",
                &dc.discarded_fraction,
                &dc.discarded_mpjpe_mm,
                "discarded",
                if disc_max <= 500.0 { 500.0 } else { 1.1 * disc_max },
            ),
        ] {
            let axes = Axes {
                title: format!("{}: joints {what} vs MC-dropout std threshold {note}", m.label()),
                x_desc: format!(
                    "Std. dev. threshold (mm) for discarding data, V = MC dropout passes ({} joints)",
                    dc.n
                ),
                x: (0.0, x_max),
                y_desc: format!("Fraction of joints {what}"),
                y: (0.0, 1.0),
                y2: Some((format!("MPJPE of {what} joints (mm)"), (0.0, y2max))),
            };
            let pts = |v: &Vec<f64>| dc.threshold_mm.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>();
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
            figure_section(&mut s, &format!("Joints {what}"), stem, &format!("Fraction and MPJPE of the joints {what} against the std threshold τ ({} thresholds; data: [discard_curve.csv](discard_curve.csv)). {note}", N_DISCARD_THRESHOLDS));
        }
    } else {
        let _ = writeln!(
            s,
            "## Uncertainty (§7.5, §7.6)\n\nNot computed: no ConvNet results with MC-dropout stds were found.\n"
        );
    }

    // Pressure maps with the estimate (and its MC samples), one per posture (paper Fig. 7): from
    // the MC-dropout model if there is one, else the best-placed method with stored showcases.
    let showcase_row = uncertainty_row(&lines).or_else(|| {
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
    });
    if let Some((m, row)) = showcase_row {
        let mut drawn = Vec::new();
        for posture in [Posture::Supine, Posture::Seated] {
            let ok = |x: &&crate::runner::store::Showcase| x.posture == posture.name() && x.pressure.len() == x.rows * x.cols && x.rows > 0;
            let all = || row.folds.iter().flat_map(|f| f.record.showcase.iter());
            let sc = all().filter(ok).find(|x| x.mc.is_some()).or_else(|| all().find(ok));
            if let Some(sc) = sc {
                let stem = format!("pressure_{}", posture.name());
                let title = format!("{}: p{} frame {} ({})", m.label(), sc.participant, sc.frame, posture.name());
                out.figure(figures::showcase(&out.stem(&stem), sc, &title)?);
                drawn.push((stem, sc.participant, sc.frame, posture, sc.mc.is_some()));
            }
        }
        if !drawn.is_empty() {
            let _ = writeln!(s, "## Pressure maps with the estimate and its MC-dropout samples (paper Fig. 7)\n");
            for (stem, p, f, posture, mc) in drawn {
                let cloud = if mc {
                    ", MC-dropout samples (orange)"
                } else {
                    " (this model stores no MC-dropout samples)"
                };
                figure_section(&mut s, posture.name(), &stem, &format!("{} estimate (yellow, with skeleton), ground truth (green){cloud} over the pressure image of participant {p}, frame {f}; colormap bwr 0–100. {note}", m.label()));
            }
        }
    }

    // Error-threshold curves (§8.3).
    let mut csv = String::from("method,threshold_mm,within_fraction,above_fraction\n");
    let mut within = Vec::new();
    let mut above = Vec::new();
    for l in &lines {
        let Some(r) = l.row.filter(|r| !r.folds.is_empty()) else { continue };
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
            points: tc.threshold_mm.iter().copied().zip(v.iter().copied()).collect(),
            secondary: false,
        };
        within.push(mk(&tc.within_fraction));
        above.push(mk(&tc.above_fraction));
    }
    out.write("error_threshold.csv", &csv)?;
    let _ = writeln!(s, "## Error-threshold curves (§8.3)\n");
    for (stem, ls, what) in [("error_threshold", &within, "≤"), ("error_threshold_above", &above, ">")] {
        let axes = Axes {
            title: format!("Fraction of joints with error {what} threshold {note}"),
            x_desc: "Error threshold (mm)".into(),
            x: (0.0, 300.0),
            y_desc: format!("Fraction of joints, error {what} threshold"),
            y: (0.0, 1.0),
            y2: None,
        };
        out.figure(figures::lines(&out.stem(stem), (800, 450), &axes, ls)?);
        figure_section(
            &mut s,
            &format!("error {what} threshold"),
            stem,
            &format!("Main test set, both postures, every method that was run (data: [error_threshold.csv](error_threshold.csv)). {note}"),
        );
    }

    // All numbers as JSON, for scripts.
    let json = serde_json::json!({
        "provenance_note": note,
        "methods": lines.iter().map(|l| serde_json::json!({
            "method": l.method.label(),
            "spec": l.row.map(|r| r.spec_name.clone()),
            "scores": l.scores,
        })).collect::<Vec<_>>(),
        "tests": tests.iter().map(|t| serde_json::json!({"a": t.a.label(), "b": t.b.label(), "posture": t.posture.map(|p| p.name()), "test": t.test})).collect::<Vec<_>>(),
    });
    out.write("summary.json", &serde_json::to_string_pretty(&json).unwrap_or_default())?;
    Ok(s)
}

/// The paper's qualitative findings, checked against these results (computed, never asserted):
/// the ConvNets ahead of the baselines, regressed link lengths ahead of constant ones, and
/// higher MC-dropout uncertainty for a leg in the air than on the mat (§7.5).
fn findings(lines: &[Table1Line], note: &str) -> String {
    let overall = |m: Method| -> Option<f64> {
        lines.iter().find(|l| l.method == m).and_then(|l| l.scores.as_ref()).and_then(|s| s.overall.pooled).map(|p| p.mean)
    };
    let best = |ms: &[Method]| -> Option<(Method, f64)> {
        ms.iter().filter_map(|&m| overall(m).map(|v| (m, v))).min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let verdict = |ok: bool| if ok { "**reproduced**" } else { "**not reproduced**" };
    let mut s = format!("## Findings of the paper, checked on these results\n\nComputed from the tables below. {note}\n\n");
    let convnets = [Method::Direct, Method::KinConst, Method::KinRegr];
    let baselines = [Method::Knn, Method::Lrr, Method::Krr];
    match (best(&convnets), best(&baselines)) {
        (Some((mc, vc)), Some((mb, vb))) => {
            let _ = writeln!(s, "- The ConvNets are more accurate than the baselines: {} (best ConvNet, {}: {vc:.1} mm overall; best baseline, {}: {vb:.1} mm).", verdict(vc < vb), mc.label(), mb.label());
        }
        _ => s.push_str("- The ConvNets against the baselines: not checked (one side was not run).\n"),
    }
    match (overall(Method::KinRegr), overall(Method::KinConst)) {
        (Some(r), Some(c)) => {
            let _ = writeln!(s, "- Regressed link lengths beat constant ones: {} (regressed {r:.1} mm, constant {c:.1} mm overall).", verdict(r < c));
        }
        _ => s.push_str("- Regressed against constant link lengths: not checked (one was not run).\n"),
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
    s.push_str("\nA finding that does not reproduce is reported as such; the simulator is not tuned to the paper's numbers.\n\n");
    s
}

fn ablation_report(c: &Collected, prov: &Provenance, opts: &ReportOptions, out: &mut Out) -> Result<String, ReportError> {
    let note = &prov.note;
    let baseline = match &opts.baseline {
        Some(b) => c
            .rows
            .iter()
            .position(|r| r.label() == *b || r.point == *b || r.spec_name == *b)
            .ok_or_else(|| ReportError::Input {
                path: opts.inputs.first().cloned().unwrap_or_default(),
                msg: format!(
                    "--baseline `{b}` is none of the rows: {}",
                    c.rows.iter().map(|r| r.label()).collect::<Vec<_>>().join(", ")
                ),
            })?,
        None => 0,
    };
    let lines = tables::ablation(&c.rows, baseline);
    let t = tables::ablation_table(&lines, note);
    out.table("ablation", &t)?;
    let mut s = String::new();
    table_section(&mut s, "Ablation table", "ablation", &t);
    let groups: Vec<String> = lines
        .iter()
        .map(|l| if l.label.is_empty() { l.spec_name.clone() } else { l.label.clone() })
        .collect();
    let series = vec![BarSeries {
        label: "overall MPJPE (± std over folds)".into(),
        color: RGBColor(0, 0, 255),
        mean: lines
            .iter()
            .map(|l| l.scores.as_ref().and_then(|s| s.overall.pooled).map(|p| p.mean).unwrap_or(f64::NAN))
            .collect(),
        std: lines
            .iter()
            .map(|l| l.scores.as_ref().map(|s| s.overall.fold_std).unwrap_or(f64::NAN))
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
        &groups,
        &series,
        false,
        true,
    )?);
    figure_section(
        &mut s,
        "MPJPE per row",
        "ablation_bars",
        &format!(
            "Overall MPJPE of each row (bars: std of the per-fold MPJPEs); baseline: {}. {note}",
            groups.get(baseline).cloned().unwrap_or_default()
        ),
    );
    ablation_timing(c, &groups, note, out, &mut s)?;
    ablation_discard(c, &groups, note, out, &mut s)?;
    Ok(s)
}

/// Per row: training and prediction time as the units recorded them (ConvNets:
/// `info.train_seconds`, `info.predict_seconds`; baselines: `info.fit_s`, `info.predict_s`), per test frame, mean over folds. Answers "what
/// does V (or a bigger mat) cost", next to what it buys.
fn ablation_timing(c: &Collected, groups: &[String], note: &str, out: &mut Out, s: &mut String) -> Result<(), ReportError> {
    let secs = |r: &Row, keys: &[&str], per_frame: bool| -> Option<f64> {
        let v: Vec<f64> = r
            .folds
            .iter()
            .filter_map(|f| {
                let x = keys.iter().find_map(|k| f.record.info.get(*k).and_then(|v| v.as_f64()))?;
                Some(if per_frame { x / (f.record.n_test_frames.max(1) as f64) } else { x })
            })
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let fmt = |x: Option<f64>, scale: f64, digits: usize| x.map(|x| format!("{:.*}", digits, x * scale)).unwrap_or_else(|| "–".into());
    let wall = |r: &Row| -> Option<f64> {
        let v: Vec<f64> = r.folds.iter().map(|f| f.record.provenance.wall_seconds).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut md = String::from("| row | folds | unit wall (s per fold) | train / fit (s per fold) | predict (s per fold) | predict (ms per test frame) |\n|---|---|---|---|---|---|\n");
    let mut csv = String::from("row,folds,wall_seconds,train_seconds,predict_seconds,predict_ms_per_frame\n");
    for (r, g) in c.rows.iter().zip(groups) {
        let train = secs(r, &["train_seconds", "fit_s"], false);
        let pred = secs(r, &["predict_seconds", "predict_s"], false);
        let per = secs(r, &["predict_seconds", "predict_s"], true);
        let _ = writeln!(md, "| {g} | {} | {} | {} | {} | {} |", r.folds.len(), fmt(wall(r), 1.0, 1), fmt(train, 1.0, 1), fmt(pred, 1.0, 1), fmt(per, 1000.0, 2));
        let _ = writeln!(csv, "\"{g}\",{},{},{},{},{}", r.folds.len(), fmt(wall(r), 1.0, 3), fmt(train, 1.0, 3), fmt(pred, 1.0, 3), fmt(per, 1000.0, 4));
    }
    out.write("ablation_timing.md", &md)?;
    out.write("ablation_timing.csv", &csv)?;
    let _ = writeln!(s, "## Time per row\n\nWall time recorded by each unit, mean over its folds (2-core CPU unless the provenance says otherwise). {note}\n\n{md}");
    Ok(())
}

/// The uncertainty-discard curve (§7.6) of every row that has MC-dropout stds, overlaid.
fn ablation_discard(c: &Collected, groups: &[String], note: &str, out: &mut Out, s: &mut String) -> Result<(), ReportError> {
    const COLORS: [RGBColor; 8] = [
        RGBColor(0, 0, 255), RGBColor(255, 0, 0), RGBColor(0, 128, 0), RGBColor(255, 140, 0),
        RGBColor(128, 0, 128), RGBColor(0, 160, 160), RGBColor(120, 120, 120), RGBColor(0, 0, 0),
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
            let _ = writeln!(csv, "\"{g}\",{},{},{}", dc.threshold_mm[k], dc.kept_fraction[k], dc.kept_mpjpe_mm[k]);
        }
        y2max = y2max.max(1.1 * dc.kept_mpjpe_mm.iter().copied().filter(|x| x.is_finite()).fold(0.0f64, f64::max));
        let color = COLORS[i % COLORS.len()];
        let pts = |v: &Vec<f64>| dc.threshold_mm.iter().copied().zip(v.iter().copied()).filter(|p| p.1.is_finite()).collect::<Vec<_>>();
        lines.push(Line { label: format!("{g}: fraction kept"), color, dashed: true, width: 2, points: pts(&dc.kept_fraction), secondary: false });
        lines.push(Line { label: format!("{g}: MPJPE kept"), color, dashed: false, width: 2, points: pts(&dc.kept_mpjpe_mm), secondary: true });
    }
    if lines.is_empty() {
        return Ok(());
    }
    out.write("ablation_discard.csv", &csv)?;
    let x_max = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)).fold(0.0f64, f64::max).max(1.0);
    let axes = Axes {
        title: format!("Joints kept vs MC-dropout std threshold, per row {note}"),
        x_desc: "Std. dev. threshold (mm) for discarding joints".into(),
        x: (0.0, x_max),
        y_desc: "Fraction of joints kept (dashed)".into(),
        y: (0.0, 1.0),
        y2: Some(("MPJPE of kept joints, mm (solid)".into(), (0.0, y2max))),
    };
    out.figure(figures::lines(&out.stem("ablation_discard"), (900, 500), &axes, &lines)?);
    figure_section(s, "Uncertainty-discard curves per row (§7.6)", "ablation_discard", &format!("Fraction (dashed) and MPJPE (solid) of the joints kept against the std threshold, one colour per row (data: [ablation_discard.csv](ablation_discard.csv)). {note}"));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::tests::{record, table};

    #[test]
    fn paper_report_on_fake_results() {
        let tmp = tempfile::tempdir().unwrap();
        let res = tmp.path().join("results");
        for (name, kind, base) in [("knn", "knn", 50.0), ("ridge", "ridge", 70.0)] {
            let d = res.join(name).join("h");
            std::fs::create_dir_all(&d).unwrap();
            let mut r = record("p09");
            r.spec_name = name.into();
            r.model_kind = kind.into();
            r.spec = serde_json::json!({"model": {"kind": kind}});
            table(base, 3, &["supine", "seated"])
                .write_parquet(&d.join("fold-p09.parquet"))
                .unwrap();
            r.write(&d.join("fold-p09.json")).unwrap();
        }
        let out = tmp.path().join("out");
        let opts = ReportOptions {
            inputs: vec![res.clone()],
            out: out.clone(),
            results_root: res,
            baseline: None,
        };
        let sum = build(&opts).unwrap();
        assert!(!sum.ablation);
        assert_eq!(sum.n_folds, 2);
        for f in [
            "table1.md",
            "table1.tex",
            "table1.csv",
            "per_joint_supine.png",
            "per_joint_seated.svg",
            "error_threshold.png",
            "README.md",
        ] {
            assert!(out.join(f).is_file(), "{f}");
        }
        let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
        assert!(readme.contains("cut-down") && readme.contains("simulated"), "{readme}");
        assert!(readme.contains("![") && readme.contains("per_joint_supine.png"));
    }
}
