//! The kinematic head's skeleton (docs/original-code.md §5): decoding the 40 network outputs into
//! 20 clamped angles (§5.2), 17 link lengths and the root (§5.3), the forward kinematics of §5.4
//! written with burn tensor ops (so the joint error backpropagates through it), and the
//! ground-truth link lengths of §5.5.
//!
//! Units: metres for positions and lengths; angles 0–17 are network units of 100° (θ = D·α,
//! D = 100·π/180), angles 18–19 (the torso pitches φu, φl) are radians.

use burn_tensor::Tensor;
use ndarray::{Array2, Array3};

/// Number of angular DOFs, links, and kinematic outputs (20 + 17 + 3).
pub const N_ANGLES: usize = 20;
pub const N_LINKS: usize = 17;
pub const N_KIN_OUT: usize = N_ANGLES + N_LINKS + 3;

/// Radians per network angle unit (§5.2).
pub const D_RAD: f64 = 100.0 * std::f64::consts::PI / 180.0;

/// Per-angle (offset, clamp) in network units (§5.2 table); `None` = no clamp. Indices 18 and 19
/// are radians (no D factor).
pub const ANGLE_OFFSET: [f64; N_ANGLES] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 1.5, 0.0, 0.0, 0.0, 0.0, -0.6, -0.6, -0.6, -0.6, 1.5, 1.5,
    0.2, 0.0,
];
pub const ANGLE_CLAMP: [Option<(f64, f64)>; N_ANGLES] = [
    Some((-1.8, 1.8)),
    Some((-1.8, 1.8)),
    Some((-1.35, 1.35)),
    Some((-1.35, 1.35)),
    Some((-1.35, 1.35)),
    Some((-1.35, 1.35)),
    Some((0.2, 1.8)),
    Some((0.2, 1.8)),
    None,
    None,
    Some((-1.8, 1.8)),
    Some((-1.8, 1.8)),
    Some((-1.8, 0.0)),
    Some((-1.8, 0.0)),
    Some((-1.35, 1.35)),
    Some((-1.35, 1.35)),
    Some((0.2, 1.8)),
    Some((0.2, 1.8)),
    Some((-0.5, 1.3)),
    Some((-1.3, 0.5)),
];

/// Link-length offsets m_k in metres (§5.3), in link order.
pub const LINK_OFFSET_M: [f64; N_LINKS] = [
    0.10, 0.26, 0.17, 0.17, 0.28, 0.28, 0.19, 0.19, 0.28, 0.14, 0.19, 0.10, 0.10, 0.40, 0.40, 0.30,
    0.30,
];
pub const LINK_NAMES: [&str; N_LINKS] = [
    "chest_upper_spine",
    "upper_spine_neck",
    "neck_r_shoulder",
    "neck_l_shoulder",
    "r_upper_arm",
    "l_upper_arm",
    "r_forearm",
    "l_forearm",
    "neck_head",
    "chest_lower_spine",
    "lower_spine_pelvis",
    "pelvis_r_hip",
    "pelvis_l_hip",
    "r_thigh",
    "l_thigh",
    "r_shin",
    "l_shin",
];
/// L/R link pairs swapped by a left–right flip (§3.4).
pub const LINK_FLIP_PAIRS: [(usize, usize); 6] =
    [(2, 3), (4, 5), (6, 7), (11, 12), (13, 14), (15, 16)];
/// Root offset (m), also the direct head's per-joint output offset (§4.2, §5.3).
pub const ROOT_OFFSET_M: [f64; 3] = [0.6, 1.3, 0.1];

/// The unlabelled points the FK also returns (§5.1), in this order.
pub const EXTRA_JOINT_NAMES: [&str; 8] = [
    "neck",
    "r_shoulder",
    "l_shoulder",
    "upper_spine",
    "lower_spine",
    "pelvis",
    "r_hip",
    "l_hip",
];

/// Which upper-arm length the right-wrist equation uses (§5.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RightWrist {
    /// ℓ4, the right upper arm (the intended model).
    #[default]
    Intended,
    /// ℓ5, the left upper arm, as the original code.
    Original,
}

/// A batch of 3-vectors as three [B, 1] columns.
#[derive(Clone)]
pub struct V3 {
    pub x: Tensor<2>,
    pub y: Tensor<2>,
    pub z: Tensor<2>,
}

impl V3 {
    fn add(&self, o: &V3) -> V3 {
        V3 {
            x: self.x.clone() + o.x.clone(),
            y: self.y.clone() + o.y.clone(),
            z: self.z.clone() + o.z.clone(),
        }
    }
    /// Rotation about x by the angle with cosine `c` and sine `s`.
    fn rx(&self, c: &Tensor<2>, s: &Tensor<2>) -> V3 {
        V3 {
            x: self.x.clone(),
            y: c.clone() * self.y.clone() - s.clone() * self.z.clone(),
            z: s.clone() * self.y.clone() + c.clone() * self.z.clone(),
        }
    }
    fn ry(&self, c: &Tensor<2>, s: &Tensor<2>) -> V3 {
        V3 {
            x: c.clone() * self.x.clone() + s.clone() * self.z.clone(),
            y: self.y.clone(),
            z: c.clone() * self.z.clone() - s.clone() * self.x.clone(),
        }
    }
    fn rz(&self, c: &Tensor<2>, s: &Tensor<2>) -> V3 {
        V3 {
            x: c.clone() * self.x.clone() - s.clone() * self.y.clone(),
            y: s.clone() * self.x.clone() + c.clone() * self.y.clone(),
            z: self.z.clone(),
        }
    }
    /// [B, 3].
    fn cat(&self) -> Tensor<2> {
        Tensor::cat(vec![self.x.clone(), self.y.clone(), self.z.clone()], 1)
    }
}

/// Decoded kinematic outputs.
pub struct Decoded {
    /// [B, 20]: θ in radians (D·α for 0–17, α for 18–19).
    pub angles_rad: Tensor<2>,
    /// [B, 17] network lengths (outputs + offsets), metres.
    pub lengths_m: Tensor<2>,
    /// [B, 3] root (chest) position, metres.
    pub root_m: Tensor<2>,
}

/// Decode the 40 raw outputs [B, 40] (§5.2, §5.3): offsets, hard clamps (zero gradient outside
/// the range, as `torch.clamp`), the D factor; lengths and root plus their offsets.
pub fn decode(out: Tensor<2>) -> Decoded {
    let dev = out.device();
    let mut cols = Vec::with_capacity(N_ANGLES);
    for i in 0..N_ANGLES {
        let mut a = out.clone().narrow(1, i, 1).add_scalar(ANGLE_OFFSET[i]);
        if let Some((lo, hi)) = ANGLE_CLAMP[i] {
            a = a.clamp(lo, hi);
        }
        if i < 18 {
            a = a.mul_scalar(D_RAD);
        }
        cols.push(a);
    }
    let angles_rad = Tensor::cat(cols, 1);
    let loff: Vec<f32> = LINK_OFFSET_M.iter().map(|&v| v as f32).collect();
    let loff = Tensor::<2>::from_data(burn_tensor::TensorData::new(loff, [1, N_LINKS]), &dev);
    let lengths_m = out.clone().narrow(1, N_ANGLES, N_LINKS) + loff;
    let roff: Vec<f32> = ROOT_OFFSET_M.iter().map(|&v| v as f32).collect();
    let roff = Tensor::<2>::from_data(burn_tensor::TensorData::new(roff, [1, 3]), &dev);
    let root_m = out.narrow(1, N_ANGLES + N_LINKS, 3) + roff;
    Decoded {
        angles_rad,
        lengths_m,
        root_m,
    }
}

/// FK output: the 10 labelled joints in marker order and the unlabelled ones.
pub struct FkOut {
    /// [B, 10, 3] metres: head, chest, r/l elbow, r/l wrist, r/l knee, r/l ankle.
    pub joints_m: Tensor<3>,
    /// [B, 8, 3] metres, `EXTRA_JOINT_NAMES` order.
    pub extra_m: Tensor<3>,
}

/// The cosine and sine of each entry of a [B, 1] column of angles.
fn cos_sin(a: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
    (a.clone().cos(), a.sin())
}

/// A limb's rotations in forward kinematics: the chain R_outer · R_yaw · R_pitch applied to the
/// upper segment, and with the extra roll+yaw rotation about x to the lower segment.
struct Limb {
    c_pitch: Tensor<2>,
    s_pitch: Tensor<2>,
    c_yaw: Tensor<2>,
    s_yaw: Tensor<2>,
    c_roll: Tensor<2>,
    s_roll: Tensor<2>,
}

impl Limb {
    /// The cosines and sines of the pitch, yaw and roll+yaw angles, in that order.
    fn new(pitch: Tensor<2>, yaw: Tensor<2>, roll_plus_yaw: Tensor<2>) -> Limb {
        let (c_pitch, s_pitch) = cos_sin(pitch);
        let (c_yaw, s_yaw) = cos_sin(yaw);
        let (c_roll, s_roll) = cos_sin(roll_plus_yaw);
        Limb {
            c_pitch,
            s_pitch,
            c_yaw,
            s_yaw,
            c_roll,
            s_roll,
        }
    }

    /// `vec` rotated through the limb's chain (first by the roll when `with_roll`, for the lower
    /// segment), then by the girdle's rotation about x with cosine `co` and sine `so`.
    fn chain(&self, vec: V3, with_roll: bool, co: &Tensor<2>, so: &Tensor<2>) -> V3 {
        let mut w = vec;
        if with_roll {
            w = w.rx(&self.c_roll, &self.s_roll);
        }
        w.rz(&self.c_pitch, &self.s_pitch)
            .ry(&self.c_yaw, &self.s_yaw)
            .rx(co, so)
    }
}

/// Forward kinematics of §5.4 (the STVL equations). `angles_rad` [B, 20] (already decoded),
/// `lengths_m` [B, 17], `root_m` [B, 3].
pub fn forward_kinematics(
    angles_rad: Tensor<2>,
    lengths_m: Tensor<2>,
    root_m: Tensor<2>,
    wrist: RightWrist,
) -> FkOut {
    let b = angles_rad.dims()[0];
    let dev = angles_rad.device();
    let th = |i: usize| angles_rad.clone().narrow(1, i, 1);
    let l = |k: usize| lengths_m.clone().narrow(1, k, 1);
    let zero = Tensor::<2>::zeros([b, 1], &dev);
    let v = |x: Tensor<2>, y: Tensor<2>, z: Tensor<2>| V3 { x, y, z };
    let cs = cos_sin;
    let t = v(
        root_m.clone().narrow(1, 0, 1),
        root_m.clone().narrow(1, 1, 1),
        root_m.narrow(1, 2, 1),
    );
    let (cu, su) = cs(th(18));
    let (cl, sl) = cs(th(19));
    // Spine and girdles.
    let upper_spine = v(t.x.clone(), t.y.clone(), t.z.clone() - l(0));
    let lower_spine = v(t.x.clone(), t.y.clone(), t.z.clone() - l(9));
    let neck = v(
        t.x.clone(),
        t.y.clone() + l(1) * cu.clone(),
        t.z.clone() + l(1) * su.clone() - l(0),
    );
    let pelvis = v(
        t.x.clone(),
        t.y.clone() - l(10) * cl.clone(),
        t.z.clone() + l(10) * sl.clone() - l(9),
    );
    let s_r = v(neck.x.clone() - l(2), neck.y.clone(), neck.z.clone());
    let s_l = v(neck.x.clone() + l(3), neck.y.clone(), neck.z.clone());
    let g_r = v(pelvis.x.clone() - l(11), pelvis.y.clone(), pelvis.z.clone());
    let g_l = v(pelvis.x.clone() + l(12), pelvis.y.clone(), pelvis.z.clone());
    // Head.
    let (c8, s8) = cs(th(8));
    let (c9, s9) = cs(th(9));
    let hd = v(s8 * s9.clone(), c8 * s9, c9).rx(&cu, &su);
    let l8 = l(8);
    let head = neck.add(&v(hd.x * l8.clone(), hd.y * l8.clone(), hd.z * l8));
    let limb = Limb::new;
    let chain = Limb::chain;
    let neg = |a: Tensor<2>| a.neg();
    // Right arm: Q_r = Rx(φu)·Ry(θ4)·Rz(−θ2); lower segment rotated by Rx(−(θ0 + θ4)).
    let ra = limb(neg(th(2)), th(4), neg(th(0) + th(4)));
    let e_r = s_r.add(&chain(
        &ra,
        v(neg(l(4)), zero.clone(), zero.clone()),
        false,
        &cu,
        &su,
    ));
    let ua_r = match wrist {
        RightWrist::Intended => l(4),
        RightWrist::Original => l(5),
    };
    let (c6, s6) = cs(th(6));
    let w_r = s_r.add(&chain(
        &ra,
        v(neg(ua_r) + l(6) * c6, zero.clone(), l(6) * s6),
        true,
        &cu,
        &su,
    ));
    // Left arm: Q_l = Rx(φu)·Ry(−θ5)·Rz(θ3); Rx(−(θ1 + θ5)).
    let la = limb(th(3), neg(th(5)), neg(th(1) + th(5)));
    let e_l = s_l.add(&chain(
        &la,
        v(l(5), zero.clone(), zero.clone()),
        false,
        &cu,
        &su,
    ));
    let (c7, s7) = cs(th(7));
    let w_l = s_l.add(&chain(
        &la,
        v(l(5) - l(7) * c7, zero.clone(), l(7) * s7),
        true,
        &cu,
        &su,
    ));
    // Right leg: U_r = Rx(φl)·Ry(−θ14)·Rz(−θ12); Rx(−(θ10 + θ14)).
    let rl = limb(neg(th(12)), neg(th(14)), neg(th(10) + th(14)));
    let k_r = g_r.add(&chain(
        &rl,
        v(neg(l(13)), zero.clone(), zero.clone()),
        false,
        &cl,
        &sl,
    ));
    let (c16, s16) = cs(th(16));
    let a_r = g_r.add(&chain(
        &rl,
        v(neg(l(13)) + l(15) * c16, zero.clone(), l(15) * s16),
        true,
        &cl,
        &sl,
    ));
    // Left leg: U_l = Rx(φl)·Ry(θ15)·Rz(θ13); Rx(−(θ11 + θ15)).
    let ll = limb(th(13), th(15), neg(th(11) + th(15)));
    let k_l = g_l.add(&chain(
        &ll,
        v(l(14), zero.clone(), zero.clone()),
        false,
        &cl,
        &sl,
    ));
    let (c17, s17) = cs(th(17));
    let a_l = g_l.add(&chain(
        &ll,
        v(l(14) - l(16) * c17, zero.clone(), l(16) * s17),
        true,
        &cl,
        &sl,
    ));

    let joints = [&head, &t, &e_r, &e_l, &w_r, &w_l, &k_r, &k_l, &a_r, &a_l];
    let joints_m = Tensor::cat(joints.iter().map(|p| p.cat()).collect(), 1).reshape([b, 10, 3]);
    let extra = [
        &neck,
        &s_r,
        &s_l,
        &upper_spine,
        &lower_spine,
        &pelvis,
        &g_r,
        &g_l,
    ];
    let extra_m = Tensor::cat(extra.iter().map(|p| p.cat()).collect(), 1).reshape([
        b,
        EXTRA_JOINT_NAMES.len(),
        3,
    ]);
    FkOut { joints_m, extra_m }
}

/// Ground-truth link lengths (§5.5) of each frame, N×17 metres, from the markers (N×10×3, m),
/// the participant's height h (m) and the bed angle β (degrees).
pub fn link_lengths_gt(
    markers_m: &Array3<f32>,
    height_m: &[f32],
    bed_angle_deg: &[f32],
) -> Array2<f32> {
    let n = markers_m.shape()[0];
    let mut out = Array2::<f32>::zeros((n, N_LINKS));
    for i in 0..n {
        let m = |j: usize| {
            [
                markers_m[[i, j, 0]] as f64,
                markers_m[[i, j, 1]] as f64,
                markers_m[[i, j, 2]] as f64,
            ]
        };
        let dist = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let h = height_m[i] as f64;
        let beta = (bed_angle_deg[i] as f64).to_radians();
        let t = m(1);
        let u0 = 0.10;
        let u1 = 0.2065 * h - 0.0529;
        let u2 = 0.13454 * h - 0.03547;
        let nk = [
            t[0],
            t[1] + u1 * (0.75 * beta).cos(),
            t[2] + u1 * (0.75 * beta).sin() - u0,
        ];
        let s_r = [nk[0] - u2, nk[1], nk[2]];
        let s_l = [nk[0] + u2, nk[1], nk[2]];
        let l0 = 0.14;
        let l1 = 0.1549 * h - 0.03968;
        let l2 = 0.08072 * h - 0.02128;
        let p = [
            t[0],
            t[1] - l1 * (0.6 * beta).cos(),
            t[2] - l0 - l1 * (0.6 * beta).sin(),
        ];
        let g_r = [p[0] - l2, p[1], p[2]];
        let g_l = [p[0] + l2, p[1], p[2]];
        let v = [
            u0,
            u1,
            u2,
            u2,
            dist(m(2), s_r),
            dist(m(3), s_l),
            dist(m(4), m(2)),
            dist(m(5), m(3)),
            dist(m(0), nk),
            l0,
            l1,
            l2,
            l2,
            dist(m(6), g_r),
            dist(m(7), g_l),
            dist(m(8), m(6)),
            dist(m(9), m(7)),
        ];
        for k in 0..N_LINKS {
            out[[i, k]] = v[k] as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn_tensor::{Device, TensorData};

    fn t2(v: Vec<f32>, b: usize, c: usize, dev: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, [b, c]), dev)
    }
    fn vec3(t: &Tensor<3>) -> Vec<f32> {
        t.to_data().try_to_vec::<f32>().expect("f32")
    }
    fn lens() -> Vec<f32> {
        vec![
            0.1, 0.26, 0.17, 0.18, 0.28, 0.27, 0.21, 0.20, 0.3, 0.14, 0.2, 0.10, 0.11, 0.41, 0.43,
            0.42, 0.40,
        ]
    }

    #[test]
    fn straight_limbs_at_zero_angles() {
        // All angles zero except elbows and knees at 180° (straight): arms along −x/+x from the
        // shoulders, legs along ∓x from the hips, head straight up from the neck.
        let dev = Device::flex();
        let mut a = vec![0f32; N_ANGLES];
        for i in [6, 7, 16, 17] {
            a[i] = std::f32::consts::PI;
        }
        let l = lens();
        let root = vec![0.5f32, 1.0, 0.2];
        let fk = forward_kinematics(
            t2(a, 1, 20, &dev),
            t2(l.clone(), 1, 17, &dev),
            t2(root.clone(), 1, 3, &dev),
            RightWrist::Intended,
        );
        let j = vec3(&fk.joints_m);
        let e = vec3(&fk.extra_m);
        let p = |v: &[f32], k: usize| [v[3 * k], v[3 * k + 1], v[3 * k + 2]];
        let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-5);
        let neck = [0.5, 1.0 + l[1], 0.2 - l[0]];
        let pelvis = [0.5, 1.0 - l[10], 0.2 - l[9]];
        assert!(close(p(&e, 0), neck));
        assert!(close(p(&e, 5), pelvis));
        assert!(close(p(&j, 1), [0.5, 1.0, 0.2]), "chest = root");
        assert!(close(p(&j, 0), [neck[0], neck[1], neck[2] + l[8]]), "head");
        let sr = [neck[0] - l[2], neck[1], neck[2]];
        let sl = [neck[0] + l[3], neck[1], neck[2]];
        assert!(close(p(&j, 2), [sr[0] - l[4], sr[1], sr[2]]), "r elbow");
        assert!(
            close(p(&j, 4), [sr[0] - l[4] - l[6], sr[1], sr[2]]),
            "r wrist"
        );
        assert!(close(p(&j, 3), [sl[0] + l[5], sl[1], sl[2]]), "l elbow");
        assert!(
            close(p(&j, 5), [sl[0] + l[5] + l[7], sl[1], sl[2]]),
            "l wrist"
        );
        let gr = [pelvis[0] - l[11], pelvis[1], pelvis[2]];
        let gl = [pelvis[0] + l[12], pelvis[1], pelvis[2]];
        assert!(close(p(&j, 6), [gr[0] - l[13], gr[1], gr[2]]), "r knee");
        assert!(
            close(p(&j, 8), [gr[0] - l[13] - l[15], gr[1], gr[2]]),
            "r ankle"
        );
        assert!(close(p(&j, 7), [gl[0] + l[14], gl[1], gl[2]]), "l knee");
        assert!(
            close(p(&j, 9), [gl[0] + l[14] + l[16], gl[1], gl[2]]),
            "l ankle"
        );
    }

    #[test]
    fn original_right_wrist_uses_the_left_upper_arm() {
        let dev = Device::flex();
        let mut a = vec![0f32; N_ANGLES];
        a[6] = std::f32::consts::PI;
        let l = lens();
        let run = |w| {
            let fk = forward_kinematics(
                t2(a.clone(), 1, 20, &dev),
                t2(l.clone(), 1, 17, &dev),
                t2(vec![0.0; 3], 1, 3, &dev),
                w,
            );
            vec3(&fk.joints_m)
        };
        let (i, o) = (run(RightWrist::Intended), run(RightWrist::Original));
        // Right wrist x differs by ℓ5 − ℓ4 (the upper arm is along −x); the elbow does not.
        assert!(
            ((o[12] - i[12]) - (l[4] - l[5])).abs() < 1e-6,
            "{} {}",
            o[12],
            i[12]
        );
        assert_eq!(o[6], i[6]);
    }

    #[test]
    fn elbow_pitch_matches_the_explicit_form() {
        // E_r − S_r = Rx(φu)·ℓ4·(−cos θ2·cos θ4, sin θ2, cos θ2·sin θ4) (§5.4).
        let dev = Device::flex();
        let mut a = vec![0f32; N_ANGLES];
        let (t2_, t4, pu) = (0.3f32, -0.4f32, 0.25f32);
        a[2] = t2_;
        a[4] = t4;
        a[18] = pu;
        let l = lens();
        let fk = forward_kinematics(
            t2(a, 1, 20, &dev),
            t2(l.clone(), 1, 17, &dev),
            t2(vec![0.0; 3], 1, 3, &dev),
            RightWrist::Intended,
        );
        let j = vec3(&fk.joints_m);
        let e = vec3(&fk.extra_m);
        let v = [
            -t2_.cos() * t4.cos() * l[4],
            t2_.sin() * l[4],
            t2_.cos() * t4.sin() * l[4],
        ];
        let r = [
            v[0],
            pu.cos() * v[1] - pu.sin() * v[2],
            pu.sin() * v[1] + pu.cos() * v[2],
        ];
        for k in 0..3 {
            assert!((j[6 + k] - e[3 + k] - r[k]).abs() < 1e-5);
        }
    }

    #[test]
    fn decode_applies_offsets_and_clamps() {
        let dev = Device::flex();
        let mut o = vec![0f32; N_KIN_OUT];
        o[0] = 5.0; // roll clamps to 1.8
        o[6] = -5.0; // elbow: −5 + 1.5 clamps to 0.2
        o[12] = 1.0; // hip pitch: 1 − 0.6 = 0.4 clamps to 0
        o[8] = 3.0; // neck yaw: no clamp
        o[18] = 0.0; // φu = 0.2 rad
        o[19] = -2.0; // φl clamps to −1.3 rad
        o[20] = 0.01;
        o[37] = 0.1;
        let d = decode(t2(o, 1, N_KIN_OUT, &dev));
        let a = d.angles_rad.to_data().try_to_vec::<f32>().unwrap();
        let dr = D_RAD as f32;
        assert!((a[0] - 1.8 * dr).abs() < 1e-6);
        assert!((a[6] - 0.2 * dr).abs() < 1e-6);
        assert!(a[12].abs() < 1e-7);
        assert!((a[8] - 3.0 * dr).abs() < 1e-5);
        assert!((a[18] - 0.2).abs() < 1e-7);
        assert!((a[19] + 1.3).abs() < 1e-7);
        assert!((a[16] - 1.5 * dr).abs() < 1e-6);
        let l = d.lengths_m.to_data().try_to_vec::<f32>().unwrap();
        assert!((l[0] - 0.11).abs() < 1e-6 && (l[13] - 0.40).abs() < 1e-6);
        let r = d.root_m.to_data().try_to_vec::<f32>().unwrap();
        assert!((r[0] - 0.7).abs() < 1e-6 && (r[1] - 1.3).abs() < 1e-6);
    }

    #[test]
    fn gradients_flow_through_fk_and_match_finite_differences() {
        let dev = Device::flex().autodiff();
        let base: Vec<f32> = (0..N_KIN_OUT)
            .map(|i| 0.05 * ((i as f32 * 1.7).sin()))
            .collect();
        let target: Vec<f32> = (0..30)
            .map(|i| 0.5 + 0.3 * ((i as f32 * 0.9).cos()))
            .collect();
        let loss_of = |o: Tensor<2>| -> Tensor<1> {
            let d = decode(o);
            let fk = forward_kinematics(d.angles_rad, d.lengths_m, d.root_m, RightWrist::Intended);
            let tg = Tensor::<3>::from_data(
                TensorData::new(target.clone(), [1, 10, 3]),
                &fk.joints_m.device(),
            );
            (fk.joints_m - tg).powf_scalar(2.0).sum_dim(2).sqrt().sum()
        };
        let x = t2(base.clone(), 1, N_KIN_OUT, &dev).require_grad();
        let loss = loss_of(x.clone());
        let grads = loss.backward();
        let g = x
            .grad(&grads)
            .expect("grad")
            .to_data()
            .try_to_vec::<f32>()
            .unwrap();
        let pdev = Device::flex();
        let eval = |v: Vec<f32>| loss_of(t2(v, 1, N_KIN_OUT, &pdev)).into_scalar::<f32>() as f64;
        // A few angles (shoulder pitch, elbow, hip yaw, torso pitch), a length and the root.
        for &i in &[2usize, 6, 14, 18, 24, 38] {
            let h = 1e-2f32;
            let mut p = base.clone();
            p[i] += h;
            let mut m = base.clone();
            m[i] -= h;
            let fd = (eval(p) - eval(m)) / (2.0 * h as f64);
            assert!(
                (fd - g[i] as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                "output {i}: fd {fd} vs autodiff {}",
                g[i]
            );
            assert!(g[i].abs() > 1e-4, "output {i} has no gradient");
        }
        // A clamped angle passes no gradient.
        let mut c = base.clone();
        c[0] = 5.0;
        let x = t2(c, 1, N_KIN_OUT, &dev).require_grad();
        let grads = loss_of(x.clone()).backward();
        let g = x
            .grad(&grads)
            .unwrap()
            .to_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(g[0], 0.0);
    }

    #[test]
    fn link_lengths_of_a_flat_pose() {
        // Flat bed, h = 1.6: the arm lengths are the marker distances to the constructed shoulders.
        let mut mk = Array3::<f32>::zeros((1, 10, 3));
        let t = [0.6f32, 1.3, 0.1];
        let h = 1.6f64;
        let u1 = 0.2065 * h - 0.0529;
        let u2 = 0.13454 * h - 0.03547;
        let nk = [t[0] as f64, t[1] as f64 + u1, t[2] as f64 - 0.10];
        for k in 0..3 {
            mk[[0, 1, k]] = t[k];
        }
        mk[[0, 2, 0]] = (nk[0] - u2 - 0.3) as f32;
        mk[[0, 2, 1]] = nk[1] as f32;
        mk[[0, 2, 2]] = nk[2] as f32;
        mk[[0, 4, 0]] = (nk[0] - u2 - 0.3) as f32;
        mk[[0, 4, 1]] = (nk[1] - 0.25) as f32;
        mk[[0, 4, 2]] = nk[2] as f32;
        let l = link_lengths_gt(&mk, &[1.6], &[0.0]);
        assert!((l[[0, 0]] - 0.10).abs() < 1e-6);
        assert!((l[[0, 1]] as f64 - u1).abs() < 1e-6);
        assert!((l[[0, 4]] - 0.3).abs() < 1e-5);
        assert!((l[[0, 6]] - 0.25).abs() < 1e-5);
        assert!((l[[0, 9]] - 0.14).abs() < 1e-6);
    }
    /// At a raised head rest (β = 60°) the constructed neck and pelvis follow the spine at 0.75β
    /// and 0.6β (docs/original-code.md §5.5). The markers are placed at known offsets from the
    /// pseudo-joints written here from the document's formulas, as rotations of the spine links
    /// in the sagittal plane; every one of the 17 lengths must come back.
    #[test]
    fn link_lengths_at_a_raised_head_rest() {
        let (h, beta_deg) = (1.66f64, 60.0f64);
        let b = beta_deg.to_radians();
        let t = [0.55, 1.25, 0.35];
        let (u0, u1, u2) = (0.10, 0.2065 * h - 0.0529, 0.13454 * h - 0.03547);
        let (l0, l1, l2) = (0.14, 0.1549 * h - 0.03968, 0.08072 * h - 0.02128);
        // The spine links as vectors of length u1 and l1 in the (y, z) plane.
        let up = [0.0, u1 * (0.75 * b).cos(), u1 * (0.75 * b).sin()];
        let down = [0.0, -l1 * (0.6 * b).cos(), -l1 * (0.6 * b).sin()];
        let nk = add3(add3(t, up), [0.0, 0.0, -u0]);
        let pv = add3(add3(t, down), [0.0, 0.0, -l0]);
        let s_r = add3(nk, [-u2, 0.0, 0.0]);
        let s_l = add3(nk, [u2, 0.0, 0.0]);
        let g_r = add3(pv, [-l2, 0.0, 0.0]);
        let g_l = add3(pv, [l2, 0.0, 0.0]);
        // Offsets with every component non-zero, so that a wrong anchor moves each distance.
        let off = |len: f64, d: [f64; 3]| {
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            [d[0] * len / n, d[1] * len / n, d[2] * len / n]
        };
        let head = add3(nk, off(0.21, [0.1, 0.7, 0.5]));
        let e_r = add3(s_r, off(0.29, [-0.8, -0.3, 0.4]));
        let e_l = add3(s_l, off(0.28, [0.7, -0.4, 0.5]));
        let w_r = add3(e_r, off(0.24, [-0.2, -0.9, 0.3]));
        let w_l = add3(e_l, off(0.25, [0.3, -0.8, 0.4]));
        let k_r = add3(g_r, off(0.43, [-0.1, -0.9, 0.35]));
        let k_l = add3(g_l, off(0.42, [0.15, -0.85, 0.3]));
        let a_r = add3(k_r, off(0.41, [-0.05, -0.95, -0.2]));
        let a_l = add3(k_l, off(0.40, [0.1, -0.9, -0.25]));
        let markers = [head, t, e_r, e_l, w_r, w_l, k_r, k_l, a_r, a_l];
        let mut mk = Array3::<f32>::zeros((1, 10, 3));
        for (j, m) in markers.iter().enumerate() {
            for k in 0..3 {
                mk[[0, j, k]] = m[k] as f32;
            }
        }
        let want = [
            u0, u1, u2, u2, 0.29, 0.28, 0.24, 0.25, 0.21, l0, l1, l2, l2, 0.43, 0.42, 0.41, 0.40,
        ];
        let got = link_lengths_gt(&mk, &[h as f32], &[beta_deg as f32]);
        for k in 0..N_LINKS {
            // f32 markers of about 1 m: a few µm of rounding.
            assert!(
                (got[[0, k]] as f64 - want[k]).abs() < 5e-6,
                "link {k}: {} m, expected {} m",
                got[[0, k]],
                want[k]
            );
        }
        // At β = 0 the same markers give other arm and leg lengths: the angle matters.
        let flat = link_lengths_gt(&mk, &[h as f32], &[0.0]);
        assert!(
            (flat[[0, 4]] as f64 - 0.29).abs() > 1e-3 && (flat[[0, 13]] as f64 - 0.43).abs() > 1e-3
        );
    }

    // ---- Independent closed forms of §5.4 in plain f64 (3×3 matrices, not the code's chains). ----

    type M3 = [[f64; 3]; 3];
    fn rx(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    }
    fn ry(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    }
    fn rz(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    }
    fn mm(a: M3, b: M3) -> M3 {
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        r
    }
    fn mv(a: M3, v: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
    }
    fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    }

    /// §5.4 for one pose: (10 labelled joints in marker order, 8 extra points in
    /// `EXTRA_JOINT_NAMES` order). `th` radians, `l` metres, `t` the root.
    fn fk_reference(
        th: &[f64; N_ANGLES],
        l: &[f64; N_LINKS],
        t: [f64; 3],
        wrist: RightWrist,
    ) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let (pu, pl) = (th[18], th[19]);
        let n = add3(t, [0.0, l[1] * pu.cos(), l[1] * pu.sin() - l[0]]);
        let p = add3(t, [0.0, -l[10] * pl.cos(), l[10] * pl.sin() - l[9]]);
        let s_r = add3(n, [-l[2], 0.0, 0.0]);
        let s_l = add3(n, [l[3], 0.0, 0.0]);
        let g_r = add3(p, [-l[11], 0.0, 0.0]);
        let g_l = add3(p, [l[12], 0.0, 0.0]);
        let head = add3(
            n,
            mv(
                rx(pu),
                [
                    l[8] * th[8].sin() * th[9].sin(),
                    l[8] * th[8].cos() * th[9].sin(),
                    l[8] * th[9].cos(),
                ],
            ),
        );
        // Right arm.
        let q_r = mm(mm(rx(pu), ry(th[4])), rz(-th[2]));
        let e_r = add3(s_r, mv(q_r, [-l[4], 0.0, 0.0]));
        // The explicit form of E_r (§5.4) agrees with the matrix product.
        let e_r_explicit = add3(
            s_r,
            mv(
                rx(pu),
                [
                    -l[4] * th[2].cos() * th[4].cos(),
                    l[4] * th[2].sin(),
                    l[4] * th[2].cos() * th[4].sin(),
                ],
            ),
        );
        for k in 0..3 {
            assert!((e_r[k] - e_r_explicit[k]).abs() < 1e-12);
        }
        let ua = match wrist {
            RightWrist::Intended => l[4],
            RightWrist::Original => l[5],
        };
        let w_r = add3(
            s_r,
            mv(
                mm(q_r, rx(-(th[0] + th[4]))),
                [-ua + l[6] * th[6].cos(), 0.0, l[6] * th[6].sin()],
            ),
        );
        // Left arm.
        let q_l = mm(mm(rx(pu), ry(-th[5])), rz(th[3]));
        let e_l = add3(s_l, mv(q_l, [l[5], 0.0, 0.0]));
        let w_l = add3(
            s_l,
            mv(
                mm(q_l, rx(-(th[1] + th[5]))),
                [l[5] - l[7] * th[7].cos(), 0.0, l[7] * th[7].sin()],
            ),
        );
        // Right leg.
        let u_r = mm(mm(rx(pl), ry(-th[14])), rz(-th[12]));
        let k_r = add3(g_r, mv(u_r, [-l[13], 0.0, 0.0]));
        let k_r_explicit = add3(
            g_r,
            mv(
                rx(pl),
                [
                    -l[13] * th[12].cos() * th[14].cos(),
                    l[13] * th[12].sin(),
                    -l[13] * th[12].cos() * th[14].sin(),
                ],
            ),
        );
        for k in 0..3 {
            assert!((k_r[k] - k_r_explicit[k]).abs() < 1e-12);
        }
        let a_r = add3(
            g_r,
            mv(
                mm(u_r, rx(-(th[10] + th[14]))),
                [-l[13] + l[15] * th[16].cos(), 0.0, l[15] * th[16].sin()],
            ),
        );
        // Left leg.
        let u_l = mm(mm(rx(pl), ry(th[15])), rz(th[13]));
        let k_l = add3(g_l, mv(u_l, [l[14], 0.0, 0.0]));
        let a_l = add3(
            g_l,
            mv(
                mm(u_l, rx(-(th[11] + th[15]))),
                [l[14] - l[16] * th[17].cos(), 0.0, l[16] * th[17].sin()],
            ),
        );
        let upper = add3(t, [0.0, 0.0, -l[0]]);
        let lower = add3(t, [0.0, 0.0, -l[9]]);
        (
            vec![head, t, e_r, e_l, w_r, w_l, k_r, k_l, a_r, a_l],
            vec![n, s_r, s_l, upper, lower, p, g_r, g_l],
        )
    }

    /// Seeded random poses: decoded angles (radians) drawn over each DOF's clamp range (±π for
    /// the unclamped neck angles), lengths = offsets ± 5 cm, root anywhere over the mat.
    fn random_poses(
        b: usize,
        seed: u64,
    ) -> (Vec<[f64; N_ANGLES]>, Vec<[f64; N_LINKS]>, Vec<[f64; 3]>) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (mut a, mut l, mut r) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..b {
            let mut th = [0.0; N_ANGLES];
            for i in 0..N_ANGLES {
                let (lo, hi) = ANGLE_CLAMP[i].unwrap_or((-1.8, 1.8));
                let u = rng.gen_range(lo..hi);
                th[i] = if i < 18 { u * D_RAD } else { u };
            }
            a.push(th);
            l.push(std::array::from_fn(|k| {
                LINK_OFFSET_M[k] + rng.gen_range(-0.05..0.05)
            }));
            r.push([
                rng.gen_range(0.3..1.0),
                rng.gen_range(0.8..1.8),
                rng.gen_range(0.0..0.3),
            ]);
        }
        (a, l, r)
    }

    /// Run the code under test on a batch; (joints, extra) as f64 triples per pose.
    fn fk_burn(
        a: &[[f64; N_ANGLES]],
        l: &[[f64; N_LINKS]],
        r: &[[f64; 3]],
        wrist: RightWrist,
    ) -> (Vec<Vec<[f64; 3]>>, Vec<Vec<[f64; 3]>>) {
        let dev = Device::flex();
        let b = a.len();
        let flat = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
        let fk = forward_kinematics(
            t2(
                flat(a.iter().flatten().copied().collect()),
                b,
                N_ANGLES,
                &dev,
            ),
            t2(
                flat(l.iter().flatten().copied().collect()),
                b,
                N_LINKS,
                &dev,
            ),
            t2(flat(r.iter().flatten().copied().collect()), b, 3, &dev),
            wrist,
        );
        let split = |v: Vec<f32>, n: usize| -> Vec<Vec<[f64; 3]>> {
            (0..b)
                .map(|i| {
                    (0..n)
                        .map(|j| {
                            let o = (i * n + j) * 3;
                            [v[o] as f64, v[o + 1] as f64, v[o + 2] as f64]
                        })
                        .collect()
                })
                .collect()
        };
        (
            split(vec3(&fk.joints_m), 10),
            split(vec3(&fk.extra_m), EXTRA_JOINT_NAMES.len()),
        )
    }

    #[test]
    fn fk_equals_the_closed_forms_of_section_5_4() {
        let (a, l, r) = random_poses(64, 20181001);
        for wrist in [RightWrist::Intended, RightWrist::Original] {
            let (j, e) = fk_burn(&a, &l, &r, wrist);
            let mut worst = 0f64;
            for i in 0..a.len() {
                let (rj, re) = fk_reference(&a[i], &l[i], r[i], wrist);
                for (got, want) in j[i]
                    .iter()
                    .chain(e[i].iter())
                    .zip(rj.iter().chain(re.iter()))
                {
                    for k in 0..3 {
                        worst = worst.max((got[k] - want[k]).abs());
                    }
                }
            }
            println!("{wrist:?}: max |burn FK − closed form| = {worst:.2e} m");
            assert!(worst < 1e-5, "{wrist:?}: {worst} m");
        }
        // The check can fail: the two wrist variants differ from each other's closed form.
        let (j, _) = fk_burn(&a, &l, &r, RightWrist::Original);
        let (rj, _) = fk_reference(&a[0], &l[0], r[0], RightWrist::Intended);
        let d = (0..3)
            .map(|k| (j[0][4][k] - rj[4][k]).abs())
            .fold(0.0, f64::max);
        assert!(d > 1e-4, "right wrist should depend on the variant ({d})");
    }

    /// Mirror a pose about x = `mirror`: root x → mirror − x, L/R angle and link pairs swapped
    /// (the pairs §3.4 swaps), and the neck azimuth θ8 negated — the head direction
    /// (sin θ8·sin θ9, cos θ8·sin θ9, cos θ9) of §5.4 has x ∝ sin θ8, the only x-odd angle term.
    fn mirror_pose(
        a: &[f64; N_ANGLES],
        l: &[f64; N_LINKS],
        r: [f64; 3],
        mirror: f64,
    ) -> ([f64; N_ANGLES], [f64; N_LINKS], [f64; 3]) {
        let mut a2 = *a;
        for (p, q) in [
            (0, 1),
            (2, 3),
            (4, 5),
            (6, 7),
            (10, 11),
            (12, 13),
            (14, 15),
            (16, 17),
        ] {
            a2.swap(p, q);
        }
        a2[8] = -a2[8];
        let mut l2 = *l;
        for (p, q) in LINK_FLIP_PAIRS {
            l2.swap(p, q);
        }
        (a2, l2, [mirror - r[0], r[1], r[2]])
    }

    #[test]
    fn mirrored_angles_give_mirrored_joints() {
        let mat = crate::data::MatGeometry::paper();
        let mirror = mat.flip_mirror_x_m();
        let (a, l, r) = random_poses(64, 7);
        let mut ma = Vec::new();
        let mut ml = Vec::new();
        let mut mr = Vec::new();
        for i in 0..a.len() {
            let (x, y, z) = mirror_pose(&a[i], &l[i], r[i], mirror);
            ma.push(x);
            ml.push(y);
            mr.push(z);
        }
        let worst_for = |wrist: RightWrist| {
            let (j, e) = fk_burn(&a, &l, &r, wrist);
            let (mj, me) = fk_burn(&ma, &ml, &mr, wrist);
            let mut worst = 0f64;
            for i in 0..a.len() {
                // The labelled joints flipped exactly as the flip augmentation flips labels.
                let mut lab = Array2::<f32>::zeros((10, 3));
                for jj in 0..10 {
                    for k in 0..3 {
                        lab[[jj, k]] = j[i][jj][k] as f32;
                    }
                }
                crate::features::augment::flip_markers(&mut lab, &mat);
                for jj in 0..10 {
                    for k in 0..3 {
                        worst = worst.max((mj[i][jj][k] - lab[[jj, k]] as f64).abs());
                    }
                }
                // Unlabelled points: shoulders and hips swap, the rest stay.
                let swap = [0usize, 2, 1, 3, 4, 5, 7, 6];
                for (q, &src) in swap.iter().enumerate() {
                    let want = [mirror - e[i][src][0], e[i][src][1], e[i][src][2]];
                    for k in 0..3 {
                        worst = worst.max((me[i][q][k] - want[k]).abs());
                    }
                }
            }
            worst
        };
        let w = worst_for(RightWrist::Intended);
        println!("max mirror mismatch (intended wrist): {w:.2e} m");
        assert!(w < 1e-5, "{w} m");
        // The original's ℓ5 in the right wrist breaks the symmetry whenever ℓ4 ≠ ℓ5.
        let wo = worst_for(RightWrist::Original);
        println!("max mirror mismatch (original wrist): {wo:.2e} m");
        assert!(wo > 1e-3, "{wo} m");
        // Without negating θ8 the head is not mirrored: the sign change is needed.
        let mut bad = ma.clone();
        for p in bad.iter_mut() {
            p[8] = -p[8];
        }
        let (j, _) = fk_burn(&a, &l, &r, RightWrist::Intended);
        let (bj, _) = fk_burn(&bad, &ml, &mr, RightWrist::Intended);
        let hx = (0..a.len())
            .map(|i| (bj[i][0][0] - (mirror - j[i][0][0])).abs())
            .fold(0.0, f64::max);
        assert!(hx > 1e-2, "{hx}");
    }
}
