//! End-to-end tests of `bedpose report` on fake fold results written through `bedpose::results`
//! with known errors: the numbers in Table I, the t-tests against scipy (when importable), the
//! ablation table, the figures, and the exit codes.

use crate::util::{bedpose, find};
use bedpose::core::reference;
use bedpose::data::{Posture, Subset, MARKER_NAMES};
use bedpose::results::{LossPoint, McSamples, PredictionTable, Provenance, Showcase, UnitRecord};
use std::path::Path;

/// MC std (before the subset's scale) of fold f, uncertainty-set image i, joint j: uneven, and
/// different for every joint, so that a test of the wrong joint or side cannot pass.
fn leg_std(f: usize, i: usize, j: usize) -> f64 {
    10.0 + ((i + j + f) % 3) as f64 + 0.5 * j as f64 + 0.25 * i as f64
}

/// Error of (method base, fold f, posture p, image i, joint j): a known, uneven pattern.
fn err(base: f64, f: usize, p: usize, i: usize, j: usize) -> f64 {
    base + ((i * 7 + j * 3 + f * 5 + p * 2) % 11) as f64 * 1.5 + (j as f64) * 0.25
}

const N_IMG: [usize; 2] = [4, 2]; // supine, seated images per fold
const FOLDS: [&str; 3] = ["p09", "p10", "p11"];

fn table(base: f64, f: usize, with_std: bool) -> PredictionTable {
    let mut t = PredictionTable::default();
    let push = |t: &mut PredictionTable,
                posture: &str,
                subset: &str,
                motion: &str,
                frame: u32,
                j: usize,
                e: f64,
                std: Option<f64>| {
        t.participant.push(9 + f as u32);
        t.frame.push(frame);
        t.posture
            .push(Posture::from_name(posture).expect("posture"));
        t.subset.push(Subset::from_name(subset).expect("subset"));
        t.motion.push(motion.into());
        t.joint.push(MARKER_NAMES[j].into());
        t.joint_index.push(j as u32);
        t.gt_mm.push([500.0, 1000.0, 100.0]);
        t.pred_mm.push([500.0 + e, 1000.0, 100.0]);
        t.std_mm.push(std);
        t.error_mm.push(e);
    };
    for (p, posture) in ["supine", "seated"].iter().enumerate() {
        for i in 0..N_IMG[p] {
            for j in 0..10 {
                let e = err(base, f, p, i, j);
                push(
                    &mut t,
                    posture,
                    "main",
                    "main",
                    (p * 100 + i) as u32,
                    j,
                    e,
                    with_std.then_some(e * 0.3),
                );
            }
        }
    }
    if with_std {
        // Uncertainty subsets: air stds larger than mat stds on the moving leg.
        for (subset, scale) in [("leg_air", 3.0), ("leg_mat", 1.0)] {
            for i in 0..4usize {
                let motion = if i < 2 { "leg_right" } else { "leg_left" };
                for j in 0..10 {
                    push(
                        &mut t,
                        "supine",
                        subset,
                        motion,
                        (500 + i) as u32,
                        j,
                        50.0,
                        Some(scale * leg_std(f, i, j)),
                    );
                }
            }
        }
    }
    t
}

fn record(
    spec: &str,
    point: &str,
    fold: &str,
    model: serde_json::Value,
    profile: &str,
    with_showcase: bool,
) -> UnitRecord {
    let kind = model["kind"].as_str().unwrap().to_string();
    let showcase = if with_showcase {
        ["supine", "seated"]
            .iter()
            .map(|p| Showcase {
                participant: 9,
                frame: 0,
                posture: p.to_string(),
                motion: "main".into(),
                pressure: (0..64 * 27).map(|k| (k % 100) as f32).collect(),
                rows: 64,
                cols: 27,
                gt_mm: (0..10)
                    .map(|j| [600.0 + 20.0 * j as f32, 1200.0 + 50.0 * j as f32, 100.0])
                    .collect(),
                pred_mm: (0..10)
                    .map(|j| [610.0 + 20.0 * j as f32, 1190.0 + 50.0 * j as f32, 100.0])
                    .collect(),
                extra_joint_names: vec![],
                extra_pred_mm: vec![],
                mc: Some(McSamples {
                    test_index: 0,
                    joint_names: MARKER_NAMES.iter().map(|s| s.to_string()).collect(),
                    samples_mm: (0..5)
                        .map(|v| {
                            (0..10)
                                .map(|j| {
                                    [
                                        605.0 + 20.0 * j as f32 + v as f32 * 3.0,
                                        1195.0 + 50.0 * j as f32,
                                        100.0,
                                    ]
                                })
                                .collect()
                        })
                        .collect(),
                }),
            })
            .collect()
    } else {
        vec![]
    };
    UnitRecord {
        hash: format!("{spec}-{point}-{fold}"),
        spec_name: spec.into(),
        point: point.into(),
        fold_id: fold.into(),
        model_kind: kind,
        profile: profile.into(),
        description: String::new(),
        train_participants: vec![],
        test_participants: vec![],
        n_train_frames: 0,
        n_test_frames: 0,
        epochs: Some(2),
        seed: 1,
        dataset_hash: "d".into(),
        dataset_kind: "simulated".into(),
        dataset_source: "bedpose simulate --preset tiny".into(),
        code_version: "0.1.0".into(),
        spec: serde_json::json!({ "model": model }),
        provenance: Provenance {
            git_revision: "abc1234".into(),
            ..Default::default()
        },
        loss_curve: held_out_curve(spec, fold),
        timings: Default::default(),
        info: Default::default(),
        showcase,
    }
}

/// The slope each synthetic ConvNet's held-out curve has over its last four epochs (mm/epoch):
/// the direct net flat (converged), the constant-length one still falling, the regressed-length
/// one rising.
fn tail_slope(spec: &str) -> Option<f64> {
    match spec {
        "direct" => Some(-0.2),
        "kin_const" => Some(-3.0),
        "kin_regr" => Some(2.0),
        _ => None,
    }
}

/// A ConvNet's held-out learning curve over 7 epochs: steep at first, then a straight line of
/// `tail_slope` ending at 80 + the fold's index mm.
fn held_out_curve(spec: &str, fold: &str) -> Vec<LossPoint> {
    let Some(k) = tail_slope(spec) else {
        return vec![];
    };
    let last = 80.0 + FOLDS.iter().position(|f| *f == fold).unwrap() as f64;
    (1..=7usize)
        .map(|e| {
            let tail = last + k * (e as f64 - 7.0);
            LossPoint {
                epoch: e,
                train_loss: 0.1,
                seconds: 1.0,
                test_mpjpe_mm: Some(if e <= 3 { tail + 40.0 / e as f64 } else { tail }),
            }
        })
        .collect()
}

fn write_unit(
    root: &Path,
    spec: &str,
    point: &str,
    fold: &str,
    model: serde_json::Value,
    t: &PredictionTable,
    showcase: bool,
) {
    let dir = root
        .join(spec)
        .join(format!("h{}", point.replace(['=', '.', ','], "_")));
    std::fs::create_dir_all(&dir).unwrap();
    t.write_parquet(&dir.join(format!("fold-{fold}.parquet")))
        .unwrap();
    record(spec, point, fold, model, "quick", showcase)
        .write(&dir.join(format!("fold-{fold}.json")))
        .unwrap();
}

/// (spec name, model json, error base, ConvNet?)
fn methods() -> Vec<(&'static str, serde_json::Value, f64, bool)> {
    vec![
        ("knn", serde_json::json!({"kind": "knn"}), 90.0, false),
        ("lrr", serde_json::json!({"kind": "ridge"}), 110.0, false),
        (
            "krr",
            serde_json::json!({"kind": "kernel_ridge"}),
            95.0,
            false,
        ),
        ("direct", serde_json::json!({"kind": "direct"}), 70.0, true),
        (
            "kin_const",
            serde_json::json!({"kind": "kinematic", "lengths": "constant"}),
            98.0,
            true,
        ),
        (
            "kin_regr",
            serde_json::json!({"kind": "kinematic", "lengths": "regressed"}),
            72.0,
            true,
        ),
    ]
}

/// CSV with quoted fields (no embedded newlines).
fn csv(path: &Path) -> Vec<Vec<String>> {
    let split = |l: &str| {
        let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        let mut chars = l.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '"' if quoted && chars.peek() == Some(&'"') => {
                    cur.push('"');
                    chars.next();
                }
                '"' => quoted = !quoted,
                ',' if !quoted => out.push(std::mem::take(&mut cur)),
                c => cur.push(c),
            }
        }
        out.push(cur);
        out
    };
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(split)
        .collect()
}

fn pooled_errors(base: f64, postures: &[usize]) -> Vec<f64> {
    let mut v = Vec::new();
    for f in 0..FOLDS.len() {
        for &p in postures {
            for i in 0..N_IMG[p] {
                for j in 0..10 {
                    v.push(err(base, f, p, i, j));
                }
            }
        }
    }
    v
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn paper_report_numbers_figures_and_scipy() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    for (name, model, base, conv) in methods() {
        for (f, fold) in FOLDS.iter().enumerate() {
            write_unit(
                &res,
                name,
                "",
                fold,
                model.clone(),
                &table(base, f, conv),
                conv && f == 0,
            );
        }
    }
    let out = tmp.path().join("fig");
    bedpose()
        .args([
            "report",
            res.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .assert()
        .success();
    // For looking at the figures: BEDPOSE_REPORT_TEST_OUT=<dir> keeps a copy.
    if let Ok(keep) = std::env::var("BEDPOSE_REPORT_TEST_OUT") {
        std::fs::create_dir_all(&keep).unwrap();
        for e in std::fs::read_dir(&out).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), Path::new(&keep).join(e.file_name())).unwrap();
        }
    }

    // Table I: pooled over (image, joint) pairs, and the fold spread.
    let t = csv(&out.join("table1.csv"));
    let head = &t[0];
    let col = |name: &str| {
        head.iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("{name} in {head:?}"))
    };
    for (k, (_, _, base, _)) in methods().iter().enumerate() {
        let row = &t[k + 1];
        let sup: f64 = row[col("Supine")].parse().unwrap();
        let sea: f64 = row[col("Seated")].parse().unwrap();
        let all: f64 = row[col("Overall")].parse().unwrap();
        assert!(
            (sup - mean(&pooled_errors(*base, &[0]))).abs() < 1e-9,
            "{row:?}"
        );
        assert!((sea - mean(&pooled_errors(*base, &[1]))).abs() < 1e-9);
        assert!((all - mean(&pooled_errors(*base, &[0, 1]))).abs() < 1e-9);
        // Fold mean ± sample std over the three folds.
        let fm: Vec<f64> = (0..3)
            .map(|f| {
                let v: Vec<f64> = (0..N_IMG[0])
                    .flat_map(|i| (0..10).map(move |j| err(*base, f, 0, i, j)))
                    .collect();
                mean(&v)
            })
            .collect();
        let m = mean(&fm);
        let sd = (fm.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 2.0).sqrt();
        assert!((row[col("Supine folds")].parse::<f64>().unwrap() - m).abs() < 1e-9);
        assert!((row[col("Supine folds std")].parse::<f64>().unwrap() - sd).abs() < 1e-9);
        let paper: f64 = row[col("Supine paper")].parse().unwrap();
        assert!((row[col("Supine Δ")].parse::<f64>().unwrap() - (sup - paper)).abs() < 1e-9);
        assert_eq!(row[col("Folds run")], "3");
    }
    assert_eq!(t[1][col("Supine paper")], "102.01");
    // The convergence rule on the ConvNets' held-out curves, and their dropout-off error after
    // the last epoch (80, 81, 82 mm over the three folds) beside the MC estimate.
    let slope_col = col("Held-out slope over the last 4 epochs (mm/epoch; fold mean)");
    for (k, (name, _, _, conv)) in methods().iter().enumerate() {
        let row = &t[k + 1];
        if !conv {
            assert_eq!(row[col("Convergence")], "—", "{row:?}");
            assert_eq!(row[slope_col], "", "{row:?}");
            continue;
        }
        let want = match *name {
            "direct" => "converged",
            "kin_const" => "still improving",
            _ => "getting worse",
        };
        assert_eq!(row[col("Convergence")], want, "{row:?}");
        let slope: f64 = row[slope_col].parse().unwrap();
        assert!((slope - tail_slope(name).unwrap()).abs() < 1e-9, "{row:?}");
        let off: f64 = row[col("Overall dropout off folds")].parse().unwrap();
        assert!((off - 81.0).abs() < 1e-9, "{row:?}");
    }
    let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(md.contains("still improving (-3.0 mm/epoch)"), "{md}");
    // The learning curve: the fold mean with its spread, and the verdict on every row.
    let lc = csv(&out.join("learning_curve.csv"));
    let lcol = |name: &str| lc[0].iter().position(|h| h == name).unwrap();
    let direct_7 = lc
        .iter()
        .find(|r| r[0] == "Direct ConvNet" && r[1] == "7")
        .unwrap_or_else(|| panic!("{lc:?}"));
    assert!(
        (direct_7[lcol("test_mpjpe_mm_fold_mean")]
            .parse::<f64>()
            .unwrap()
            - 81.0)
            .abs()
            < 1e-9
    );
    assert!(
        (direct_7[lcol("test_mpjpe_mm_fold_std")]
            .parse::<f64>()
            .unwrap()
            - 1.0)
            .abs()
            < 1e-9
    );
    assert_eq!(direct_7[lcol("convergence")], "converged");
    // Each pooled MPJPE has its participant-bootstrap interval beside it, inside the range of
    // the folds' own MPJPEs (a resample of participants cannot leave it).
    for row in &t[1..] {
        for p in ["Supine", "Seated", "Overall"] {
            let x: f64 = row[col(p)].parse().unwrap();
            let lo: f64 = row[col(&format!("{p} ci95 low"))].parse().unwrap();
            let hi: f64 = row[col(&format!("{p} ci95 high"))].parse().unwrap();
            assert!(lo <= x && x <= hi && lo < hi, "{p} {lo} {x} {hi}: {row:?}");
        }
        assert_eq!(col("Supine ci95 low"), col("Supine") + 1);
    }

    // Findings, tested per held-out participant (findings.csv). Every method's error is its base
    // plus a pattern shared by all methods, so the MPJPE differences are the same in every fold:
    // a zero-width interval, the paper's side decided by the sign.
    let fnd = csv(&out.join("findings.csv"));
    let fh = &fnd[0];
    assert_eq!(
        fh[..14],
        [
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
            "verdict"
        ]
    );
    let fc = |name: &str| fh.iter().position(|h| h == name).unwrap();
    let finding = |f: &str, a: &str, b: &str, subset: &str| {
        fnd.iter()
            .find(|r| r[0] == f && r[1].starts_with(a) && r[2].starts_with(b) && r[3] == subset)
            .unwrap_or_else(|| panic!("{f} {a} {b} {subset} in {fnd:?}"))
            .clone()
    };
    // 9 ConvNet–baseline pairs, regressed vs constant, direct vs regressed: 3 subsets each; the
    // knee, the ankle and the discard gain.
    assert_eq!(fnd.len() - 1, 11 * 3 + 3, "{fnd:?}");
    for (f, a, b, d, verdict) in [
        (
            "convnet_vs_baseline",
            "Direct ConvNet",
            "KNN",
            -20.0,
            "reproduced",
        ),
        (
            "convnet_vs_baseline",
            "Kin. ConvNet const. len.",
            "KRR",
            3.0,
            "contradicted",
        ),
        (
            "regressed_vs_constant",
            "Kin. ConvNet regr. len.",
            "Kin. ConvNet const. len.",
            -26.0,
            "reproduced",
        ),
        (
            "direct_vs_regressed",
            "Direct ConvNet",
            "Kin. ConvNet regr. len.",
            -2.0,
            "reproduced",
        ),
    ] {
        for subset in ["overall", "supine", "seated"] {
            let r = finding(f, a, b, subset);
            assert_eq!(
                (r[fc("folds")].as_str(), r[fc("seeds")].as_str()),
                ("3", "1")
            );
            close(&r[fc("mean_diff_mm")], d, "mean difference");
            close(&r[fc("ci95_low_mm")], d, "ci low");
            close(&r[fc("ci95_high_mm")], d, "ci high");
            assert_eq!(r[fc("df")], "2");
            assert_eq!(r[fc("verdict")], verdict, "{r:?}");
            // The frame-paired difference clustered by participant: the same frames, the same gap.
            close(&r[fc("clustered_mean_diff_mm")], d, "clustered");
            assert_eq!(
                r[fc("frame_pairs")],
                if subset == "overall" {
                    "180"
                } else if subset == "supine" {
                    "120"
                } else {
                    "60"
                }
            );
        }
    }
    // Finding 5 by hand: per fold, the MPJPE of all main-set joints minus that of the joints
    // with MC std ≤ the fold's 90 % quantile of the stds (the regressed-length net: std 0.3·e).
    let gains: Vec<f64> = (0..3)
        .map(|f| {
            let e: Vec<f64> = (0..2)
                .flat_map(|p| {
                    (0..N_IMG[p]).flat_map(move |i| (0..10).map(move |j| err(72.0, f, p, i, j)))
                })
                .collect();
            let mut s: Vec<f64> = e.iter().map(|x| x * 0.3).collect();
            s.sort_by(f64::total_cmp);
            let h = (s.len() - 1) as f64 * 0.9;
            let k = h.floor() as usize;
            let tau = s[k] + (h - h.floor()) * (s[k + 1] - s[k]);
            let kept: Vec<f64> = e.iter().copied().filter(|x| x * 0.3 <= tau).collect();
            mean(&e) - mean(&kept)
        })
        .collect();
    let g = mean(&gains);
    let sd = var1(&gains).sqrt();
    let r = finding(
        "discard_gain",
        "Kin. ConvNet regr. len.",
        "Kin. ConvNet regr. len.",
        "overall",
    );
    close(&r[fc("mean_diff_mm")], g, "discard gain");
    close(&r[fc("t")], g / (sd / 3f64.sqrt()), "discard gain t");
    // scipy.stats.t.ppf(0.975, 2)
    let q = 4.302652729749464;
    near(
        &r[fc("ci95_low_mm")],
        g - q * sd / 3f64.sqrt(),
        "discard gain ci",
    );
    let lo: f64 = r[fc("ci95_low_mm")].parse().unwrap();
    assert_eq!(r[fc("verdict")] == "reproduced", lo > 0.0, "{r:?}");
    // Finding 4: the knee and the ankle, per held-out participant; the leg in the air has three
    // times the std on the mat in every fold.
    for joint in ["knee", "ankle"] {
        let r = finding(
            "leg_air_uncertainty",
            "Kin. ConvNet regr. len.",
            "Kin. ConvNet regr. len.",
            joint,
        );
        assert!(r[fc("mean_diff_mm")].parse::<f64>().unwrap() > 0.0);
        assert_eq!(r[fc("verdict")], "reproduced", "{r:?}");
    }
    // The README states exactly these verdicts; the paper's pooled tests are labelled as such.
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.contains("## Findings of the paper, tested per held-out participant"));
    let stated = readme.matches("**reproduced**").count()
        + readme.matches("**contradicted**").count()
        + readme.matches("**inconclusive").count();
    // The three verdict words once each in the section's explanation, then one per line.
    assert_eq!(stated, 3 + fnd.len() - 1, "{readme}");
    let sig = std::fs::read_to_string(out.join("significance.md")).unwrap();
    assert!(
        sig.starts_with("The paper's test")
            && sig.contains("independent")
            && sig.contains("findings.csv")
    );

    for f in [
        "table1.md",
        "table1.tex",
        "per_joint_supine.png",
        "per_joint_supine.svg",
        "per_joint_seated.png",
        "per_joint_seated.svg",
        "significance.csv",
        "uncertainty_test.csv",
        "discard_curve.png",
        "discard_complement.svg",
        "error_threshold.png",
        "error_threshold_above.svg",
        "pressure_supine.png",
        "pressure_seated.svg",
        "README.md",
    ] {
        let m = std::fs::metadata(out.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(m.len() > 200, "{f} is nearly empty");
    }
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    for needle in [
        "simulated",
        "quick",
        "cut-down",
        "| Code version | 0.1.0",
        "Epochs | 2",
        "MC-dropout samples (orange)",
        "![",
        "per_joint_supine.png",
        "pressure_supine.png",
    ] {
        assert!(
            readme.contains(needle),
            "README lacks `{needle}`:\n{readme}"
        );
    }
    let tex = std::fs::read_to_string(out.join("table1.tex")).unwrap();
    assert!(tex.contains("\\toprule") && tex.contains("\\bottomrule"));

    // Uncertainty test (§7.5) of STVL, by hand: the moving leg's knee (6 right, 7 left) and ankle
    // (8, 9) MC stds in `leg_air` (3 × leg_std) against `leg_mat` (1 × leg_std), frames i = 0, 1
    // moving the right leg and 2, 3 the left, in each fold f.
    let u = csv(&out.join("uncertainty_test.csv"));
    assert_eq!(u.len(), 7, "{u:?}");
    let leg_stds = |scale: f64, j_right: usize, side: &str| -> Vec<f64> {
        let mut v = Vec::new();
        for f in 0..FOLDS.len() {
            for i in 0..4usize {
                let right = i < 2;
                if (side == "right" && !right) || (side == "left" && right) {
                    continue;
                }
                let j = if right { j_right } else { j_right + 1 };
                v.push(scale * leg_std(f, i, j));
            }
        }
        v
    };
    let mut uncertainty_refs = Vec::new();
    for (k, (joint, side)) in [
        ("knee", "right"),
        ("knee", "left"),
        ("knee", "both"),
        ("ankle", "right"),
        ("ankle", "left"),
        ("ankle", "both"),
    ]
    .iter()
    .enumerate()
    {
        let r = &u[k + 1];
        assert_eq!((r[0].as_str(), r[1].as_str()), (*joint, *side), "{r:?}");
        let j_right = if *joint == "knee" { 6 } else { 8 };
        let (air, mat) = (leg_stds(3.0, j_right, side), leg_stds(1.0, j_right, side));
        assert_eq!(r[2], air.len().to_string(), "{r:?}");
        assert_eq!(r[5], mat.len().to_string(), "{r:?}");
        close(&r[3], mean(&air), &format!("{joint} {side}: air mean"));
        close(&r[4], pop_std(&air), &format!("{joint} {side}: air std"));
        close(&r[6], mean(&mat), &format!("{joint} {side}: mat mean"));
        close(&r[7], pop_std(&mat), &format!("{joint} {side}: mat std"));
        let (t, df) = welch_by_hand(&air, &mat);
        close(&r[8], t, &format!("{joint} {side}: Welch t"));
        close(&r[9], df, &format!("{joint} {side}: Welch df"));
        uncertainty_refs.push((air, mat, r[10].clone()));
    }

    // Discard curve (§7.6) of STVL against a brute-force count over the hand-made rows: its main
    // rows' errors e and stds 0.3·e; 200 thresholds evenly from max(std) down to 0; kept: std ≤ τ,
    // discarded: std ≥ τ, each with the MPJPE of its joints (0 when none).
    let d = csv(&out.join("discard_curve.csv"));
    assert_eq!(d.len(), 201, "{d:?}");
    assert_eq!(
        d[0],
        [
            "threshold_mm",
            "kept_fraction",
            "kept_mpjpe_mm",
            "discarded_fraction",
            "discarded_mpjpe_mm"
        ]
    );
    let e_stvl = pooled_errors(72.0, &[0, 1]);
    let s_stvl: Vec<f64> = e_stvl.iter().map(|e| e * 0.3).collect();
    let max_s = s_stvl.iter().copied().fold(0.0, f64::max);
    let n = e_stvl.len() as f64;
    let num = |x: &str| -> f64 { x.parse().unwrap_or_else(|_| panic!("number `{x}`")) };
    for (k, row) in d[1..].iter().enumerate() {
        let tau = num(&row[0]);
        let want_tau = if k == 199 {
            0.0
        } else {
            max_s - max_s * k as f64 / 199.0
        };
        assert!(
            (tau - want_tau).abs() <= 1e-12 * max_s,
            "threshold {k}: {tau} vs {want_tau}"
        );
        let pick = |keep: &dyn Fn(f64) -> bool| -> (f64, f64) {
            let v: Vec<f64> = e_stvl
                .iter()
                .zip(&s_stvl)
                .filter(|(_, s)| keep(**s))
                .map(|(e, _)| *e)
                .collect();
            let m = if v.is_empty() { 0.0 } else { mean(&v) };
            (v.len() as f64 / n, m)
        };
        let (kf, km) = pick(&|s| s <= tau);
        let (df_, dm) = pick(&|s| s >= tau);
        let at = format!("discard curve at τ = {tau} (row {k}): {row:?}");
        assert!(
            (num(&row[1]) - kf).abs() < 1e-15,
            "kept fraction {kf}: {at}"
        );
        assert!((num(&row[2]) - km).abs() < 1e-9, "kept MPJPE {km}: {at}");
        assert!(
            (num(&row[3]) - df_).abs() < 1e-15,
            "discarded fraction {df_}: {at}"
        );
        assert!(
            (num(&row[4]) - dm).abs() < 1e-9,
            "discarded MPJPE {dm}: {at}"
        );
    }

    // Significance tests (§7.4): the paper's pairs by name, per posture and pooled (STVL vs CL,
    // Student and Welch; STVL vs Direct, Student and Welch; Direct vs Direct, Student), then
    // Welch on both postures for every other pair of the methods that ran; t and df by hand.
    let s = csv(&out.join("significance.csv"));
    assert_eq!(&s[0][..4], ["A", "B", "Posture", "Test"]);
    let label = |base: f64| -> &'static str {
        match base as u32 {
            90 => "KNN",
            110 => "LRR",
            95 => "KRR",
            70 => "Direct ConvNet",
            98 => "Kin. ConvNet const. len.",
            72 => "Kin. ConvNet regr. len.",
            _ => unreachable!(),
        }
    };
    let (stvl, cl, direct) = (72.0, 98.0, 70.0);
    let mut want: Vec<(f64, f64, &str, &str)> = Vec::new();
    for (a, b, kind) in [
        (stvl, cl, "Student"),
        (stvl, cl, "Welch"),
        (stvl, direct, "Student"),
        (stvl, direct, "Welch"),
        (
            direct,
            direct,
            "Student (sanity check: a method against itself)",
        ),
    ] {
        for posture in ["supine", "seated", "both"] {
            want.push((a, b, posture, kind));
        }
    }
    let order = [90.0, 110.0, 95.0, 70.0, 98.0, 72.0]; // Table I's order of the methods
    for (i, &a) in order.iter().enumerate() {
        for &b in &order[i + 1..] {
            let original = [(stvl, cl), (stvl, direct)]
                .iter()
                .any(|&(x, y)| (x, y) == (a, b) || (x, y) == (b, a));
            if !original {
                want.push((a, b, "both", "Welch"));
            }
        }
    }
    assert_eq!(want.len(), 28);
    let got: Vec<[&str; 4]> = s[1..]
        .iter()
        .map(|r| [r[0].as_str(), r[1].as_str(), r[2].as_str(), r[3].as_str()])
        .collect();
    let want_names: Vec<[&str; 4]> = want
        .iter()
        .map(|&(a, b, p, k)| [label(a), label(b), p, k])
        .collect();
    assert_eq!(got, want_names, "the significance table's comparisons");
    let postures = |p: &str| -> Vec<usize> {
        match p {
            "supine" => vec![0],
            "seated" => vec![1],
            _ => vec![0, 1],
        }
    };
    let mut scipy_cases = Vec::new();
    for (row, &(a, b, p, kind)) in s[1..].iter().zip(&want) {
        let (ea, eb) = (
            pooled_errors(a, &postures(p)),
            pooled_errors(b, &postures(p)),
        );
        assert_eq!(row[4], ea.len().to_string(), "{row:?}");
        assert_eq!(row[5], eb.len().to_string(), "{row:?}");
        close(&row[6], mean(&ea), "mean A");
        close(&row[7], mean(&eb), "mean B");
        let (t, df) = if kind.starts_with("Student") {
            student_by_hand(&ea, &eb)
        } else {
            welch_by_hand(&ea, &eb)
        };
        if a == b {
            assert_eq!((num(&row[8]), num(&row[10])), (0.0, 1.0), "{row:?}");
        } else {
            close(&row[8], t, &format!("t of {row:?}"));
        }
        close(&row[9], df, &format!("df of {row:?}"));
        scipy_cases.push((ea, eb, kind.starts_with("Student"), row[10].clone()));
    }
    // STVL's errors are the smaller: t < 0 against CL.
    assert!(num(&s[1][8]) < 0.0, "{:?}", s[1]);

    // The p-values against scipy on the same arrays.
    if !reference::available("paper_report_numbers_figures_and_scipy", &["scipy"]) {
        return;
    }
    let cases: Vec<serde_json::Value> = scipy_cases
        .iter()
        .map(|(a, b, eq, _)| serde_json::json!([a, b, eq]))
        .chain(
            uncertainty_refs
                .iter()
                .map(|(a, b, _)| serde_json::json!([a, b, false])),
        )
        .collect();
    let cases_file = tmp.path().join("cases.json");
    std::fs::write(&cases_file, serde_json::to_vec(&cases).unwrap()).unwrap();
    let script = "import json, sys, scipy.stats as st\ncases = json.load(open(sys.argv[1]))\nprint(json.dumps([[float(r.statistic), float(r.df), float(r.pvalue)] for r in (st.ttest_ind(a, b, equal_var=eq) for a, b, eq in cases)]))";
    let v: Vec<[f64; 3]> =
        serde_json::from_str(reference::run(script, &[cases_file.to_str().unwrap()]).trim())
            .unwrap();
    let ps: Vec<&String> = scipy_cases
        .iter()
        .map(|c| &c.3)
        .chain(uncertainty_refs.iter().map(|c| &c.2))
        .collect();
    assert_eq!(v.len(), ps.len());
    for (k, (w, p)) in v.iter().zip(&ps).enumerate() {
        if w[2].is_nan() {
            // scipy's t of two equal samples is NaN (0/0); the report states t = 0, p = 1.
            assert_eq!(p.as_str(), "1", "case {k}");
            continue;
        }
        let got = num(p);
        assert!(
            (got - w[2]).abs() <= 1e-9 * w[2].abs().max(1e-300),
            "case {k}: p {got} vs scipy {}",
            w[2]
        );
    }
}

/// Parse a CSV number and compare it with `want` to 1e-9 (relative; absolute near 0).
/// `close` for values through a Student t quantile (statrs' inverse CDF, to about 1e-9).
fn near(x: &str, want: f64, what: &str) {
    let x: f64 = x
        .parse()
        .unwrap_or_else(|_| panic!("{what}: `{x}` is not a number"));
    assert!((x - want).abs() <= 1e-6, "{what}: {x} vs {want} by hand");
}

fn close(x: &str, want: f64, what: &str) {
    let x: f64 = x
        .parse()
        .unwrap_or_else(|_| panic!("{what}: `{x}` is not a number"));
    assert!(
        (x - want).abs() <= 1e-9 * want.abs().max(1.0),
        "{what}: {x} vs {want} by hand"
    );
}

/// Population std (ddof = 0).
fn pop_std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

/// Sample variance (ddof = 1).
fn var1(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64
}

/// Student's t (pooled variance) and its df.
fn student_by_hand(a: &[f64], b: &[f64]) -> (f64, f64) {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let df = na + nb - 2.0;
    let sp2 = ((na - 1.0) * var1(a) + (nb - 1.0) * var1(b)) / df;
    (
        (mean(a) - mean(b)) / (sp2 * (1.0 / na + 1.0 / nb)).sqrt(),
        df,
    )
}

/// Welch's t and the Welch–Satterthwaite df.
fn welch_by_hand(a: &[f64], b: &[f64]) -> (f64, f64) {
    let (qa, qb) = (var1(a) / a.len() as f64, var1(b) / b.len() as f64);
    let t = (mean(a) - mean(b)) / (qa + qb).sqrt();
    let df = (qa + qb).powi(2) / (qa * qa / (a.len() - 1) as f64 + qb * qb / (b.len() - 1) as f64);
    (t, df)
}

#[test]
fn ablation_report_rows_baseline_and_paired_test() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    let points = [
        ("model.k=1", 80.0),
        ("model.k=5", 75.0),
        ("model.k=9", 77.0),
    ];
    for (point, base) in points {
        for (f, fold) in FOLDS.iter().enumerate() {
            write_unit(
                &res,
                "ablations/knn_k",
                point,
                fold,
                serde_json::json!({"kind": "knn"}),
                &table(base + f as f64 * 0.5 * (base - 75.0), f, false),
                false,
            );
        }
    }
    let out = tmp.path().join("abl");
    bedpose()
        .args([
            "report",
            res.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            "model.k=5",
        ])
        .assert()
        .success();
    let t = csv(&out.join("ablation.csv"));
    assert_eq!(t.len(), 4, "{t:?}");
    let head = &t[0];
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let overall = |r: &Vec<String>| r[col("Overall")].parse::<f64>().unwrap();
    let base_row = t.iter().find(|r| r[0] == "model.k=5").unwrap();
    let k1 = t.iter().find(|r| r[0] == "model.k=1").unwrap();
    let d: f64 = k1[col("Δ overall")].parse().unwrap();
    assert!((d - (overall(k1) - overall(base_row))).abs() < 1e-9);
    assert_eq!(k1[col("Shared folds")], "3");
    assert_eq!(k1[col("df")], "2");
    // Fold differences 5, 7.5, 10 (sd 2.5): the 95 % interval 7.5 ± t(0.975, 2)·2.5/√3, the
    // MDD (t(0.975, 2) + t(0.8, 2))·2.5/√3 (scipy.stats.t.ppf), above zero: "higher".
    let (q, q80) = (4.302652729749464, 1.0606601717798212);
    let se = 2.5 / 3f64.sqrt();
    near(&k1[col("Δ ci95 low")], 7.5 - q * se, "ci low");
    near(&k1[col("Δ ci95 high")], 7.5 + q * se, "ci high");
    near(&k1[col("MDD")], (q + q80) * se, "mdd");
    assert_eq!(k1[col("Δ verdict")], "higher");
    assert_eq!(base_row[col("Δ verdict")], "—");
    assert!(out.join("ablation_bars.png").is_file() && out.join("ablation_bars.svg").is_file());
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.contains("Ablation") && readme.contains("ablation_bars.png"));
    // A baseline that is no row is bad input.
    bedpose()
        .args([
            "report",
            res.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            "nope",
        ])
        .assert()
        .code(2);
}

#[test]
fn empty_folder_exits_2_with_a_clear_message() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    bedpose()
        .args([
            "report",
            tmp.path().to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .assert()
        .code(2)
        .stderr(predicates::str::contains("no stored fold results"));
    bedpose()
        .args(["report", "/no/such/folder", "--out", out.to_str().unwrap()])
        .assert()
        .code(2);
}

#[test]
fn spec_without_results_exits_2_and_names_it_not_run() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = tmp.path().join("a.toml");
    std::fs::write(
        &spec,
        "seed = 3\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n",
    )
    .unwrap();
    bedpose()
        .args([
            "report",
            spec.to_str().unwrap(),
            "--results",
            tmp.path().join("r").to_str().unwrap(),
            "--out",
            tmp.path().join("o").to_str().unwrap(),
        ])
        .assert()
        .code(2)
        .stderr(predicates::str::contains("not run"));
}

/// The real pipeline on the `tiny` simulated preset: `bedpose run` two fast specs, then
/// `bedpose report` the specs (plus one that was never run) and check Table I against the stored
/// Parquet rows.
#[test]
fn report_of_real_runs_on_the_tiny_preset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let spec = |name: &str, kind: &str| {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(
            &p,
            format!("seed = 3\nprofile = \"quick\"\n[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\nkind = \"{kind}\"\n"),
        )
        .unwrap();
        p
    };
    let (mp, knn, lrr) = (
        spec("mp", "mean_pose"),
        spec("knn", "knn"),
        spec("lrr", "ridge"),
    );
    let run = |args: &[&str]| {
        bedpose()
            .current_dir(dir)
            .env("BEDPOSE_DATA_DIR", dir.join("data"))
            .args(args)
            .assert()
    };
    run(&["run", "-q", "mp.toml", "knn.toml", "--results", "res"]).success();
    run(&[
        "report",
        "mp.toml",
        "knn.toml",
        "lrr.toml",
        "--results",
        "res",
        "--out",
        "figs",
    ])
    .success()
    .stderr(predicates::str::contains("not run: lrr"));
    let _ = (mp, knn, lrr);
    // Overall MPJPE of KNN = mean error over all main-set rows of its folds.
    let (knn_overall, n_folds) = stored_overall(&dir.join("res/knn"));
    assert!(n_folds >= 2);
    let t = csv(&dir.join("figs/table1.csv"));
    let col = t[0].iter().position(|h| h == "Overall").unwrap();
    let knn_row = t.iter().find(|r| r[0] == "K-Nearest Neighbors").unwrap();
    let got: f64 = knn_row[col].parse().unwrap();
    assert!(
        (got - knn_overall).abs() < 1e-9 * got,
        "{got} vs {knn_overall}"
    );
    assert!(t
        .iter()
        .any(|r| r[0] == "Mean pose (no learning)" && !r[col].is_empty()));
    assert!(t.iter().any(|r| r[0] == "Linear Ridge Regression"
        && r[col].is_empty()
        && r.last().unwrap() == "not run"));
    let readme = std::fs::read_to_string(dir.join("figs/README.md")).unwrap();
    assert!(
        readme.contains("## Missing units") && readme.contains("not run: lrr"),
        "{readme}"
    );
    assert!(dir.join("figs/per_joint_supine.png").is_file());
}

/// An ablation spec with a [sweep]: one row per point, the chosen baseline, a paired t over the
/// shared folds (df = folds − 1).
#[test]
fn ablation_of_a_real_sweep_spec() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::write(
        dir.join("knn_k.toml"),
        "seed = 3\nprofile = \"quick\"\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"knn\"\n[sweep]\n\"model.k\" = [1, 5]\n",
    )
    .unwrap();
    let run = |args: &[&str]| {
        bedpose()
            .current_dir(dir)
            .env("BEDPOSE_DATA_DIR", dir.join("data"))
            .args(args)
            .assert()
    };
    run(&["run", "-q", "knn_k.toml", "--results", "res"]).success();
    run(&[
        "report",
        "knn_k.toml",
        "--results",
        "res",
        "--out",
        "abl",
        "--baseline",
        "model.k=5",
    ])
    .success();
    let t = csv(&dir.join("abl/ablation.csv"));
    assert_eq!(t.len(), 3, "{t:?}");
    let col = |name: &str| t[0].iter().position(|h| h == name).unwrap();
    let k1 = t
        .iter()
        .find(|r| r[0] == "model.k=1")
        .unwrap_or_else(|| panic!("{t:?}"));
    let k5 = t.iter().find(|r| r[0] == "model.k=5").unwrap();
    assert_eq!(k5[col("Δ overall")], "0");
    let folds: usize = k1[col("Shared folds")].parse().unwrap();
    assert!(folds >= 2);
    assert_eq!(k1[col("df")], (folds - 1).to_string());
    assert!(dir.join("abl/ablation_bars.svg").is_file());
}

/// Overall MPJPE of the stored folds under `dir`: the mean error over every main-set row.
fn stored_overall(dir: &Path) -> (f64, usize) {
    let mut errs = Vec::new();
    let mut n_folds = 0;
    for e in find(dir, |p| p.extension().is_some_and(|x| x == "parquet")) {
        let t = PredictionTable::read_parquet(&e).unwrap();
        errs.extend(
            (0..t.len())
                .filter(|&i| t.subset[i].name() == "main")
                .map(|i| t.error_mm[i]),
        );
        n_folds += 1;
    }
    assert!(!errs.is_empty(), "no stored rows under {}", dir.display());
    (mean(&errs), n_folds)
}

/// `bedpose reproduce` end to end on a profile folder of two tiny specs (`<experiments>/quick/`):
/// it runs both (simulating the study on first use), then writes Table I with a row for each
/// method whose numbers are the stored folds'.
#[test]
fn reproduce_runs_a_profile_and_reports_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let quick = dir.join("exp/quick");
    std::fs::create_dir_all(&quick).unwrap();
    for (file, kind) in [("a_mp.toml", "mean_pose"), ("b_knn.toml", "knn")] {
        std::fs::write(
            quick.join(file),
            format!("seed = 3\nprofile = \"quick\"\n[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\nkind = \"{kind}\"\n"),
        )
        .unwrap();
    }
    let out = bedpose()
        .current_dir(dir)
        .env("BEDPOSE_DATA_DIR", dir.join("data"))
        .args([
            "reproduce",
            "--experiments",
            "exp",
            "--results",
            "res",
            "--out",
            "figs",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("reproduce --profile quick: 2 specs"), "{err}");
    let t = csv(&dir.join("figs/table1.csv"));
    let col = |name: &str| t[0].iter().position(|h| h == name).unwrap();
    for (label, spec) in [
        ("Mean pose (no learning)", "a_mp"),
        ("K-Nearest Neighbors", "b_knn"),
    ] {
        let row = t
            .iter()
            .find(|r| r[0] == label)
            .unwrap_or_else(|| panic!("no `{label}` row in {t:?}"));
        let (want, n_folds) = stored_overall(&dir.join("res").join(spec));
        assert_eq!(n_folds, 3, "{spec}: the three tiny folds");
        let got: f64 = row[col("Overall")].parse().unwrap();
        assert!(
            (got - want).abs() < 1e-9 * want,
            "{label}: {got} vs stored {want}"
        );
        assert_eq!(row[col("Folds run")], "3", "{row:?}");
    }
    assert!(dir.join("figs/README.md").is_file());
    // reproduce writes the browsable page by default.
    assert!(dir.join("figs/index.html").is_file());
    // ... and the realism diagnostics of the study it ran on, in the README, the page and a file.
    let readme = std::fs::read_to_string(dir.join("figs/README.md")).unwrap();
    assert!(
        readme.contains("## How hard the data was") && readme.contains("Oracle nearest"),
        "{readme}"
    );
    let page = std::fs::read_to_string(dir.join("figs/index.html")).unwrap();
    assert!(page.contains("id=\"realism\""));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("figs/dataset_realism.json")).unwrap())
            .unwrap();
    assert_eq!(r["source"], "preset tiny");
    assert!(r["oracle_nn_mm"].as_f64().unwrap() > 0.0);
}
