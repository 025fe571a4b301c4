//! The paper's findings, each checked at the participant level (`eval::inference`): the unit of
//! inference is the held-out participant (fold), never the pooled (image, joint) error. One line
//! per finding, method pair and subset:
//!
//! 1. each ConvNet against each baseline (paper §V, Table I: the ConvNets are more accurate);
//! 2. regressed against constant link lengths (Table I: regressed is more accurate);
//! 3. the Direct ConvNet against the regressed-length kinematic ConvNet (Table I: equal within
//!    0.2 mm; checked as an equivalence, the 95 % interval inside ±5 mm);
//! 4. a leg in the air more uncertain than a leg on the mat (§V "Measure of Uncertainty";
//!    docs/original-code.md §7.5): per held-out participant, the mean MC-dropout std of the moving
//!    leg's knee (or ankle) in the air minus on the mat, both sides pooled;
//! 5. discarding uncertain joints lowers the error (§VI-D, Fig. 10; docs/original-code.md §7.6):
//!    per held-out participant, the MPJPE of all its joints minus that of the joints kept by the
//!    discard curve's rule (MC std s ≤ τ) at the threshold τ that keeps
//!    [`DISCARD_KEEP_FRACTION`] of them (the paper draws the curve and states no single threshold);
//! 6. each method from outside the harness (`kind = "predictions"` or `"command"`) against each of
//!    the paper's six: the claim is that the outside method is more accurate; `contradicted`
//!    means the built-in method is, `inconclusive` that the folds cannot tell.
//!
//! Several seeds of one method on one fold are replicates: averaged within the fold for the
//! paired test, their variance reported beside. Every number comes from the stored prediction
//! tables. Units: mm.

use super::{Cell, Table, Table1Line};
use crate::data::{Posture, Subset};
use crate::eval::inference::{
    bootstrap_pooled_ci, clustered_difference, compare_replicated, directional_verdict,
    equivalence_verdict, quantile_sorted, Bootstrap, ClusteredDifference, FoldSum, Interval,
    PairedComparison, Verdict, EQUIVALENCE_MARGIN_MM,
};
use crate::eval::uncertainty::moving_leg_stds;
use crate::eval::{errors, errors_and_stds, selected_rows, Method, Selection};
use crate::report::input::Row;
use crate::results::FoldResult;
use std::collections::BTreeMap;

/// Finding 5: the fraction of each participant's joints the discard threshold keeps.
pub const DISCARD_KEEP_FRACTION: f64 = 0.9;

/// The bootstrap every finding and interval of the report uses (2,000 resamples, seed 2018).
pub const BOOTSTRAP: Bootstrap = Bootstrap {
    resamples: 2000,
    seed: 2018,
};

/// One checked finding.
#[derive(Clone, Debug)]
pub struct FindingLine {
    /// 1–6, as in the module documentation.
    pub number: u8,
    /// Short name: `convnet_vs_baseline`, `regressed_vs_constant`, `direct_vs_regressed`,
    /// `leg_air_uncertainty`, `discard_gain`, `outside_vs_builtin`.
    pub finding: &'static str,
    /// What the paper says, in words.
    pub claim: String,
    pub method_a: String,
    pub method_b: String,
    /// overall | supine | seated | knee | ankle.
    pub subset: String,
    /// The per-participant comparison (a − b).
    pub paired: PairedComparison,
    /// The frame-paired difference clustered by participant, where a and b predicted the same
    /// frames (findings 1–3).
    pub clustered: Option<ClusteredDifference>,
    pub verdict: Verdict,
}

/// The folds of a row by fold id (participant), each with its seed replicates in stored order.
pub fn by_fold(row: &Row) -> BTreeMap<String, Vec<&FoldResult>> {
    let mut m: BTreeMap<String, Vec<&FoldResult>> = BTreeMap::new();
    for f in &row.folds {
        m.entry(f.record.fold_id.clone()).or_default().push(f);
    }
    m
}

fn posture_of(subset: &str) -> Option<Posture> {
    Posture::from_name(subset)
}

/// `values[fold][seed]` of `stat` for the fold ids both rows have, in fold-id order.
pub fn paired_values(
    a: &Row,
    b: &Row,
    stat: &dyn Fn(&FoldResult) -> Option<f64>,
) -> (Vec<String>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let (fa, fb) = (by_fold(a), by_fold(b));
    let (mut ids, mut va, mut vb) = (Vec::new(), Vec::new(), Vec::new());
    for (id, ra) in &fa {
        let Some(rb) = fb.get(id) else { continue };
        let xa: Vec<f64> = ra.iter().filter_map(|f| stat(f)).collect();
        let xb: Vec<f64> = rb.iter().filter_map(|f| stat(f)).collect();
        if !xa.is_empty() && !xb.is_empty() {
            ids.push(id.clone());
            va.push(xa);
            vb.push(xb);
        }
    }
    (ids, va, vb)
}

/// `values[fold][seed]` of `stat` over one row's folds, in fold-id order.
fn row_values(row: &Row, stat: &dyn Fn(&FoldResult) -> Option<f64>) -> Vec<Vec<f64>> {
    by_fold(row)
        .values()
        .map(|fs| fs.iter().filter_map(|f| stat(f)).collect::<Vec<f64>>())
        .filter(|v| !v.is_empty())
        .collect()
}

/// A fold's MPJPE on the main test set of one posture (None: both).
pub fn fold_mpjpe(f: &FoldResult, posture: Option<Posture>) -> Option<f64> {
    let e = errors(&[&f.table], Selection::main(posture));
    (!e.is_empty()).then(|| e.iter().sum::<f64>() / e.len() as f64)
}

/// The frame-paired differences a − b of the main-set (frame, joint)s both rows predicted, one
/// cluster per shared fold (participant); each method's error averaged over its seeds first.
fn frame_pairs(a: &Row, b: &Row, posture: Option<Posture>) -> Vec<Vec<f64>> {
    let (fa, fb) = (by_fold(a), by_fold(b));
    let mean_errors = |fs: &[&FoldResult]| {
        let mut m: BTreeMap<(u32, &'static str, u32, u32), (f64, usize)> = BTreeMap::new();
        let tables: Vec<&crate::results::PredictionTable> = fs.iter().map(|f| &f.table).collect();
        for (t, i) in selected_rows(&tables, Selection::main(posture)) {
            let e = m
                .entry((
                    t.participant[i],
                    t.posture[i].name(),
                    t.frame[i],
                    t.joint_index[i],
                ))
                .or_default();
            e.0 += t.error_mm[i];
            e.1 += 1;
        }
        m
    };
    fa.iter()
        .filter_map(|(id, ra)| {
            let rb = fb.get(id)?;
            let (ma, mb) = (mean_errors(ra.as_slice()), mean_errors(rb.as_slice()));
            let d: Vec<f64> = ma
                .iter()
                .filter_map(|(k, (sa, na))| {
                    mb.get(k).map(|(sb, nb)| sa / *na as f64 - sb / *nb as f64)
                })
                .collect();
            (!d.is_empty()).then_some(d)
        })
        .collect()
}

/// A method's pooled MPJPE on one posture (None: both) and its 95 % participant-bootstrap
/// interval: each held-out participant's errors (all its seeds) resampled as one unit.
pub fn mpjpe_interval(row: &Row, posture: Option<Posture>, boot: Bootstrap) -> (f64, Interval) {
    let sums: Vec<FoldSum> = by_fold(row)
        .values()
        .map(|fs| {
            let tables: Vec<&crate::results::PredictionTable> =
                fs.iter().map(|f| &f.table).collect();
            FoldSum::of(&errors(&tables, Selection::main(posture)))
        })
        .collect();
    bootstrap_pooled_ci(&sums, boot)
}

/// Finding 4 on one fold: the mean MC std of the moving knee (or ankle) in the air minus on the
/// mat, both sides pooled; None without both subsets.
fn air_minus_mat(f: &FoldResult, ankle: bool) -> Option<f64> {
    let pooled = |subset| {
        let v: Vec<f64> = moving_leg_stds(&[&f.table], subset, ankle)
            .into_values()
            .flatten()
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    Some(pooled(Subset::LegAir)? - pooled(Subset::LegMat)?)
}

/// Finding 5 on one fold: MPJPE of all main-set joints minus that of the joints with MC std
/// s ≤ τ, τ the fold's `DISCARD_KEEP_FRACTION` quantile of s; None without stds.
pub fn discard_gain(f: &FoldResult) -> Option<f64> {
    let (e, s) = errors_and_stds(&[&f.table], Selection::main(None));
    let pairs: Vec<(f64, f64)> = e
        .iter()
        .zip(&s)
        .filter(|(e, s)| e.is_finite() && s.is_finite())
        .map(|(&e, &s)| (e, s))
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let mut sorted: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    sorted.sort_by(f64::total_cmp);
    let tau = quantile_sorted(&sorted, DISCARD_KEEP_FRACTION);
    let all = pairs.iter().map(|p| p.0).sum::<f64>() / pairs.len() as f64;
    let kept: Vec<f64> = pairs.iter().filter(|p| p.1 <= tau).map(|p| p.0).collect();
    Some(all - kept.iter().sum::<f64>() / kept.len() as f64)
}

fn row_of<'a>(lines: &[Table1Line<'a>], m: Method) -> Option<&'a Row> {
    lines
        .iter()
        .find(|l| l.method == m)
        .and_then(|l| l.row)
        .filter(|r| !r.folds.is_empty())
}

/// Every finding that can be checked on these rows, in the order 1–6 (within a finding: pairs,
/// then overall, supine, seated). `uncertainty` is the MC-dropout model of findings 4 and 5.
pub fn findings(
    lines: &[Table1Line],
    uncertainty: Option<(Method, &Row)>,
    boot: Bootstrap,
) -> Vec<FindingLine> {
    let mut out = Vec::new();
    let mut mpjpe_pairs: Vec<(u8, &'static str, String, Method, Method, bool)> = Vec::new();
    for c in [Method::Direct, Method::KinConst, Method::KinRegr] {
        for b in [Method::Knn, Method::Lrr, Method::Krr] {
            mpjpe_pairs.push((
                1,
                "convnet_vs_baseline",
                format!("{} is more accurate than {}", c.label(), b.label()),
                c,
                b,
                false,
            ));
        }
    }
    mpjpe_pairs.push((
        2,
        "regressed_vs_constant",
        "regressed link lengths are more accurate than constant ones".into(),
        Method::KinRegr,
        Method::KinConst,
        false,
    ));
    mpjpe_pairs.push((
        3,
        "direct_vs_regressed",
        format!(
            "the Direct ConvNet and the regressed-length kinematic ConvNet are equally accurate (within ±{EQUIVALENCE_MARGIN_MM} mm)"
        ),
        Method::Direct,
        Method::KinRegr,
        true,
    ));
    // Finding 6: each outside method against each of the paper's methods, two-sided: the
    // claim is the outside method's (more accurate), and "contradicted" means the built-in one is.
    for o in lines.iter().map(|l| l.method).filter(|m| m.is_outside()) {
        for b in Method::PAPER {
            mpjpe_pairs.push((
                6,
                "outside_vs_builtin",
                format!("{} is more accurate than {}", o.label(), b.label()),
                o,
                b,
                false,
            ));
        }
    }
    for (number, finding, claim, a, b, equivalence) in mpjpe_pairs {
        let (Some(ra), Some(rb)) = (row_of(lines, a), row_of(lines, b)) else {
            continue;
        };
        for subset in ["overall", "supine", "seated"] {
            let posture = posture_of(subset);
            let (_, va, vb) = paired_values(ra, rb, &|f| fold_mpjpe(f, posture));
            let Ok(paired) = compare_replicated(&va, &vb, boot) else {
                continue;
            };
            let clustered = clustered_difference(&frame_pairs(ra, rb, posture)).ok();
            let verdict = if equivalence {
                equivalence_verdict(paired.ci_t, EQUIVALENCE_MARGIN_MM, paired.mdd)
            } else {
                directional_verdict(paired.ci_t, true, paired.mdd)
            };
            out.push(FindingLine {
                number,
                finding,
                claim: claim.clone(),
                method_a: a.label().into(),
                method_b: b.label().into(),
                subset: subset.into(),
                paired,
                clustered,
                verdict,
            });
        }
    }
    if let Some((m, row)) = uncertainty {
        for (joint, ankle) in [("knee", false), ("ankle", true)] {
            let v = row_values(row, &|f| air_minus_mat(f, ankle));
            let zeros: Vec<Vec<f64>> = v.iter().map(|x| vec![0.0; x.len()]).collect();
            if let Ok(paired) = compare_replicated(&v, &zeros, boot) {
                let verdict = directional_verdict(paired.ci_t, false, paired.mdd);
                out.push(FindingLine {
                    number: 4,
                    finding: "leg_air_uncertainty",
                    claim: format!(
                        "the moving leg's {joint} has a higher MC-dropout std in the air than on the mat"
                    ),
                    method_a: format!("{} (leg in the air)", m.label()),
                    method_b: format!("{} (leg on the mat)", m.label()),
                    subset: joint.into(),
                    paired,
                    clustered: None,
                    verdict,
                });
            }
        }
        let v = row_values(row, &discard_gain);
        let zeros: Vec<Vec<f64>> = v.iter().map(|x| vec![0.0; x.len()]).collect();
        if let Ok(paired) = compare_replicated(&v, &zeros, boot) {
            let verdict = directional_verdict(paired.ci_t, false, paired.mdd);
            out.push(FindingLine {
                number: 5,
                finding: "discard_gain",
                claim: format!(
                    "discarding the most uncertain joints lowers the MPJPE (the {:.0} % least uncertain kept)",
                    100.0 * DISCARD_KEEP_FRACTION
                ),
                method_a: format!("{} (all joints)", m.label()),
                method_b: format!(
                    "{} ({:.0} % least uncertain)",
                    m.label(),
                    100.0 * DISCARD_KEEP_FRACTION
                ),
                subset: "overall".into(),
                paired,
                clustered: None,
                verdict,
            });
        }
    }
    // Finding 6 was checked with the MPJPE pairs; list it last (a stable sort keeps the rest).
    out.sort_by_key(|l| l.number);
    out
}

/// The findings as a table: `findings.md|tex|csv`. The CSV's first columns are
/// `finding, method_a, method_b, subset, folds, seeds, mean_diff_mm, ci95_low_mm, ci95_high_mm,
/// t, df, p, mdd_mm, verdict`; after them the participant-bootstrap interval, the fold and seed
/// spread, the frame-paired clustered difference and the paper's claim.
pub fn findings_table(lines: &[FindingLine], note: &str) -> Table {
    let mut t = Table::new(
        format!("The paper's findings, tested at the participant level: per held-out participant (fold) the difference a − b (mm; seeds averaged within a fold), its mean, the 95 % t interval over folds, the paired t, the minimum detectable difference (α = 0.05, 80 % power) and the verdict, decided on the interval. {note}"),
        &[
            "finding",
            "method_a",
            "method_b",
            "subset",
            "folds",
            "seeds",
            "mean_diff_mm",
            "ci95_low_mm",
            "ci95_high_mm",
            "t",
            "df",
            "p",
            "mdd_mm",
            "verdict",
        ],
    );
    let mut extra: [Vec<String>; 9] = Default::default();
    let f = |x: f64| {
        if x.is_finite() {
            format!("{x}")
        } else {
            String::new()
        }
    };
    for l in lines {
        let p = &l.paired;
        let mut name = Cell::text(format!("{}. {}", l.number, l.finding));
        name.raw = l.finding.to_string();
        t.rows.push(vec![
            name,
            Cell::text(&l.method_a),
            Cell::text(&l.method_b),
            Cell::text(&l.subset),
            Cell::text(p.folds.to_string()),
            Cell::text(p.seeds.to_string()),
            Cell::num(p.mean_diff, 2),
            Cell::num(p.ci_t.lo, 2),
            Cell::num(p.ci_t.hi, 2),
            Cell::num(p.t, 2),
            Cell::num(p.df, 0),
            Cell::p(p.p),
            Cell::num(p.mdd, 1),
            Cell::text(l.verdict.text()),
        ]);
        let c = l.clustered.as_ref();
        let vals = [
            f(p.ci_boot.lo),
            f(p.ci_boot.hi),
            f(p.sd_diff),
            f(p.seed_var),
            c.map(|c| c.n.to_string()).unwrap_or_default(),
            c.map(|c| f(c.mean_diff)).unwrap_or_default(),
            c.map(|c| f(c.ci.lo)).unwrap_or_default(),
            c.map(|c| f(c.ci.hi)).unwrap_or_default(),
            l.claim.clone(),
        ];
        for (k, v) in vals.into_iter().enumerate() {
            extra[k].push(v);
        }
    }
    let names = [
        "boot_ci95_low_mm",
        "boot_ci95_high_mm",
        "fold_sd_mm",
        "seed_var_mm2",
        "frame_pairs",
        "clustered_mean_diff_mm",
        "clustered_ci95_low_mm",
        "clustered_ci95_high_mm",
        "claim",
    ];
    t.csv_extra = names
        .iter()
        .zip(extra)
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::tests::{record, table};
    use crate::report::tables::method_rows;

    /// A row whose fold i has errors `base_i + image + joint` (2 images per posture).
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
    fn a_consistent_gap_is_reproduced_and_a_mixed_one_inconclusive() {
        let rows = vec![
            row(
                "knn",
                Method::Knn,
                &[("a", 100.0), ("b", 120.0), ("c", 90.0)],
            ),
            // 40 mm better in every fold, give or take 1.
            row(
                "d",
                Method::Direct,
                &[("a", 60.0), ("b", 81.0), ("c", 49.0)],
            ),
            // Folds pointing both ways.
            row(
                "r",
                Method::KinRegr,
                &[("a", 70.0), ("b", 85.0), ("c", 40.0)],
            ),
            row(
                "c",
                Method::KinConst,
                &[("a", 60.0), ("b", 95.0), ("c", 45.0)],
            ),
        ];
        let lines = method_rows(&rows);
        let f = findings(&lines, None, BOOTSTRAP);
        let get = |finding: &str, a: Method, b: Method, subset: &str| {
            f.iter()
                .find(|l| {
                    l.finding == finding
                        && l.method_a == a.label()
                        && l.method_b == b.label()
                        && l.subset == subset
                })
                .unwrap_or_else(|| panic!("{finding} {a:?} {b:?} {subset}"))
        };
        let d = get(
            "convnet_vs_baseline",
            Method::Direct,
            Method::Knn,
            "overall",
        );
        assert_eq!(d.verdict, Verdict::Reproduced);
        assert_eq!((d.paired.folds, d.paired.seeds), (3, 1));
        assert!((d.paired.mean_diff + 40.0).abs() < 1e-9);
        // Equal cluster sizes: the frame-paired clustered t equals the fold-paired one.
        let c = d.clustered.as_ref().unwrap();
        assert!((c.t - d.paired.t).abs() < 1e-9 * d.paired.t.abs());
        let r = get(
            "regressed_vs_constant",
            Method::KinRegr,
            Method::KinConst,
            "overall",
        );
        assert!(
            matches!(r.verdict, Verdict::Inconclusive { .. }),
            "{}",
            r.verdict
        );
        // Direct vs regressed: differences −10, −4, +9: not shown equal within ±5 mm.
        let e = get(
            "direct_vs_regressed",
            Method::Direct,
            Method::KinRegr,
            "overall",
        );
        assert!(matches!(e.verdict, Verdict::Inconclusive { .. }));
        // No MC stds: no findings 4 and 5; the three ConvNets against KNN (the only baseline
        // run), regressed vs constant and direct vs regressed: 5 pairs, 3 subsets each.
        assert_eq!(f.len(), 5 * 3);
        let t = findings_table(&f, "");
        let csv = t.to_csv();
        assert!(csv.starts_with("finding,method_a,method_b,subset,folds,seeds,mean_diff_mm,ci95_low_mm,ci95_high_mm,t,df,p,mdd_mm,verdict,boot_ci95_low_mm"), "{csv}");
        assert!(csv.contains(",reproduced,"));
    }

    #[test]
    fn seeds_of_one_fold_are_replicates() {
        let mut knn = row(
            "knn",
            Method::Knn,
            &[("a", 100.0), ("b", 120.0), ("c", 90.0)],
        );
        let mut direct = row(
            "d",
            Method::Direct,
            &[("a", 60.0), ("b", 81.0), ("c", 49.0)],
        );
        let more = row(
            "d",
            Method::Direct,
            &[("a", 62.0), ("b", 79.0), ("c", 51.0)],
        );
        direct.folds.extend(more.folds);
        // KNN's second seed repeats its first: no seed variance of its own.
        let again = knn.folds.clone();
        knn.folds.extend(again);
        knn.folds
            .sort_by(|a, b| a.record.fold_id.cmp(&b.record.fold_id));
        let rows = vec![knn, direct];
        let lines = method_rows(&rows);
        let f = findings(&lines, None, BOOTSTRAP);
        let d = &f[0];
        assert_eq!((d.paired.folds, d.paired.seeds), (3, 2));
        // Direct's seeds differ by 2 mm in every fold: a within-fold variance of 2.
        assert!(
            (d.paired.seed_var - 2.0).abs() < 1e-9,
            "{}",
            d.paired.seed_var
        );
        // Seed means of Direct: 61, 80, 50 → differences −39, −40, −40.
        assert!((d.paired.mean_diff - (-119.0 / 3.0)).abs() < 1e-9);
    }

    #[test]
    fn mpjpe_interval_resamples_participants() {
        let r = row("knn", Method::Knn, &[("a", 0.0), ("b", 10.0), ("c", 20.0)]);
        let (m, ci) = mpjpe_interval(&r, None, BOOTSTRAP);
        // Fold means 5, 15, 25 (base + 0.5 + 4.5); pooled 15.
        assert!((m - 15.0).abs() < 1e-12);
        assert!(ci.lo >= 5.0 && ci.hi <= 25.0 && ci.lo < m && m < ci.hi);
    }
}
