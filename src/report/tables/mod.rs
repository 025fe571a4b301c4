//! The report's tables, each rendered as Markdown, LaTeX (booktabs) and CSV from one `Table`:
//! - Table I (paper §V; docs/original-code.md §7.3): MPJPE supine / seated / overall per method,
//!   pooled over all (image, joint) pairs of the main test set, the mean ± sample std of the
//!   per-fold MPJPEs, the paper's value and the difference;
//! - the unpaired t-tests between methods (§7.4) and the uncertainty test (§7.5);
//! - the ablation table: one row per (spec, sweep point), its difference from a baseline row
//!   with the spread over shared folds and a paired t-test over those folds.
//!
//! Markdown and LaTeX show rounded numbers; the CSV keeps full precision. Units: mm.
//!
//! This module holds what a table is (`Cell`, `Table`) and the tables computed from loaded
//! results; its `markdown`, `latex` and `csv` modules each export a `Table`.

use super::input::Row;
use crate::data::Posture;
use crate::eval::convergence::{self, Convergence};
use crate::eval::inference::{compare_replicated, Interval, PairedComparison, Verdict};
use crate::eval::paper_numbers::paper_table1;
use crate::eval::stats::{self, paired_t, student_t, welch_t, TTest};
use crate::eval::uncertainty::UncertaintyRow;
use crate::eval::{errors, scores, Method, Mpjpe, Scores, Selection};
use crate::results::PredictionTable;

mod csv;
pub mod findings;
mod latex;
mod markdown;

pub use latex::tex_escape;

/// One cell: `text` for Markdown / LaTeX, `raw` for CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    pub text: String,
    pub raw: String,
}

impl Cell {
    pub fn text(s: impl Into<String>) -> Self {
        let s = s.into();
        Self {
            raw: s.clone(),
            text: s,
        }
    }
    /// A number rounded to `dp` places in the text, full precision in the CSV; "—" / "" if NaN.
    pub fn num(x: f64, dp: usize) -> Self {
        if x.is_finite() {
            Self {
                text: format!("{x:.dp$}"),
                raw: format!("{x}"),
            }
        } else if x.is_nan() {
            Self {
                text: "—".into(),
                raw: String::new(),
            }
        } else {
            Self {
                text: format!("{x}"),
                raw: format!("{x}"),
            }
        }
    }
    pub fn opt(x: Option<f64>, dp: usize) -> Self {
        x.map(|v| Self::num(v, dp)).unwrap_or_else(|| Self {
            text: "—".into(),
            raw: String::new(),
        })
    }
    /// A p-value: 3 significant digits, scientific below 1e-3.
    pub fn p(p: f64) -> Self {
        let text = if !p.is_finite() {
            "—".into()
        } else if p < 1e-3 {
            format!("{p:.2e}")
        } else {
            format!("{p:.3}")
        };
        Self {
            text,
            raw: if p.is_finite() {
                format!("{p}")
            } else {
                String::new()
            },
        }
    }
    /// "mean ± std" of fold values (text), raw is the mean; the std goes in its own CSV column
    /// through `Table::csv_extra`.
    pub fn pm(mean: f64, std: f64, dp: usize) -> Self {
        let text = if !mean.is_finite() {
            "—".into()
        } else if std.is_finite() {
            format!("{mean:.dp$} ± {std:.dp$}")
        } else {
            format!("{mean:.dp$}")
        };
        Self {
            text,
            raw: if mean.is_finite() {
                format!("{mean}")
            } else {
                String::new()
            },
        }
    }
}

/// A table with a caption; `csv_headers` may differ from the shown headers (extra columns).
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub caption: String,
    pub headers: Vec<String>,
    pub rows: Vec<Vec<Cell>>,
    /// Extra CSV-only columns: (header, one value per row).
    pub csv_extra: Vec<(String, Vec<String>)>,
}

impl Table {
    pub fn new(caption: impl Into<String>, headers: &[&str]) -> Self {
        Self {
            caption: caption.into(),
            headers: headers.iter().map(|s| s.to_string()).collect(),
            rows: vec![],
            csv_extra: vec![],
        }
    }
}

/// The rows of Table I: one per method in `Method::ALL` order (the mean pose only if run).
#[derive(Clone, Debug)]
pub struct Table1Line<'a> {
    pub method: Method,
    pub row: Option<&'a Row>,
    pub scores: Option<Scores>,
}

/// The row reporting each method: the first row (in input order) recognised as it that has folds,
/// else the first recognised at all.
pub fn method_rows(rows: &[Row]) -> Vec<Table1Line<'_>> {
    // The outside methods follow the built-in ones, in input order.
    let mut outside: Vec<Method> = Vec::new();
    for m in rows.iter().filter_map(|r| r.method) {
        if m.is_outside() && !outside.contains(&m) {
            outside.push(m);
        }
    }
    Method::ALL
        .iter()
        .chain(outside.iter())
        .filter_map(|&m| {
            let of_m: Vec<&Row> = rows.iter().filter(|r| r.method == Some(m)).collect();
            let row = of_m
                .iter()
                .find(|r| !r.folds.is_empty())
                .or(of_m.first())
                .copied();
            if row.is_none() && (m == Method::MeanPose || m.is_outside()) {
                return None;
            }
            let scores = row
                .filter(|r| !r.folds.is_empty())
                .map(|r| scores(&r.fold_refs()));
            Some(Table1Line {
                method: m,
                row,
                scores,
            })
        })
        .collect()
}

fn mpjpe_cells(m: Option<&Mpjpe>, ci: Option<Interval>, paper: Option<f64>) -> Vec<Cell> {
    let pooled = m.and_then(|m| m.pooled).map(|s| s.mean);
    let ci = ci.filter(|_| pooled.is_some()).unwrap_or(Interval::NAN);
    let folds = m
        .map(|m| Cell::pm(m.fold_mean, m.fold_std, 2))
        .unwrap_or_else(|| Cell::text("—"));
    let diff = match (pooled, paper) {
        (Some(a), Some(b)) => Cell::text(format!("{:+.2}", a - b)),
        _ => Cell::text("—"),
    };
    let mut diff = diff;
    if let (Some(a), Some(b)) = (pooled, paper) {
        diff.raw = format!("{}", a - b);
    } else {
        diff.raw = String::new();
    }
    vec![
        Cell::opt(pooled, 2),
        Cell::num(ci.lo, 2),
        Cell::num(ci.hi, 2),
        folds,
        Cell::opt(paper, 2),
        diff,
    ]
}

/// Table I. `suffix` goes into the caption (profile, data).
pub fn table1(lines: &[Table1Line<'_>], suffix: &str) -> Table {
    table1_with(lines, suffix, true)
}

/// Table I, with the paper's numbers in their columns or (`with_paper = false`, results made
/// under an evaluation protocol other than the paper's) left empty.
pub fn table1_with(lines: &[Table1Line<'_>], suffix: &str, with_paper: bool) -> Table {
    let mut t = Table::new(
        format!(
            "Table I: MPJPE (mm) on the main test set, pooled over all (image, joint) pairs, with its 95 % participant-bootstrap interval (\"ci95\": held-out participants resampled, their frames kept as they are; 2,000 resamples, seed 2018); \"folds\" = mean ± std over folds. For the ConvNets, \"dropout off\" is the held-out MPJPE after the last epoch with dropout off (mean ± std over folds; their Table I estimate averages the MC-dropout passes), and \"Convergence\" the rule of docs/profiles.md: the least-squares slope of that held-out curve over each fold's last {} epochs, averaged over folds, is converged within ±{} mm/epoch. {suffix}",
            convergence::WINDOW,
            convergence::TOLERANCE_MM_PER_EPOCH
        ),
        &[
            "Method",
            "Supine",
            "Supine ci95 low",
            "Supine ci95 high",
            "Supine folds",
            "Supine paper",
            "Supine Δ",
            "Seated",
            "Seated ci95 low",
            "Seated ci95 high",
            "Seated folds",
            "Seated paper",
            "Seated Δ",
            "Overall",
            "Overall ci95 low",
            "Overall ci95 high",
            "Overall folds",
            "Overall paper",
            "Overall Δ",
            "Folds run",
            "Overall dropout off folds",
            "Convergence",
        ],
    );
    let mut slopes: Vec<String> = Vec::new();
    let mut stds: [Vec<String>; 3] = Default::default();
    let mut spec: Vec<String> = Vec::new();
    let mut status: Vec<String> = Vec::new();
    for l in lines {
        let paper = paper_table1(l.method).filter(|_| with_paper);
        let s = l.scores.as_ref();
        // The 95 % participant-bootstrap interval of each pooled MPJPE (`findings`).
        let ci = |posture: Option<Posture>| {
            l.row
                .filter(|r| !r.folds.is_empty())
                .map(|r| findings::mpjpe_interval(r, posture, findings::BOOTSTRAP).1)
        };
        let mut r = vec![Cell::text(l.method.table_label())];
        if s.is_none() {
            r[0].text = format!("{} (not run)", l.method.table_label());
        }
        r.extend(mpjpe_cells(
            s.map(|s| &s.supine),
            ci(Some(Posture::Supine)),
            paper.map(|p| p.supine_mm),
        ));
        r.extend(mpjpe_cells(
            s.map(|s| &s.seated),
            ci(Some(Posture::Seated)),
            paper.map(|p| p.seated_mm),
        ));
        r.extend(mpjpe_cells(
            s.map(|s| &s.overall),
            ci(None),
            paper.map(|p| p.overall_mm),
        ));
        r.push(Cell::text(
            l.row.map(|r| r.folds.len()).unwrap_or(0).to_string(),
        ));
        // The ConvNets' held-out error after the last epoch with dropout off, beside the
        // MC-dropout estimate, and whether the held-out curve had flattened (`eval::convergence`).
        let conv = l.row.and_then(convergence_of);
        match &conv {
            Some(c) => {
                r.push(Cell::pm(c.last_epoch_mm.mean, fold_sd(&c.last_epoch_mm), 2));
                let mut st = Cell::text(format!(
                    "{} ({:+.1} mm/epoch)",
                    c.status.label(),
                    c.mean_slope
                ));
                st.raw = c.status.label().to_string();
                r.push(st);
                slopes.push(format!("{}", c.mean_slope));
            }
            None => {
                r.push(Cell::text("—"));
                r.push(Cell::text("—"));
                slopes.push(String::new());
            }
        }
        for (k, m) in [
            s.map(|s| &s.supine),
            s.map(|s| &s.seated),
            s.map(|s| &s.overall),
        ]
        .into_iter()
        .enumerate()
        {
            stds[k].push(
                m.filter(|m| m.fold_std.is_finite())
                    .map(|m| format!("{}", m.fold_std))
                    .unwrap_or_default(),
            );
        }
        spec.push(l.row.map(|r| r.spec_name.clone()).unwrap_or_default());
        status.push(if s.is_some() { "run" } else { "not run" }.to_string());
        t.rows.push(r);
    }
    let [a, b, c] = stds;
    t.csv_extra = vec![
        ("Supine folds std".into(), a),
        ("Seated folds std".into(), b),
        ("Overall folds std".into(), c),
        (
            format!(
                "Held-out slope over the last {} epochs (mm/epoch; fold mean)",
                convergence::WINDOW
            ),
            slopes,
        ),
        ("Spec".into(), spec),
        ("Status".into(), status),
    ];
    t
}

/// The sample std over folds of a fold summary (whose own std is the population one).
fn fold_sd(s: &stats::Summary) -> f64 {
    if s.n < 2 {
        return f64::NAN;
    }
    s.std * (s.n as f64 / (s.n - 1) as f64).sqrt()
}

/// The convergence rule (`eval::convergence`) on a row's held-out learning curves; None for a
/// row without them (the baselines, outside methods, runs shorter than the rule's window).
pub fn convergence_of(row: &Row) -> Option<Convergence> {
    let curves: Vec<Vec<(usize, f64)>> = row
        .folds
        .iter()
        .map(|f| {
            f.record
                .loss_curve
                .iter()
                .filter_map(|p| p.test_mpjpe_mm.map(|m| (p.epoch, m)))
                .collect()
        })
        .collect();
    convergence::assess(&curves)
}

/// The pooled main-set errors of a row for a posture (None: both).
pub fn row_errors(row: &Row, posture: Option<Posture>) -> Vec<f64> {
    let tables: Vec<&PredictionTable> = row.folds.iter().map(|f| &f.table).collect();
    errors(&tables, Selection::main(posture))
}

/// One t-test line.
#[derive(Clone, Debug)]
pub struct TestLine {
    pub a: Method,
    pub b: Method,
    pub posture: Option<Posture>,
    pub test: TTest,
}

/// §7.4: STVL vs CL (Student and Welch), STVL vs Direct (Student and Welch), Direct vs Direct
/// (sanity, t = 0), on the pooled per-(image, joint) errors, per posture and both pooled; then
/// Welch for every other pair of methods that were run (both postures pooled).
pub fn significance(lines: &[Table1Line<'_>]) -> Vec<TestLine> {
    let get = |m: Method| {
        lines
            .iter()
            .find(|l| l.method == m && l.scores.is_some())
            .and_then(|l| l.row)
    };
    let mut out = Vec::new();
    let original = [
        (Method::KinRegr, Method::KinConst, true),
        (Method::KinRegr, Method::KinConst, false),
        (Method::KinRegr, Method::Direct, true),
        (Method::KinRegr, Method::Direct, false),
        (Method::Direct, Method::Direct, true),
    ];
    for (a, b, student) in original {
        let (Some(ra), Some(rb)) = (get(a), get(b)) else {
            continue;
        };
        for posture in [Some(Posture::Supine), Some(Posture::Seated), None] {
            let (ea, eb) = (row_errors(ra, posture), row_errors(rb, posture));
            let r = if student {
                student_t(&ea, &eb)
            } else {
                welch_t(&ea, &eb)
            };
            if let Ok(test) = r {
                out.push(TestLine {
                    a,
                    b,
                    posture,
                    test,
                });
            }
        }
    }
    let run: Vec<Method> = Method::ALL
        .iter()
        .copied()
        .filter(|&m| get(m).is_some())
        .collect();
    for (i, &a) in run.iter().enumerate() {
        for &b in &run[i + 1..] {
            if original
                .iter()
                .any(|&(x, y, _)| (x, y) == (a, b) || (x, y) == (b, a))
            {
                continue;
            }
            let (Some(ra), Some(rb)) = (get(a), get(b)) else {
                continue;
            };
            if let Ok(test) = welch_t(&row_errors(ra, None), &row_errors(rb, None)) {
                out.push(TestLine {
                    a,
                    b,
                    posture: None,
                    test,
                });
            }
        }
    }
    out
}

fn posture_name(p: Option<Posture>) -> &'static str {
    p.map(|p| p.name()).unwrap_or("both")
}

pub fn significance_table(tests: &[TestLine], suffix: &str) -> Table {
    let mut t = Table::new(
        format!("The paper's test: unpaired t-tests on the pooled per-(image, joint) errors of the main test set (docs/original-code.md §7.4; t > 0: A has the larger error). These tests assume every error independent of every other; the errors of one participant are strongly correlated, so their p-values count frames where the study has a few held-out participants. The participant-level answer is in findings.csv. {suffix}"),
        &["A", "B", "Posture", "Test", "n A", "n B", "mean A (mm)", "mean B (mm)", "t", "df", "p (two-sided)"],
    );
    for l in tests {
        let x = &l.test;
        t.rows.push(vec![
            Cell::text(l.a.label()),
            Cell::text(l.b.label()),
            Cell::text(posture_name(l.posture)),
            Cell::text(if l.a == l.b {
                // The original code's self-comparison (§7.4): t = 0 by construction.
                format!("{} (sanity check: a method against itself)", x.kind.name())
            } else {
                x.kind.name().to_string()
            }),
            Cell::text(x.n_a.to_string()),
            Cell::text(x.n_b.to_string()),
            Cell::num(x.mean_a, 2),
            Cell::num(x.mean_b, 2),
            Cell::num(x.t, 3),
            Cell::num(x.df, 1),
            Cell::p(x.p),
        ]);
    }
    t
}

pub fn uncertainty_table(rows: &[UncertaintyRow], method: Method, suffix: &str) -> Table {
    let mut t = Table::new(
        format!(
            "Uncertainty test (docs/original-code.md §7.5): MC-dropout std (mm) of the moving leg's knee and ankle, leg in the air vs leg on the mat, Welch's t (model: {}) {suffix}",
            method.label()
        ),
        &["Joint", "Side", "n air", "air mean", "air std", "n mat", "mat mean", "mat std", "t", "df", "p"],
    );
    for r in rows {
        let w = r.welch.as_ref();
        t.rows.push(vec![
            Cell::text(r.joint),
            Cell::text(r.side),
            Cell::text(r.air.map(|s| s.n).unwrap_or(0).to_string()),
            Cell::opt(r.air.map(|s| s.mean), 2),
            Cell::opt(r.air.map(|s| s.std), 2),
            Cell::text(r.mat.map(|s| s.n).unwrap_or(0).to_string()),
            Cell::opt(r.mat.map(|s| s.mean), 2),
            Cell::opt(r.mat.map(|s| s.std), 2),
            Cell::opt(w.map(|w| w.t), 3),
            Cell::opt(w.map(|w| w.df), 1),
            w.map(|w| Cell::p(w.p)).unwrap_or_else(|| Cell::text("—")),
        ]);
    }
    t
}

/// One line of the ablation table.
#[derive(Clone, Debug)]
pub struct AblationLine {
    pub label: String,
    pub spec_name: String,
    pub n_folds: usize,
    pub scores: Option<Scores>,
    /// Overall MPJPE minus the baseline's (pooled), mm.
    pub diff_mm: Option<f64>,
    /// Mean and sample std over shared folds of (this fold's overall MPJPE − the baseline's).
    pub fold_diff_mean: f64,
    pub fold_diff_std: f64,
    pub n_shared: usize,
    /// Paired t over the shared folds (None with fewer than 2 shared folds, or for the baseline).
    pub paired: Option<TTest>,
    /// The participant-level comparison with the baseline over the shared folds (seeds averaged
    /// within a fold): the 95 % interval of the overall MPJPE difference and the MDD
    /// (`eval::inference`); None for the baseline or without shared folds.
    pub comparison: Option<PairedComparison>,
    pub is_baseline: bool,
}

/// What an ablation row's 95 % interval says about its difference from the baseline: `lower`,
/// `higher`, or `inconclusive (MDD x mm)` where the interval spans zero.
pub fn ablation_verdict(c: &PairedComparison) -> String {
    if c.ci_t.is_finite() && c.ci_t.hi < 0.0 {
        "lower".into()
    } else if c.ci_t.is_finite() && c.ci_t.lo > 0.0 {
        "higher".into()
    } else {
        Verdict::Inconclusive { mdd_mm: c.mdd }.text()
    }
}

/// Ablation lines: every row, compared with `rows[baseline]`.
pub fn ablation(rows: &[Row], baseline: usize) -> Vec<AblationLine> {
    let base = rows.get(baseline);
    let base_scores = base
        .filter(|r| !r.folds.is_empty())
        .map(|r| scores(&r.fold_refs()));
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let sc = (!r.folds.is_empty()).then(|| scores(&r.fold_refs()));
            let pooled =
                |s: &Option<Scores>| s.as_ref().and_then(|s| s.overall.pooled).map(|p| p.mean);
            let diff_mm = match (pooled(&sc), pooled(&base_scores)) {
                (Some(a), Some(b)) => Some(a - b),
                _ => None,
            };
            // Folds shared with the baseline, by fold id.
            let (mut a, mut b) = (Vec::new(), Vec::new());
            if let (Some(s), Some(bs)) = (&sc, &base_scores) {
                for (id, v) in &s.overall.per_fold {
                    if let Some((_, w)) = bs.overall.per_fold.iter().find(|(j, _)| j == id) {
                        a.push(*v);
                        b.push(*w);
                    }
                }
            }
            let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
            let is_baseline = i == baseline;
            let comparison = base.filter(|_| !is_baseline).and_then(|b| {
                let (_, va, vb) = findings::paired_values(r, b, &|f| findings::fold_mpjpe(f, None));
                compare_replicated(&va, &vb, findings::BOOTSTRAP).ok()
            });
            AblationLine {
                comparison,
                label: r.label(),
                spec_name: r.spec_name.clone(),
                n_folds: r.folds.len(),
                diff_mm,
                fold_diff_mean: if d.is_empty() {
                    f64::NAN
                } else {
                    stats::mean(&d)
                },
                fold_diff_std: stats::std_sample(&d),
                n_shared: d.len(),
                paired: if is_baseline {
                    None
                } else {
                    paired_t(&a, &b).ok()
                },
                scores: sc,
                is_baseline,
            }
        })
        .collect()
}

pub fn ablation_table(lines: &[AblationLine], suffix: &str) -> Table {
    let mut t = Table::new(
        format!("Ablation: MPJPE (mm) per sweep point; Δ against the baseline row (pooled, and mean ± std over shared folds), paired t-test over shared folds with the 95 % interval of the fold-paired Δ, the minimum detectable difference (α = 0.05, 80 % power) and what the interval says (inconclusive where it spans zero). {suffix}"),
        &["Point", "Folds", "Supine", "Seated", "Overall", "Overall folds", "Δ overall", "Δ folds", "Shared folds", "paired t", "df", "p", "Δ ci95 low", "Δ ci95 high", "MDD", "Δ verdict"],
    );
    let mut dstd = Vec::new();
    let mut spec = Vec::new();
    for l in lines {
        let s = l.scores.as_ref();
        let pooled = |m: Option<&Mpjpe>| Cell::opt(m.and_then(|m| m.pooled).map(|p| p.mean), 2);
        let mut label = Cell::text(if l.is_baseline {
            format!("{} (baseline)", l.label)
        } else {
            l.label.clone()
        });
        label.raw = l.label.clone();
        if s.is_none() {
            label.text = format!("{} (not run)", label.text);
        }
        let diff = match l.diff_mm {
            Some(d) if l.is_baseline => Cell {
                text: "0 (baseline)".into(),
                raw: format!("{d}"),
            },
            Some(d) => Cell {
                text: format!("{d:+.2}"),
                raw: format!("{d}"),
            },
            None => Cell::text("—"),
        };
        let p = l.paired.as_ref();
        t.rows.push(vec![
            label,
            Cell::text(l.n_folds.to_string()),
            pooled(s.map(|s| &s.supine)),
            pooled(s.map(|s| &s.seated)),
            pooled(s.map(|s| &s.overall)),
            s.map(|s| Cell::pm(s.overall.fold_mean, s.overall.fold_std, 2))
                .unwrap_or_else(|| Cell::text("—")),
            diff,
            if l.is_baseline || l.n_shared == 0 {
                Cell::text("—")
            } else {
                Cell::pm(l.fold_diff_mean, l.fold_diff_std, 2)
            },
            Cell::text(l.n_shared.to_string()),
            Cell::opt(p.map(|p| p.t), 3),
            Cell::opt(p.map(|p| p.df), 0),
            p.map(|p| Cell::p(p.p)).unwrap_or_else(|| Cell::text("—")),
            Cell::opt(l.comparison.as_ref().map(|c| c.ci_t.lo), 2),
            Cell::opt(l.comparison.as_ref().map(|c| c.ci_t.hi), 2),
            Cell::opt(l.comparison.as_ref().map(|c| c.mdd), 1),
            Cell::text(
                l.comparison
                    .as_ref()
                    .map(ablation_verdict)
                    .unwrap_or_else(|| "—".into()),
            ),
        ]);
        dstd.push(if l.fold_diff_std.is_finite() {
            format!("{}", l.fold_diff_std)
        } else {
            String::new()
        });
        spec.push(l.spec_name.clone());
    }
    t.csv_extra = vec![("Δ folds std".into(), dstd), ("Spec".into(), spec)];
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::tests::{record, table};
    use crate::results::FoldResult;

    fn row(name: &str, m: Method, bases: &[(&str, f64)]) -> Row {
        Row {
            spec_name: name.into(),
            point: String::new(),
            spec_path: None,
            method: Some(m),
            folds: bases
                .iter()
                .map(|(f, b)| FoldResult {
                    record: record(f),
                    table: table(*b, 2, &["supine", "seated"]),
                })
                .collect(),
        }
    }

    #[test]
    fn table1_has_every_paper_method_and_marks_missing() {
        let rows = vec![row("knn", Method::Knn, &[("a", 0.0), ("b", 10.0)])];
        let lines = method_rows(&rows);
        assert_eq!(lines.len(), 6);
        let t = table1(&lines, "");
        // KNN: errors base + i + j, i ∈ {0,1}, j ∈ 0..10: fold means 5 and 15 → pooled 10.
        assert_eq!(t.rows[0][1].raw, "10");
        assert_eq!(t.rows[0][5].raw, "102.01");
        assert!((t.rows[0][6].raw.parse::<f64>().unwrap() - (10.0 - 102.01)).abs() < 1e-12);
        assert_eq!(t.rows[0][4].text, format!("10.00 ± {:.2}", 50f64.sqrt()));
        // The participant-bootstrap interval of two folds (means 5 and 15) lies between them.
        let (lo, hi): (f64, f64) = (
            t.rows[0][2].raw.parse().unwrap(),
            t.rows[0][3].raw.parse().unwrap(),
        );
        assert!(
            (5.0..10.0).contains(&lo) && (10.0..=15.0).contains(&hi),
            "{lo} {hi}"
        );
        assert_eq!(t.headers[2], "Supine ci95 low");
        assert_eq!(t.rows[1][2].raw, "");
        assert!(t.rows[1][0].text.ends_with("(not run)"));
        let md = t.to_markdown();
        assert!(md.contains("| K-Nearest Neighbors | 10.00 |"), "{md}");
        let tex = t.to_latex("tab:one");
        assert!(tex.contains("\\toprule") && tex.contains("$\\pm$") && tex.contains("$\\Delta$"));
        let csv = t.to_csv();
        assert_eq!(csv.lines().count(), 7);
        assert!(csv
            .lines()
            .next()
            .unwrap()
            .ends_with("Overall folds std,Held-out slope over the last 4 epochs (mm/epoch; fold mean),Spec,Status"));
        assert!(
            csv.lines()
                .nth(2)
                .unwrap()
                .starts_with("Linear Ridge Regression,")
                && csv.lines().nth(2).unwrap().ends_with(",not run")
        );
    }

    #[test]
    fn significance_runs_the_original_comparisons() {
        let rows = vec![
            row("d", Method::Direct, &[("a", 0.0)]),
            row("c", Method::KinConst, &[("a", 3.0)]),
            row("r", Method::KinRegr, &[("a", 1.0)]),
        ];
        let lines = method_rows(&rows);
        let tests = significance(&lines);
        // 5 comparisons × 3 posture sets, plus Welch for the other pair (Direct vs Kin. const.).
        assert_eq!(tests.len(), 16);
        assert!(tests
            .iter()
            .any(|l| l.a == Method::Direct && l.b == Method::KinConst && l.posture.is_none()));
        let sanity = tests
            .iter()
            .find(|l| l.a == Method::Direct && l.b == Method::Direct)
            .unwrap();
        assert_eq!(sanity.test.t, 0.0);
        assert_eq!(sanity.test.p, 1.0);
        let t = significance_table(&tests, "");
        assert_eq!(t.rows.len(), 16);
    }

    #[test]
    fn ablation_differences_and_paired_test() {
        let rows = vec![
            row("x", Method::Knn, &[("a", 0.0), ("b", 10.0), ("c", 20.0)]),
            row("x", Method::Knn, &[("a", 1.0), ("b", 12.0), ("c", 20.5)]),
            row("x", Method::Knn, &[]),
        ];
        let lines = ablation(&rows, 0);
        assert!(lines[0].is_baseline && lines[0].paired.is_none());
        assert!((lines[1].diff_mm.unwrap() - 3.5 / 3.0).abs() < 1e-12);
        assert_eq!(lines[1].n_shared, 3);
        assert!((lines[1].fold_diff_mean - 3.5 / 3.0).abs() < 1e-12);
        let p = lines[1].paired.unwrap();
        assert_eq!(p.df, 2.0);
        assert!(lines[2].scores.is_none());
        // Differences 1, 2, 0.5: the interval spans zero with three folds.
        let c = lines[1].comparison.as_ref().unwrap();
        assert_eq!(c.folds, 3);
        assert!(c.ci_t.lo < 0.0 && c.ci_t.hi > 0.0);
        assert!(ablation_verdict(c).starts_with("inconclusive (MDD "));
        assert!(lines[0].comparison.is_none() && lines[2].comparison.is_none());
        let t = ablation_table(&lines, "");
        assert!(t.rows[2][0].text.contains("not run"));
        assert!(t.rows[1][15].text.starts_with("inconclusive"));
    }
}
