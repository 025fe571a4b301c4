//! What a `trainval_*.p` file name says: the movements of the study, the fixed motion table, and
//! the frame counts of a name's movement tokens.

use super::MAX_NAME_FRAME_COUNT;
use crate::data::{MotionInfo, Posture, Subset};

/// The movements of the original study (docs/original-code.md §1.2; docs/simulator.md "Motion patterns").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Movement {
    /// `rlh1`: supine arm sweep on the mat.
    ArmSweep,
    /// `rlh2`: supine elbow flexion, upper arm on the mat.
    ElbowFlex,
    /// `rlh3`: supine arm raised off the mat (double inverted pendulum).
    ArmRaised,
    /// `rll`: supine leg abduction sliding on the mat.
    LegMat,
    /// `rllair`: supine leg raised and abducted in the air.
    LegAir,
    /// `sit…rlh`: seated arm reaching.
    SeatedArm,
    /// `sit…rll`: seated knee raise.
    SeatedLeg,
}

impl Movement {
    fn index(self) -> u8 {
        self as u8
    }
    fn name(self) -> &'static str {
        match self {
            Self::ArmSweep => "supine_arm_sweep",
            Self::ElbowFlex => "supine_elbow_flex",
            Self::ArmRaised => "supine_arm_raised",
            Self::LegMat => "supine_leg_abduct_mat",
            Self::LegAir => "supine_leg_abduct_air",
            Self::SeatedArm => "seated_arm_reach",
            Self::SeatedLeg => "seated_knee_raise",
        }
    }
    const ALL: [Movement; 7] = [
        Self::ArmSweep,
        Self::ElbowFlex,
        Self::ArmRaised,
        Self::LegMat,
        Self::LegAir,
        Self::SeatedArm,
        Self::SeatedLeg,
    ];
}

/// Motion id of a movement and side: `2·movement + (0 right, 1 left)`.
pub fn motion_id(m: Movement, left: bool) -> u8 {
    2 * m.index() + left as u8
}
/// Motion id of frames whose movement the file name does not tell.
pub const MOTION_UNKNOWN: u8 = 14;

/// The fixed motion table every import writes (ids are the same for every dataset).
pub fn motion_table() -> Vec<MotionInfo> {
    let mut v = Vec::new();
    for m in Movement::ALL {
        for (left, side) in [(false, "r"), (true, "l")] {
            v.push(MotionInfo {
                id: motion_id(m, left),
                name: format!("{}_{side}", m.name()),
            });
        }
    }
    v.push(MotionInfo {
        id: MOTION_UNKNOWN,
        name: "unknown".into(),
    });
    v
}

/// One run of frames of a file name: `frames` frames of `movement`, right side first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub movement: Movement,
    pub posture: Posture,
    pub subset: Subset,
    /// Right-side frames, then `left` left-side frames.
    pub right: usize,
    pub left: usize,
}

/// What a `trainval_*.p` file name says about its frames.
#[derive(Clone, Debug, PartialEq)]
pub enum FileKind {
    /// Baseline HOG features (`_HOGshift`): not images, skipped.
    HogFeatures,
    /// Images, with the segments the name encodes (`None`: the name could not be read).
    Images(Option<Vec<Segment>>),
}

/// Read a file name such as `trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p`.
/// A name that does not follow the pattern gives `Images(None)` (the bed-angle fallback); a
/// count above [`MAX_NAME_FRAME_COUNT`] is an error (the message says which count).
pub fn parse_file_name(name: &str) -> Result<FileKind, String> {
    let Some(stem) = name
        .strip_prefix("trainval_")
        .and_then(|s| s.strip_suffix(".p"))
    else {
        return Ok(FileKind::Images(None));
    };
    if stem.ends_with("_HOGshift") || stem.contains("HOG") {
        return Ok(FileKind::HogFeatures);
    }
    let tokens: Vec<&str> = stem.split('_').collect();
    let single = tokens.len() == 1;
    let mut segs = Vec::new();
    for t in &tokens {
        let (sit, rest) = match t.strip_prefix("sit") {
            Some(r) => (true, r),
            None => (false, *t),
        };
        let ndig = rest.bytes().take_while(|b| b.is_ascii_digit()).count();
        if ndig == 0 {
            return Ok(FileKind::Images(None));
        }
        let digits = &rest[..ndig];
        let count = match digits.parse::<usize>() {
            Ok(c) if c <= MAX_NAME_FRAME_COUNT => c,
            _ => {
                return Err(format!(
                    "the file name's frame count {digits} (token `{t}`) exceeds the limit MAX_NAME_FRAME_COUNT = {MAX_NAME_FRAME_COUNT} (the study's largest count is 200)"
                ))
            }
        };
        let code = &rest[ndig..];
        let (movement, subset, total) = match (sit, code) {
            (false, "rlh1") => (Movement::ArmSweep, Subset::Main, false),
            (false, "rlh2") => (Movement::ElbowFlex, Subset::Main, false),
            (false, "rlh3") => (Movement::ArmRaised, Subset::Main, false),
            (false, "rll") => (Movement::LegMat, Subset::Main, false),
            (false, "rllsnow") => (Movement::LegMat, Subset::LegMat, true),
            (false, "rllair") if single => (Movement::LegAir, Subset::LegAir, true),
            (false, "rllair") => (Movement::LegAir, Subset::Main, false),
            (true, "rlh") => (Movement::SeatedArm, Subset::Main, false),
            (true, "rll") => (Movement::SeatedLeg, Subset::Main, false),
            _ => return Ok(FileKind::Images(None)),
        };
        let posture = if sit {
            Posture::Seated
        } else {
            Posture::Supine
        };
        let (right, left) = if total {
            (count - count / 2, count / 2)
        } else {
            (count, count)
        };
        segs.push(Segment {
            movement,
            posture,
            subset,
            right,
            left,
        });
    }
    Ok(FileKind::Images(Some(segs)))
}
