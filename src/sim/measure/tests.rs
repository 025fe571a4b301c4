//! Checks of the third version (docs/simulator.md "The third version"): each source of label
//! noise as configured, the cohort's span, the display floor and hysteresis, and determinism.

use super::*;
use crate::sim::bed::norm;
use crate::sim::bed::Bed;
use crate::sim::body::{neutral_pose, Body};
use crate::sim::sensor::{image_force_n, read_mat_with, Hysteresis, SensorModel, PA_PER_MMHG};
use crate::sim::study::{draw_participants, simulate_frame};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The tiny third-version parameters with every label source off.
fn all_off() -> SimParams {
    let mut p = SimParams::preset("tiny-v3").unwrap();
    p.measurement = MeasurementParams::default();
    p
}

/// A still body: every frame the same markers (a plausible supine layout) and joints.
fn still_run_markers(n: usize) -> (Vec<[V3; 10]>, Vec<[V3; 5]>) {
    let mk: [V3; 10] = std::array::from_fn(|k| {
        let side = if k % 2 == 0 { 0.5 } else { 0.8 };
        [side, 1.9 - 0.12 * k as f64, 0.1]
    });
    let j: [V3; 5] = [
        [0.65, 1.95, 0.1],
        [0.5, 1.85, 0.1],
        [0.8, 1.85, 0.1],
        [0.57, 1.3, 0.1],
        [0.73, 1.3, 0.1],
    ];
    (vec![mk; n], vec![j; n])
}

fn run<'a>(mk: &'a [[V3; 10]], j: &'a [[V3; 5]], beta: f64) -> Run<'a> {
    Run {
        markers: mk,
        joints: j,
        rest_markers: mk[0],
        rest_joints: j[0],
        bed_angle_deg: beta,
    }
}

fn sd(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn offsets_and_registration_are_drawn_as_configured() {
    let p = SimParams::preset("paper-v3").unwrap();
    let m = &p.measurement;
    let sessions: Vec<Session> = (0..400).map(|id| Session::draw(&p, id)).collect();
    let offsets: Vec<f64> = sessions
        .iter()
        .flat_map(|s| s.offsets.iter().flatten().copied())
        .collect();
    let shifts: Vec<f64> = sessions.iter().flat_map(|s| s.shift).collect();
    // Small rotations: the (2, 1) entry is about the x angle.
    let rot_x: Vec<f64> = sessions.iter().map(|s| s.rotation[2][1]).collect();
    for (name, got, want) in [
        ("placement", sd(&offsets), m.placement_sd_m),
        ("shift", sd(&shifts), m.registration_shift_sd_m),
        (
            "rotation",
            sd(&rot_x),
            m.registration_rot_sd_deg.to_radians(),
        ),
    ] {
        assert!(
            (got / want - 1.0).abs() < 0.12,
            "{name}: sample sd {got}, configured {want}"
        );
    }
    // Sessions differ; the same participant's session is the same draw.
    assert_ne!(sessions[3], sessions[4]);
    assert_eq!(Session::draw(&p, 3), sessions[3]);
}

#[test]
fn registration_error_is_one_per_session() {
    let mut p = all_off();
    p.measurement.registration_shift_sd_m = 0.01;
    p.measurement.registration_rot_sd_deg = 1.0;
    let (mk, j) = still_run_markers(12);
    let mut errors = Vec::new();
    for id in [2, 3] {
        let session = Session::draw(&p, id);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (labels, _) = measure_run(&p, &run(&mk, &j, 0.0), &session, &mut rng.clone(), &mut rng);
        let err: Vec<V3> = labels.iter().map(|l| sub(l[4], mk[0][4])).collect();
        // The same error in every frame of the session, and not none.
        assert!(err.iter().all(|e| norm(sub(*e, err[0])) < 1e-12));
        assert!(norm(err[0]) > 1e-4, "{err:?}");
        errors.push(err[0]);
    }
    assert!(norm(sub(errors[0], errors[1])) > 1e-4);
}

#[test]
fn pairing_lag_moves_a_moving_limb_and_not_a_still_one() {
    let mut p = all_off();
    p.measurement.transport_delay_s = 0.05;
    p.measurement.pairing_lag_max_s = 0.01;
    let (mut mk, j) = still_run_markers(10);
    // The right wrist slides 0.1 m per frame along x.
    for (f, m) in mk.iter_mut().enumerate() {
        m[4][0] += 0.1 * f as f64;
    }
    let session = Session::draw(&p, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (labels, _) = measure_run(&p, &run(&mk, &j, 0.0), &session, &mut rng.clone(), &mut rng);
    let rate = p.motion.rate_hz;
    for f in 1..mk.len() {
        for k in [0, 1, 5, 6, 9] {
            assert!(
                norm(sub(labels[f][k], mk[f][k])) < 1e-12,
                "still marker {k} moved"
            );
        }
        // Older by 0.05–0.06 s: 0.1 m/frame × 7 frames/s × lag behind.
        let behind = mk[f][4][0] - labels[f][4][0];
        let (lo, hi) = (0.1 * rate * 0.05, 0.1 * rate * 0.06);
        assert!(
            behind >= lo - 1e-9 && behind <= hi + 1e-9,
            "frame {f}: {behind}"
        );
    }
}

#[test]
fn the_scan_reads_row_zero_first() {
    let mut p = all_off();
    p.measurement.scan_s = 0.1;
    let g = p.mat.geometry();
    let mut mk = still_run_markers(1).0[0];
    mk[0][1] = g.row_to_y(0.0);
    mk[8][1] = g.row_to_y((g.rows - 1) as f64);
    let dt = label_offsets_s(&p, &mk, 0.0, 0.0);
    let rows = g.rows as f64;
    assert!((dt[0] - 0.1 * (1.0 - 0.5 / rows)).abs() < 1e-9, "{}", dt[0]);
    assert!((dt[8] - 0.1 * 0.5 / rows).abs() < 1e-9, "{}", dt[8]);
}

#[test]
fn soft_tissue_artefact_grows_with_the_segments_turn() {
    let mut p = all_off();
    p.measurement.sta_m_per_rad = 0.02;
    let (mut mk, j) = still_run_markers(2);
    // Frame 1: the forearm (elbow 2 → wrist 4) turned by 90° about the elbow.
    let fore = sub(mk[0][4], mk[0][2]);
    mk[1][4] = add(mk[0][2], [-fore[1], fore[0], fore[2]]);
    let session = Session::draw(&p, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (labels, _) = measure_run(&p, &run(&mk, &j, 0.0), &session, &mut rng.clone(), &mut rng);
    assert!(
        norm(sub(labels[0][4], mk[0][4])) < 1e-12,
        "at rest no artefact"
    );
    let d = norm(sub(labels[1][4], mk[1][4]));
    assert!((d - 0.02 * std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{d}");
    assert!(
        norm(sub(labels[1][0], mk[1][0])) < 1e-12,
        "the head did not turn"
    );
}

#[test]
fn the_hinge_shift_follows_the_bend() {
    let (hinge, r) = (1.5, 0.1);
    let beta = 60f64.to_radians();
    let full = r * (2.0 * (0.5 * beta).tan() - beta);
    assert_eq!(hinge_shift([0.5, 2.0, 0.0], hinge, 0.0, r), [0.0; 3]);
    assert_eq!(hinge_shift([0.5, 1.0, 0.1], hinge, beta, r), [0.0; 3]);
    let up = [0.0, beta.cos(), beta.sin()];
    let far = add([0.5, hinge, 0.0], scale(up, 0.4));
    assert!((norm(hinge_shift(far, hinge, beta, r)) - full).abs() < 1e-12);
    let at = norm(hinge_shift([0.5, hinge, 0.0], hinge, beta, r));
    assert!((at - 0.5 * full).abs() < 1e-12, "{at} {full}");
}

#[test]
fn label_faults_occur_at_the_configured_rate() {
    let m = MeasurementParams {
        fault_rate_per_frame: 0.01,
        fault_min_frames: 2,
        fault_max_frames: 6,
        swap_share: 0.5,
        ..MeasurementParams::default()
    };
    let n = 40_000;
    let exact: Vec<[V3; 10]> = (0..n)
        .map(|f| std::array::from_fn(|k| [k as f64, f as f64, 0.0]))
        .collect();
    let mut labels = exact.clone();
    let codes = apply_faults(&m, &mut labels, &mut ChaCha8Rng::seed_from_u64(3));
    let faulty = codes.iter().filter(|c| c.iter().any(|x| *x != 0)).count();
    // Each frame outside a fault starts one with p: the share in faults is pL/(1+pL), L = 4.
    let want = 0.04 / 1.04 * n as f64;
    assert!(
        (faulty as f64 / want - 1.0).abs() < 0.15,
        "{faulty} vs {want}"
    );
    let swapped = codes.iter().filter(|c| c.contains(&FAULT_SWAPPED)).count();
    let share = swapped as f64 / faulty as f64;
    assert!((share - 0.5).abs() < 0.1, "swap share {share}");
    for (f, ((code, label), exact)) in codes.iter().zip(&labels).zip(&exact).enumerate() {
        for k in 0..10 {
            match code[k] {
                0 => assert_eq!(label[k], exact[k]),
                FAULT_SWAPPED => assert_eq!(label[k], exact[k ^ 1]),
                _ => assert!(
                    (label[k][1] as usize) < f.max(1),
                    "a held label is an earlier one"
                ),
            }
        }
    }
    let none = apply_faults(
        &MeasurementParams::default(),
        &mut labels,
        &mut ChaCha8Rng::seed_from_u64(3),
    );
    assert!(none.iter().all(|c| *c == [0; 10]));
}

#[test]
fn the_third_versions_cohort_spans_the_papers_ranges() {
    let v3 = draw_participants(&SimParams::preset("paper-v3").unwrap());
    let v2 = draw_participants(&SimParams::preset("paper-v2").unwrap());
    let range = |w: &[crate::sim::study::Participant],
                 f: fn(&crate::sim::study::Participant) -> f64| {
        w.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            })
    };
    assert_eq!(range(&v3, |w| w.weight_kg), (45.0, 94.0));
    assert_eq!(range(&v3, |w| w.height_m), (1.57, 1.83));
    let (lo, hi) = range(&v2, |w| w.weight_kg);
    assert!(
        lo > 45.0 && hi < 94.0,
        "the second version's cohort is not stretched"
    );
    assert_eq!(v3.iter().filter(|w| w.sex == "F").count(), 6);
    // Force balance for the lightest and the heaviest drawn, as for any body.
    let p = SimParams::preset("paper-v3").unwrap();
    for w in [
        v3.iter()
            .min_by(|a, b| a.weight_kg.total_cmp(&b.weight_kg))
            .unwrap(),
        v3.iter()
            .max_by(|a, b| a.weight_kg.total_cmp(&b.weight_kg))
            .unwrap(),
    ] {
        let body = Body::with_build(w.height_m, w.weight_kg, &p.body, w.build);
        let mut cache = None;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pose = neutral_pose(0.0);
        let out = simulate_frame(
            &p,
            &body,
            1.0,
            &pose,
            false,
            &SensorModel::ideal(1.0),
            &mut cache,
            &mut rng,
        );
        let force = image_force_n(&out.image, p.mat.pitch_m, 1.0);
        let weight = body.weight_n(p.contact.gravity_m_s2);
        assert!(
            (force / weight - 1.0).abs() < 0.03,
            "{} kg: {force} N of {weight} N",
            w.weight_kg
        );
    }
}

#[test]
fn display_floor_and_hysteresis_on_a_synthetic_load() {
    let p = SimParams::preset("paper-v3").unwrap();
    let bed = Bed::new(p.mat.geometry(), 0.0, 0, 1);
    let model = SensorModel {
        crosstalk: 0.0,
        noise_sd: 0.0,
        ..SensorModel::new(&p.sensor, p.mat.saturation)
    };
    let cells = p.mat.rows * p.mat.cols;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut out = vec![0.0f32; cells];
    let mut scratch = vec![0.0f64; cells];
    let mut read = |mmhg: f64, h: Option<&mut Hysteresis>| {
        let field = vec![mmhg * PA_PER_MMHG; bed.grid_rows * bed.grid_cols];
        read_mat_with(&bed, &field, &model, h, &mut rng, &mut out, &mut scratch);
        out[cells / 2]
    };
    // The display floor: 4 mmHg reads 0, 6 mmHg reads 6.
    assert_eq!(read(4.0, None), 0.0);
    assert_eq!(read(6.0, None), 6.0);
    // Loaded at 80 mmHg, then 40: reads high, then settles to 40.
    let mut h = Hysteresis::new(&p.sensor, p.motion.rate_hz, cells).unwrap();
    for _ in 0..3 {
        assert_eq!(read(80.0, Some(&mut h)), 80.0);
    }
    let a = (-1.0 / (p.motion.rate_hz * p.sensor.hysteresis_tau_s)).exp();
    let want = (40.0 + p.sensor.hysteresis * (80.0 * a - 40.0)).round() as f32;
    assert!(want > 40.0);
    assert_eq!(read(40.0, Some(&mut h)), want);
    for _ in 0..40 {
        read(40.0, Some(&mut h));
    }
    assert_eq!(read(40.0, Some(&mut h)), 40.0);
    assert_eq!(read(40.0, None), 40.0, "without hysteresis no memory");
    // The second version has none.
    let v2 = SimParams::preset("paper-v2").unwrap();
    assert!(Hysteresis::new(&v2.sensor, 7.0, cells).is_none());
}

#[test]
fn tiny_v3_is_deterministic_whatever_the_threads() {
    let p = SimParams::preset("tiny-v3").unwrap();
    let (m1, d1) = crate::sim::simulate(&p).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (m2, d2) = pool.install(|| crate::sim::simulate(&p).unwrap());
    assert_eq!(m1, m2);
    assert_eq!(d1, d2);
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.npz"), dir.path().join("b.npz"));
    crate::data::npz::write_participant(&a, &d1[0]).unwrap();
    crate::data::npz::write_participant(&b, &d2[0]).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Measured labels beside the exact ones; the second version stores neither record.
    for d in &d1 {
        let ex = d.markers_exact.as_ref().unwrap();
        assert_eq!(ex.shape(), d.markers.shape());
        assert_ne!(ex, &d.markers);
        assert_eq!(d.label_fault.as_ref().unwrap().shape(), &[d.n_frames(), 10]);
    }
    let other = SimParams {
        seed: 1,
        ..p.clone()
    };
    assert_ne!(
        crate::sim::simulate(&other).unwrap().1[0].markers,
        d1[0].markers
    );
}
