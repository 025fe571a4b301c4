//! Physics checks of docs/simulator.md "Checks a simulator must pass", on single frames with an ideal
//! sensor (no blur, noise, dead band, rounding or ceiling), and determinism of the study.

use super::bed::{Bed, Plane};
use super::body::{
    neutral_pose, pose_body, Body, Dir, Elev, Placement, Pose, FOREARM, HAND, N_SEG, THORAX,
    UPPER_ARM,
};
use super::contact::ContactSolver;
use super::sensor::{image_force_n, read_mat, SensorModel};
use super::study::{draw_participants, simulate_frame, FrameOut};
use super::SimParams;
use rand::SeedableRng;

/// The physics checks hold for every version of the study: the first (`paper-v1`), the second
/// (`paper-v2`: bony prominences, build, cover sheet and the rest) and the third (`paper`:
/// measured labels, the wider cohort, the display floor and hysteresis).
fn physics_presets() -> [SimParams; 3] {
    [
        SimParams::preset("paper-v1").unwrap(),
        SimParams::preset("paper-v2").unwrap(),
        SimParams::preset("paper").unwrap(),
    ]
}

fn ideal() -> SensorModel {
    SensorModel::ideal(1.0)
}

fn frame(p: &SimParams, body: &Body, pose: &Pose, seated: bool) -> FrameOut {
    let mut cache = None;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    simulate_frame(p, body, 1.0, pose, seated, &ideal(), &mut cache, &mut rng)
}

/// One frame with an ideal sensor, and the integral (N) of the contact solver's pressure field:
/// over the whole bed grid (mat and margin), and over the mat's taxels only.
fn frame_and_field(p: &SimParams, body: &Body, pose: &Pose, seated: bool) -> (FrameOut, f64, f64) {
    let mut cache = None;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let out = simulate_frame(p, body, 1.0, pose, seated, &ideal(), &mut cache, &mut rng);
    let (_, bed, solver) = cache.expect("simulate_frame keeps its bed and solver");
    let area = bed.sub_area_m2();
    let total = solver.pressure_pa.iter().sum::<f64>() * area;
    let mut on_mat = 0.0;
    for r in 0..bed.mat.rows {
        for c in 0..bed.mat.cols {
            for a in 0..bed.ns {
                for b in 0..bed.ns {
                    on_mat += solver.pressure_pa[bed.mat_sub_index(r, c, a, b)];
                }
            }
        }
    }
    (out, total, on_mat * area)
}

fn sum_rows_f64(img: &[f32], cols: usize, rows: std::ops::Range<usize>) -> f64 {
    rows.map(|r| {
        img[r * cols..(r + 1) * cols]
            .iter()
            .map(|v| *v as f64)
            .sum::<f64>()
    })
    .sum()
}

/// The contact solver's force balance is exact to rounding (src/sim/contact.rs: Newton's method
/// on the piecewise-linear force–sink curve, loads re-solved on the exclusive footprints): on a
/// flat bed the carried normal forces plus the unsupported load are the body weight, the
/// pressure field integrates to the carried forces, and with the whole body on the mat the ideal
/// image (f32 taxels, each rounded by at most 2⁻²⁴ ≈ 6e-8 of itself) holds that force to 1e-7.
#[test]
fn supine_force_equals_body_weight() {
    for p in physics_presets() {
        for (h, w) in [(1.57, 45.0), (1.70, 70.0), (1.83, 94.0)] {
            let body = Body::new(h, w, &p.body);
            let (out, field, field_on_mat) = frame_and_field(&p, &body, &neutral_pose(0.0), false);
            let weight = body.weight_n(p.contact.gravity_m_s2);
            let carried: f64 = out.summary.force_n.iter().sum();
            let f = image_force_n(&out.image, p.mat.pitch_m, 1.0);
            assert!(
                ((carried + out.summary.unsupported_n) / weight - 1.0).abs() < 1e-12,
                "{h} m {w} kg: carried {carried} N + unsupported {} N, weight {weight} N",
                out.summary.unsupported_n
            );
            assert!(
                out.summary.unsupported_n < 1e-9 * weight,
                "{h} m {w} kg: {} N unsupported",
                out.summary.unsupported_n
            );
            assert!(
                (field / carried - 1.0).abs() < 1e-9,
                "{h} m {w} kg: pressure field {field} N, carried {carried} N"
            );
            assert!(
                (field - field_on_mat).abs() <= 1e-9 * field,
                "{h} m {w} kg: {} N of pressure beyond the mat's edge",
                field - field_on_mat
            );
            assert!(
                (f / weight - 1.0).abs() < 1e-7,
                "{h} m {w} kg: mat force {f} N, weight {weight} N"
            );
            // The contact area of a supine adult is a few tenths of a square metre.
            let area = out.image.iter().filter(|v| **v > 0.0).count() as f64
                * p.mat.pitch_m
                * p.mat.pitch_m;
            assert!((0.15..0.6).contains(&area), "contact area {area} m²");
        }
    }
}

/// The head-rest share, exactly as src/sim/contact.rs states it: a segment on the head rest
/// presses with L·cos β of the load L it carries, and its slope push adds L·sin²β on the flat
/// section. Between the carried forces the balance holds to rounding (1e-12); the ideal image
/// holds each part to f32 rounding (1e-7) when no pressure falls beyond the mat's edge.
#[test]
fn seated_head_rest_carries_the_normal_share() {
    for p in physics_presets() {
        let body = Body::new(1.75, 75.0, &p.body);
        let beta = p.bed.seated_angle_deg.to_radians();
        let (out, field, field_on_mat) =
            frame_and_field(&p, &body, &neutral_pose(p.bed.seated_angle_deg), true);
        let weight = body.weight_n(p.contact.gravity_m_s2);
        let s = &out.summary;
        assert!(
            s.unsupported_n < 1e-9 * weight,
            "{} N unsupported",
            s.unsupported_n
        );
        let on_hr = |k: &usize| s.plane[*k] == Plane::HeadRest;
        let hr_sum: f64 = (0..N_SEG).filter(on_hr).map(|k| s.force_n[k]).sum();
        let flat_sum: f64 = (0..N_SEG).filter(|k| !on_hr(k)).map(|k| s.force_n[k]).sum();
        // The head rest presses with L·cos β of the load L resting on it; the flat section carries
        // the rest of the weight plus the slope's push L·sin²β.
        let l_hr = hr_sum / beta.cos();
        assert!(
            l_hr > 0.25 * weight && l_hr < 0.75 * weight,
            "load on the head rest {l_hr:.1} N of {weight:.1} N"
        );
        let expect_flat = weight - l_hr + l_hr * beta.sin().powi(2);
        assert!(
            ((flat_sum + s.unsupported_n) / expect_flat - 1.0).abs() < 1e-12,
            "carried on the flat section {flat_sum} N, expected {expect_flat} N"
        );
        // The pressure field integrates to the carried forces, all of it on the mat.
        assert!(
            (field / (hr_sum + flat_sum) - 1.0).abs() < 1e-9,
            "field {field} N vs carried {} N",
            hr_sum + flat_sum
        );
        assert!(
            (field - field_on_mat).abs() <= 1e-9 * field,
            "{} N beyond the mat's edge",
            field - field_on_mat
        );
        // The image: head-rest rows and flat rows hold those forces to f32 rounding.
        let cols = p.mat.cols;
        let hr = p.mat.head_rest_rows;
        let unit = super::sensor::PA_PER_MMHG * p.mat.pitch_m * p.mat.pitch_m;
        let f_hr = sum_rows_f64(&out.image, cols, 0..hr) * unit;
        let f_flat = sum_rows_f64(&out.image, cols, hr..p.mat.rows) * unit;
        assert!(
            (f_hr / hr_sum - 1.0).abs() < 1e-7,
            "head-rest rows {f_hr} N, carried on the head rest {hr_sum} N"
        );
        assert!(
            (f_flat / expect_flat - 1.0).abs() < 1e-7,
            "flat rows {f_flat} N, expected {expect_flat} N"
        );
        // And the sensed total differs from the weight: the mat senses normal forces.
        let total = f_hr + f_flat;
        let expect_total = weight - l_hr + l_hr * (beta.cos() + beta.sin().powi(2));
        assert!(
            (total / expect_total - 1.0).abs() < 1e-7,
            "total {total} vs {expect_total}"
        );
        assert!(
            (total / weight - 1.0).abs() > 0.01,
            "total {total} N, weight {weight} N"
        );
    }
}

#[test]
fn raised_forearm_leaves_no_pressure_and_loads_the_upper_arm() {
    for p in physics_presets() {
        let body = Body::new(1.72, 72.0, &p.body);
        let rest = neutral_pose(0.0);
        let mut raised = rest;
        raised.arms[0].fore = Dir {
            az: 0.15,
            el: Elev::Rad(1.45),
        };
        let a = frame(&p, &body, &rest, false);
        let b = frame(&p, &body, &raised, false);
        // A solver reused from the resting frame leaves none of its pressure in the next frame.
        {
            let mut cache = None;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let _ = simulate_frame(&p, &body, 1.0, &rest, false, &ideal(), &mut cache, &mut rng);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let again = simulate_frame(
                &p,
                &body,
                1.0,
                &raised,
                false,
                &ideal(),
                &mut cache,
                &mut rng,
            );
            let diff = again.image.iter().zip(&b.image).position(|(x, y)| x != y);
            assert!(
                diff.is_none(),
                "a reused solver differs from a fresh one at taxel {diff:?}"
            );
        }
        assert!(a.contact[FOREARM[0]] && a.contact[HAND[0]]);
        assert!(!b.contact[FOREARM[0]] && !b.contact[HAND[0]]);
        // No pressure where the resting forearm and hand lay (taxels beyond the elbow).
        let bed = Bed::new(
            p.mat.geometry(),
            0.0,
            p.bed.margin_taxels,
            p.sensor.subsamples,
        );
        let posed = pose_body(
            &body,
            &rest,
            &bed,
            Placement::HeadClearance(p.bed.head_clearance_m),
        );
        let hand = posed
            .capsules
            .iter()
            .find(|(s, _)| *s == HAND[0])
            .map(|(_, c)| c.b)
            .expect("hand");
        let wrist = posed
            .capsules
            .iter()
            .find(|(s, _)| *s == FOREARM[0])
            .map(|(_, c)| c.b)
            .expect("wrist");
        let g = p.mat.geometry();
        for q in [hand, wrist] {
            let r = g.y_to_row(q[1]).round() as usize;
            let c = g.x_to_col(q[0]).round() as usize;
            let i = r * p.mat.cols + c;
            assert!(a.image[i] > 0.0, "resting limb presses at ({r}, {c})");
            assert_eq!(b.image[i], 0.0, "raised limb leaves ({r}, {c}) empty");
        }
        // The raised limb's weight appears under its parent; the total stays the body weight.
        let g0 = p.contact.gravity_m_s2;
        let limb = (body.seg_mass_kg[FOREARM[0]] + body.seg_mass_kg[HAND[0]]) * g0;
        let gain = b.summary.force_n[UPPER_ARM[0]] - a.summary.force_n[UPPER_ARM[0]];
        assert!(
            gain > 0.8 * limb,
            "upper arm gained {gain:.1} N of the forearm+hand's {limb:.1} N"
        );
        let fa = image_force_n(&a.image, p.mat.pitch_m, 1.0);
        let fb = image_force_n(&b.image, p.mat.pitch_m, 1.0);
        // Both images hold the whole weight (the balance is exact; the image rounds to f32).
        let weight = body.weight_n(g0);
        for (what, f) in [("resting", fa), ("raised", fb)] {
            assert!(
                (f / weight - 1.0).abs() < 1e-7,
                "{what} forearm: mat force {f} N, weight {weight} N"
            );
        }

        // A whole arm in the air loads the thorax (the double inverted pendulum).
        let mut up = rest;
        up.arms[0].upper = Dir {
            az: 0.25,
            el: Elev::Rad(1.4),
        };
        up.arms[0].fore = Dir {
            az: std::f64::consts::PI,
            el: Elev::Rad(0.9),
        };
        let c = frame(&p, &body, &up, false);
        assert!(!c.contact[UPPER_ARM[0]] && !c.contact[FOREARM[0]] && !c.contact[HAND[0]]);
        let arm = (body.seg_mass_kg[UPPER_ARM[0]]
            + body.seg_mass_kg[FOREARM[0]]
            + body.seg_mass_kg[HAND[0]])
            * g0;
        let gain = c.summary.force_n[THORAX] - a.summary.force_n[THORAX];
        assert!(
            gain > 0.5 * arm,
            "thorax gained {gain:.1} N of the arm's {arm:.1} N"
        );
    }
}

#[test]
fn mirrored_pose_gives_the_mirrored_image() {
    for p in physics_presets() {
        let body = Body::new(1.68, 63.0, &p.body);
        for (beta, seated) in [(0.0, false), (60.0, true)] {
            let mut pose = neutral_pose(beta);
            pose.arms[0].upper = Dir {
                az: 1.2,
                el: Elev::Rest,
            };
            pose.arms[0].fore = Dir {
                az: 1.6,
                el: Elev::Rest,
            };
            pose.legs[1].thigh = Dir {
                az: 0.4,
                el: Elev::Rest,
            };
            pose.legs[1].shank = Dir {
                az: 0.38,
                el: Elev::Rest,
            };
            pose.thorax_roll = 0.02;
            pose.head_yaw = 0.1;
            let a = frame(&p, &body, &pose, seated);
            let b = frame(&p, &body, &pose.mirrored(), seated);
            let (rows, cols) = (p.mat.rows, p.mat.cols);
            let max = a.image.iter().cloned().fold(0.0f32, f32::max);
            assert!(max > 1.0);
            let mut worst = 0.0f32;
            for r in 0..rows {
                for c in 0..cols {
                    worst =
                        worst.max((a.image[r * cols + c] - b.image[r * cols + cols - 1 - c]).abs());
                }
            }
            assert!(
                worst <= 1e-3 * max,
                "β={beta}: mirror mismatch {worst} of {max}"
            );
            // Markers mirror too (x ↦ mirror − x, left and right swapped).
            let g = p.mat.geometry();
            let mx = g.col_to_x(0.0) + g.col_to_x(cols as f64 - 1.0);
            let swap = |k: usize| if k < 2 { k } else { k ^ 1 };
            for k in 0..10 {
                let (ma, mb) = (a.markers[k], b.markers[swap(k)]);
                assert!(
                    (ma[0] - (mx - mb[0])).abs() < 1e-6
                        && (ma[1] - mb[1]).abs() < 1e-6
                        && (ma[2] - mb[2]).abs() < 1e-6,
                    "marker {k}"
                );
            }
        }
    }
}

#[test]
fn peak_pressures_where_real_mats_have_them() {
    for p in physics_presets() {
        let body = Body::new(1.75, 75.0, &p.body);
        let out = frame(&p, &body, &neutral_pose(0.0), false);
        let (rows, cols) = (p.mat.rows, p.mat.cols);
        // Head, scapulae, sacrum and heels: local maxima in the top, upper-middle, middle and bottom
        // parts of the mat; the arms in between are lighter than the sacrum.
        let band_max = |r0: usize, r1: usize| {
            (r0..r1)
                .flat_map(|r| (0..cols).map(move |c| (r, c)))
                .map(|(r, c)| out.image[r * cols + c])
                .fold(0.0f32, f32::max)
        };
        for r in 0..rows {
            let line: String = (0..cols)
                .map(|c| {
                    let v = out.image[r * cols + c];
                    if v <= 0.0 {
                        '.'
                    } else if v < 10.0 {
                        '-'
                    } else if v < 25.0 {
                        '+'
                    } else if v < 50.0 {
                        '*'
                    } else {
                        '#'
                    }
                })
                .collect();
            eprintln!("{r:2} {line}");
        }
        // Calves touch as well as the heels.
        assert!(out.contact[super::body::SHANK[0]] && out.contact[super::body::SHANK[1]]);
        let head = band_max(0, 9);
        let sacrum = band_max(26, 40);
        let heels = band_max(rows - 8, rows);
        assert!(
            head > 0.0 && sacrum > 0.0 && heels > 0.0,
            "head {head} sacrum {sacrum} heels {heels}"
        );
        let mean_nz = {
            let nz: Vec<f32> = out.image.iter().cloned().filter(|v| *v > 0.0).collect();
            nz.iter().sum::<f32>() / nz.len() as f32
        };
        assert!(sacrum > 1.5 * mean_nz, "sacrum {sacrum} vs mean {mean_nz}");
    }
}

#[test]
fn same_seed_same_data_other_seed_other_participants() {
    let mut p = SimParams::preset("tiny").unwrap();
    p.motion.arm_sweep_frames = 2;
    let (ma, a) = super::simulate(&p).unwrap();
    let (mb, b) = super::simulate(&p).unwrap();
    assert_eq!(ma, mb);
    assert_eq!(a, b);
    let mut q = p.clone();
    q.seed = 7;
    let wa = draw_participants(&p);
    let wb = draw_participants(&q);
    assert_ne!(wa, wb);
    assert!(wa.iter().zip(&wb).any(|(x, y)| x.height_m != y.height_m));
    // The sensor model adds noise that depends on the seed too.
    let (_, c) = super::simulate(&q).unwrap();
    assert_ne!(a[0].pressure, c[0].pressure);
}

#[test]
fn tiny_preset_has_every_kind_of_frame() {
    let p = SimParams::preset("tiny").unwrap();
    let (m, data) = super::simulate(&p).unwrap();
    assert_eq!(m.participants.len(), 5);
    assert_eq!(m.ids_with_role(crate::data::Role::Design), vec![2, 3]);
    assert_eq!(m.ids_with_role(crate::data::Role::Cv), vec![4, 5, 6]);
    for d in &data {
        assert!(
            d.n_frames() >= 24 && d.n_frames() <= 80,
            "{} frames",
            d.n_frames()
        );
        assert!(d.posture.iter().any(|v| *v == 0) && d.posture.iter().any(|v| *v == 1));
        assert!(d
            .pressure
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0 && *v <= p.mat.saturation));
        assert!(d.pressure.iter().any(|v| *v > 0.0));
    }
    let all: Vec<u8> = data.iter().flat_map(|d| d.subset.iter().cloned()).collect();
    for s in 0..3u8 {
        assert!(all.contains(&s), "subset {s} missing");
    }
}

#[test]
fn sensor_quantises_saturates_and_dead_bands() {
    let bed = Bed::new(crate::data::MatGeometry::paper(), 0.0, 0, 1);
    let n = bed.grid_rows * bed.grid_cols;
    let mut field = vec![0.0f64; n];
    field[bed.mat_sub_index(10, 10, 0, 0)] = 200.0 * super::sensor::PA_PER_MMHG;
    field[bed.mat_sub_index(20, 10, 0, 0)] = 1.0 * super::sensor::PA_PER_MMHG;
    field[bed.mat_sub_index(30, 10, 0, 0)] = 42.4 * super::sensor::PA_PER_MMHG;
    let model = SensorModel {
        units_per_mmhg: 1.0,
        crosstalk: 0.0,
        noise_sd: 0.0,
        dead_band: 1.5,
        quantise: true,
        saturation: 100.0,
        gain: 1.0,
        cover_spread_m: 0.0,
    };
    let mut out = vec![0.0f32; 64 * 27];
    let mut scratch = vec![0.0f64; 64 * 27];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    read_mat(&bed, &field, &model, &mut rng, &mut out, &mut scratch);
    assert_eq!(out[10 * 27 + 10], 100.0);
    assert_eq!(out[20 * 27 + 10], 0.0);
    assert_eq!(out[30 * 27 + 10], 42.0);
    // Crosstalk moves a share to the neighbours and keeps the sum inside the mat.
    let model = SensorModel {
        crosstalk: 0.05,
        quantise: false,
        dead_band: 0.0,
        saturation: f32::INFINITY,
        ..model
    };
    read_mat(&bed, &field, &model, &mut rng, &mut out, &mut scratch);
    assert!((out[30 * 27 + 11] - 0.05 * 42.4).abs() < 1e-4);
    // A fresh contact solver holds an empty pressure field over the whole bed grid (mat and
    // margin), and the mat reads nothing from it.
    let solver = ContactSolver::new(&bed);
    assert_eq!(solver.pressure_pa.len(), bed.grid_rows * bed.grid_cols);
    assert!(solver.pressure_pa.iter().all(|v| *v == 0.0));
    read_mat(
        &bed,
        &solver.pressure_pa,
        &model,
        &mut rng,
        &mut out,
        &mut scratch,
    );
    assert!(
        out.iter().all(|v| *v == 0.0),
        "an empty field reads as zeros"
    );
}

#[test]
fn materialise_writes_once_and_reloads_by_hash() {
    let p = SimParams::preset("tiny").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join(format!("sim-{}", &p.hash()[..12]));
    let a = super::materialise(&p, &out).unwrap();
    assert_eq!(a.participants.len(), 5);
    let stamp = std::fs::metadata(out.join("manifest.toml"))
        .unwrap()
        .modified()
        .unwrap();
    let b = super::materialise(&p, &out).unwrap();
    assert_eq!(
        std::fs::metadata(out.join("manifest.toml"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );
    assert_eq!(a.participants, b.participants);
    // The manifest's parameters give the same parameters (and hash) back.
    let back = SimParams::from_manifest_params(&a.manifest.params).unwrap();
    assert_eq!(back, p);
    assert_eq!(back.hash(), p.hash());
    // Other parameters at the same place: simulated again.
    let mut q = p.clone();
    q.seed = 3;
    let c = super::materialise(&q, &out).unwrap();
    assert_eq!(c.manifest.seed, Some(3));
}

#[test]
fn cover_sheet_spreads_the_load_and_keeps_its_integral() {
    let bed = Bed::new(crate::data::MatGeometry::paper(), 0.0, 4, 3);
    let mut field = vec![0.0f64; bed.grid_rows * bed.grid_cols];
    field[bed.mat_sub_index(30, 13, 1, 1)] = 90.0 * 9.0 * super::sensor::PA_PER_MMHG;
    let read = |cover: f64, gain: f64| {
        let model = SensorModel {
            cover_spread_m: cover,
            gain,
            ..SensorModel::ideal(1.0)
        };
        let mut out = vec![0.0f32; 64 * 27];
        let mut scratch = vec![0.0f64; 64 * 27];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        read_mat(&bed, &field, &model, &mut rng, &mut out, &mut scratch);
        out
    };
    let bare = read(0.0, 1.0);
    let covered = read(0.01, 1.0);
    let sum = |v: &[f32]| v.iter().map(|x| *x as f64).sum::<f64>();
    assert!(
        (bare[30 * 27 + 13] - 90.0).abs() < 1e-4,
        "{}",
        bare[30 * 27 + 13]
    );
    assert!((sum(&covered) / sum(&bare) - 1.0).abs() < 1e-6);
    assert!(covered[30 * 27 + 13] < 0.8 * bare[30 * 27 + 13]);
    assert!(covered[30 * 27 + 14] > 0.0 && covered[29 * 27 + 13] > 0.0);
    assert_eq!(bare[30 * 27 + 14], 0.0);
    // The gain scales every reading.
    let gained = read(0.0, 1.1);
    assert!((gained[30 * 27 + 13] / bare[30 * 27 + 13] - 1.1).abs() < 1e-6);
}

/// The second version's ceiling is reached under the sacrum and the heels of heavier adults, and
/// nowhere but within a few centimetres of a bony prominence.
#[test]
fn ceiling_only_under_bony_prominences() {
    let p = SimParams::preset("paper-v2").unwrap();
    let sensor = SensorModel::new(&p.sensor, p.mat.saturation);
    let g = p.mat.geometry();
    let mut saturated_bodies = 0;
    // Lying still, and with the right leg raised (its weight then bears on the pelvis).
    let mut leg_up = neutral_pose(0.0);
    leg_up.legs[0].thigh.el = Elev::Rad(0.6);
    leg_up.legs[0].shank.el = Elev::Rad(0.5);
    let cases = [(1.83, 94.0), (1.78, 90.0), (1.70, 80.0), (1.60, 50.0)]
        .into_iter()
        .flat_map(|b| [(b, neutral_pose(0.0)), (b, leg_up)]);
    for ((h, w), pose) in cases {
        let body = Body::new(h, w, &p.body);
        let mut cache = None;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let out = simulate_frame(&p, &body, 1.0, &pose, false, &sensor, &mut cache, &mut rng);
        eprintln!(
            "{h} m {w} kg, leg raised {}: peak {}",
            pose != neutral_pose(0.0),
            out.image.iter().cloned().fold(0.0f32, f32::max)
        );
        assert_eq!(
            out.bony.len(),
            8,
            "sacrum, 2 + 2 heels, 2 scapulae, occiput"
        );
        let mut any = false;
        for (i, v) in out.image.iter().enumerate() {
            if *v < p.mat.saturation {
                continue;
            }
            any = true;
            let (x, y) = (
                g.col_to_x((i % g.cols) as f64),
                g.row_to_y((i / g.cols) as f64),
            );
            let near = out
                .bony
                .iter()
                .map(|b| ((b.at[0] - x).powi(2) + (b.at[1] - y).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert!(
                near < 0.06,
                "{h} m {w} kg: ceiling taxel {i} is {near} m from any prominence"
            );
        }
        saturated_bodies += any as usize;
        if w < 60.0 {
            assert!(
                !any,
                "a 50 kg adult lying still should not reach the ceiling"
            );
        }
    }
    assert!(
        saturated_bodies >= 1,
        "no adult reaches the ceiling anywhere"
    );
}

/// Placement, build and habits spread across participants as configured; the first version's
/// participants keep the nominal build.
#[test]
fn participants_spread_as_configured() {
    let mut p = SimParams::preset("paper-v2").unwrap();
    p.participants.n_design = 0;
    p.participants.n_cv = 200;
    p.participants.n_female = 100;
    let who = draw_participants(&p);
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let q = &p.participants;
    let dx: Vec<f64> = who.iter().map(|w| w.dx_m).collect();
    let dy: Vec<f64> = who.iter().map(|w| w.dy_m).collect();
    assert!(
        (sd(&dx) / q.offset_sd_m - 1.0).abs() < 0.2,
        "dx sd {}",
        sd(&dx)
    );
    assert!(
        (sd(&dy) / q.longitudinal_sd_m - 1.0).abs() < 0.2,
        "dy sd {}",
        sd(&dy)
    );
    let ln_sh: Vec<f64> = who
        .iter()
        .filter(|w| w.sex == "M")
        .map(|w| w.build.shoulder_bone.ln())
        .collect();
    assert!(
        (sd(&ln_sh) / q.width_sd - 1.0).abs() < 0.25,
        "log shoulder sd {}",
        sd(&ln_sh)
    );
    let mean = |sex: &str, f: &dyn Fn(&super::study::Participant) -> f64| {
        let v: Vec<f64> = who.iter().filter(|w| w.sex == sex).map(f).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let sh = |w: &super::study::Participant| w.build.shoulder_bone;
    let hip = |w: &super::study::Participant| w.build.hip_bone;
    assert!(mean("F", &sh) < 0.98 * mean("M", &sh));
    assert!(mean("F", &hip) > 1.03 * mean("M", &hip));
    // Heavier for their height, broader.
    let soft_bmi: Vec<(f64, f64)> = who
        .iter()
        .map(|w| (w.weight_kg / (w.height_m * w.height_m), w.build.soft))
        .collect();
    let (lo, hi) = soft_bmi
        .iter()
        .fold((f64::INFINITY, 0.0f64), |a, x| (a.0.min(x.0), a.1.max(x.0)));
    let at = |b: f64| {
        soft_bmi
            .iter()
            .min_by(|x, y| (x.0 - b).abs().total_cmp(&(y.0 - b).abs()))
            .unwrap()
            .1
    };
    assert!(at(hi) > at(lo));
    let gains: Vec<f64> = who.iter().map(|w| w.gain.ln()).collect();
    assert!((sd(&gains) / p.sensor.gain_sd - 1.0).abs() < 0.25);

    let v1 = draw_participants(&SimParams::preset("paper-v1").unwrap());
    for w in &v1 {
        assert_eq!(w.build, super::body::Build::NOMINAL);
        assert_eq!((w.mattress, w.gain), (1.0, 1.0));
    }
}

/// Two participants do the same path their own way: their rest poses, ranges, tempo and pauses
/// differ, and so do the marker tracks of the same run.
#[test]
fn participants_perform_the_same_path_differently() {
    use super::motion::{base_pose, run_poses, script, Habits};
    let p = SimParams::preset("paper-v2").unwrap();
    let draw = |seed: u64, pause_u: f64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Habits::draw(&p, &mut rng, pause_u)
    };
    let all: Vec<Habits> = (0..17).map(|i| draw(i, i as f64 / 17.0)).collect();
    let spread = |f: &dyn Fn(&Habits) -> f64| {
        let v: Vec<f64> = all.iter().map(f).collect();
        v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    let h = &p.motion.habits;
    for (what, got, range) in [
        ("sweep", spread(&|x| x.sweep_max_az), h.sweep_max_az_rad),
        ("leg rest", spread(&|x| x.leg_rest_az), h.leg_rest_az_rad),
        ("tempo", spread(&|x| x.tempo), h.tempo),
    ] {
        assert!(
            got > 0.5 * (range[1] - range[0]),
            "{what}: spread {got} of {range:?}"
        );
    }
    assert!(spread(&|x| x.pause) > 0.5 * p.motion.pause_max);
    let run = script(crate::data::Role::Cv, &p.motion)[0];
    let poses = |hb: &Habits| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        run_poses(&run, &p, hb, &base_pose(hb), &mut rng)
    };
    let (a, b) = (poses(&all[0]), poses(&all[1]));
    let az = |v: &[Pose]| v.iter().map(|q| q.arms[0].upper.az).fold(0.0, f64::max);
    assert!((az(&a) - az(&b)).abs() > 0.01, "{} vs {}", az(&a), az(&b));
    // A pause holds the pose: with a share of 0.3 some consecutive frames are at the range's end.
    let mut hp = all[0].clone();
    hp.pause = 0.3;
    let held = poses(&hp)
        .windows(2)
        .filter(|w| w[0].arms[0].upper.az == w[1].arms[0].upper.az)
        .count();
    assert!(held > 0);
}
