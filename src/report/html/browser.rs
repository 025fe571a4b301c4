//! The case browser's data: for each method that was run, a sample of its test frames (every
//! n-th frame, the worst frames and the frames stored as showcases), each with the truth, the
//! estimate, the per-joint error and MC-dropout std from the fold's prediction table; for a
//! showcase frame also the pressure image, the kinematic model's unlabelled joints and the
//! MC-dropout samples, as the fold's record stores them. Nothing here is computed beyond what
//! the stored results hold: the sample is chosen, the numbers are rounded to 0.1 (mm, or sensor
//! units), the frame MPJPE is the mean of the stored per-joint errors.
//!
//! The mat is drawn with the paper's geometry (`MatGeometry::paper`, rows and columns from the
//! stored images); the stored results do not record the bed angle, so a seated frame's head
//! rest is drawn at the paper's incline ([`PAPER_SEATED_ANGLE_DEG`]) and the page says so.

use super::super::tables::Table1Line;
use crate::data::{MatGeometry, Posture, MARKER_NAMES, N_MARKERS};
use crate::results::{FoldResult, Showcase};
use serde::Serialize;
use std::collections::BTreeMap;

/// At most this many every-n-th frames per method (n is chosen per method to stay below it).
pub const MAX_SAMPLED_PER_METHOD: usize = 300;
/// The worst frames (by frame MPJPE) kept per method.
pub const N_WORST: usize = 15;
/// The head rest's incline in the seated posture, degrees (paper §I: 0° flat, 60° incline).
pub const PAPER_SEATED_ANGLE_DEG: f64 = 60.0;

/// The kinematic model's links (docs/original-code.md §5.3: its 17 link lengths), as pairs of
/// joint names over the 10 markers and the FK's unlabelled joints.
pub const FK_BONES: [(&str, &str); 17] = [
    ("chest", "upper_spine"),
    ("upper_spine", "neck"),
    ("neck", "r_shoulder"),
    ("neck", "l_shoulder"),
    ("r_shoulder", "r_elbow"),
    ("l_shoulder", "l_elbow"),
    ("r_elbow", "r_wrist"),
    ("l_elbow", "l_wrist"),
    ("neck", "head"),
    ("chest", "lower_spine"),
    ("lower_spine", "pelvis"),
    ("pelvis", "r_hip"),
    ("pelvis", "l_hip"),
    ("r_hip", "r_knee"),
    ("l_hip", "l_knee"),
    ("r_knee", "r_ankle"),
    ("l_knee", "l_ankle"),
];

/// Everything the browser holds; serialised as the page's inline JSON.
#[derive(Clone, Debug, Serialize)]
pub struct BrowserData {
    pub mat: MatJson,
    pub joints: Vec<&'static str>,
    /// The paper's skeleton over the 10 markers (index pairs).
    pub edges: Vec<(usize, usize)>,
    pub fk_bones: Vec<(&'static str, &'static str)>,
    pub methods: Vec<MethodData>,
    /// Pressure images of the showcase frames, by "p<participant>/f<frame>".
    pub pressure: BTreeMap<String, Vec<f64>>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MatJson {
    pub rows: usize,
    pub cols: usize,
    pub pitch_mm: f64,
    pub pad: usize,
    pub head_rest_rows: usize,
    pub saturation: f64,
    pub seated_angle_deg: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct MethodData {
    pub label: &'static str,
    pub name: &'static str,
    pub spec: String,
    /// Test frames in the stored results (all folds).
    pub n_frames: usize,
    /// Every `every`-th of them is held.
    pub every: usize,
    pub has_std: bool,
    pub frames: Vec<FrameData>,
    /// Indices into `frames`, worst first.
    pub worst: Vec<usize>,
}

#[derive(Clone, Debug, Serialize)]
pub struct FrameData {
    pub fold: String,
    pub participant: u32,
    pub frame: u32,
    pub posture: &'static str,
    pub subset: &'static str,
    pub motion: String,
    /// Index of the frame among the method's test frames (all folds, stored order).
    pub index: usize,
    /// Why it is held: "sample", "worst", "showcase".
    pub why: Vec<&'static str>,
    pub mpjpe: f64,
    pub gt: Vec<[f64; 3]>,
    pub pred: Vec<[f64; 3]>,
    pub err: Vec<f64>,
    pub std: Option<Vec<f64>>,
    pub showcase: Option<ShowcaseData>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ShowcaseData {
    /// Key into `BrowserData::pressure` (None when the stored image is malformed).
    pub pressure: Option<String>,
    pub extra_names: Vec<String>,
    pub extra: Vec<[f64; 3]>,
    /// Joint names of the MC samples (the markers, then the unlabelled joints).
    pub mc_names: Vec<String>,
    /// V passes × joints × 3, mm.
    pub mc: Vec<Vec<[f64; 3]>>,
}

fn r1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

fn r1v(p: [f64; 3]) -> [f64; 3] {
    p.map(r1)
}

fn r1f(p: &[f32; 3]) -> [f64; 3] {
    p.map(|x| r1(x as f64))
}

/// One test frame of a fold, rebuilt from the table's (frame, joint) rows.
struct Frame {
    fold: usize,
    participant: u32,
    frame: u32,
    posture: Posture,
    subset: crate::data::Subset,
    motion: String,
    gt: [[f64; 3]; N_MARKERS],
    pred: [[f64; 3]; N_MARKERS],
    err: [f64; N_MARKERS],
    std: [Option<f64>; N_MARKERS],
}

impl Frame {
    fn mpjpe(&self) -> f64 {
        let v: Vec<f64> = self.err.iter().copied().filter(|e| e.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}

/// The frames of a fold's table, in stored order (rows of one frame need not be adjacent).
fn frames_of(fold: usize, f: &FoldResult) -> Vec<Frame> {
    let t = &f.table;
    let mut index: BTreeMap<(u32, u32, u8), usize> = BTreeMap::new();
    let mut out: Vec<Frame> = Vec::new();
    for i in 0..t.len() {
        let j = t.joint_index.get(i).copied().unwrap_or(u32::MAX) as usize;
        if j >= N_MARKERS {
            continue;
        }
        let key = (t.participant[i], t.frame[i], t.subset[i] as u8);
        let k = *index.entry(key).or_insert_with(|| {
            out.push(Frame {
                fold,
                participant: t.participant[i],
                frame: t.frame[i],
                posture: t.posture[i],
                subset: t.subset[i],
                motion: t.motion[i].clone(),
                gt: [[f64::NAN; 3]; N_MARKERS],
                pred: [[f64::NAN; 3]; N_MARKERS],
                err: [f64::NAN; N_MARKERS],
                std: [None; N_MARKERS],
            });
            out.len() - 1
        });
        let fr = &mut out[k];
        fr.gt[j] = t.gt_mm[i];
        fr.pred[j] = t.pred_mm[i];
        fr.err[j] = t.error_mm[i];
        fr.std[j] = t.std_mm[i];
    }
    out
}

fn showcase_data(s: &Showcase, pressure: &mut BTreeMap<String, Vec<f64>>) -> ShowcaseData {
    let key = format!("p{}/f{}", s.participant, s.frame);
    let ok = s.rows > 0 && s.cols > 0 && s.rows.checked_mul(s.cols) == Some(s.pressure.len());
    if ok {
        pressure
            .entry(key.clone())
            .or_insert_with(|| s.pressure.iter().map(|&v| r1(v as f64)).collect());
    }
    let (mc_names, mc) = match &s.mc {
        Some(m) => (
            m.joint_names.clone(),
            m.samples_mm
                .iter()
                .map(|pass| pass.iter().map(r1f).collect())
                .collect(),
        ),
        None => (vec![], vec![]),
    };
    ShowcaseData {
        pressure: ok.then_some(key),
        extra_names: s.extra_joint_names.clone(),
        extra: s.extra_pred_mm.iter().map(r1f).collect(),
        mc_names,
        mc,
    }
}

/// The browser's data for the methods of Table I that were run.
pub fn browser_data(lines: &[Table1Line]) -> BrowserData {
    let mut pressure = BTreeMap::new();
    let mut methods = Vec::new();
    let mut mat = MatGeometry::paper();
    for l in lines {
        let Some(row) = l.row.filter(|r| !r.folds.is_empty()) else {
            continue;
        };
        let frames: Vec<Frame> = row
            .folds
            .iter()
            .enumerate()
            .flat_map(|(k, f)| frames_of(k, f))
            .collect();
        let n = frames.len();
        let every = n.div_ceil(MAX_SAMPLED_PER_METHOD).max(1);
        let mut why: BTreeMap<usize, Vec<&'static str>> = BTreeMap::new();
        for i in (0..n).step_by(every) {
            why.entry(i).or_default().push("sample");
        }
        let mut by_err: Vec<usize> = (0..n).filter(|&i| frames[i].mpjpe().is_finite()).collect();
        by_err.sort_by(|&a, &b| {
            frames[b]
                .mpjpe()
                .total_cmp(&frames[a].mpjpe())
                .then(a.cmp(&b))
        });
        by_err.truncate(N_WORST);
        for &i in &by_err {
            why.entry(i).or_default().push("worst");
        }
        // Showcase frames, matched to the table by (participant, frame) within their fold.
        let mut showcase: BTreeMap<usize, &Showcase> = BTreeMap::new();
        for (k, f) in row.folds.iter().enumerate() {
            for s in &f.record.showcase {
                if let Some(i) = (0..n).find(|&i| {
                    frames[i].fold == k
                        && frames[i].participant == s.participant
                        && frames[i].frame == s.frame
                }) {
                    showcase.entry(i).or_insert(s);
                    why.entry(i).or_default().push("showcase");
                    if s.rows > 0 && s.cols > 0 {
                        mat.rows = s.rows;
                        mat.cols = s.cols;
                    }
                }
            }
        }
        let mut held = Vec::new();
        let mut position = BTreeMap::new();
        for (&i, reasons) in &why {
            let fr = &frames[i];
            let mut reasons = reasons.clone();
            reasons.dedup();
            let has_std = fr.std.iter().any(|s| s.is_some());
            position.insert(i, held.len());
            held.push(FrameData {
                fold: row.folds[fr.fold].record.fold_id.clone(),
                participant: fr.participant,
                frame: fr.frame,
                posture: fr.posture.name(),
                subset: fr.subset.name(),
                motion: fr.motion.clone(),
                index: i,
                why: reasons,
                mpjpe: r1(fr.mpjpe()),
                gt: fr.gt.iter().map(|&p| r1v(p)).collect(),
                pred: fr.pred.iter().map(|&p| r1v(p)).collect(),
                err: fr.err.iter().map(|&e| r1(e)).collect(),
                std: has_std.then(|| {
                    fr.std
                        .iter()
                        .map(|s| s.map(r1).unwrap_or(f64::NAN))
                        .collect()
                }),
                showcase: showcase.get(&i).map(|s| showcase_data(s, &mut pressure)),
            });
        }
        methods.push(MethodData {
            label: l.method.label(),
            name: l.method.table_label(),
            spec: row.spec_name.clone(),
            n_frames: n,
            every,
            has_std: row
                .folds
                .iter()
                .any(|f| f.table.std_mm.iter().any(|s| s.is_some())),
            worst: by_err
                .iter()
                .filter_map(|i| position.get(i).copied())
                .collect(),
            frames: held,
        });
    }
    BrowserData {
        mat: MatJson {
            rows: mat.rows,
            cols: mat.cols,
            pitch_mm: mat.pitch_m * 1000.0,
            pad: mat.pad,
            head_rest_rows: mat.head_rest_rows.min(mat.rows),
            saturation: mat.saturation as f64,
            seated_angle_deg: PAPER_SEATED_ANGLE_DEG,
        },
        joints: MARKER_NAMES.to_vec(),
        edges: super::super::pressure_map::SKELETON_EDGES.to_vec(),
        fk_bones: FK_BONES.to_vec(),
        methods,
        pressure,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::input::Row;
    use crate::report::tables::method_rows;
    use crate::results::{McSamples, PredictionTable, UnitRecord};

    fn fold(id: &str, frames: u32, with_showcase: bool) -> FoldResult {
        let mut t = PredictionTable::default();
        for f in 0..frames {
            for j in 0..N_MARKERS {
                t.participant.push(9);
                t.frame.push(f * 10);
                t.posture.push(if f % 2 == 0 {
                    Posture::Supine
                } else {
                    Posture::Seated
                });
                t.subset.push(crate::data::Subset::Main);
                t.motion.push("m".into());
                t.joint.push(MARKER_NAMES[j].into());
                t.joint_index.push(j as u32);
                t.gt_mm.push([100.0, 200.0, 30.0]);
                t.pred_mm.push([100.0 + f as f64, 200.0, 30.0]);
                t.std_mm.push(Some(1.25));
                t.error_mm.push(f as f64 + j as f64 * 0.01);
            }
        }
        let mut r: UnitRecord = crate::eval::tests::record(id);
        r.spec_name = "direct".into();
        if with_showcase {
            r.showcase = vec![Showcase {
                participant: 9,
                frame: 30,
                posture: "seated".into(),
                motion: "m".into(),
                pressure: vec![1.26; 4 * 3],
                rows: 4,
                cols: 3,
                gt_mm: vec![[0.0; 3]; 10],
                pred_mm: vec![[0.0; 3]; 10],
                extra_joint_names: vec!["neck".into()],
                extra_pred_mm: vec![[1.0, 2.0, 3.04]],
                mc: Some(McSamples {
                    test_index: 3,
                    joint_names: vec!["head".into()],
                    samples_mm: vec![vec![[1.0, 2.0, 3.0]]; 4],
                }),
            }];
        }
        FoldResult {
            record: r,
            table: t,
        }
    }

    #[test]
    fn samples_worst_and_showcase_frames() {
        let rows = vec![Row {
            spec_name: "direct".into(),
            point: String::new(),
            spec_path: None,
            method: Some(crate::eval::Method::Direct),
            folds: vec![fold("p9", 700, true)],
        }];
        let lines = method_rows(&rows);
        let d = browser_data(&lines);
        assert_eq!(d.methods.len(), 1);
        let m = &d.methods[0];
        assert_eq!(m.n_frames, 700);
        assert_eq!(m.every, 3);
        // Worst first: the last frames have the largest errors.
        let worst: Vec<u32> = m.worst.iter().map(|&i| m.frames[i].frame).collect();
        assert_eq!(worst[..3], [6990, 6980, 6970]);
        assert_eq!(worst.len(), N_WORST);
        let sc = m.frames.iter().find(|f| f.showcase.is_some()).unwrap();
        assert_eq!((sc.frame, sc.posture), (30, "seated"));
        assert!(sc.why.contains(&"showcase") && sc.why.contains(&"sample"));
        let s = sc.showcase.as_ref().unwrap();
        assert_eq!(s.extra, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(s.mc.len(), 4);
        assert_eq!(d.pressure["p9/f30"], vec![1.3; 12]);
        assert_eq!((d.mat.rows, d.mat.cols), (4, 3));
        assert_eq!(sc.std.as_ref().unwrap()[0], 1.3);
        // Held: every third frame, plus the worst not already sampled.
        let sampled = m
            .frames
            .iter()
            .filter(|f| f.why.contains(&"sample"))
            .count();
        assert_eq!(sampled, 234);
        assert!(m.frames.windows(2).all(|w| w[0].index < w[1].index));
    }
}
