//! The declared map from SLP's labels to the harness's 10 markers (docs/slp.md "Joint map").
//!
//! SLP labels 14 joints in the Leeds Sports Pose order, in 2D image coordinates. 3D joints come
//! from SMPL fits (24 SMPL joints), where a user has them. Every one of the paper's 10 markers
//! has a counterpart in both; the paper's chest marker (on the sternum) has none exactly: it is
//! mapped to SLP's `Thorax` label, the top of the sternum between the shoulders (BodyPressure
//! maps the same label to SMPL's neck joint), and in 3D to SMPL's `neck` joint, so that 2D and 3D
//! use the same anatomical point. It lies a few centimetres above the paper's chest marker; the
//! errors of `chest` are therefore not comparable with the paper's chest errors.

use crate::data::{MARKER_NAMES, N_MARKERS};

/// SLP's 14 labelled joints (LSP order), as its loader names them.
pub const SLP_JOINTS: [&str; 14] = [
    "R_Ankle",
    "R_Knee",
    "R_Hip",
    "L_Hip",
    "L_Knee",
    "L_Ankle",
    "R_Wrist",
    "R_Elbow",
    "R_Shoulder",
    "L_Shoulder",
    "L_Elbow",
    "L_Wrist",
    "Thorax",
    "Head",
];

/// The 24 SMPL joints, in SMPL's order.
pub const SMPL_JOINTS: [&str; 24] = [
    "pelvis",
    "l_hip",
    "r_hip",
    "spine1",
    "l_knee",
    "r_knee",
    "spine2",
    "l_ankle",
    "r_ankle",
    "spine3",
    "l_foot",
    "r_foot",
    "neck",
    "l_collar",
    "r_collar",
    "head",
    "l_shoulder",
    "r_shoulder",
    "l_elbow",
    "r_elbow",
    "l_wrist",
    "r_wrist",
    "l_hand",
    "r_hand",
];

/// For each harness marker (`MARKER_NAMES` order), the SLP joint index it is taken from (2D).
pub const FROM_SLP: [usize; N_MARKERS] = [13, 12, 7, 10, 6, 11, 1, 4, 0, 5];

/// For each harness marker, the SMPL joint index it is taken from (3D).
pub const FROM_SMPL: [usize; N_MARKERS] = [15, 12, 19, 18, 21, 20, 5, 4, 8, 7];

/// Name and version of the map, recorded in the manifest and in every protocol that uses it.
pub const JOINT_MAP_2D: &str = "slp-lsp14-2d/v1";
pub const JOINT_MAP_3D: &str = "slp-smpl24-3d/v1";

/// The map as rows `marker ← source joint`, for the manifest.
pub fn rows(three_d: bool) -> Vec<(String, String)> {
    (0..N_MARKERS)
        .map(|k| {
            let src = if three_d {
                format!("SMPL {}", SMPL_JOINTS[FROM_SMPL[k]])
            } else {
                format!("SLP {}", SLP_JOINTS[FROM_SLP[k]])
            };
            (MARKER_NAMES[k].to_string(), src)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_pairs_sides_and_names() {
        for k in 0..N_MARKERS {
            let m = MARKER_NAMES[k];
            let s = SLP_JOINTS[FROM_SLP[k]].to_ascii_lowercase();
            let p = SMPL_JOINTS[FROM_SMPL[k]];
            for (side, tag) in [("r_", "r_"), ("l_", "l_")] {
                if m.starts_with(side) {
                    assert!(s.starts_with(tag) && p.starts_with(tag), "{m}: {s} / {p}");
                    let part = &m[2..];
                    assert!(s.ends_with(part) && p.ends_with(part), "{m}: {s} / {p}");
                }
            }
        }
        assert_eq!(SLP_JOINTS[FROM_SLP[0]], "Head");
        assert_eq!(SLP_JOINTS[FROM_SLP[1]], "Thorax");
        assert_eq!(SMPL_JOINTS[FROM_SMPL[1]], "neck");
        assert_eq!(
            rows(false)[1],
            ("chest".to_string(), "SLP Thorax".to_string())
        );
    }
}
