//! Importer of the paper's recorded dataset in its original files (
//! docs/original-code.md §1.2 and §2): `<folder>/subject_<S>/p_files/trainval_*.p`, Python 2
//! `cPickle` dicts of per-image lists, read with the safe reader of [`pickle`] and written in the
//! project's dataset format (docs/data-format.md "Dataset format").
//!
//! Mapping (units: pressure in sensor units 0–100, markers in metres, angles in degrees):
//! - `images` (3948 = 84×47 floats, the 64×27 map zero-padded by 10 taxels) → cropped back to
//!   rows 10–73, columns 10–36; every value must lie in [0, 100], nothing is clipped;
//! - `markers_xyz_m` (30 floats) → 10×3, kept in the padded mat frame of §2.2 (the project's frame);
//! - `bed_angle_deg` (one scalar per image) → the per-frame head-rest angle;
//! - posture, motion and side from the frame counts in the file name
//!   (`trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p`: for every movement token,
//!   `count` right-side frames then `count` left-side frames, in token order; `sit` tokens are
//!   seated). When the counts do not add up to the number of images, posture falls back to
//!   bed angle > 10° ⇒ seated, motion to `unknown`, and a warning says so;
//! - a file whose only token is `<n>rllsnow` is the leg-on-mat test set (subset 2), one whose only
//!   token is `<n>rllair` the leg-in-air test set (subset 1); their count is the total, the first
//!   half right leg, the second half left (§7.5). `*_HOGshift.p` files (baseline features, §6)
//!   are skipped;
//! - participant ids from the folder names; roles 2–8 design, 9–18 cv (others cv, with a warning);
//!   `height_m` = the pseudoheights of §5.5; weight and sex are not in the files (placeholders,
//!   recorded as unknown in the manifest's `params`).
//!
//! Everything is read and checked before anything is written; the dataset is then written by
//! [`Dataset::write`](super::Dataset::write) into a staging folder beside `--out` and moved into
//! place by renames, so that a kill at any moment leaves either the old or the new dataset at
//! `--out` (see [`import_with_stages`]).
//!
//! Hostile input is refused with exit 2 in time and memory linear in the input: the pickle
//! reader's limits are in [`pickle`]; here [`MAX_FILE_BYTES`] bounds a file and
//! [`MAX_NAME_FRAME_COUNT`] a count read from a file name.

mod convert;
mod error;
mod folder;
mod names;
pub mod pickle;
mod write;

pub use convert::{convert_file, FileFrames};
pub use error::ImportError;
pub(crate) use folder::canonical;
pub use folder::{paper_role, read_folder, Imported, SourceFile};
pub use names::{
    motion_id, motion_table, parse_file_name, FileKind, Movement, Segment, MOTION_UNKNOWN,
};
pub use write::{import, import_with_stages, STAGES};
pub(crate) use write::{import_staged, Staged};

/// Padded working grid of the original code (§2.1).
pub const PADDED_ROWS: usize = 84;
pub const PADDED_COLS: usize = 47;
pub const PAD: usize = 10;
/// Head-rest angle above which a frame counts as seated in the fallback rule (degrees).
pub const SEATED_ANGLE_DEG: f32 = 10.0;
/// Participant "pseudoheights" P1…P18 of `create_dataset.py` (docs/original-code.md §5.5), metres.
pub const PSEUDOHEIGHT_M: [f64; 18] = [
    1.53, 1.42, 1.52, 1.63, 1.66, 1.59, 1.49, 1.53, 1.69, 1.58, 1.64, 1.45, 1.58, 1.67, 1.63, 1.48,
    1.43, 1.54,
];
/// Placeholder weight: the files do not record it (the manifest says `weights_unknown = true`).
pub const WEIGHT_PLACEHOLDER_KG: f64 = 70.0;
/// The dict keys the importer needs; the others (pseudo-markers, IK angles, …) are not used.
pub const REQUIRED_KEYS: [&str; 3] = ["images", "markers_xyz_m", "bed_angle_deg"];

/// Largest `trainval_*.p` file read (bytes). The largest recorded file is about 400 MB (1670
/// images of about 250 KB in protocol 0) and reading one takes about three times its size in
/// memory; 2 GiB leaves five times the largest file. Raise it here on a machine with the memory.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// Largest frame count a file name may give per movement token (`trainval_<count><movement>_…`).
/// The study's largest is 200; a million frames of 3948 values would be a file far above
/// [`MAX_FILE_BYTES`]. Counts are added with checked arithmetic, so no name can wrap a total.
pub const MAX_NAME_FRAME_COUNT: usize = 1_000_000;

#[cfg(test)]
mod tests {
    use super::*;

    use crate::data::{MatGeometry, Posture, Subset};
    use pickle::Value;
    use std::path::Path;

    #[test]
    fn file_names_of_the_paper() {
        let FileKind::Images(Some(s)) =
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p")
                .unwrap()
        else {
            panic!()
        };
        let total: usize = s.iter().map(|g| g.right + g.left).sum();
        assert_eq!(total, 1670);
        let supine: usize = s
            .iter()
            .filter(|g| g.posture == Posture::Supine)
            .map(|g| g.right + g.left)
            .sum();
        assert_eq!(supine, 1080);
        assert_eq!(s[4].movement, Movement::SeatedArm);
        let FileKind::Images(Some(s)) =
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_175rllair.p").unwrap()
        else {
            panic!()
        };
        assert_eq!(s.iter().map(|g| g.right + g.left).sum::<usize>(), 1130);
        assert!(s.iter().all(|g| g.subset == Subset::Main));
        assert_eq!(s[3].movement, Movement::LegAir);
        let FileKind::Images(Some(s)) = parse_file_name("trainval_sit175rlh_sit120rll.p").unwrap()
        else {
            panic!()
        };
        assert_eq!(s.iter().map(|g| g.right + g.left).sum::<usize>(), 590);
        assert!(s.iter().all(|g| g.posture == Posture::Seated));
        let FileKind::Images(Some(s)) = parse_file_name("trainval_50rllsnow.p").unwrap() else {
            panic!()
        };
        assert_eq!(
            (s[0].right, s[0].left, s[0].subset),
            (25, 25, Subset::LegMat)
        );
        let FileKind::Images(Some(s)) = parse_file_name("trainval_50rllair.p").unwrap() else {
            panic!()
        };
        assert_eq!(
            (s[0].right, s[0].left, s[0].subset),
            (25, 25, Subset::LegAir)
        );
        assert_eq!(
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_150rll_HOGshift.p").unwrap(),
            FileKind::HogFeatures
        );
        assert_eq!(
            parse_file_name("trainval_head100.p").unwrap(),
            FileKind::Images(None)
        );
        assert_eq!(
            parse_file_name("trainval_100head.p").unwrap(),
            FileKind::Images(None)
        );
        // Counts near 2^63 (or beyond usize) are refused, never wrapped.
        let e = parse_file_name("trainval_9223372036854775807rlh1_3rlh3.p").unwrap_err();
        assert!(
            e.contains("9223372036854775807") && e.contains("MAX_NAME_FRAME_COUNT"),
            "{e}"
        );
        assert!(parse_file_name("trainval_99999999999999999999999rll.p").is_err());
        assert!(parse_file_name(&format!("trainval_{MAX_NAME_FRAME_COUNT}rll.p")).is_ok());
    }

    #[test]
    fn motion_table_ids_are_unique_and_named() {
        let t = motion_table();
        let ids: std::collections::BTreeSet<u8> = t.iter().map(|m| m.id).collect();
        assert_eq!(ids.len(), t.len());
        assert!(t.iter().any(
            |m| m.id == motion_id(Movement::SeatedLeg, true) && m.name == "seated_knee_raise_l"
        ));
        assert!(t.iter().any(|m| m.id == MOTION_UNKNOWN));
    }

    fn frame_dict(n: usize, img_len: usize, value: f64) -> Value {
        let img = Value::List(
            (0..img_len)
                .map(|j| {
                    let (r, c) = (j / PADDED_COLS, j % PADDED_COLS);
                    let inside = (PAD..PAD + 64).contains(&r) && (PAD..PAD + 27).contains(&c);
                    Value::Float(if inside { value } else { 0.0 })
                })
                .collect(),
        );
        let mk = Value::List((0..30).map(|k| Value::Float(0.01 * k as f64)).collect());
        Value::Dict(vec![
            (Value::Bytes(b"images".to_vec()), Value::List(vec![img; n])),
            (
                Value::Bytes(b"markers_xyz_m".to_vec()),
                Value::List(vec![mk; n]),
            ),
            (
                Value::Bytes(b"bed_angle_deg".to_vec()),
                Value::List(
                    (0..n)
                        .map(|i| Value::Float(if i == 0 { 0.0 } else { 45.0 }))
                        .collect(),
                ),
            ),
        ])
    }

    #[test]
    fn convert_crops_and_assigns_segments() {
        let mat = MatGeometry::paper();
        let p = Path::new("x/trainval_1rlh1.p");
        let kind = parse_file_name("trainval_1rlh1.p").unwrap();
        let (ff, w) = convert_file(p, &frame_dict(2, 3948, 7.0), &kind, &mat).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(ff.pressure.len(), 2 * 64 * 27);
        assert!(ff.pressure.iter().all(|&v| v == 7.0));
        assert_eq!(
            ff.motion,
            vec![
                motion_id(Movement::ArmSweep, false),
                motion_id(Movement::ArmSweep, true)
            ]
        );
        assert_eq!(ff.posture, vec![0, 0]);
        // Counts that do not add up: bed-angle fallback, with a warning.
        let (ff, w) = convert_file(p, &frame_dict(3, 3948, 7.0), &kind, &mat).unwrap();
        assert_eq!(ff.posture, vec![0, 1, 1]);
        assert_eq!(ff.motion, vec![MOTION_UNKNOWN; 3]);
        assert!(w[0].contains("add up to 2, but it holds 3"), "{w:?}");
    }

    #[test]
    fn convert_refuses_bad_content() {
        let mat = MatGeometry::paper();
        let p = Path::new("dir/trainval_1rlh1.p");
        let kind = parse_file_name("trainval_1rlh1.p").unwrap();
        let e = convert_file(p, &frame_dict(2, 3900, 7.0), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("dir/trainval_1rlh1.p")
                && e.contains("frame 0")
                && e.contains("3900 values"),
            "{e}"
        );
        let e = convert_file(p, &frame_dict(2, 3948, 100.5), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(e.contains("100.5") && e.contains("outside [0, 100]"), "{e}");
        let mut d = frame_dict(2, 3948, 1.0);
        if let Value::Dict(items) = &mut d {
            items[2].0 = Value::Str("bed_angle".into());
        }
        let e = convert_file(p, &d, &kind, &mat).unwrap_err().to_string();
        assert!(
            e.contains("missing key `bed_angle_deg`") && e.contains("`bed_angle`"),
            "{e}"
        );
        let e = convert_file(p, &Value::List(vec![]), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected a dict"), "{e}");
    }
}
