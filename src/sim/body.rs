//! The simulated body (docs/simulator.md "Body"): segment lengths from fractions of height and masses
//! from fractions of body mass (Winter's tables), each segment one or more capsules whose radius
//! is solved from its mass at the tissue density, posed in the bed's frame.
//!
//! The skeleton is deliberately richer than the estimator's 20-DOF model (docs/original-code.md
//! §5): the upper and lower trunk segments roll a little about the spine, the wrist and ankle
//! flex, the head nods and turns on its own, and the markers sit on the body surface (plus the
//! marker ball's radius), not at joint centres.
//!
//! Limb segment directions are given as an azimuth in the trunk's plane (0 = toward the feet,
//! 90° = away from the body, 180° = overhead) and an elevation toward the body's front (up when
//! supine), or `Elev::Rest`: the segment is lowered until its lowest point touches the bed.
//! Lengths in metres, masses in kg, angles in radians.
//!
//! Posing a body on the bed ([`pose_body`]) is in `posing`.

mod posing;

use super::bed::{Bed, V3};
use super::params::BodyParams;
pub use posing::pose_body;

/// Body segments, in the order of the `contact` array (parents before children).
pub const SEGMENT_NAMES: [&str; 16] = [
    "pelvis",
    "abdomen",
    "thorax",
    "head",
    "r_upper_arm",
    "l_upper_arm",
    "r_forearm",
    "l_forearm",
    "r_hand",
    "l_hand",
    "r_thigh",
    "l_thigh",
    "r_shank",
    "l_shank",
    "r_foot",
    "l_foot",
];
pub const N_SEG: usize = 16;
pub const PELVIS: usize = 0;
pub const ABDOMEN: usize = 1;
pub const THORAX: usize = 2;
pub const HEAD: usize = 3;
pub const UPPER_ARM: [usize; 2] = [4, 5];
pub const FOREARM: [usize; 2] = [6, 7];
pub const HAND: [usize; 2] = [8, 9];
pub const THIGH: [usize; 2] = [10, 11];
pub const SHANK: [usize; 2] = [12, 13];
pub const FOOT: [usize; 2] = [14, 15];
/// Parent of each segment (the pelvis is the root).
pub const PARENT: [usize; N_SEG] = [usize::MAX, 0, 1, 2, 2, 2, 4, 5, 6, 7, 0, 0, 10, 11, 12, 13];
/// The true joints no marker sees, as stored in `joints_true`.
pub const JOINTS_TRUE_NAMES: [&str; 5] = ["neck", "r_shoulder", "l_shoulder", "r_hip", "l_hip"];

/// Side index 0 = right, 1 = left; `SIDE_SIGN` is the sign of the lateral (x) direction.
pub const SIDE_SIGN: [f64; 2] = [-1.0, 1.0];

/// A capsule: the points within `r` of the segment a–b (world, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub a: V3,
    pub b: V3,
    pub r: f64,
}

/// One participant's body: lengths (m), capsule radii (m) and masses (kg).
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    pub height_m: f64,
    pub mass_kg: f64,
    pub seg_mass_kg: [f64; N_SEG],
    pub upper_arm_m: f64,
    pub forearm_m: f64,
    pub hand_m: f64,
    pub thigh_m: f64,
    pub shank_m: f64,
    pub foot_m: f64,
    pub shoulder_width_m: f64,
    pub hip_width_m: f64,
    pub pelvis_m: f64,
    /// Buttocks: how far the pelvis capsules extend below the hip joints along the spine.
    pub buttock_m: f64,
    pub abdomen_m: f64,
    pub thorax_m: f64,
    pub neck_m: f64,
    pub head_m: f64,
    pub thorax_width_m: f64,
    pub pelvis_width_m: f64,
    /// Distance between the hip joint centres (m).
    pub hip_joint_m: f64,
    pub trunk_capsules: usize,
    pub lordosis_m: f64,
    pub marker_radius_m: f64,
    /// Capsule radius of each segment (every trunk capsule of a segment has the same radius).
    pub radius_m: [f64; N_SEG],
    /// Stiffness gains of the bony prominences (sacrum, heels, scapulae, occiput) and their
    /// spread on the bed (m).
    pub bony_gain: [f64; 4],
    pub bony_sigma_m: f64,
}

/// Build beyond height and weight: factors on the breadths relative to height (1 = the
/// fractions of `BodyParams` as they are).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Build {
    /// Skeletal breadth of the shoulder girdle (sex, individual): shoulder joints and the
    /// chest's breadth.
    pub shoulder_bone: f64,
    /// Skeletal breadth of the pelvis (sex, individual): hip joints and the pelvis's breadth.
    pub hip_bone: f64,
    /// Soft tissue (from BMI): the surface breadths of chest and pelvis, not the joints.
    pub soft: f64,
}

impl Build {
    pub const NOMINAL: Build = Build {
        shoulder_bone: 1.0,
        hip_bone: 1.0,
        soft: 1.0,
    };
}

/// The bony prominences, in the order of `Body::bony_gain`.
pub const BONY_NAMES: [&str; 4] = ["sacrum", "heels", "scapulae", "occiput"];

/// A bony prominence of a posed body: the segment it belongs to, where it is (world, m) and
/// its stiffness gain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prominence {
    pub segment: usize,
    /// Index into [`BONY_NAMES`].
    pub kind: usize,
    pub at: V3,
    pub gain: f64,
}

/// Radius of a capsule of axis length `len` and volume `vol`: π r² len + 4/3 π r³ = vol.
fn capsule_radius(vol: f64, len: f64) -> f64 {
    let f = |r: f64| {
        std::f64::consts::PI * r * r * len + 4.0 / 3.0 * std::f64::consts::PI * r * r * r - vol
    };
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

impl Body {
    pub fn new(height_m: f64, mass_kg: f64, p: &BodyParams) -> Body {
        Body::with_build(height_m, mass_kg, p, Build::NOMINAL)
    }

    /// [`Body::new`] with a build of its own.
    pub fn with_build(height_m: f64, mass_kg: f64, p: &BodyParams, build: Build) -> Body {
        let h = height_m;
        let m = mass_kg;
        let trunk = p.trunk_mass_frac * m;
        let mut seg_mass = [0.0; N_SEG];
        seg_mass[PELVIS] = trunk * p.pelvis_share;
        seg_mass[ABDOMEN] = trunk * p.abdomen_share;
        seg_mass[THORAX] = trunk * p.thorax_share;
        seg_mass[HEAD] = p.head_neck_mass_frac * m;
        for s in 0..2 {
            seg_mass[UPPER_ARM[s]] = p.upper_arm_mass_frac * m;
            seg_mass[FOREARM[s]] = p.forearm_mass_frac * m;
            seg_mass[HAND[s]] = p.hand_mass_frac * m;
            seg_mass[THIGH[s]] = p.thigh_mass_frac * m;
            seg_mass[SHANK[s]] = p.shank_mass_frac * m;
            seg_mass[FOOT[s]] = p.foot_mass_frac * m;
        }
        let mut b = Body {
            height_m: h,
            mass_kg: m,
            seg_mass_kg: seg_mass,
            upper_arm_m: p.upper_arm_len_frac * h,
            forearm_m: p.forearm_len_frac * h,
            hand_m: p.hand_len_frac * h,
            thigh_m: p.thigh_len_frac * h,
            shank_m: p.shank_len_frac * h,
            foot_m: p.foot_len_frac * h,
            shoulder_width_m: p.shoulder_width_frac * h * build.shoulder_bone,
            hip_width_m: p.hip_width_frac * h * build.hip_bone * build.soft,
            pelvis_m: p.pelvis_len_frac * h,
            buttock_m: 0.035 * h,
            abdomen_m: p.abdomen_len_frac * h,
            thorax_m: p.thorax_len_frac * h,
            neck_m: p.neck_len_frac * h,
            head_m: p.head_len_frac * h,
            thorax_width_m: p.thorax_width_frac * h * build.shoulder_bone * build.soft,
            pelvis_width_m: p.pelvis_width_frac * h * build.hip_bone * build.soft,
            hip_joint_m: p.hip_joint_spacing_frac * h * build.hip_bone,
            trunk_capsules: p.trunk_capsules,
            lordosis_m: p.lordosis_m,
            marker_radius_m: p.marker_radius_m,
            radius_m: [0.0; N_SEG],
            bony_gain: [p.sacrum_gain, p.heel_gain, p.scapula_gain, p.occiput_gain],
            bony_sigma_m: p.bony_sigma_m,
        };
        let rho = p.tissue_density_kg_m3;
        let nt = p.trunk_capsules as f64;
        let axis = |s: usize, b: &Body| -> f64 {
            match s {
                PELVIS => b.pelvis_m + b.buttock_m,
                ABDOMEN => b.abdomen_m,
                THORAX => b.thorax_m,
                HEAD => b.head_m,
                4 | 5 => b.upper_arm_m,
                6 | 7 => b.forearm_m,
                8 | 9 => 0.8 * b.hand_m,
                10 | 11 => b.thigh_m,
                12 | 13 => b.shank_m,
                _ => 0.85 * b.foot_m,
            }
        };
        for s in 0..N_SEG {
            let per = if s <= THORAX { nt } else { 1.0 };
            b.radius_m[s] = capsule_radius(seg_mass[s] / rho / per, axis(s, &b));
        }
        b
    }

    /// Weight of the whole body (N).
    pub fn weight_n(&self, g: f64) -> f64 {
        self.seg_mass_kg.iter().sum::<f64>() * g
    }
}

/// Elevation of a limb segment: an angle toward the body's front, or resting on the bed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Elev {
    Rest,
    Rad(f64),
}

/// Direction of a limb segment in its trunk segment's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dir {
    /// Azimuth in the trunk plane: 0 toward the feet, π/2 away from the body, π overhead.
    pub az: f64,
    pub el: Elev,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPose {
    pub upper: Dir,
    pub fore: Dir,
    /// Wrist flexion relative to the forearm (rad), toward the palm (down when supine).
    pub wrist_flex: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegPose {
    pub thigh: Dir,
    pub shank: Dir,
    /// Ankle plantar flexion (rad): 0 = foot at right angles to the shank.
    pub ankle_flex: f64,
}

/// A whole-body pose on the bed. Index 0 of `arms`/`legs` is the right side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub bed_angle_deg: f64,
    pub arms: [ArmPose; 2],
    pub legs: [LegPose; 2],
    /// Roll of the thorax and of the pelvis about the spine (rad), the abdomen follows.
    pub thorax_roll: f64,
    pub pelvis_roll: f64,
    /// Head turn about the trunk normal and nod beyond resting (rad).
    pub head_yaw: f64,
    pub head_nod: f64,
    /// Placement: lateral offset from the mat centre line (m), longitudinal offset (m), yaw (rad).
    pub dx_m: f64,
    pub dy_m: f64,
    pub yaw: f64,
}

impl Pose {
    /// The left–right mirror image of this pose (about the mat's centre line).
    pub fn mirrored(&self) -> Pose {
        Pose {
            arms: [self.arms[1], self.arms[0]],
            legs: [self.legs[1], self.legs[0]],
            thorax_roll: -self.thorax_roll,
            pelvis_roll: -self.pelvis_roll,
            head_yaw: -self.head_yaw,
            dx_m: -self.dx_m,
            yaw: -self.yaw,
            ..*self
        }
    }
}

/// Where the placement puts the body along the bed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Placement {
    /// Supine: the top of the head this far from the head end of the mat (m).
    HeadClearance(f64),
    /// Seated: the lumbar joint this far before the hinge (m).
    LumbarBeforeHinge(f64),
}

/// A posed body: capsules per segment, the 10 markers (paper order) and the true joints.
#[derive(Clone, Debug)]
pub struct Posed {
    pub capsules: Vec<(usize, Capsule)>,
    pub markers: [V3; 10],
    pub joints_true: [V3; 5],
    /// The bony prominences whose gain is not 0.
    pub bony: Vec<Prominence>,
}

/// Minimum clearance of a capsule above the bed (planes are flat, so an endpoint is lowest).
fn cap_clear(bed: &Bed, c: &Capsule) -> f64 {
    bed.clearance(c.a).min(bed.clearance(c.b)) - c.r
}

/// A neutral pose: arms at the sides on the bed, legs straight, feet relaxed.
pub fn neutral_pose(bed_angle_deg: f64) -> Pose {
    let arm = ArmPose {
        upper: Dir {
            az: 0.2,
            el: Elev::Rest,
        },
        fore: Dir {
            az: 0.15,
            el: Elev::Rest,
        },
        wrist_flex: 0.15,
    };
    let leg = LegPose {
        thigh: Dir {
            az: 0.06,
            el: Elev::Rest,
        },
        shank: Dir {
            az: 0.04,
            el: Elev::Rest,
        },
        ankle_flex: 0.5,
    };
    Pose {
        bed_angle_deg,
        arms: [arm; 2],
        legs: [leg; 2],
        thorax_roll: 0.0,
        pelvis_roll: 0.0,
        head_yaw: 0.0,
        head_nod: 0.0,
        dx_m: 0.0,
        dy_m: 0.0,
        yaw: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::MatGeometry;

    #[test]
    fn masses_and_radii_are_plausible() {
        let b = Body::new(1.7, 70.0, &BodyParams::default());
        let total: f64 = b.seg_mass_kg.iter().sum();
        assert!((total - 70.0).abs() < 1.0, "{total}");
        for (s, r) in b.radius_m.iter().enumerate() {
            assert!((0.015..0.13).contains(r), "{} radius {r}", SEGMENT_NAMES[s]);
        }
        // Volume check for one capsule.
        let r = b.radius_m[THIGH[0]];
        let v =
            std::f64::consts::PI * r * r * b.thigh_m + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((v * 1050.0 - b.seg_mass_kg[THIGH[0]]).abs() < 1e-6);
    }

    #[test]
    fn resting_segments_touch_and_do_not_penetrate() {
        let body = Body::new(1.7, 70.0, &BodyParams::default());
        for beta in [0.0, 60.0] {
            let bed = Bed::new(MatGeometry::paper(), beta, 10, 2);
            let place = if beta == 0.0 {
                Placement::HeadClearance(0.04)
            } else {
                Placement::LumbarBeforeHinge(0.06)
            };
            let posed = pose_body(&body, &neutral_pose(beta), &bed, place);
            for (s, c) in &posed.capsules {
                let cl = cap_clear(&bed, c);
                assert!(
                    cl > -0.02,
                    "β={beta} {} penetrates by {cl}",
                    SEGMENT_NAMES[*s]
                );
            }
            let pelvis_clear = posed
                .capsules
                .iter()
                .filter(|(s, _)| *s == PELVIS)
                .map(|(_, c)| cap_clear(&bed, c))
                .fold(f64::INFINITY, f64::min);
            assert!(pelvis_clear.abs() < 1e-9);
            // Markers are off the joints, on the surface.
            for m in posed.markers {
                assert!(m.iter().all(|v| v.is_finite()));
                assert!(bed.clearance(m) > 0.0);
            }
        }
    }
}
