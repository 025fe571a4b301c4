//! Labels that are measured, not known (docs/simulator.md "The third version"): the exact
//! markers of each frame become what a motion-capture system, registered to the mat once per
//! session and paired with the mat's images, would have recorded.
//!
//! In order, for each frame of a run (one continuous recording):
//! 1. timing: the label is the marker at the time of the latest motion-capture reading, which
//!    differs from the time the mat sensed that marker's row (pairing lag, transport delay, the
//!    mat's row scan), found by interpolating the run's exact markers between frames;
//! 2. placement: each marker sits off its landmark by a per-session offset in the limb's frame,
//!    plus a soft-tissue artefact growing with the segment's rotation from the rest pose;
//! 3. registration: one rigid error of the motion-capture → mat transform per session;
//! 4. the hinge: beyond the bend of the head rest the grid frame is off by the difference of
//!    the sharp fold's and the bend's path lengths;
//! 5. faults: swapped left/right pairs and held (dropped) markers for a few frames.
//!
//! Each source draws from its own seeded stream, so none shifts another's numbers, nor those of
//! the first and second versions.

use super::bed::{add, cross, dot, scale, sub, unit_or, V3};
use super::params::{MeasurementParams, SimParams};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The left/right marker pairs a swap exchanges (elbows, wrists, knees, ankles).
pub const SWAP_PAIRS: [(usize, usize); 4] = [(2, 3), (4, 5), (6, 7), (8, 9)];
/// Fault codes of the simulator's record: the label is the other side's marker, or held at an
/// earlier frame's value.
pub const FAULT_SWAPPED: u8 = 1;
pub const FAULT_HELD: u8 = 2;

/// One run of frames: its exact markers and true joints, the rest pose's, and the bed angle.
pub struct Run<'a> {
    pub markers: &'a [[V3; 10]],
    pub joints: &'a [[V3; 5]],
    pub rest_markers: [V3; 10],
    pub rest_joints: [V3; 5],
    pub bed_angle_deg: f64,
}

/// What one session's markers carry throughout: offsets and artefact directions per marker (in
/// the limb's frame), and the registration error.
#[derive(Clone, Debug, PartialEq)]
pub struct Session {
    pub offsets: [V3; 10],
    pub sta_dirs: [V3; 10],
    /// Rotation (row-major) about the mat's centre, then the shift (m).
    pub rotation: [V3; 3],
    pub shift: V3,
}

impl Session {
    /// Draw participant `id`'s session (stream `sim-measure-p<id>`).
    pub fn draw(p: &SimParams, id: u32) -> Session {
        let m = &p.measurement;
        let mut rng = crate::core::seed::rng(p.seed, &format!("sim-measure-p{id}"));
        let z = Normal::new(0.0, 1.0).expect("unit normal");
        let mut zv = || -> V3 { [0, 1, 2].map(|_| z.sample(&mut rng)) };
        let offsets = [(); 10].map(|_| scale(zv(), m.placement_sd_m));
        let sta_dirs = [(); 10].map(|_| unit_or(zv(), [1.0, 0.0, 0.0]));
        let a = scale(zv(), m.registration_rot_sd_deg.to_radians());
        let shift = scale(zv(), m.registration_shift_sd_m);
        Session {
            offsets,
            sta_dirs,
            rotation: rotation_xyz(a),
            shift,
        }
    }
}

/// The rotation by `a[0]` about x, then `a[1]` about y, then `a[2]` about z (rad).
fn rotation_xyz(a: V3) -> [V3; 3] {
    let (sx, cx) = a[0].sin_cos();
    let (sy, cy) = a[1].sin_cos();
    let (sz, cz) = a[2].sin_cos();
    [
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ]
}

fn mat_vec(r: &[V3; 3], v: V3) -> V3 {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

/// The segment a marker rides on, as (proximal point, distal point): the neck to the head, the
/// hips' midpoint to the neck (chest), shoulder to elbow, elbow to wrist, hip to knee, knee to
/// ankle.
fn segment(k: usize, mk: &[V3; 10], j: &[V3; 5]) -> (V3, V3) {
    match k {
        0 => (j[0], mk[0]),
        1 => (scale(add(j[3], j[4]), 0.5), j[0]),
        2 | 3 => (j[k - 1], mk[k]),
        4 | 5 => (mk[k - 2], mk[k]),
        6 | 7 => (j[k - 3], mk[k]),
        _ => (mk[k - 2], mk[k]),
    }
}

/// The limb's frame of marker `k`: along the segment, across it (horizontal), and their normal.
fn limb_frame(k: usize, mk: &[V3; 10], j: &[V3; 5]) -> [V3; 3] {
    let (a, b) = segment(k, mk, j);
    let u = unit_or(sub(b, a), [0.0, 1.0, 0.0]);
    let v = unit_or(cross([0.0, 0.0, 1.0], u), [1.0, 0.0, 0.0]);
    [u, v, cross(u, v)]
}

fn lerp(a: V3, b: V3, t: f64) -> V3 {
    add(a, scale(sub(b, a), t))
}

/// Fractional mat row of a world point (along the head rest beyond the hinge), clamped to the
/// mat: which row the scan reads it in.
fn mat_row(p: &SimParams, q: V3, beta: f64) -> f64 {
    let g = p.mat.geometry();
    let dy = q[1] - g.hinge_y_m();
    let s_hr = dy * beta.cos() + q[2] * beta.sin();
    let s = if beta != 0.0 && s_hr > 0.0 { s_hr } else { dy };
    let rho = g.head_rest_rows as f64 - 0.5 - s / g.pitch_m;
    rho.clamp(0.0, (g.rows - 1) as f64)
}

/// The time (s) of frame `i`'s label of each marker relative to the instant the mat sensed it:
/// positive when the label is later. `u` is the pairing draw, uniform in [0, 1).
pub fn label_offsets_s(p: &SimParams, markers: &[V3; 10], beta: f64, u: f64) -> [f64; 10] {
    let m = &p.measurement;
    let rows = p.mat.rows as f64;
    let lag = m.transport_delay_s + u * m.pairing_lag_max_s;
    std::array::from_fn(|k| {
        let row = mat_row(p, markers[k], beta);
        // Row 0 is read first, so its reading is the oldest when the image is stamped.
        m.scan_s * (1.0 - (row + 0.5) / rows) - lag
    })
}

/// The label shift (m, world) of a point at the hinge of a bed at `beta` (rad) whose mat bends
/// over radius `r`: the sharp fold's path is longer than the bend's by `r·(2 tan(β/2) − β)`;
/// beyond the bend the grid frame is off by that much along the head rest, across the bend by
/// a share growing linearly.
pub fn hinge_shift(q: V3, hinge_y: f64, beta: f64, r: f64) -> V3 {
    if beta == 0.0 || r == 0.0 {
        return [0.0; 3];
    }
    let half = r * (0.5 * beta).tan();
    let delta = r * (2.0 * (0.5 * beta).tan() - beta);
    let dy = q[1] - hinge_y;
    let s_hr = dy * beta.cos() + q[2] * beta.sin();
    let (s, dir) = if s_hr > 0.0 {
        (s_hr, [0.0, beta.cos(), beta.sin()])
    } else {
        (dy, [0.0, 1.0, 0.0])
    };
    let share = ((s + half) / (2.0 * half)).clamp(0.0, 1.0);
    scale(dir, delta * share)
}

/// The measured labels of one run and each label's fault code (0 for none). `session` is the
/// participant's, `lag_rng` and `fault_rng` its streams for the per-frame draws.
pub fn measure_run(
    p: &SimParams,
    run: &Run,
    session: &Session,
    lag_rng: &mut impl Rng,
    fault_rng: &mut impl Rng,
) -> (Vec<[V3; 10]>, Vec<[u8; 10]>) {
    let m = &p.measurement;
    let n = run.markers.len();
    let beta = run.bed_angle_deg.to_radians();
    let rate = p.motion.rate_hz;
    let g = p.mat.geometry();
    let centre = [
        g.col_to_x(0.5 * (g.cols - 1) as f64),
        g.row_to_y(0.5 * (g.rows - 1) as f64),
        0.0,
    ];
    let rest_dirs: [V3; 10] =
        std::array::from_fn(|k| limb_frame(k, &run.rest_markers, &run.rest_joints)[0]);
    let at = |x: f64| -> ([V3; 10], [V3; 5]) {
        let x = x.clamp(0.0, (n - 1) as f64);
        let (i, t) = (x.floor() as usize, x.fract());
        let i1 = (i + 1).min(n - 1);
        (
            std::array::from_fn(|k| lerp(run.markers[i][k], run.markers[i1][k], t)),
            std::array::from_fn(|k| lerp(run.joints[i][k], run.joints[i1][k], t)),
        )
    };
    let mut labels = Vec::with_capacity(n);
    for (i, exact) in run.markers.iter().enumerate() {
        let u: f64 = lag_rng.gen_range(0.0..1.0);
        let dt = label_offsets_s(p, exact, beta, u);
        let label: [V3; 10] = std::array::from_fn(|k| {
            let (mk, j) = at(i as f64 + dt[k] * rate);
            let f = limb_frame(k, &mk, &j);
            let turned = dot(f[0], rest_dirs[k]).clamp(-1.0, 1.0).acos();
            let local = add(
                session.offsets[k],
                scale(session.sta_dirs[k], m.sta_m_per_rad * turned),
            );
            let placed = add(
                mk[k],
                add(
                    scale(f[0], local[0]),
                    add(scale(f[1], local[1]), scale(f[2], local[2])),
                ),
            );
            let reg = add(
                add(mat_vec(&session.rotation, sub(placed, centre)), centre),
                session.shift,
            );
            add(reg, hinge_shift(reg, g.hinge_y_m(), beta, m.hinge_radius_m))
        });
        labels.push(label);
    }
    let faults = apply_faults(m, &mut labels, fault_rng);
    (labels, faults)
}

/// Faults over one run, in place: at each frame not already in a fault one starts with
/// probability `fault_rate_per_frame`, lasts a uniform number of frames (cut at the run's end)
/// and either swaps a left/right pair or holds one marker at the frame before it began.
pub fn apply_faults(
    m: &MeasurementParams,
    labels: &mut [[V3; 10]],
    rng: &mut impl Rng,
) -> Vec<[u8; 10]> {
    let n = labels.len();
    let mut codes = vec![[0u8; 10]; n];
    if m.fault_rate_per_frame <= 0.0 {
        return codes;
    }
    let mut i = 0;
    while i < n {
        if !rng.gen_bool(m.fault_rate_per_frame) {
            i += 1;
            continue;
        }
        let len = rng.gen_range(m.fault_min_frames..=m.fault_max_frames);
        let end = (i + len).min(n);
        if rng.gen_bool(m.swap_share) {
            let (a, b) = SWAP_PAIRS[rng.gen_range(0..SWAP_PAIRS.len())];
            for (label, code) in labels[i..end].iter_mut().zip(&mut codes[i..end]) {
                label.swap(a, b);
                code[a] = FAULT_SWAPPED;
                code[b] = FAULT_SWAPPED;
            }
        } else {
            let k = rng.gen_range(0..10);
            let held = labels[i.saturating_sub(1)][k];
            for (label, code) in labels[i..end].iter_mut().zip(&mut codes[i..end]) {
                label[k] = held;
                code[k] = FAULT_HELD;
            }
        }
        i = end;
    }
    codes
}

#[cfg(test)]
mod tests;
