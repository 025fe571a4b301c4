//! The whole simulated study (docs/simulator.md "Participants", "What each frame records"):
//! participants drawn from the seed, their recordings generated in parallel over participants
//! (each participant's frames depend only on the seed and its id, so the result does not
//! depend on the number of threads), and the dataset manifest.

use super::bed::Bed;
use super::body::{
    pose_body, Body, Build, Placement, Pose, Prominence, JOINTS_TRUE_NAMES, N_SEG, SEGMENT_NAMES,
};
use super::contact::ContactSolver;
use super::motion::{base_pose, motion_names, run_poses, script, Habits};
use super::params::SimParams;
use super::sensor::{read_mat, SensorModel};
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
    let placement = if seated {
        Placement::LumbarBeforeHinge(p.bed.seated_lumbar_before_hinge_m)
    } else {
        Placement::HeadClearance(p.bed.head_clearance_m)
    };
    let posed = pose_body(body, pose, bed, placement);
    let k = p.contact.stiffness_pa_per_m / soft_tissue;
    let summary = solver.solve(bed, body, &posed, &p.contact, k);
    let cells = p.mat.rows * p.mat.cols;
    let mut image = vec![0.0f32; cells];
    let mut scratch = vec![0.0f64; cells];
    read_mat(
        bed,
        &solver.pressure_pa,
        sensor,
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
    let mut cache = None;
    let mut f = 0usize;
    let mut since = 0usize;
    for run in &runs {
        let poses = run_poses(run, p, &habits, &base, &mut motion_rng);
        let seated = run.pattern.posture() == Posture::Seated;
        for pose in &poses {
            // The session's gain, rising by `creep` over the recording.
            let sensor = SensorModel {
                gain: who.gain * (1.0 + p.sensor.creep * f as f64 / n.max(1) as f64),
                ..session
            };
            let out = simulate_frame(
                p,
                &body,
                who.soft_tissue / who.mattress,
                pose,
                seated,
                &sensor,
                &mut cache,
                &mut sensor_rng,
            );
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
    ParticipantData {
        id: who.id,
        pressure,
        markers,
        bed_angle_deg: bed_angle,
        posture,
        motion,
        subset,
        joints_true: Some(joints),
        contact: Some(contact),
    }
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
