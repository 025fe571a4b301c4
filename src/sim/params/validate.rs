//! Validation of [`SimParams`]: every field checked once, before any work, one function per
//! section of the parameters (in the order mat, bed, participants, body, contact, sensor,
//! motion), and the upper bounds that make a typo fail here instead of in an allocation far
//! away. Each error names the key and the reason.

use super::{
    BedParams, BodyParams, ContactParams, MatParams, MotionParams, ParticipantParams, SensorParams,
    SimParams,
};
use crate::sim::SimError;

/// Upper bound on `mat.rows` and on `mat.cols` (taxels along one side of the mat). The paper's
/// mat is 64×27 and the resolution ablation doubles it; 4096 leaves room for any real mat while a
/// typo (10¹¹) fails here instead of in an allocation far away.
pub const MAX_MAT_SIDE: usize = 4096;
/// Upper bound on `mat.rows × mat.cols` (taxels per frame; computed with checked arithmetic, so
/// that a product that wraps around cannot pass). 10⁶ is 580 times the paper's 1728 taxels; a
/// frame of 10⁶ taxels is already 4 MB of f32, times every frame of the study.
pub const MAX_MAT_TAXELS: usize = 1_000_000;
/// Upper bound on `mat.pad` (zero taxels added on every side of the working grid). The paper
/// pads by 10; the augmentations shift by at most a few taxels, so 256 is generous while keeping
/// the padded grid (and every image the features build on it) small.
pub const MAX_MAT_PAD: usize = 256;
/// Upper bound on the padded grid, `(rows + 2·pad) × (cols + 2·pad)` taxels (checked
/// arithmetic): the size of every padded image the features and augmentations allocate per frame
/// (84×47 = 3948 on the paper's mat; twice [`MAX_MAT_TAXELS`] leaves room for the usual pad on
/// the largest mat).
pub const MAX_PADDED_TAXELS: usize = 2_000_000;
/// Upper bound on `bed.margin_taxels` (bed beyond the mat on every side, in taxel pitches; the
/// paper's bed uses 12). 200 pitches is more than 5 m of bed at the paper's pitch.
pub const MAX_BED_MARGIN_TAXELS: usize = 200;
/// Upper bound on `sensor.subsamples` (sub-grid points per taxel side; the paper's 3). The
/// contact grid grows with its square; 16² = 256 points per taxel is far past convergence.
pub const MAX_SENSOR_SUBSAMPLES: usize = 16;
/// Upper bound on the contact grid, `((rows + 2·margin)·subsamples) × ((cols +
/// 2·margin)·subsamples)` sub-points (checked arithmetic): each simulating thread holds a few
/// arrays of this length (the paper's grid has 264×153 = 40,392 points; 4·10⁶ is 100 times that,
/// a few hundred MB per thread).
pub const MAX_CONTACT_SUBPOINTS: usize = 4_000_000;
/// Upper bound on `participants.n_design + participants.n_cv` (the paper has 17).
pub const MAX_PARTICIPANTS: usize = 200;
/// Participant ids (`participants.first_id` + index) stay below this (the paper's run 2–18).
pub const MAX_PARTICIPANT_ID: usize = 250;
/// Upper bound on each `motion.*_frames` count (frames of one motion pattern per side; the
/// paper's largest is 200): every frame is simulated and stored.
pub const MAX_FRAMES_PER_MOTION: usize = 100_000;
/// Upper bound on the frames of one side of one participant, all motions and both uncertainty
/// sets summed (checked arithmetic); a participant records both sides (the paper: 860 per side).
pub const MAX_FRAMES_PER_SIDE: usize = 100_000;
/// Upper bound on the pressure values of the whole study, participants × frames × taxels
/// (checked arithmetic). The simulator holds the study in memory as f32 before writing it:
/// 2·10⁹ values are 8 GB, 39 times the paper's study (29,890 frames × 1728 taxels), enough for
/// the paper's protocol with the most participants allowed.
pub const MAX_STUDY_PRESSURE_VALUES: usize = 2_000_000_000;
/// Upper bound on `body.trunk_capsules` (side-by-side capsules per trunk segment; the paper's 3).
pub const MAX_TRUNK_CAPSULES: usize = 9;
/// Upper bound on `contact.overlap_iterations` (re-assignment rounds per frame; the paper's 3).
pub const MAX_OVERLAP_ITERATIONS: usize = 20;

impl SimParams {
    /// Check every field once, before any work: names the key and the reason.
    pub fn validate(&self) -> Result<(), SimError> {
        mat(&self.mat)?;
        bed(&self.bed)?;
        participants(&self.participants)?;
        body(&self.body)?;
        contact(&self.contact)?;
        sensor(&self.sensor, &self.mat, &self.bed)?;
        motion(&self.motion, &self.participants, &self.mat)?;
        super::measurement::validate_v3(self)
    }
}

/// The error of `key`, for `msg`.
fn bad(key: &str, msg: String) -> Result<(), SimError> {
    Err(SimError::Param {
        key: key.to_string(),
        msg,
    })
}

macro_rules! pos {
    ($key:literal, $v:expr) => {
        if !($v.is_finite() && $v > 0.0) {
            return bad($key, format!("must be positive, got {}", $v));
        }
    };
}
macro_rules! nonneg {
    ($key:literal, $v:expr) => {
        if !($v.is_finite() && $v >= 0.0) {
            return bad($key, format!("must be non-negative, got {}", $v));
        }
    };
}
macro_rules! at_most {
    ($key:literal, $v:expr, $max:ident, $what:literal) => {
        if $v > $max {
            return bad(
                $key,
                format!(
                    "{} {} is more than this simulator allows (at most {}, `{}`)",
                    $v,
                    $what,
                    $max,
                    stringify!($max)
                ),
            );
        }
    };
}

/// The mat: its size (bounded, the products checked), padding, pitch, head rest and ceiling.
fn mat(m: &MatParams) -> Result<(), SimError> {
    if m.rows == 0 {
        return bad("mat.rows", "the mat needs at least one row (got 0)".into());
    }
    if m.cols == 0 {
        return bad(
            "mat.cols",
            "the mat needs at least one column (got 0)".into(),
        );
    }
    at_most!("mat.rows", m.rows, MAX_MAT_SIDE, "rows");
    at_most!("mat.cols", m.cols, MAX_MAT_SIDE, "columns");
    match m.rows.checked_mul(m.cols) {
        Some(n) if n <= MAX_MAT_TAXELS => {}
        _ => {
            return bad(
                "mat.rows",
                format!(
                    "mat.rows × mat.cols = {}×{} taxels is more than this simulator allows \
                     (at most {MAX_MAT_TAXELS}, `MAX_MAT_TAXELS`)",
                    m.rows, m.cols
                ),
            )
        }
    }
    at_most!("mat.pad", m.pad, MAX_MAT_PAD, "taxels of padding");
    let padded = |n: usize| m.pad.checked_mul(2).and_then(|p2| n.checked_add(p2));
    match padded(m.rows)
        .zip(padded(m.cols))
        .and_then(|(r, c)| r.checked_mul(c))
    {
        Some(n) if n <= MAX_PADDED_TAXELS => {}
        _ => {
            return bad(
                "mat.pad",
                format!(
                    "the padded grid (rows + 2·pad) × (cols + 2·pad) of {}×{} with pad {} is \
                     more than this simulator allows (at most {MAX_PADDED_TAXELS} taxels, \
                     `MAX_PADDED_TAXELS`)",
                    m.rows, m.cols, m.pad
                ),
            )
        }
    }
    pos!("mat.pitch_m", m.pitch_m);
    if m.pitch_m > 0.2 {
        return bad(
            "mat.pitch_m",
            format!("{} m is not a plausible taxel pitch (≤ 0.2 m)", m.pitch_m),
        );
    }
    if m.head_rest_rows > m.rows {
        return bad(
            "mat.head_rest_rows",
            format!("{} exceeds mat.rows = {}", m.head_rest_rows, m.rows),
        );
    }
    if !(m.saturation.is_finite() && m.saturation > 0.0) {
        return bad(
            "mat.saturation",
            format!("must be positive, got {}", m.saturation),
        );
    }
    Ok(())
}

/// The bed: head-rest angles, margin, clearance and the seated placement.
fn bed(b: &BedParams) -> Result<(), SimError> {
    for (k, v) in [
        ("bed.supine_angle_deg", b.supine_angle_deg),
        ("bed.seated_angle_deg", b.seated_angle_deg),
    ] {
        if !(v.is_finite() && (0.0..=80.0).contains(&v)) {
            return bad(k, format!("must be within 0–80 degrees, got {v}"));
        }
    }
    at_most!(
        "bed.margin_taxels",
        b.margin_taxels,
        MAX_BED_MARGIN_TAXELS,
        "taxels of margin"
    );
    nonneg!("bed.head_clearance_m", b.head_clearance_m);
    if !b.seated_lumbar_before_hinge_m.is_finite() {
        return bad("bed.seated_lumbar_before_hinge_m", "must be finite".into());
    }
    Ok(())
}

/// The participants: how many (and their ids), their heights, weights, build, placement and
/// the per-session mattress and soft-tissue factors.
fn participants(p: &ParticipantParams) -> Result<(), SimError> {
    at_most!(
        "participants.n_design",
        p.n_design,
        MAX_PARTICIPANTS,
        "design participants"
    );
    at_most!(
        "participants.n_cv",
        p.n_cv,
        MAX_PARTICIPANTS,
        "cross-validation participants"
    );
    // Both are ≤ MAX_PARTICIPANTS: the sums below cannot overflow.
    let n_all = p.n_design + p.n_cv;
    if n_all == 0 {
        return bad(
            "participants.n_cv",
            "the study needs at least one participant".into(),
        );
    }
    if n_all > MAX_PARTICIPANTS {
        return bad(
            "participants.n_cv",
            format!(
                "n_design + n_cv = {n_all} participants is more than this simulator allows \
                 (at most {MAX_PARTICIPANTS}, `MAX_PARTICIPANTS`)"
            ),
        );
    }
    if p.first_id as usize + n_all > MAX_PARTICIPANT_ID {
        return bad(
            "participants.first_id",
            format!(
                "ids {}–{} must stay below {MAX_PARTICIPANT_ID} (`MAX_PARTICIPANT_ID`)",
                p.first_id,
                p.first_id as usize + n_all - 1
            ),
        );
    }
    if p.n_female > n_all {
        return bad(
            "participants.n_female",
            format!("{} exceeds the {} participants", p.n_female, n_all),
        );
    }
    pos!("participants.height_min_m", p.height_min_m);
    pos!("participants.height_max_m", p.height_max_m);
    if p.height_min_m > p.height_max_m {
        return bad(
            "participants.height_min_m",
            format!("{} exceeds height_max_m {}", p.height_min_m, p.height_max_m),
        );
    }
    if p.height_min_m < 0.8 || p.height_max_m > 2.3 {
        return bad(
            "participants.height_max_m",
            "heights must lie within 0.8–2.3 m".into(),
        );
    }
    pos!("participants.weight_min_kg", p.weight_min_kg);
    pos!("participants.weight_max_kg", p.weight_max_kg);
    if p.weight_min_kg > p.weight_max_kg {
        return bad(
            "participants.weight_min_kg",
            format!(
                "{} exceeds weight_max_kg {}",
                p.weight_min_kg, p.weight_max_kg
            ),
        );
    }
    if p.weight_max_kg > 300.0 {
        return bad("participants.weight_max_kg", "at most 300 kg".into());
    }
    pos!("participants.male_height_mean_m", p.male_height_mean_m);
    pos!("participants.female_height_mean_m", p.female_height_mean_m);
    nonneg!("participants.height_sd_m", p.height_sd_m);
    pos!("participants.bmi_mean_kg_m2", p.bmi_mean_kg_m2);
    nonneg!("participants.bmi_sd_kg_m2", p.bmi_sd_kg_m2);
    nonneg!("participants.offset_sd_m", p.offset_sd_m);
    nonneg!("participants.longitudinal_sd_m", p.longitudinal_sd_m);
    nonneg!("participants.yaw_sd_deg", p.yaw_sd_deg);
    if !(p.width_bmi_exponent.is_finite() && p.width_bmi_exponent.abs() <= 2.0) {
        return bad(
            "participants.width_bmi_exponent",
            format!("must be within ±2, got {}", p.width_bmi_exponent),
        );
    }
    for (k, v) in [
        (
            "participants.female_shoulder_scale",
            p.female_shoulder_scale,
        ),
        ("participants.female_hip_scale", p.female_hip_scale),
    ] {
        if !(v.is_finite() && (0.5..=2.0).contains(&v)) {
            return bad(k, format!("must be within 0.5–2, got {v}"));
        }
    }
    for (k, v) in [
        ("participants.width_sd", p.width_sd),
        (
            "participants.mattress_stiffness_sd",
            p.mattress_stiffness_sd,
        ),
    ] {
        if !(v.is_finite() && (0.0..=0.5).contains(&v)) {
            return bad(
                k,
                format!("must be within 0–0.5 (a log-normal sd), got {v}"),
            );
        }
    }
    pos!("participants.soft_tissue_min", p.soft_tissue_min);
    pos!("participants.soft_tissue_max", p.soft_tissue_max);
    if p.soft_tissue_min > p.soft_tissue_max {
        return bad(
            "participants.soft_tissue_min",
            "exceeds soft_tissue_max".into(),
        );
    }
    Ok(())
}

/// The anthropometry: length and mass fractions (the masses summing to 1), trunk capsules,
/// the DOFs the estimator lacks, markers and bony prominences.
fn body(y: &BodyParams) -> Result<(), SimError> {
    pos!("body.tissue_density_kg_m3", y.tissue_density_kg_m3);
    for (k, v) in [
        ("body.upper_arm_len_frac", y.upper_arm_len_frac),
        ("body.forearm_len_frac", y.forearm_len_frac),
        ("body.hand_len_frac", y.hand_len_frac),
        ("body.thigh_len_frac", y.thigh_len_frac),
        ("body.shank_len_frac", y.shank_len_frac),
        ("body.foot_len_frac", y.foot_len_frac),
        ("body.shoulder_width_frac", y.shoulder_width_frac),
        ("body.hip_width_frac", y.hip_width_frac),
        ("body.pelvis_len_frac", y.pelvis_len_frac),
        ("body.abdomen_len_frac", y.abdomen_len_frac),
        ("body.thorax_len_frac", y.thorax_len_frac),
        ("body.neck_len_frac", y.neck_len_frac),
        ("body.head_len_frac", y.head_len_frac),
        ("body.head_neck_mass_frac", y.head_neck_mass_frac),
        ("body.trunk_mass_frac", y.trunk_mass_frac),
        ("body.thorax_share", y.thorax_share),
        ("body.abdomen_share", y.abdomen_share),
        ("body.pelvis_share", y.pelvis_share),
        ("body.upper_arm_mass_frac", y.upper_arm_mass_frac),
        ("body.forearm_mass_frac", y.forearm_mass_frac),
        ("body.hand_mass_frac", y.hand_mass_frac),
        ("body.thigh_mass_frac", y.thigh_mass_frac),
        ("body.shank_mass_frac", y.shank_mass_frac),
        ("body.foot_mass_frac", y.foot_mass_frac),
        ("body.thorax_width_frac", y.thorax_width_frac),
        ("body.pelvis_width_frac", y.pelvis_width_frac),
    ] {
        if !(v.is_finite() && v > 0.0 && v < 1.0) {
            return bad(k, format!("must be a fraction in (0, 1), got {v}"));
        }
    }
    let shares = y.thorax_share + y.abdomen_share + y.pelvis_share;
    if (shares - 1.0).abs() > 1e-3 {
        return bad(
            "body.thorax_share",
            format!("thorax_share + abdomen_share + pelvis_share must be 1, got {shares}"),
        );
    }
    let total = y.head_neck_mass_frac
        + y.trunk_mass_frac
        + 2.0
            * (y.upper_arm_mass_frac
                + y.forearm_mass_frac
                + y.hand_mass_frac
                + y.thigh_mass_frac
                + y.shank_mass_frac
                + y.foot_mass_frac);
    if (total - 1.0).abs() > 0.02 {
        return bad(
            "body.trunk_mass_frac",
            format!("segment mass fractions must sum to 1 (±0.02), got {total:.4}"),
        );
    }
    if !(1..=MAX_TRUNK_CAPSULES).contains(&y.trunk_capsules) {
        return bad(
            "body.trunk_capsules",
            format!(
                "must be 1–{MAX_TRUNK_CAPSULES} (`MAX_TRUNK_CAPSULES`), got {}",
                y.trunk_capsules
            ),
        );
    }
    nonneg!("body.lordosis_m", y.lordosis_m);
    nonneg!("body.spine_roll_sd_deg", y.spine_roll_sd_deg);
    if !y.ankle_plantarflex_deg.is_finite() || y.ankle_plantarflex_deg.abs() > 80.0 {
        return bad(
            "body.ankle_plantarflex_deg",
            "must be within ±80 degrees".into(),
        );
    }
    nonneg!("body.ankle_sd_deg", y.ankle_sd_deg);
    if !y.wrist_flex_deg.is_finite() || y.wrist_flex_deg.abs() > 80.0 {
        return bad("body.wrist_flex_deg", "must be within ±80 degrees".into());
    }
    nonneg!("body.wrist_sd_deg", y.wrist_sd_deg);
    nonneg!("body.marker_radius_m", y.marker_radius_m);
    if !(y.hip_joint_spacing_frac.is_finite()
        && y.hip_joint_spacing_frac > 0.0
        && y.hip_joint_spacing_frac < 0.5)
    {
        return bad(
            "body.hip_joint_spacing_frac",
            format!(
                "must be a fraction in (0, 0.5), got {}",
                y.hip_joint_spacing_frac
            ),
        );
    }
    for (k, v) in [
        ("body.sacrum_gain", y.sacrum_gain),
        ("body.heel_gain", y.heel_gain),
        ("body.scapula_gain", y.scapula_gain),
        ("body.occiput_gain", y.occiput_gain),
    ] {
        if !(v.is_finite() && (0.0..=50.0).contains(&v)) {
            return bad(k, format!("must be within 0–50, got {v}"));
        }
    }
    if !(y.bony_sigma_m.is_finite() && y.bony_sigma_m > 0.0 && y.bony_sigma_m <= 0.2) {
        return bad(
            "body.bony_sigma_m",
            format!("must be within (0, 0.2] m, got {}", y.bony_sigma_m),
        );
    }
    Ok(())
}

/// The mattress and equilibrium.
fn contact(c: &ContactParams) -> Result<(), SimError> {
    pos!("contact.stiffness_pa_per_m", c.stiffness_pa_per_m);
    nonneg!("contact.contact_gap_m", c.contact_gap_m);
    pos!("contact.max_sink_m", c.max_sink_m);
    pos!("contact.gravity_m_s2", c.gravity_m_s2);
    at_most!(
        "contact.overlap_iterations",
        c.overlap_iterations,
        MAX_OVERLAP_ITERATIONS,
        "rounds"
    );
    Ok(())
}

/// The sensor: sub-sampling (with the size of the contact grid it makes over the mat and the
/// bed's margin), units, crosstalk, noise, gain, creep and the cover sheet.
fn sensor(s: &SensorParams, m: &MatParams, bed: &BedParams) -> Result<(), SimError> {
    if !(1..=MAX_SENSOR_SUBSAMPLES).contains(&s.subsamples) {
        return bad(
            "sensor.subsamples",
            format!(
                "must be 1–{MAX_SENSOR_SUBSAMPLES} (`MAX_SENSOR_SUBSAMPLES`), got {}",
                s.subsamples
            ),
        );
    }
    // Every factor is bounded above: the products cannot overflow, checked all the same.
    let grid = |n: usize| {
        bed.margin_taxels
            .checked_mul(2)
            .and_then(|m2| n.checked_add(m2))
            .and_then(|x| x.checked_mul(s.subsamples))
    };
    match grid(m.rows)
        .zip(grid(m.cols))
        .and_then(|(r, c)| r.checked_mul(c))
    {
        Some(n) if n <= MAX_CONTACT_SUBPOINTS => {}
        _ => {
            return bad(
                "sensor.subsamples",
                format!(
                    "the contact grid ((rows + 2·margin)·subsamples) × ((cols + \
                     2·margin)·subsamples) of {}×{} taxels, margin {}, {} subsamples is more \
                     than this simulator allows (at most {MAX_CONTACT_SUBPOINTS} points, \
                     `MAX_CONTACT_SUBPOINTS`)",
                    m.rows, m.cols, bed.margin_taxels, s.subsamples
                ),
            )
        }
    }
    pos!("sensor.units_per_mmhg", s.units_per_mmhg);
    if !(s.crosstalk.is_finite() && (0.0..0.25).contains(&s.crosstalk)) {
        return bad(
            "sensor.crosstalk",
            format!("must be within [0, 0.25), got {}", s.crosstalk),
        );
    }
    nonneg!("sensor.noise_sd", s.noise_sd);
    nonneg!("sensor.dead_band", s.dead_band);
    if !(s.gain_sd.is_finite() && (0.0..=0.5).contains(&s.gain_sd)) {
        return bad(
            "sensor.gain_sd",
            format!("must be within 0–0.5 (a log-normal sd), got {}", s.gain_sd),
        );
    }
    if !(s.creep.is_finite() && (-0.5..=1.0).contains(&s.creep)) {
        return bad(
            "sensor.creep",
            format!("must be within −0.5–1, got {}", s.creep),
        );
    }
    // The blur's kernel reaches 3σ: keep it within a few taxels (its cost grows with σ over
    // the sub-grid step, so bound it by the pitch, not in metres alone).
    if !(s.cover_spread_m.is_finite()
        && s.cover_spread_m >= 0.0
        && s.cover_spread_m <= 2.0 * m.pitch_m)
    {
        return bad(
            "sensor.cover_spread_m",
            format!(
                "must be within 0 and 2 taxel pitches ({} m), got {}",
                2.0 * m.pitch_m,
                s.cover_spread_m
            ),
        );
    }
    Ok(())
}

/// The motions: rate, sway, pauses and habit ranges, then the frame counts (per motion, per
/// side of a participant, and the whole study's pressure values held in memory).
fn motion(mo: &MotionParams, p: &ParticipantParams, m: &MatParams) -> Result<(), SimError> {
    pos!("motion.rate_hz", mo.rate_hz);
    pos!("motion.cycle_s", mo.cycle_s);
    nonneg!("motion.sway_deg", mo.sway_deg);
    nonneg!("motion.sway_m", mo.sway_m);
    if !(mo.pause_max.is_finite() && (0.0..0.9).contains(&mo.pause_max)) {
        return bad(
            "motion.pause_max",
            format!("must be within [0, 0.9), got {}", mo.pause_max),
        );
    }
    let h = &mo.habits;
    for (k, [lo, hi]) in [
        ("motion.habits.arm_rest_az_rad", h.arm_rest_az_rad),
        ("motion.habits.leg_rest_az_rad", h.leg_rest_az_rad),
        ("motion.habits.sweep_max_az_rad", h.sweep_max_az_rad),
        ("motion.habits.elbow_max_rad", h.elbow_max_rad),
        ("motion.habits.leg_air_max_el_rad", h.leg_air_max_el_rad),
        ("motion.habits.leg_abd_max_rad", h.leg_abd_max_rad),
        ("motion.habits.knee_max_el_rad", h.knee_max_el_rad),
        (
            "motion.habits.ankle_rest_jitter_rad",
            h.ankle_rest_jitter_rad,
        ),
        ("motion.habits.tempo", h.tempo),
    ] {
        if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs() <= 3.2 && hi.abs() <= 3.2) {
            return bad(
                k,
                format!("must be [low, high] with low < high within ±3.2, got [{lo}, {hi}]"),
            );
        }
    }
    if h.tempo[0] <= 0.0 {
        return bad("motion.habits.tempo", "the tempo must be positive".into());
    }
    for (k, v) in [
        ("motion.arm_sweep_frames", mo.arm_sweep_frames),
        ("motion.elbow_flex_frames", mo.elbow_flex_frames),
        ("motion.arm_raised_frames", mo.arm_raised_frames),
        ("motion.leg_air_frames", mo.leg_air_frames),
        ("motion.leg_mat_frames", mo.leg_mat_frames),
        ("motion.seated_reach_frames", mo.seated_reach_frames),
        ("motion.seated_knee_frames", mo.seated_knee_frames),
        (
            "motion.uncertainty_frames_per_side",
            mo.uncertainty_frames_per_side,
        ),
    ] {
        if v > MAX_FRAMES_PER_MOTION {
            return bad(
                k,
                format!(
                    "{v} frames is more than this simulator allows (at most \
                     {MAX_FRAMES_PER_MOTION}, `MAX_FRAMES_PER_MOTION`)"
                ),
            );
        }
    }
    // The frames of one side of a design and of a cv participant (checked arithmetic).
    let sum = |xs: &[usize]| xs.iter().try_fold(0usize, |a, &x| a.checked_add(x));
    let common = [
        mo.arm_sweep_frames,
        mo.elbow_flex_frames,
        mo.arm_raised_frames,
        mo.seated_reach_frames,
        mo.seated_knee_frames,
    ];
    let design_side = sum(&common).and_then(|c| c.checked_add(mo.leg_mat_frames));
    let cv_side = sum(&common)
        .and_then(|c| c.checked_add(mo.leg_air_frames))
        .and_then(|c| {
            mo.uncertainty_frames_per_side
                .checked_mul(2)
                .and_then(|u| c.checked_add(u))
        });
    let (Some(design_side), Some(cv_side)) = (design_side, cv_side) else {
        return bad(
            "motion.arm_sweep_frames",
            "the frame counts overflow when summed".into(),
        );
    };
    let per_side = design_side.max(cv_side);
    if per_side == 0 {
        return bad(
            "motion.arm_sweep_frames",
            "every frame count is 0: the study would be empty".into(),
        );
    }
    if per_side > MAX_FRAMES_PER_SIDE {
        return bad(
            "motion.arm_sweep_frames",
            format!(
                "{per_side} frames per side of a participant (all motions summed) is more \
                 than this simulator allows (at most {MAX_FRAMES_PER_SIDE}, \
                 `MAX_FRAMES_PER_SIDE`)"
            ),
        );
    }
    // The whole study in memory: participants × frames × taxels (checked arithmetic).
    let study = p
        .n_design
        .checked_mul(2 * design_side)
        .zip(p.n_cv.checked_mul(2 * cv_side))
        .and_then(|(d, c)| d.checked_add(c))
        .and_then(|frames| frames.checked_mul(m.rows * m.cols));
    match study {
        Some(n) if n <= MAX_STUDY_PRESSURE_VALUES => {}
        _ => {
            return bad(
                "motion.arm_sweep_frames",
                format!(
                    "the study's participants × frames × taxels is more pressure values \
                     than this simulator allows (at most {MAX_STUDY_PRESSURE_VALUES}, \
                     `MAX_STUDY_PRESSURE_VALUES`): fewer participants, frames or taxels"
                ),
            )
        }
    }
    Ok(())
}
