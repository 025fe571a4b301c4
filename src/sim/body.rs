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

use super::bed::{add, axpy, cross, dot, norm, ortho, scale, sub, unit_or, Bed, V3};
use super::params::BodyParams;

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

/// An orthonormal frame: lateral (toward the left), longitudinal (toward the head), front.
#[derive(Clone, Copy, Debug)]
struct Frame {
    x: V3,
    y: V3,
    z: V3,
}

impl Frame {
    /// Direction of azimuth `az`, elevation `el` for side `side`.
    fn dir(&self, side: usize, az: f64, el: f64) -> V3 {
        let planar = add(
            scale(self.y, -az.cos()),
            scale(self.x, SIDE_SIGN[side] * az.sin()),
        );
        add(scale(planar, el.cos()), scale(self.z, el.sin()))
    }
}

/// Rotate `v` about the unit axis `k` by `a` (Rodrigues).
fn rotate(v: V3, k: V3, a: f64) -> V3 {
    let (s, c) = a.sin_cos();
    add(
        add(scale(v, c), scale(cross(k, v), s)),
        scale(k, dot(k, v) * (1.0 - c)),
    )
}

/// Elevation in [lo, hi] at which `clear(el)` (increasing in el) is 0, by bisection; the nearer
/// bound when there is none.
fn drape(lo: f64, hi: f64, clear: impl Fn(f64) -> f64) -> f64 {
    if clear(lo) >= 0.0 {
        return lo;
    }
    if clear(hi) <= 0.0 {
        return hi;
    }
    let (mut a, mut b) = (lo, hi);
    for _ in 0..40 {
        let m = 0.5 * (a + b);
        if clear(m) < 0.0 {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

const REST_LO: f64 = -1.45;
const REST_HI: f64 = 1.45;

/// Minimum clearance of a capsule above the bed (planes are flat, so an endpoint is lowest).
fn cap_clear(bed: &Bed, c: &Capsule) -> f64 {
    bed.clearance(c.a).min(bed.clearance(c.b)) - c.r
}

/// Pose `body` on `bed`.
pub fn pose_body(body: &Body, pose: &Pose, bed: &Bed, placement: Placement) -> Posed {
    let beta = bed.beta_rad;
    let mut caps: Vec<(usize, Capsule)> = Vec::with_capacity(24);
    let r = &body.radius_m;
    let mat = &bed.mat;
    let x0 = mat.col_to_x((mat.cols as f64 - 1.0) / 2.0) + pose.dx_m;
    let (sy, cy) = pose.yaw.sin_cos();
    let base_x = [cy, sy, 0.0];
    let base_y = [-sy, cy, 0.0];
    let base_z = [0.0, 0.0, 1.0];
    let roll = |f: Frame, a: f64| Frame {
        x: rotate(f.x, f.y, a),
        y: f.y,
        z: rotate(f.z, f.y, a),
    };
    let fp = roll(
        Frame {
            x: base_x,
            y: base_y,
            z: base_z,
        },
        pose.pelvis_roll,
    );
    let rx = |v: V3| {
        [
            v[0],
            v[1] * beta.cos() - v[2] * beta.sin(),
            v[1] * beta.sin() + v[2] * beta.cos(),
        ]
    };
    let ft0 = Frame {
        x: rx(base_x),
        y: rx(base_y),
        z: rx(base_z),
    };
    let ft = roll(ft0, pose.thorax_roll);

    // Side-by-side capsule offsets, and the axis height that rests the lowest capsule on the bed.
    let n = body.trunk_capsules;
    let offsets = |width: f64, rad: f64| -> Vec<f64> {
        if n == 1 {
            return vec![0.0];
        }
        let span = (width - 2.0 * rad).max(0.0);
        (0..n)
            .map(|k| (k as f64 / (n as f64 - 1.0) - 0.5) * span)
            .collect()
    };
    let off_p = offsets(body.pelvis_width_m, r[PELVIS]);
    let off_t = offsets(body.thorax_width_m, r[THORAX]);
    let lift = |f: &Frame, offs: &[f64], normal: V3, rad: f64| -> f64 {
        rad + offs
            .iter()
            .map(|o| -o * dot(f.x, normal))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let w_p = lift(&fp, &off_p, [0.0, 0.0, 1.0], r[PELVIS]);
    let w_t = lift(
        &ft,
        &off_t,
        bed.normal(super::bed::Plane::HeadRest),
        r[THORAX],
    );

    // Lumbar joint L on the flat section; the thorax axis on the head rest's line.
    let y_l = match placement {
        Placement::HeadClearance(c) => {
            let top = mat.row_to_y(-0.5);
            top - c - (body.abdomen_m + body.thorax_m + body.neck_m + 0.5 * body.head_m + r[HEAD])
        }
        Placement::LumbarBeforeHinge(c) => bed.hinge_y_m - c,
    } + pose.dy_m;
    let l = [x0, y_l, w_p];
    // Tb = C + s·ft.y with |Tb − L| = abdomen length, C on the head-rest line through x0.
    let c0 = axpy([x0, bed.hinge_y_m, 0.0], w_t, bed.n_hr);
    let lc = sub(c0, l);
    let bq = dot(lc, ft0.y);
    let cq = dot(lc, lc) - body.abdomen_m * body.abdomen_m;
    let disc = bq * bq - cq;
    let s_tb = if disc >= 0.0 { -bq + disc.sqrt() } else { -bq };
    let tb = axpy(c0, s_tb, ft0.y);
    let neck = axpy(tb, body.thorax_m, ft.y);
    let p_hip = axpy(l, -body.pelvis_m, fp.y);

    // Trunk capsules.
    for (k, o) in off_p.iter().enumerate() {
        let _ = k;
        let a = axpy(axpy(p_hip, -body.buttock_m, fp.y), *o, fp.x);
        let b = axpy(l, *o, fp.x);
        caps.push((PELVIS, Capsule { a, b, r: r[PELVIS] }));
    }
    for o in &off_t {
        caps.push((
            THORAX,
            Capsule {
                a: axpy(tb, *o, ft.x),
                b: axpy(neck, *o, ft.x),
                r: r[THORAX],
            },
        ));
    }
    // Abdomen: between the pelvis and the thorax, raised by the lordosis.
    {
        let fx = unit_or(add(fp.x, ft.x), fp.x);
        let offs_a: Vec<f64> = off_p
            .iter()
            .zip(&off_t)
            .map(|(a, b)| 0.5 * (a + b))
            .collect();
        let mut ab: Vec<Capsule> = offs_a
            .iter()
            .map(|o| Capsule {
                a: axpy(l, *o, fx),
                b: axpy(tb, *o, fx),
                r: r[ABDOMEN],
            })
            .collect();
        let min_clear = ab
            .iter()
            .map(|c| cap_clear(bed, c))
            .fold(f64::INFINITY, f64::min);
        let nrm = unit_or(add(fp.z, ft.z), fp.z);
        let up = body.lordosis_m - min_clear;
        for c in &mut ab {
            c.a = axpy(c.a, up, nrm);
            c.b = axpy(c.b, up, nrm);
        }
        caps.extend(ab.into_iter().map(|c| (ABDOMEN, c)));
    }

    // Head: nodded until the back of the head rests on the bed, then the pose's own nod and turn.
    let head_dir = |nod: f64| -> V3 {
        let d = rotate(ft.y, ft.x, nod);
        rotate(d, ft.z, pose.head_yaw)
    };
    let head_cap = |nod: f64| -> Capsule {
        let d = head_dir(nod);
        let c = axpy(neck, body.neck_m, d);
        Capsule {
            a: axpy(c, -0.5 * body.head_m, d),
            b: axpy(c, 0.5 * body.head_m, d),
            r: r[HEAD],
        }
    };
    // A positive nod lifts the head off the bed (clearance increases with it).
    let nod_rest = drape(-0.9, 0.9, |a| cap_clear(bed, &head_cap(a)));
    let nod = nod_rest + pose.head_nod;
    let hc = head_cap(nod);
    caps.push((HEAD, hc));
    let hd = head_dir(nod);
    let head_centre = scale(add(hc.a, hc.b), 0.5);
    let head_front = unit_or(ortho(ft.z, hd), ft.z);

    let mut markers = [[0.0; 3]; 10];
    let mr = body.marker_radius_m;
    markers[0] = axpy(
        head_centre,
        r[HEAD] + mr,
        unit_or(add(head_front, scale(hd, 0.45)), head_front),
    );
    let chest_axis = axpy(tb, 0.6 * body.thorax_m, ft.y);
    // The sternum: one thorax radius in front of the spine's axis.
    markers[1] = axpy(chest_axis, r[THORAX] + mr, ft.z);

    let mut joints = [[0.0; 3]; 5];
    joints[0] = neck;

    // Arms.
    for side in 0..2 {
        let sg = SIDE_SIGN[side];
        let sh = axpy(
            axpy(neck, -0.025 * body.height_m, ft.y),
            sg * 0.425 * body.shoulder_width_m,
            ft.x,
        );
        joints[1 + side] = sh;
        let ap = &pose.arms[side];
        let seg_dir = |d: &Dir, from: V3, len: f64, rad: f64| -> V3 {
            match d.el {
                Elev::Rad(e) => ft.dir(side, d.az, e),
                Elev::Rest => {
                    let e = drape(REST_LO, REST_HI, |e| {
                        bed.clearance(axpy(from, len, ft.dir(side, d.az, e))) - rad
                    });
                    ft.dir(side, d.az, e)
                }
            }
        };
        let u = seg_dir(&ap.upper, sh, body.upper_arm_m, r[UPPER_ARM[side]]);
        let e = axpy(sh, body.upper_arm_m, u);
        caps.push((
            UPPER_ARM[side],
            Capsule {
                a: sh,
                b: e,
                r: r[UPPER_ARM[side]],
            },
        ));
        let f = seg_dir(&ap.fore, e, body.forearm_m, r[FOREARM[side]]);
        let w = axpy(e, body.forearm_m, f);
        caps.push((
            FOREARM[side],
            Capsule {
                a: e,
                b: w,
                r: r[FOREARM[side]],
            },
        ));
        // Hand: wrist flexion toward the palm (the back of the forearm faces the front).
        let palm = unit_or(ortho(scale(ft.z, -1.0), f), scale(ft.y, -1.0));
        let hl = 0.8 * body.hand_m;
        let hand_at = |flex: f64| -> V3 { add(scale(f, flex.cos()), scale(palm, flex.sin())) };
        let hflex = if matches!(ap.fore.el, Elev::Rest) {
            // A resting hand lies on the bed.
            -drape(-1.2, 1.2, |a| {
                bed.clearance(axpy(w, hl, hand_at(-a))) - r[HAND[side]]
            })
        } else {
            ap.wrist_flex
        };
        let hdir = hand_at(hflex);
        caps.push((
            HAND[side],
            Capsule {
                a: w,
                b: axpy(w, hl, hdir),
                r: r[HAND[side]],
            },
        ));
        let lat = unit_or(
            add(ortho(scale(ft.x, sg), u), scale(ortho(ft.z, u), 0.3)),
            ft.z,
        );
        markers[2 + side] = axpy(e, r[UPPER_ARM[side]] + mr, lat);
        let dors = unit_or(
            add(ortho(ft.z, f), scale(ortho(scale(ft.x, sg), f), 0.3)),
            ft.z,
        );
        markers[4 + side] = axpy(w, r[FOREARM[side]] + mr, dors);
    }

    // Legs.
    for side in 0..2 {
        let sg = SIDE_SIGN[side];
        let hip = axpy(p_hip, sg * 0.5 * body.hip_joint_m, fp.x);
        joints[3 + side] = hip;
        let lp = &pose.legs[side];
        let foot_caps = |a: V3, sd: V3, ankle: f64| -> Capsule {
            let front = unit_or(ortho(fp.z, sd), fp.z);
            let fd = add(scale(front, ankle.cos()), scale(sd, ankle.sin()));
            let fl = 0.85 * body.foot_m;
            Capsule {
                a: axpy(a, -0.22 * fl, fd),
                b: axpy(a, 0.78 * fl, fd),
                r: r[FOOT[side]],
            }
        };
        let th = match lp.thigh.el {
            Elev::Rad(e) => fp.dir(side, lp.thigh.az, e),
            Elev::Rest => {
                let e = drape(REST_LO, REST_HI, |e| {
                    bed.clearance(axpy(hip, body.thigh_m, fp.dir(side, lp.thigh.az, e)))
                        - r[THIGH[side]]
                });
                fp.dir(side, lp.thigh.az, e)
            }
        };
        let k = axpy(hip, body.thigh_m, th);
        caps.push((
            THIGH[side],
            Capsule {
                a: hip,
                b: k,
                r: r[THIGH[side]],
            },
        ));
        let sd = match lp.shank.el {
            Elev::Rad(e) => fp.dir(side, lp.shank.az, e),
            Elev::Rest => {
                let e = drape(REST_LO, REST_HI, |e| {
                    let d = fp.dir(side, lp.shank.az, e);
                    let a = axpy(k, body.shank_m, d);
                    let fc = foot_caps(a, d, lp.ankle_flex);
                    (bed.clearance(a) - r[SHANK[side]]).min(cap_clear(bed, &fc))
                });
                fp.dir(side, lp.shank.az, e)
            }
        };
        let a = axpy(k, body.shank_m, sd);
        caps.push((
            SHANK[side],
            Capsule {
                a: k,
                b: a,
                r: r[SHANK[side]],
            },
        ));
        caps.push((FOOT[side], foot_caps(a, sd, lp.ankle_flex)));
        let front = unit_or(add(ortho(fp.z, th), ortho(fp.z, sd)), fp.z);
        markers[6 + side] = axpy(k, r[THIGH[side]] + mr, front);
        let lat = unit_or(ortho(scale(fp.x, sg), sd), fp.z);
        markers[8 + side] = axpy(a, r[SHANK[side]] + mr, lat);
    }
    let _ = norm;
    // Bony prominences: the sacrum on the spine a little above the hip joints, the heels at
    // the back end of the feet and the lower legs, the scapulae on the upper back either side of the spine, the
    // occiput under the head's centre.
    let mut bony = Vec::new();
    let mut add_bony = |segment: usize, kind: usize, at: V3| {
        if body.bony_gain[kind] > 0.0 {
            bony.push(Prominence {
                segment,
                kind,
                at,
                gain: body.bony_gain[kind],
            });
        }
    };
    add_bony(PELVIS, 0, axpy(p_hip, 0.4 * body.pelvis_m, fp.y));
    // The heel is the back of the foot and the end of the lower leg, which rests on it.
    for (k, c) in &caps {
        if FOOT.contains(k) {
            add_bony(*k, 1, c.a);
        } else if SHANK.contains(k) {
            // Where the lower leg's capsule meets the bed beside the heel: short of the
            // ankle joint, before the capsule's end cap curves up.
            add_bony(*k, 1, axpy(c.a, 0.92, sub(c.b, c.a)));
        }
    }
    let scap = axpy(tb, 0.65 * body.thorax_m, ft.y);
    for sg in SIDE_SIGN {
        add_bony(THORAX, 2, axpy(scap, sg * 0.22 * body.thorax_width_m, ft.x));
    }
    add_bony(HEAD, 3, head_centre);
    Posed {
        capsules: caps,
        markers,
        joints_true: joints,
        bony,
    }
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
