//! Posing a body on the bed: the trunk's frames and spine, the trunk's capsules, the head, the
//! arms and the legs (a resting segment lowered until it touches the bed), the markers on the
//! body surface, the true joints and the bony prominences.

use super::{
    cap_clear, Body, Capsule, Dir, Elev, Placement, Pose, Posed, Prominence, ABDOMEN, FOOT,
    FOREARM, HAND, HEAD, PELVIS, SHANK, SIDE_SIGN, THIGH, THORAX, UPPER_ARM,
};
use crate::sim::bed::{add, axpy, cross, dot, ortho, scale, sub, unit_or, Bed, V3};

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

/// The trunk of a posed body: the pelvis's and the thorax's frames, the side-by-side offsets
/// of their capsules and the joints along the spine.
struct Trunk {
    /// The pelvis's frame (on the flat section) and the thorax's (on the head rest), rolled.
    fp: Frame,
    ft: Frame,
    /// Lateral offsets of the pelvis's and the thorax's capsules.
    off_p: Vec<f64>,
    off_t: Vec<f64>,
    /// The lumbar joint, the thoracolumbar joint, the neck (C7) and the midpoint of the hip
    /// joints.
    l: V3,
    tb: V3,
    neck: V3,
    p_hip: V3,
}

/// Pose `body` on `bed`.
pub fn pose_body(body: &Body, pose: &Pose, bed: &Bed, placement: Placement) -> Posed {
    let t = trunk(body, pose, bed, placement);
    let mut out = Posed {
        capsules: Vec::with_capacity(24),
        markers: [[0.0; 3]; 10],
        joints_true: [[0.0; 3]; 5],
        bony: Vec::new(),
    };
    trunk_capsules(body, bed, &t, &mut out.capsules);
    let head_centre = head(body, pose, bed, &t, &mut out);
    out.joints_true[0] = t.neck;
    for side in 0..2 {
        arm(body, pose, bed, &t, side, &mut out);
    }
    for side in 0..2 {
        leg(body, pose, bed, &t, side, &mut out);
    }
    out.bony = prominences(body, &t, &out.capsules, head_centre);
    out
}

/// The trunk's frames and spine: the pelvis on the flat section and the thorax on the head rest,
/// each rolled about the spine and lifted until its lowest capsule rests on the bed, the lumbar
/// joint where the placement puts it and the abdomen spanning the two.
fn trunk(body: &Body, pose: &Pose, bed: &Bed, placement: Placement) -> Trunk {
    let beta = bed.beta_rad;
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
        bed.normal(crate::sim::bed::Plane::HeadRest),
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
    Trunk {
        fp,
        ft,
        off_p,
        off_t,
        l,
        tb,
        neck,
        p_hip,
    }
}

/// The trunk's capsules: the pelvis's and the thorax's side by side, then the abdomen's.
fn trunk_capsules(body: &Body, bed: &Bed, t: &Trunk, caps: &mut Vec<(usize, Capsule)>) {
    let r = &body.radius_m;
    let (fp, ft, l, tb, neck, p_hip) = (t.fp, t.ft, t.l, t.tb, t.neck, t.p_hip);
    let (off_p, off_t) = (&t.off_p, &t.off_t);
    for (k, o) in off_p.iter().enumerate() {
        let _ = k;
        let a = axpy(axpy(p_hip, -body.buttock_m, fp.y), *o, fp.x);
        let b = axpy(l, *o, fp.x);
        caps.push((PELVIS, Capsule { a, b, r: r[PELVIS] }));
    }
    for o in off_t {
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
            .zip(off_t)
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
}

/// The head, nodded until the back of the head rests on the bed, then turned and nodded as
/// the pose says; its marker and the sternum's. Returns the centre of the head's capsule.
fn head(body: &Body, pose: &Pose, bed: &Bed, t: &Trunk, out: &mut Posed) -> V3 {
    let r = &body.radius_m;
    let (ft, tb, neck) = (t.ft, t.tb, t.neck);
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
    out.capsules.push((HEAD, hc));
    let hd = head_dir(nod);
    let head_centre = scale(add(hc.a, hc.b), 0.5);
    let head_front = unit_or(ortho(ft.z, hd), ft.z);

    let mr = body.marker_radius_m;
    out.markers[0] = axpy(
        head_centre,
        r[HEAD] + mr,
        unit_or(add(head_front, scale(hd, 0.45)), head_front),
    );
    let chest_axis = axpy(tb, 0.6 * body.thorax_m, ft.y);
    // The sternum: one thorax radius in front of the spine's axis.
    out.markers[1] = axpy(chest_axis, r[THORAX] + mr, ft.z);
    head_centre
}

/// The arm of `side`: upper arm, forearm and hand (a resting hand lies on the bed), the
/// shoulder joint and the elbow's and wrist's markers.
fn arm(body: &Body, pose: &Pose, bed: &Bed, t: &Trunk, side: usize, out: &mut Posed) {
    let r = &body.radius_m;
    let mr = body.marker_radius_m;
    let (ft, neck) = (t.ft, t.neck);
    let sg = SIDE_SIGN[side];
    let sh = axpy(
        axpy(neck, -0.025 * body.height_m, ft.y),
        sg * 0.425 * body.shoulder_width_m,
        ft.x,
    );
    out.joints_true[1 + side] = sh;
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
    out.capsules.push((
        UPPER_ARM[side],
        Capsule {
            a: sh,
            b: e,
            r: r[UPPER_ARM[side]],
        },
    ));
    let f = seg_dir(&ap.fore, e, body.forearm_m, r[FOREARM[side]]);
    let w = axpy(e, body.forearm_m, f);
    out.capsules.push((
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
    out.capsules.push((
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
    out.markers[2 + side] = axpy(e, r[UPPER_ARM[side]] + mr, lat);
    let dors = unit_or(
        add(ortho(ft.z, f), scale(ortho(scale(ft.x, sg), f), 0.3)),
        ft.z,
    );
    out.markers[4 + side] = axpy(w, r[FOREARM[side]] + mr, dors);
}

/// The leg of `side`: thigh, shank and foot, the hip joint and the knee's and ankle's markers.
fn leg(body: &Body, pose: &Pose, bed: &Bed, t: &Trunk, side: usize, out: &mut Posed) {
    let r = &body.radius_m;
    let mr = body.marker_radius_m;
    let (fp, p_hip) = (t.fp, t.p_hip);
    let sg = SIDE_SIGN[side];
    let hip = axpy(p_hip, sg * 0.5 * body.hip_joint_m, fp.x);
    out.joints_true[3 + side] = hip;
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
    out.capsules.push((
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
    out.capsules.push((
        SHANK[side],
        Capsule {
            a: k,
            b: a,
            r: r[SHANK[side]],
        },
    ));
    out.capsules
        .push((FOOT[side], foot_caps(a, sd, lp.ankle_flex)));
    let front = unit_or(add(ortho(fp.z, th), ortho(fp.z, sd)), fp.z);
    out.markers[6 + side] = axpy(k, r[THIGH[side]] + mr, front);
    let lat = unit_or(ortho(scale(fp.x, sg), sd), fp.z);
    out.markers[8 + side] = axpy(a, r[SHANK[side]] + mr, lat);
}

/// The bony prominences of the posed capsules `caps` whose gain is not 0.
fn prominences(
    body: &Body,
    t: &Trunk,
    caps: &[(usize, Capsule)],
    head_centre: V3,
) -> Vec<Prominence> {
    let (fp, ft, tb, p_hip) = (t.fp, t.ft, t.tb, t.p_hip);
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
    for (k, c) in caps {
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
    bony
}
