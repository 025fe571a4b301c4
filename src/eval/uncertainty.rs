//! The uncertainty t-test of docs/original-code.md §7.5 (paper §V "Measure of Uncertainty"): the
//! MC-dropout std of the moving leg's knee and ankle in the "leg in the air" test set (subset
//! `leg_air`) against the "leg on the mat" set (`leg_mat`), Welch's unpaired t-test, per side and
//! both sides pooled, separately for knees and ankles. Units: mm.
//!
//! The moving side of a frame comes from its motion name (a token `right`/`r` or `left`/`l`, e.g.
//! `leg_air_right`, `leg_abduct_l`); where the name says neither, the original's order is used:
//! of each participant's frames in a subset and posture, the first half (by frame index) moves
//! the right leg, the second half the left (rows 0–24 / 25–49 of the original files).

use super::stats::{welch_t, Summary, TTest};
use crate::data::Subset;
use crate::results::PredictionTable;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Right,
    Left,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Self::Right => "right",
            Self::Left => "left",
        }
    }
    /// (knee, ankle) marker indices of this side.
    pub fn knee_ankle(self) -> (usize, usize) {
        match self {
            Self::Right => (6, 8),
            Self::Left => (7, 9),
        }
    }
}

/// The side a motion name says moves, if it says.
pub fn side_from_motion(motion: &str) -> Option<Side> {
    let lower = motion.to_ascii_lowercase();
    let tokens: Vec<&str> = lower
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .collect();
    let right = tokens
        .iter()
        .any(|t| *t == "right" || *t == "r" || *t == "rleg" || *t == "rightleg");
    let left = tokens
        .iter()
        .any(|t| *t == "left" || *t == "l" || *t == "lleg" || *t == "leftleg");
    match (right, left) {
        (true, false) => Some(Side::Right),
        (false, true) => Some(Side::Left),
        _ => None,
    }
}

/// One line of the test: a joint type on a side (or both), air against mat.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UncertaintyRow {
    /// "knee" | "ankle"
    pub joint: &'static str,
    /// "right" | "left" | "both"
    pub side: &'static str,
    pub air: Option<Summary>,
    pub mat: Option<Summary>,
    /// Welch's t of air against mat (t > 0: higher std in the air); None with fewer than 2 values.
    pub welch: Option<TTest>,
}

/// The MC stds of the moving leg's knee or ankle (`ankle` = false: knee) in `subset`, per side.
pub fn moving_leg_stds(
    tables: &[&PredictionTable],
    subset: Subset,
    ankle: bool,
) -> BTreeMap<Side, Vec<f64>> {
    let mut out: BTreeMap<Side, Vec<f64>> = BTreeMap::new();
    for t in tables {
        // Fallback sides: rank of the frame among its (participant, posture) group's frames.
        let mut groups: BTreeMap<(u32, crate::data::Posture), Vec<u32>> = BTreeMap::new();
        for i in 0..t.len() {
            if t.subset[i] == subset {
                groups
                    .entry((t.participant[i], t.posture[i]))
                    .or_default()
                    .push(t.frame[i]);
            }
        }
        for v in groups.values_mut() {
            v.sort_unstable();
            v.dedup();
        }
        for i in 0..t.len() {
            if t.subset[i] != subset {
                continue;
            }
            let Some(s) = t.std_mm[i] else { continue };
            let side = side_from_motion(&t.motion[i]).unwrap_or_else(|| {
                let frames = &groups[&(t.participant[i], t.posture[i])];
                let rank = frames.partition_point(|&f| f < t.frame[i]);
                if 2 * rank < frames.len() {
                    Side::Right
                } else {
                    Side::Left
                }
            });
            let (knee, ank) = side.knee_ankle();
            let want = if ankle { ank } else { knee };
            if t.joint_index[i] as usize == want && s.is_finite() {
                out.entry(side).or_default().push(s);
            }
        }
    }
    out
}

/// §7.5: rows knee right, knee left, knee both, ankle right, ankle left, ankle both.
pub fn uncertainty_test(tables: &[&PredictionTable]) -> Vec<UncertaintyRow> {
    let mut rows = Vec::new();
    for (ankle, joint) in [(false, "knee"), (true, "ankle")] {
        let air = moving_leg_stds(tables, Subset::LegAir, ankle);
        let mat = moving_leg_stds(tables, Subset::LegMat, ankle);
        let get = |m: &BTreeMap<Side, Vec<f64>>, s: Side| m.get(&s).cloned().unwrap_or_default();
        let sides: [(&'static str, Vec<f64>, Vec<f64>); 3] = [
            ("right", get(&air, Side::Right), get(&mat, Side::Right)),
            ("left", get(&air, Side::Left), get(&mat, Side::Left)),
            (
                "both",
                [get(&air, Side::Right), get(&air, Side::Left)].concat(),
                [get(&mat, Side::Right), get(&mat, Side::Left)].concat(),
            ),
        ];
        for (side, a, m) in sides {
            rows.push(UncertaintyRow {
                joint,
                side,
                air: Summary::of(&a),
                mat: Summary::of(&m),
                welch: welch_t(&a, &m).ok(),
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::MARKER_NAMES;

    fn push(
        t: &mut PredictionTable,
        subset: &str,
        motion: &str,
        frame: u32,
        std: impl Fn(usize) -> f64,
    ) {
        for j in 0..10 {
            t.participant.push(9);
            t.frame.push(frame);
            t.posture.push(crate::data::Posture::Supine);
            t.subset
                .push(crate::data::Subset::from_name(subset).expect("a subset name"));
            t.motion.push(motion.into());
            t.joint.push(MARKER_NAMES[j].into());
            t.joint_index.push(j as u32);
            t.gt_mm.push([0.0; 3]);
            t.pred_mm.push([0.0; 3]);
            t.std_mm.push(Some(std(j)));
            t.error_mm.push(1.0);
        }
    }

    #[test]
    fn sides_from_names() {
        assert_eq!(side_from_motion("leg_air_right"), Some(Side::Right));
        assert_eq!(
            side_from_motion("supine leg abduction (L)"),
            Some(Side::Left)
        );
        assert_eq!(side_from_motion("leg_mat"), None);
        assert_eq!(side_from_motion("left_right"), None);
    }

    #[test]
    fn picks_the_moving_leg_and_compares_air_with_mat() {
        let mut t = PredictionTable::default();
        // Named sides: right frames have std 10+f on the right knee, left frames 20+f on the left.
        for f in 0..4u32 {
            push(&mut t, "leg_air", "leg_air_right", f, |j| {
                if j == 6 {
                    10.0 + f as f64
                } else {
                    999.0
                }
            });
            push(&mut t, "leg_air", "leg_air_left", 10 + f, |j| {
                if j == 7 {
                    20.0 + f as f64
                } else {
                    999.0
                }
            });
            // Unnamed sides: first half right, second half left (frames 100..108).
            push(&mut t, "leg_mat", "leg_mat", 100 + f, |j| {
                if j == 6 {
                    1.0 + f as f64
                } else {
                    999.0
                }
            });
            push(&mut t, "leg_mat", "leg_mat", 104 + f, |j| {
                if j == 7 {
                    2.0 + f as f64
                } else {
                    999.0
                }
            });
        }
        let air = moving_leg_stds(&[&t], Subset::LegAir, false);
        assert_eq!(air[&Side::Right], vec![10.0, 11.0, 12.0, 13.0]);
        assert_eq!(air[&Side::Left], vec![20.0, 21.0, 22.0, 23.0]);
        let mat = moving_leg_stds(&[&t], Subset::LegMat, false);
        assert_eq!(mat[&Side::Right], vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(mat[&Side::Left], vec![2.0, 3.0, 4.0, 5.0]);
        let rows = uncertainty_test(&[&t]);
        assert_eq!(rows.len(), 6);
        let both = &rows[2];
        assert_eq!((both.joint, both.side), ("knee", "both"));
        assert_eq!(both.air.unwrap().n, 8);
        let w = both.welch.unwrap();
        assert!(w.t > 0.0 && w.mean_a > w.mean_b);
        // Ankles got 999 everywhere: zero variance, t infinite or NaN but no panic.
        assert_eq!(rows[5].air.unwrap().mean, 999.0);
    }
}
