//! The whole simulated study (docs/simulator.md "Participants", "What each frame records"):
//! participants drawn from the seed, their recordings generated in parallel over participants
//! (each participant's frames depend only on the seed and its id, so the result does not
//! depend on the number of threads), and the dataset manifest.

use super::bed::{Bed, V3};
use super::body::{
    pose_body, Body, Build, Placement, Pose, Prominence, JOINTS_TRUE_NAMES, N_SEG, SEGMENT_NAMES,
};
use super::contact::ContactSolver;
use super::measure::{measure_run, Session};
use super::motion::{base_pose, motion_names, run_poses, script, Habits};
use super::params::SimParams;
use super::sensor::{read_mat_with, Hysteresis, SensorModel};
use super::SimError;
use crate::data::{Manifest, MotionInfo, ParticipantData, ParticipantInfo, Posture, Role};
use ndarray::{Array1, Array2, Array3};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One simulated participant.
#[derive(Clone, Debug, PartialEq)]
pub struct Participant {
    pub id: u32,
    pub role: Role,
    /// "M" or "F".
    pub sex: String,
    pub height_m: f64,
    pub weight_kg: f64,
    /// Lying offset: lateral and longitudinal (m), yaw (rad).
    pub dx_m: f64,
    pub dy_m: f64,
    pub yaw: f64,
    /// Soft-tissue factor: the mattress stiffness is divided by it.
    pub soft_tissue: f64,
    /// Build beyond height and weight.
    pub build: Build,
    /// This session's mattress stiffness factor and sensor gain.
    pub mattress: f64,
    pub gain: f64,
    /// Uniform in [0, 1): where in `[0, motion.pause_max]` this person's pause share lies.
    pub pause_u: f64,
}

/// Draw the participants of the study from the seed.
pub fn draw_participants(p: &SimParams) -> Vec<Participant> {
    let mut who = draw_cohort(p);
    if p.participants.span_ranges {
        span_ranges(p, &mut who);
    }
    who
}

/// Stretch the cohort's heights and weights linearly onto the configured ranges, so that the
/// extremes are the paper's stated ones; the body's BMI-driven breadth follows the new weight.
/// A cohort whose drawn values are all equal is left as it is.
fn span_ranges(p: &SimParams, who: &mut [Participant]) {
    let q = &p.participants;
    let span = |v: &[f64], lo: f64, hi: f64| -> Vec<f64> {
        let (a, b) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(*x), b.max(*x))
            });
        v.iter()
            .map(|x| {
                if b > a {
                    lo + (x - a) / (b - a) * (hi - lo)
                } else {
                    *x
                }
            })
            .collect()
    };
    let h: Vec<f64> = who.iter().map(|w| w.height_m).collect();
    let w: Vec<f64> = who.iter().map(|w| w.weight_kg).collect();
    let h = span(&h, q.height_min_m, q.height_max_m);
    let w = span(&w, q.weight_min_kg, q.weight_max_kg);
    for (x, (h, w)) in who.iter_mut().zip(h.into_iter().zip(w)) {
        x.height_m = (h * 1000.0).round() / 1000.0;
        x.weight_kg = (w * 10.0).round() / 10.0;
        x.build.soft =
            (x.weight_kg / (x.height_m * x.height_m) / q.bmi_mean_kg_m2).powf(q.width_bmi_exponent);
    }
}

/// The participants as drawn, before any stretching onto the ranges.
fn draw_cohort(p: &SimParams) -> Vec<Participant> {
    let q = &p.participants;
    let n = q.n_design + q.n_cv;
    let mut rng = crate::core::seed::rng(p.seed, "sim-participants");
    let mut sexes: Vec<&str> = (0..n)
        .map(|i| if i < q.n_female { "F" } else { "M" })
        .collect();
    sexes.shuffle(&mut rng);
    let z = Normal::new(0.0, 1.0).expect("unit normal");
    (0..n)
        .map(|i| {
            let sex = sexes[i];
            let mean = if sex == "F" {
                q.female_height_mean_m
            } else {
                q.male_height_mean_m
            };
            let h =
                (mean + q.height_sd_m * z.sample(&mut rng)).clamp(q.height_min_m, q.height_max_m);
            let bmi = (q.bmi_mean_kg_m2 + q.bmi_sd_kg_m2 * z.sample(&mut rng)).max(10.0);
            let w = (bmi * h * h).clamp(q.weight_min_kg, q.weight_max_kg);
            let dx = q.offset_sd_m * z.sample(&mut rng);
            let dy = q.longitudinal_sd_m * z.sample(&mut rng);
            let yaw = q.yaw_sd_deg.to_radians() * z.sample(&mut rng);
            let soft = if q.soft_tissue_max > q.soft_tissue_min {
                rng.gen_range(q.soft_tissue_min..q.soft_tissue_max)
            } else {
                q.soft_tissue_min
            };
            // The second version's sources of variation come from a stream of their own, so
            // that the first version's draws above are the same numbers.
            let id = q.first_id + i as u32;
            let mut var = crate::core::seed::rng(p.seed, &format!("sim-variation-p{id}"));
            let mut zv = || -> f64 { z.sample(&mut var) };
            let (z_sh, z_hip, z_mat, z_gain) = (zv(), zv(), zv(), zv());
            let pause_u: f64 = var.gen_range(0.0..1.0);
            let sex_sh = if sex == "F" {
                q.female_shoulder_scale
            } else {
                1.0
            };
            let sex_hip = if sex == "F" { q.female_hip_scale } else { 1.0 };
            let build = Build {
                shoulder_bone: sex_sh * (q.width_sd * z_sh).exp(),
                hip_bone: sex_hip * (q.width_sd * z_hip).exp(),
                soft: (w / (h * h) / q.bmi_mean_kg_m2).powf(q.width_bmi_exponent),
            };
            Participant {
                id,
                role: if i < q.n_design {
                    Role::Design
                } else {
                    Role::Cv
                },
                sex: sex.to_string(),
                height_m: (h * 1000.0).round() / 1000.0,
                weight_kg: (w * 10.0).round() / 10.0,
                dx_m: dx,
                dy_m: dy,
                yaw,
                soft_tissue: soft,
                build,
                mattress: (q.mattress_stiffness_sd * z_mat).exp(),
                gain: (p.sensor.gain_sd * z_gain).exp(),
                pause_u,
            }
        })
        .collect()
}

/// One frame, simulated: the sensor image and everything the simulator knows.
#[derive(Clone, Debug)]
pub struct FrameOut {
    pub image: Vec<f32>,
    pub markers: [[f64; 3]; 10],
    pub joints_true: [[f64; 3]; 5],
    pub contact: [bool; N_SEG],
    pub summary: super::contact::ContactSummary,
    /// The bony prominences of the posed body (world, m).
    pub bony: Vec<Prominence>,
}

/// Simulate one frame of `body` in `pose` (the building block of the study and of the tests).
#[allow(clippy::too_many_arguments)]
pub fn simulate_frame(
    p: &SimParams,
    body: &Body,
    soft_tissue: f64,
    pose: &Pose,
    seated: bool,
    sensor: &SensorModel,
    solver_cache: &mut Option<(f64, Bed, ContactSolver)>,
    rng: &mut impl Rng,
) -> FrameOut {
    simulate_frame_with(
        p,
        body,
        soft_tissue,
        pose,
        seated,
        sensor,
        None,
        solver_cache,
        rng,
    )
}

/// [`simulate_frame`] with the session's sensor hysteresis, if any.
#[allow(clippy::too_many_arguments)]
pub fn simulate_frame_with(
    p: &SimParams,
    body: &Body,
    soft_tissue: f64,
    pose: &Pose,
    seated: bool,
    sensor: &SensorModel,
    memory: Option<&mut Hysteresis>,
    solver_cache: &mut Option<(f64, Bed, ContactSolver)>,
    rng: &mut impl Rng,
) -> FrameOut {
    let beta = pose.bed_angle_deg;
    let rebuild = !matches!(solver_cache, Some((b, _, _)) if *b == beta);
    if rebuild {
        let bed = Bed::new(
            p.mat.geometry(),
            beta,
            p.bed.margin_taxels,
            p.sensor.subsamples,
        );
        let solver = ContactSolver::new(&bed);
        *solver_cache = Some((beta, bed, solver));
    }
    let (_, bed, solver) = solver_cache.as_mut().expect("built above");
    let posed = pose_body(body, pose, bed, placement(p, seated));
    let k = p.contact.stiffness_pa_per_m / soft_tissue;
    let summary = solver.solve(bed, body, &posed, &p.contact, k);
    let cells = p.mat.rows * p.mat.cols;
    let mut image = vec![0.0f32; cells];
    let mut scratch = vec![0.0f64; cells];
    read_mat_with(
        bed,
        &solver.pressure_pa,
        sensor,
        memory,
        rng,
        &mut image,
        &mut scratch,
    );
    FrameOut {
        image,
        markers: posed.markers,
        joints_true: posed.joints_true,
        contact: summary.contact,
        summary,
        bony: posed.bony,
    }
}

/// Where the body lies along the bed in the posture.
fn placement(p: &SimParams, seated: bool) -> Placement {
    if seated {
        Placement::LumbarBeforeHinge(p.bed.seated_lumbar_before_hinge_m)
    } else {
        Placement::HeadClearance(p.bed.head_clearance_m)
    }
}

/// The markers and true joints of `body` in the rest pose `base` on the bed at `beta` (deg):
/// what the soft-tissue artefact measures a segment's rotation from.
fn rest_markers(
    p: &SimParams,
    body: &Body,
    base: &Pose,
    beta: f64,
    seated: bool,
) -> ([V3; 10], [V3; 5]) {
    let bed = Bed::new(
        p.mat.geometry(),
        beta,
        p.bed.margin_taxels,
        p.sensor.subsamples,
    );
    let rest = Pose {
        bed_angle_deg: beta,
        ..*base
    };
    let posed = pose_body(body, &rest, &bed, placement(p, seated));
    (posed.markers, posed.joints_true)
}

/// All frames of one participant.
pub fn simulate_participant(
    p: &SimParams,
    who: &Participant,
    progress: &(dyn Fn(usize) + Sync),
) -> ParticipantData {
    let body = Body::with_build(who.height_m, who.weight_kg, &p.body, who.build);
    let mut motion_rng = crate::core::seed::rng(p.seed, &format!("sim-motion-p{}", who.id));
    let mut sensor_rng = crate::core::seed::rng(p.seed, &format!("sim-sensor-p{}", who.id));
    let habits = Habits::draw(p, &mut motion_rng, who.pause_u);
    let mut base = base_pose(&habits);
    base.dx_m = who.dx_m;
    base.dy_m = who.dy_m;
    base.yaw = who.yaw;
    let runs = script(who.role, &p.motion);
    let n: usize = runs.iter().map(|r| r.frames).sum();
    let (rows, cols) = (p.mat.rows, p.mat.cols);
    let mut pressure = Array3::<f32>::zeros((n, rows, cols));
    let mut markers = Array3::<f32>::zeros((n, 10, 3));
    let mut joints = Array3::<f32>::zeros((n, JOINTS_TRUE_NAMES.len(), 3));
    let mut contact = Array2::<u8>::zeros((n, N_SEG));
    let mut bed_angle = Array1::<f32>::zeros(n);
    let mut posture = Array1::<u8>::zeros(n);
    let mut motion = Array1::<u8>::zeros(n);
    let mut subset = Array1::<u8>::zeros(n);
    let session = SensorModel::new(&p.sensor, p.mat.saturation);
    let mut memory = Hysteresis::new(&p.sensor, p.motion.rate_hz, rows * cols);
    let mut exact = Exact::default();
    let mut cache = None;
    let mut f = 0usize;
    let mut since = 0usize;
    for run in &runs {
        let poses = run_poses(run, p, &habits, &base, &mut motion_rng);
        let seated = run.pattern.posture() == Posture::Seated;
        if let Some(h) = memory.as_mut() {
            h.reset();
        }
        exact.runs.push((f, poses.len(), seated));
        for pose in &poses {
            // The session's gain, rising by `creep` over the recording.
            let sensor = SensorModel {
                gain: who.gain * (1.0 + p.sensor.creep * f as f64 / n.max(1) as f64),
                ..session
            };
            let out = simulate_frame_with(
                p,
                &body,
                who.soft_tissue / who.mattress,
                pose,
                seated,
                &sensor,
                memory.as_mut(),
                &mut cache,
                &mut sensor_rng,
            );
            exact.markers.push(out.markers);
            exact.joints.push(out.joints_true);
            if let Some(slice) = pressure.index_axis_mut(ndarray::Axis(0), f).as_slice_mut() {
                slice.copy_from_slice(&out.image);
            }
            for m in 0..10 {
                for k in 0..3 {
                    markers[[f, m, k]] = out.markers[m][k] as f32;
                }
            }
            for j in 0..JOINTS_TRUE_NAMES.len() {
                for k in 0..3 {
                    joints[[f, j, k]] = out.joints_true[j][k] as f32;
                }
            }
            for s in 0..N_SEG {
                contact[[f, s]] = out.contact[s] as u8;
            }
            bed_angle[f] = pose.bed_angle_deg as f32;
            posture[f] = run.pattern.posture() as u8;
            motion[f] = run.pattern.motion_id(run.side);
            subset[f] = run.pattern.subset() as u8;
            f += 1;
            since += 1;
            if since == 64 {
                progress(since);
                since = 0;
            }
        }
    }
    progress(since);
    let (markers_exact, label_fault) = if p.measurement.is_off() {
        (None, None)
    } else {
        let faults = measure_labels(p, who, &body, &base, &exact, &mut markers);
        (Some(exact.to_array()), Some(faults))
    };
    ParticipantData {
        id: who.id,
        pressure,
        markers,
        markers_exact,
        label_fault,
        bed_angle_deg: bed_angle,
        posture,
        motion,
        subset,
        joints_true: Some(joints),
        contact: Some(contact),
    }
}

/// The exact markers and true joints of a participant's frames, and its runs as (first frame,
/// frames, seated).
#[derive(Default)]
struct Exact {
    markers: Vec<[V3; 10]>,
    joints: Vec<[V3; 5]>,
    runs: Vec<(usize, usize, bool)>,
}

impl Exact {
    fn to_array(&self) -> Array3<f32> {
        Array3::from_shape_fn((self.markers.len(), 10, 3), |(f, m, k)| {
            self.markers[f][m][k] as f32
        })
    }
}

/// Replace `markers` (the exact ones) by the measured labels, run by run; returns each label's
/// fault code (N×10).
fn measure_labels(
    p: &SimParams,
    who: &Participant,
    body: &Body,
    base: &Pose,
    exact: &Exact,
    markers: &mut Array3<f32>,
) -> Array2<u8> {
    let session = Session::draw(p, who.id);
    let mut lag_rng = crate::core::seed::rng(p.seed, &format!("sim-lag-p{}", who.id));
    let mut fault_rng = crate::core::seed::rng(p.seed, &format!("sim-faults-p{}", who.id));
    let mut codes = Array2::<u8>::zeros((exact.markers.len(), 10));
    for &(start, len, seated) in &exact.runs {
        if len == 0 {
            continue;
        }
        let beta = if seated {
            p.bed.seated_angle_deg
        } else {
            p.bed.supine_angle_deg
        };
        let (rest_markers, rest_joints) = rest_markers(p, body, base, beta, seated);
        let run = super::measure::Run {
            markers: &exact.markers[start..start + len],
            joints: &exact.joints[start..start + len],
            rest_markers,
            rest_joints,
            bed_angle_deg: beta,
        };
        let (labels, faults) = measure_run(p, &run, &session, &mut lag_rng, &mut fault_rng);
        for (i, (label, fault)) in labels.iter().zip(&faults).enumerate() {
            for m in 0..10 {
                for k in 0..3 {
                    markers[[start + i, m, k]] = label[m][k] as f32;
                }
                codes[[start + i, m]] = fault[m];
            }
        }
    }
    codes
}

/// Total frames the study will have (for a progress bar).
pub fn total_frames(p: &SimParams) -> usize {
    let per = |role| {
        script(role, &p.motion)
            .iter()
            .map(|r| r.frames)
            .sum::<usize>()
    };
    p.participants.n_design * per(Role::Design) + p.participants.n_cv * per(Role::Cv)
}

/// The manifest of a study (frame counts and checksums are filled in by `Dataset::write`).
pub fn manifest(p: &SimParams, who: &[Participant], source: &str) -> Result<Manifest, SimError> {
    let mut params = p.to_table()?;
    params.insert(
        "joints_true_names".into(),
        toml::Value::Array(
            JOINTS_TRUE_NAMES
                .iter()
                .map(|s| toml::Value::String(s.to_string()))
                .collect(),
        ),
    );
    params.insert(
        "segment_names".into(),
        toml::Value::Array(
            SEGMENT_NAMES
                .iter()
                .map(|s| toml::Value::String(s.to_string()))
                .collect(),
        ),
    );
    params.insert("params_hash".into(), toml::Value::String(p.hash()));
    Ok(Manifest {
        format_version: crate::data::manifest::FORMAT_VERSION,
        generator: format!("bedpose-sim {}", env!("CARGO_PKG_VERSION")),
        source: source.to_string(),
        seed: Some(p.seed),
        mat: p.mat.geometry(),
        motions: motion_names()
            .into_iter()
            .map(|(id, name)| MotionInfo { id, name })
            .collect(),
        participants: who
            .iter()
            .map(|w| ParticipantInfo {
                id: w.id,
                role: w.role,
                sex: w.sex.clone(),
                height_m: w.height_m,
                weight_kg: w.weight_kg,
                frames: 0,
                sha256: String::new(),
            })
            .collect(),
        params,
    })
}

/// Simulate the whole study, calling `progress(frames_done_since_last_call)` as it goes.
pub fn simulate_study(
    p: &SimParams,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Vec<Participant>, Vec<ParticipantData>), SimError> {
    p.validate()?;
    let who = draw_participants(p);
    let done = AtomicUsize::new(0);
    let data: Vec<ParticipantData> = who
        .par_iter()
        .map(|w| {
            simulate_participant(p, w, &|k| {
                done.fetch_add(k, Ordering::Relaxed);
                progress(k)
            })
        })
        .collect();
    Ok((who, data))
}
