//! Evaluation (docs/original-code.md §7; paper §V, Table I): per-joint error, MPJPE supine / seated /
//! overall pooled over all (image, joint) pairs of the main test set as the original did, the
//! per-fold MPJPE and its spread over folds, the unpaired t-tests between methods (§7.4), the
//! uncertainty test (§7.5), the uncertainty-discard and error-threshold curves (§7.6, §8.3).
//! Everything is computed from stored fold results (`runner::store`), never from a model.
//! Units: millimetres.

pub mod convergence;
pub mod curves;
pub mod inference;
pub mod paper_numbers;
pub mod realism;
pub mod stats;
pub mod uncertainty;

use crate::data::{Posture, Subset, MARKER_NAMES, N_MARKERS};
use crate::results::PredictionTable;
use serde::Serialize;
pub use stats::{Summary, TTest, TestKind};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{what}: {n} values, need at least {need}")]
    TooFew { what: String, n: usize, need: usize },
    #[error("{what}: {msg}")]
    Stats { what: String, msg: String },
}

pub use crate::results::FoldResult;

/// The paper's six methods, and the no-learning floor this crate adds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub enum Method {
    Knn,
    Lrr,
    Krr,
    Direct,
    KinConst,
    KinRegr,
    MeanPose,
    /// A method from outside the harness (`kind = "predictions"` or `"command"`), named by its
    /// spec: shown after the built-in ones, compared with each of them.
    Outside(&'static str),
}

/// One `&'static str` per distinct outside method name, so that [`Method`] stays `Copy`; a report
/// names a handful of methods, so the few bytes kept for the process's life do not matter.
fn intern(name: &str) -> &'static str {
    use std::collections::BTreeSet;
    use std::sync::{Mutex, OnceLock};
    static NAMES: OnceLock<Mutex<BTreeSet<&'static str>>> = OnceLock::new();
    let mut set = NAMES
        .get_or_init(|| Mutex::new(BTreeSet::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(&s) = set.get(name) {
        return s;
    }
    let s: &'static str = Box::leak(name.to_string().into_boxed_str());
    set.insert(s);
    s
}

impl Method {
    /// The paper's order (Table I, the per-joint figure).
    pub const PAPER: [Method; 6] = [
        Method::Knn,
        Method::Lrr,
        Method::Krr,
        Method::Direct,
        Method::KinConst,
        Method::KinRegr,
    ];
    /// Every method in table order.
    pub const ALL: [Method; 7] = [
        Method::Knn,
        Method::Lrr,
        Method::Krr,
        Method::Direct,
        Method::KinConst,
        Method::KinRegr,
        Method::MeanPose,
    ];

    /// The label of the paper's figure legend.
    pub fn label(self) -> &'static str {
        match self {
            Self::Knn => "KNN",
            Self::Lrr => "LRR",
            Self::Krr => "KRR",
            Self::Direct => "Direct ConvNet",
            Self::KinConst => "Kin. ConvNet const. len.",
            Self::KinRegr => "Kin. ConvNet regr. len.",
            Self::MeanPose => "Mean pose (no learning)",
            Self::Outside(name) => name,
        }
    }
    /// Table I's row label.
    pub fn table_label(self) -> &'static str {
        match self {
            Self::Knn => "K-Nearest Neighbors",
            Self::Lrr => "Linear Ridge Regression",
            Self::Krr => "Kernel Ridge Regression",
            Self::Direct => "Direct ConvNet",
            Self::KinConst => "Kinematic ConvNet, avg. l",
            Self::KinRegr => "Kinematic ConvNet, regr. l",
            Self::MeanPose => "Mean pose (no learning)",
            Self::Outside(name) => name,
        }
    }
    pub fn is_outside(self) -> bool {
        matches!(self, Self::Outside(_))
    }
    /// Index in `Method::PAPER` (None for the mean pose, which the paper did not run).
    pub fn paper_index(self) -> Option<usize> {
        Self::PAPER.iter().position(|&m| m == self)
    }
    pub fn is_convnet(self) -> bool {
        matches!(self, Self::Direct | Self::KinConst | Self::KinRegr)
    }
    pub fn is_baseline(self) -> bool {
        matches!(self, Self::Knn | Self::Lrr | Self::Krr)
    }
    /// Recognise the method from a resolved spec (`UnitRecord::spec`): `model.kind`, and for
    /// kinematic models `model.lengths` ("constant" | "regressed"). `model_kind` (the record's
    /// own field) is the fallback for the kind.
    pub fn from_spec(spec: &serde_json::Value, model_kind: &str) -> Option<Method> {
        let model = spec.get("model");
        let kind = model
            .and_then(|m| m.get("kind"))
            .and_then(|k| k.as_str())
            .unwrap_or(model_kind);
        match kind {
            "knn" => Some(Self::Knn),
            "ridge" => Some(Self::Lrr),
            "kernel_ridge" => Some(Self::Krr),
            "direct" => Some(Self::Direct),
            "mean_pose" => Some(Self::MeanPose),
            "predictions" | "command" => {
                let name = spec.get("name").and_then(|n| n.as_str()).unwrap_or(kind);
                Some(Self::Outside(intern(name)))
            }
            "kinematic" => match model
                .and_then(|m| m.get("lengths"))
                .and_then(|l| l.as_str())
            {
                Some("constant") => Some(Self::KinConst),
                Some("regressed") => Some(Self::KinRegr),
                _ => None,
            },
            _ => None,
        }
    }
}

/// Which rows to pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Selection {
    /// None: both postures.
    pub posture: Option<Posture>,
    pub subset: Subset,
    /// None: all joints.
    pub joint: Option<usize>,
}

impl Selection {
    /// The main test set of one posture (None: both).
    pub fn main(posture: Option<Posture>) -> Self {
        Self {
            posture,
            subset: Subset::Main,
            joint: None,
        }
    }
    fn keeps(&self, t: &PredictionTable, i: usize) -> bool {
        t.subset[i] == self.subset
            && self.posture.is_none_or(|p| t.posture[i] == p)
            && self.joint.is_none_or(|j| t.joint_index[i] as usize == j)
    }
}

/// The rows of `tables` that `sel` keeps, in table order then row order.
pub fn selected_rows<'a>(
    tables: &'a [&'a PredictionTable],
    sel: Selection,
) -> impl Iterator<Item = (&'a PredictionTable, usize)> + 'a {
    tables.iter().flat_map(move |t| {
        (0..t.len())
            .filter(move |&i| sel.keeps(t, i))
            .map(move |i| (*t, i))
    })
}

/// Per-(image, joint) errors (mm) pooled over `tables`, in table then row order.
pub fn errors(tables: &[&PredictionTable], sel: Selection) -> Vec<f64> {
    selected_rows(tables, sel)
        .map(|(t, i)| t.error_mm[i])
        .collect()
}

/// Pairs (error, MC std) of the rows that have a std (mm).
pub fn errors_and_stds(tables: &[&PredictionTable], sel: Selection) -> (Vec<f64>, Vec<f64>) {
    selected_rows(tables, sel)
        .filter_map(|(t, i)| t.std_mm[i].map(|s| (t.error_mm[i], s)))
        .unzip()
}

/// Per-joint error mean and std (ddof 0, pooled over images and folds; §7.3), `MARKER_NAMES` order.
pub fn per_joint(tables: &[&PredictionTable], posture: Option<Posture>) -> Vec<Option<Summary>> {
    (0..N_MARKERS)
        .map(|j| {
            Summary::of(&errors(
                tables,
                Selection {
                    joint: Some(j),
                    ..Selection::main(posture)
                },
            ))
        })
        .collect()
}

/// MPJPE of one posture (or both): pooled over (image, joint) and per fold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mpjpe {
    /// Mean and std over all (image, joint) pairs of all folds (the paper's number).
    pub pooled: Option<Summary>,
    /// (fold id, that fold's MPJPE), for folds with rows.
    pub per_fold: Vec<(String, f64)>,
    /// Mean of the per-fold MPJPEs.
    pub fold_mean: f64,
    /// Sample std (ddof 1) of the per-fold MPJPEs; NaN with one fold.
    pub fold_std: f64,
}

/// MPJPE over `folds` for `posture` (None: both postures pooled, the paper's "overall").
pub fn mpjpe(folds: &[&FoldResult], posture: Option<Posture>) -> Mpjpe {
    let tables: Vec<&PredictionTable> = folds.iter().map(|f| &f.table).collect();
    let pooled = Summary::of(&errors(&tables, Selection::main(posture)));
    let per_fold: Vec<(String, f64)> = folds
        .iter()
        .filter_map(|f| {
            Summary::of(&errors(&[&f.table], Selection::main(posture)))
                .map(|s| (f.record.fold_id.clone(), s.mean))
        })
        .collect();
    let v: Vec<f64> = per_fold.iter().map(|p| p.1).collect();
    Mpjpe {
        pooled,
        fold_mean: if v.is_empty() {
            f64::NAN
        } else {
            stats::mean(&v)
        },
        fold_std: stats::std_sample(&v),
        per_fold,
    }
}

/// Table I's three numbers for one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scores {
    pub supine: Mpjpe,
    pub seated: Mpjpe,
    pub overall: Mpjpe,
}

pub fn scores(folds: &[&FoldResult]) -> Scores {
    Scores {
        supine: mpjpe(folds, Some(Posture::Supine)),
        seated: mpjpe(folds, Some(Posture::Seated)),
        overall: mpjpe(folds, None),
    }
}

/// Joint name → index in `MARKER_NAMES`.
pub fn joint_index(name: &str) -> Option<usize> {
    MARKER_NAMES.iter().position(|&n| n == name)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::results::{Provenance, UnitRecord};

    /// A table with `n_img` images per posture; error of (image i, joint j) = base + i + j.
    pub(crate) fn table(base: f64, n_img: usize, postures: &[&str]) -> PredictionTable {
        let mut t = PredictionTable::default();
        for p in postures {
            for i in 0..n_img {
                for j in 0..N_MARKERS {
                    t.participant.push(9);
                    t.frame.push(i as u32);
                    t.posture
                        .push(Posture::from_name(p).expect("a posture name"));
                    t.subset.push(crate::data::Subset::Main);
                    t.motion.push("m".into());
                    t.joint.push(MARKER_NAMES[j].into());
                    t.joint_index.push(j as u32);
                    t.gt_mm.push([0.0; 3]);
                    t.pred_mm.push([0.0; 3]);
                    t.std_mm.push(None);
                    t.error_mm.push(base + i as f64 + j as f64);
                }
            }
        }
        t
    }

    pub(crate) fn record(fold: &str) -> UnitRecord {
        UnitRecord {
            hash: "h".into(),
            spec_name: "s".into(),
            point: String::new(),
            fold_id: fold.into(),
            model_kind: "knn".into(),
            profile: "quick".into(),
            description: String::new(),
            train_participants: vec![],
            test_participants: vec![],
            n_train_frames: 0,
            n_test_frames: 0,
            epochs: None,
            seed: 1,
            dataset_hash: String::new(),
            dataset_kind: "simulated".into(),
            dataset_source: String::new(),
            code_version: String::new(),
            spec: serde_json::json!({"model": {"kind": "knn"}}),
            provenance: Provenance::default(),
            loss_curve: vec![],
            timings: Default::default(),
            info: Default::default(),
            showcase: vec![],
        }
    }

    #[test]
    fn mpjpe_pools_over_image_joint_pairs() {
        // Fold a: 1 image supine (errors 0..9, mean 4.5); fold b: 3 images supine, base 10
        // (errors 10+i+j, mean 10 + 1 + 4.5 = 15.5). Pooled: (10·4.5 + 30·15.5)/40 = 12.75,
        // per-fold mean (4.5 + 15.5)/2 = 10: pooling weights by image count, not by fold.
        let a = FoldResult {
            record: record("a"),
            table: table(0.0, 1, &["supine"]),
        };
        let b = FoldResult {
            record: record("b"),
            table: table(10.0, 3, &["supine", "seated"]),
        };
        let m = mpjpe(&[&a, &b], Some(Posture::Supine));
        assert!((m.pooled.unwrap().mean - 12.75).abs() < 1e-12);
        assert_eq!(m.pooled.unwrap().n, 40);
        assert!((m.fold_mean - 10.0).abs() < 1e-12);
        // Sample std of (4.5, 15.5): 11 / √2.
        assert!((m.fold_std - (60.5f64).sqrt()).abs() < 1e-12);
        // Seated: only fold b.
        let s = mpjpe(&[&a, &b], Some(Posture::Seated));
        assert_eq!(s.per_fold.len(), 1);
        assert!(s.fold_std.is_nan());
        // Overall pools both postures: (10·4.5 + 60·15.5)/70.
        let o = mpjpe(&[&a, &b], None);
        assert!((o.pooled.unwrap().mean - (45.0 + 930.0) / 70.0).abs() < 1e-12);
    }

    #[test]
    fn per_joint_means() {
        let a = table(0.0, 3, &["supine"]);
        let pj = per_joint(&[&a], Some(Posture::Supine));
        for (j, s) in pj.iter().enumerate() {
            let s = s.unwrap();
            assert!((s.mean - (1.0 + j as f64)).abs() < 1e-12);
            assert!((s.std - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        }
        assert!(per_joint(&[&a], Some(Posture::Seated))
            .iter()
            .all(|s| s.is_none()));
    }

    #[test]
    fn other_subsets_are_not_in_the_mpjpe() {
        let mut t = table(0.0, 1, &["supine"]);
        t.subset[0] = crate::data::Subset::LegAir;
        t.error_mm[0] = 1e6;
        let e = errors(&[&t], Selection::main(None));
        assert_eq!(e.len(), 9);
    }

    #[test]
    fn methods_from_spec() {
        let k = serde_json::json!({"model": {"kind": "kinematic", "lengths": "regressed"}});
        assert_eq!(Method::from_spec(&k, ""), Some(Method::KinRegr));
        let c = serde_json::json!({"model": {"kind": "kinematic", "lengths": "constant"}});
        assert_eq!(Method::from_spec(&c, ""), Some(Method::KinConst));
        assert_eq!(
            Method::from_spec(&serde_json::json!({}), "kernel_ridge"),
            Some(Method::Krr)
        );
        assert_eq!(
            Method::from_spec(&serde_json::json!({"model": {"kind": "kinematic"}}), ""),
            None
        );
    }
}
