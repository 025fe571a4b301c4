//! `SimParams`: every quantity of docs/simulator.md as a typed, documented parameter (units in the
//! names), the `paper` and `tiny` presets, the `[simulate]` TOML table (preset + overrides, merged
//! table by table, unknown keys named with a did-you-mean), validation and the cache hash.

use super::SimError;
use serde::{Deserialize, Serialize};

/// The whole simulated study: mat, bed, participants, body, contact, sensor and motions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimParams {
    /// The preset these parameters start from ("paper" or "tiny"); recorded as the source.
    pub preset: String,
    /// The study seed: participants, motions, sway and sensor noise all derive from it.
    pub seed: u64,
    pub mat: MatParams,
    pub bed: BedParams,
    pub participants: ParticipantParams,
    pub body: BodyParams,
    pub contact: ContactParams,
    pub sensor: SensorParams,
    pub motion: MotionParams,
}

/// The pressure mat (docs/simulator.md "Frame and bed"; docs/original-code.md §2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatParams {
    /// Taxel rows; row 0 at the head end.
    pub rows: usize,
    /// Taxel columns; column 0 on the participant's right.
    pub cols: usize,
    /// Distance between taxel centres (m).
    pub pitch_m: f64,
    /// Zero padding of the original working grid (taxels per side); sets the frame's origin.
    pub pad: usize,
    /// Rows (from row 0) that lie on the head rest; the hinge is after the last one.
    pub head_rest_rows: usize,
    /// Sensor ceiling (sensor units).
    pub saturation: f32,
}

/// The two-plane configurable bed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BedParams {
    /// Head-rest angle of the supine posture (deg).
    pub supine_angle_deg: f64,
    /// Head-rest angle of the seated posture (deg).
    pub seated_angle_deg: f64,
    /// The bed (the mattress that carries the body) extends this many taxel pitches beyond
    /// the mat on every side; pressure there is not sensed.
    pub margin_taxels: usize,
    /// Supine: distance from the top of the head to the head end of the mat (m), before the
    /// participant's lying offset.
    pub head_clearance_m: f64,
    /// Seated: distance of the lumbar joint (top of the pelvis) before the hinge line (m).
    pub seated_lumbar_before_hinge_m: f64,
}

/// The simulated participants (docs/simulator.md "Participants").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticipantParams {
    /// Id of the first participant (the paper's ids start at 2).
    pub first_id: u32,
    /// Number of network-design participants (ids first_id ..).
    pub n_design: usize,
    /// Number of cross-validation participants (the ids after the design set).
    pub n_cv: usize,
    /// How many of all participants are female (the rest male).
    pub n_female: usize,
    /// Range of heights (m).
    pub height_min_m: f64,
    pub height_max_m: f64,
    /// Range of weights (kg).
    pub weight_min_kg: f64,
    pub weight_max_kg: f64,
    /// Mean height of the male / female participants before clipping to the range (m).
    pub male_height_mean_m: f64,
    pub female_height_mean_m: f64,
    /// Standard deviation of height within a sex (m).
    pub height_sd_m: f64,
    /// Body-mass index, mean and standard deviation (kg/m²): weight = BMI·height², so weight
    /// correlates with height the way it does in people.
    pub bmi_mean_kg_m2: f64,
    pub bmi_sd_kg_m2: f64,
    /// Lying offset on the mat: lateral standard deviation (m), longitudinal standard deviation
    /// (m, how far from the head end a person settles) and yaw (deg).
    pub offset_sd_m: f64,
    pub longitudinal_sd_m: f64,
    pub yaw_sd_deg: f64,
    /// Body shape beyond height and weight. Trunk breadths (shoulders, chest, hips, pelvis)
    /// relative to height are multiplied by `(BMI / bmi_mean)^width_bmi_exponent`, by the sex's
    /// scale (women: `female_shoulder_scale` for shoulders and chest, `female_hip_scale` for
    /// hips and pelvis) and by a per-person log-normal factor of standard deviation
    /// `width_sd` (separately for the shoulder and the hip girdle).
    pub width_bmi_exponent: f64,
    pub female_shoulder_scale: f64,
    pub female_hip_scale: f64,
    pub width_sd: f64,
    /// Per-session mattress stiffness: log-normal factor of this standard deviation (a
    /// mattress's firmness changes with temperature, wear and how it was made up).
    pub mattress_stiffness_sd: f64,
    /// Soft-tissue factor range: the body's compliance in series with the mattress divides the
    /// stiffness by this factor (1 = nominal).
    pub soft_tissue_min: f64,
    pub soft_tissue_max: f64,
}

/// Anthropometry (docs/simulator.md "Body"; Winter's tables). Lengths are fractions of height,
/// masses fractions of body mass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BodyParams {
    /// Tissue density (kg/m³): capsule radii are solved from segment mass and length.
    pub tissue_density_kg_m3: f64,
    pub upper_arm_len_frac: f64,
    pub forearm_len_frac: f64,
    pub hand_len_frac: f64,
    pub thigh_len_frac: f64,
    pub shank_len_frac: f64,
    pub foot_len_frac: f64,
    pub shoulder_width_frac: f64,
    pub hip_width_frac: f64,
    /// Pelvis (hip joints to lumbar joint), abdomen (lumbar to thoracolumbar) and thorax
    /// (thoracolumbar to the neck, C7) lengths.
    pub pelvis_len_frac: f64,
    pub abdomen_len_frac: f64,
    pub thorax_len_frac: f64,
    /// Neck joint (C7) to the centre of the head's capsule, and the head capsule's axis length.
    pub neck_len_frac: f64,
    pub head_len_frac: f64,
    pub head_neck_mass_frac: f64,
    /// Trunk mass fraction, split into thorax / abdomen / pelvis shares (sum 1).
    pub trunk_mass_frac: f64,
    pub thorax_share: f64,
    pub abdomen_share: f64,
    pub pelvis_share: f64,
    pub upper_arm_mass_frac: f64,
    pub forearm_mass_frac: f64,
    pub hand_mass_frac: f64,
    pub thigh_mass_frac: f64,
    pub shank_mass_frac: f64,
    pub foot_mass_frac: f64,
    /// Number of side-by-side capsules of each trunk segment (footprint about shoulder-wide).
    pub trunk_capsules: usize,
    /// Footprint width of the thorax and of the pelvis as fractions of height (m/m): the trunk
    /// capsules are spread side by side over this width.
    pub thorax_width_frac: f64,
    pub pelvis_width_frac: f64,
    /// The abdomen (lumbar lordosis) lies this much higher than thorax and pelvis (m).
    pub lordosis_m: f64,
    /// Standard deviation of the spine roll (deg) per frame: a DOF the estimator lacks.
    pub spine_roll_sd_deg: f64,
    /// Relaxed ankle plantar flexion (deg) and its per-frame variation (deg).
    pub ankle_plantarflex_deg: f64,
    pub ankle_sd_deg: f64,
    /// Relaxed wrist flexion (deg) and its per-frame variation (deg).
    pub wrist_flex_deg: f64,
    pub wrist_sd_deg: f64,
    /// Radius of a mocap marker ball: its centre sits this far off the skin (m).
    pub marker_radius_m: f64,
    /// Distance between the hip joint centres as a fraction of height (the legs hang from
    /// these; `hip_width_frac` is the breadth of the hips' surface).
    pub hip_joint_spacing_frac: f64,
    /// Bony prominences: where bone lies close under the skin the tissue between bone and
    /// mattress is thin, so the body is locally stiffer and the load concentrates there. The
    /// effective stiffness under each prominence is multiplied by `1 + gain·exp(−d²/2σ²)`,
    /// d the distance on the bed from the prominence, σ `bony_sigma_m`. 0 turns one off.
    pub sacrum_gain: f64,
    pub heel_gain: f64,
    pub scapula_gain: f64,
    pub occiput_gain: f64,
    pub bony_sigma_m: f64,
}

/// Mattress and equilibrium (docs/simulator.md "Contact and pressure").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Winkler foundation stiffness: pressure per metre of penetration (Pa/m).
    pub stiffness_pa_per_m: f64,
    /// A segment whose lowest surface lies within this distance of the undeformed bed touches
    /// it; one further away carries nothing and passes its load to its parent (m).
    pub contact_gap_m: f64,
    /// A segment sinks at most this deep; load it cannot carry there goes to its parent (m).
    pub max_sink_m: f64,
    /// Gravity (m/s²).
    pub gravity_m_s2: f64,
    /// Rounds of re-assigning overlapping footprints to the lowest segment.
    pub overlap_iterations: usize,
}

/// The pressure sensor (docs/simulator.md "Sensor").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Sub-grid points per taxel side for the area integration.
    pub subsamples: usize,
    /// Sensor units per mmHg (1 mmHg = 133.32 Pa).
    pub units_per_mmhg: f64,
    /// Crosstalk: share of a taxel's value that leaks to each of its four neighbours.
    pub crosstalk: f64,
    /// Standard deviation of the additive Gaussian noise (sensor units).
    pub noise_sd: f64,
    /// Values below this read 0 (sensor units).
    pub dead_band: f64,
    /// Round to integers, as the mat reports.
    pub quantise: bool,
    /// Per-session sensor gain: log-normal factor of this standard deviation (calibration
    /// drift between sessions).
    pub gain_sd: f64,
    /// Creep: the gain rises by this share over a participant's session (linearly in frame
    /// order), as resistive pressure sensors do under sustained load.
    pub creep: f64,
    /// A cover sheet over the mat spreads each point's load: Gaussian of this standard
    /// deviation (m) over the bed, before the taxels integrate it. 0 = no cover.
    pub cover_spread_m: f64,
}

/// The motion patterns and their frame counts (docs/simulator.md "Motion patterns").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionParams {
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Frames per side of each pattern.
    pub arm_sweep_frames: usize,
    pub elbow_flex_frames: usize,
    pub arm_raised_frames: usize,
    /// Cross-validation participants: leg raised and abducted in the air.
    pub leg_air_frames: usize,
    /// Design participants: leg abducted sliding on the mat.
    pub leg_mat_frames: usize,
    pub seated_reach_frames: usize,
    pub seated_knee_frames: usize,
    /// Uncertainty sets (cross-validation participants only): frames per side of the
    /// leg-in-the-air set (subset 1) and of the leg-on-the-mat set (subset 2).
    pub uncertainty_frames_per_side: usize,
    /// Sway of the non-moving limbs: angle amplitude (deg) and trunk translation (m).
    pub sway_deg: f64,
    pub sway_m: f64,
    /// Length of one cycle of a periodic motion (s).
    pub cycle_s: f64,
    /// Pauses: each participant holds at both ends of a motion's range for a share of each
    /// cycle drawn uniformly in [0, pause_max].
    pub pause_max: f64,
    /// How each participant performs the motions and rests the limbs that do not move.
    pub habits: HabitRanges,
}

/// The ranges each participant's habits are drawn from, uniformly (radians unless named
/// otherwise). Azimuths as in the body model: 0 toward the feet, π/2 away from the body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HabitRanges {
    /// Rest azimuth of the arms that do not move.
    pub arm_rest_az_rad: [f64; 2],
    /// Rest azimuth (abduction) of the legs that do not move.
    pub leg_rest_az_rad: [f64; 2],
    /// How far overhead the arm sweep goes.
    pub sweep_max_az_rad: [f64; 2],
    /// The elbow's largest flexion.
    pub elbow_max_rad: [f64; 2],
    /// The raised leg's highest elevation.
    pub leg_air_max_el_rad: [f64; 2],
    /// The leg's largest abduction.
    pub leg_abd_max_rad: [f64; 2],
    /// The seated knee raise's highest thigh elevation.
    pub knee_max_el_rad: [f64; 2],
    /// Deviation of the relaxed ankle from `body.ankle_plantarflex_deg`.
    pub ankle_rest_jitter_rad: [f64; 2],
    /// Tempo: each cycle lasts `cycle_s` times this.
    pub tempo: [f64; 2],
}

impl Default for MatParams {
    fn default() -> Self {
        let g = crate::data::MatGeometry::paper();
        Self {
            rows: g.rows,
            cols: g.cols,
            pitch_m: g.pitch_m,
            pad: g.pad,
            head_rest_rows: g.head_rest_rows,
            saturation: g.saturation,
        }
    }
}
impl MatParams {
    pub fn geometry(&self) -> crate::data::MatGeometry {
        crate::data::MatGeometry {
            rows: self.rows,
            cols: self.cols,
            pitch_m: self.pitch_m,
            pad: self.pad,
            head_rest_rows: self.head_rest_rows,
            saturation: self.saturation,
        }
    }
}
impl Default for BedParams {
    fn default() -> Self {
        Self {
            supine_angle_deg: 0.0,
            seated_angle_deg: 60.0,
            margin_taxels: 12,
            head_clearance_m: 0.04,
            seated_lumbar_before_hinge_m: 0.06,
        }
    }
}
impl Default for ParticipantParams {
    fn default() -> Self {
        Self {
            first_id: 2,
            n_design: 7,
            n_cv: 10,
            n_female: 6,
            height_min_m: 1.57,
            height_max_m: 1.83,
            weight_min_kg: 45.0,
            weight_max_kg: 94.0,
            male_height_mean_m: 1.75,
            female_height_mean_m: 1.63,
            height_sd_m: 0.06,
            bmi_mean_kg_m2: 23.5,
            bmi_sd_kg_m2: 3.5,
            offset_sd_m: 0.02,
            longitudinal_sd_m: 0.02,
            yaw_sd_deg: 2.0,
            width_bmi_exponent: 0.0,
            female_shoulder_scale: 1.0,
            female_hip_scale: 1.0,
            width_sd: 0.0,
            mattress_stiffness_sd: 0.0,
            soft_tissue_min: 0.85,
            soft_tissue_max: 1.15,
        }
    }
}
impl Default for BodyParams {
    fn default() -> Self {
        Self {
            tissue_density_kg_m3: 1050.0,
            upper_arm_len_frac: 0.186,
            forearm_len_frac: 0.146,
            hand_len_frac: 0.108,
            thigh_len_frac: 0.245,
            shank_len_frac: 0.246,
            foot_len_frac: 0.152,
            shoulder_width_frac: 0.259,
            hip_width_frac: 0.191,
            pelvis_len_frac: 0.08,
            abdomen_len_frac: 0.07,
            thorax_len_frac: 0.17,
            neck_len_frac: 0.075,
            head_len_frac: 0.05,
            head_neck_mass_frac: 0.081,
            trunk_mass_frac: 0.497,
            thorax_share: 0.435,
            abdomen_share: 0.279,
            pelvis_share: 0.286,
            upper_arm_mass_frac: 0.028,
            forearm_mass_frac: 0.016,
            hand_mass_frac: 0.006,
            thigh_mass_frac: 0.100,
            shank_mass_frac: 0.0465,
            foot_mass_frac: 0.0145,
            trunk_capsules: 3,
            thorax_width_frac: 0.22,
            pelvis_width_frac: 0.19,
            lordosis_m: 0.012,
            spine_roll_sd_deg: 1.5,
            ankle_plantarflex_deg: 30.0,
            ankle_sd_deg: 5.0,
            wrist_flex_deg: 10.0,
            wrist_sd_deg: 8.0,
            marker_radius_m: 0.007,
            hip_joint_spacing_frac: 0.191,
            sacrum_gain: 0.0,
            heel_gain: 0.0,
            scapula_gain: 0.0,
            occiput_gain: 0.0,
            bony_sigma_m: 0.03,
        }
    }
}
impl Default for ContactParams {
    fn default() -> Self {
        Self {
            stiffness_pa_per_m: 1.2e5,
            contact_gap_m: 0.025,
            max_sink_m: 0.10,
            gravity_m_s2: 9.81,
            overlap_iterations: 3,
        }
    }
}
impl Default for SensorParams {
    fn default() -> Self {
        Self {
            subsamples: 3,
            units_per_mmhg: 1.0,
            crosstalk: 0.04,
            noise_sd: 0.6,
            dead_band: 1.5,
            quantise: true,
            gain_sd: 0.0,
            creep: 0.0,
            cover_spread_m: 0.0,
        }
    }
}
impl Default for MotionParams {
    fn default() -> Self {
        Self {
            rate_hz: 7.0,
            arm_sweep_frames: 200,
            elbow_flex_frames: 115,
            arm_raised_frames: 75,
            leg_air_frames: 175,
            leg_mat_frames: 150,
            seated_reach_frames: 175,
            seated_knee_frames: 120,
            uncertainty_frames_per_side: 25,
            sway_deg: 2.0,
            sway_m: 0.004,
            cycle_s: 9.0,
            pause_max: 0.0,
            habits: HabitRanges::default(),
        }
    }
}
impl Default for HabitRanges {
    fn default() -> Self {
        Self {
            arm_rest_az_rad: [0.12, 0.32],
            leg_rest_az_rad: [0.02, 0.09],
            sweep_max_az_rad: [2.4, 2.9],
            elbow_max_rad: [2.0, 2.4],
            leg_air_max_el_rad: [0.5, 0.8],
            leg_abd_max_rad: [0.45, 0.7],
            knee_max_el_rad: [0.8, 1.05],
            ankle_rest_jitter_rad: [-0.1, 0.1],
            tempo: [0.8, 1.25],
        }
    }
}
/// The defaults of every field are the first version of the study (preset `paper-v1`): a
/// manifest written before a field existed reads back as what generated it.
impl Default for SimParams {
    fn default() -> Self {
        Self {
            preset: "paper-v1".into(),
            seed: 0,
            mat: MatParams::default(),
            bed: BedParams::default(),
            participants: ParticipantParams::default(),
            body: BodyParams::default(),
            contact: ContactParams::default(),
            sensor: SensorParams::default(),
            motion: MotionParams::default(),
        }
    }
}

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

/// The names `SimParams::preset` accepts.
pub const PRESETS: [&str; 3] = ["paper", "paper-v1", "tiny"];

impl SimParams {
    /// `paper`: the original study's protocol (17 participants, 28,890 main frames plus 100
    /// uncertainty-set frames per cross-validation participant) with the second version's
    /// variation between people and sessions ([`SimParams::paper_v2`]). `paper-v1`: the same
    /// protocol as the first version simulated it (every new source of variation off).
    /// `tiny`: `paper` with 2 design (ids 2–3) + 3 cross-validation (ids 4–6) participants and a
    /// few frames per pattern, for tests.
    pub fn preset(name: &str) -> Result<SimParams, SimError> {
        match name {
            "paper" => Ok(SimParams::paper_v2()),
            "paper-v1" => Ok(SimParams::default()),
            "tiny" => {
                let mut p = SimParams {
                    preset: "tiny".into(),
                    ..SimParams::paper_v2()
                };
                p.participants.n_design = 2;
                p.participants.n_cv = 3;
                p.participants.n_female = 2;
                let m = &mut p.motion;
                m.arm_sweep_frames = 4;
                m.elbow_flex_frames = 3;
                m.arm_raised_frames = 3;
                m.leg_air_frames = 3;
                m.leg_mat_frames = 3;
                m.seated_reach_frames = 3;
                m.seated_knee_frames = 3;
                m.uncertainty_frames_per_side = 2;
                m.cycle_s = 1.0;
                Ok(p)
            }
            other => Err(SimError::Param {
                key: "preset".into(),
                msg: format!(
                    "unknown preset `{other}`{}",
                    crate::core::names::suggestion(other, &PRESETS)
                ),
            }),
        }
    }

    /// The second version of the study (docs/simulator.md "The second version" gives the
    /// evidence for each value): people lie where and how they settle, differ in build beyond
    /// height and weight, rest and move their limbs their own way with pauses, the trunk is not
    /// still, load concentrates under bony prominences, a cover sheet spreads it, and the
    /// mattress and sensor differ between sessions.
    pub fn paper_v2() -> SimParams {
        let mut p = SimParams {
            preset: "paper".into(),
            ..SimParams::default()
        };
        let q = &mut p.participants;
        q.offset_sd_m = 0.03;
        q.longitudinal_sd_m = 0.04;
        q.yaw_sd_deg = 3.0;
        q.width_bmi_exponent = 0.5;
        q.female_shoulder_scale = 0.95;
        q.female_hip_scale = 1.08;
        q.width_sd = 0.04;
        q.mattress_stiffness_sd = 0.1;
        let b = &mut p.body;
        b.hip_joint_spacing_frac = 0.105;
        b.trunk_capsules = 5;
        b.spine_roll_sd_deg = 2.5;
        b.sacrum_gain = 5.0;
        b.heel_gain = 20.0;
        b.scapula_gain = 3.0;
        b.occiput_gain = 0.8;
        b.bony_sigma_m = 0.02;
        p.contact.stiffness_pa_per_m = 1.5e5;
        let s = &mut p.sensor;
        s.gain_sd = 0.07;
        s.creep = 0.04;
        s.cover_spread_m = 0.01;
        let m = &mut p.motion;
        m.sway_m = 0.008;
        m.pause_max = 0.3;
        m.habits = HabitRanges {
            arm_rest_az_rad: [0.05, 0.5],
            leg_rest_az_rad: [0.0, 0.16],
            sweep_max_az_rad: [2.1, 3.0],
            elbow_max_rad: [1.7, 2.5],
            leg_air_max_el_rad: [0.4, 0.9],
            leg_abd_max_rad: [0.3, 0.75],
            knee_max_el_rad: [0.7, 1.15],
            ankle_rest_jitter_rad: [-0.2, 0.2],
            tempo: [0.7, 1.4],
        };
        p
    }

    /// A `[simulate]` table: `preset = "…"` (default "paper") plus overrides of any of the
    /// preset's fields, nested tables merged key by key.
    pub fn from_table(t: &toml::Table) -> Result<SimParams, SimError> {
        let preset = match t.get("preset") {
            None => "paper".to_string(),
            Some(toml::Value::String(s)) => s.clone(),
            Some(v) => {
                return Err(SimError::Param {
                    key: "preset".into(),
                    msg: format!("must be a string, got {v}"),
                })
            }
        };
        let base = SimParams::preset(&preset)?;
        let mut merged = base.to_table()?;
        crate::core::toml_ext::merge_known(&mut merged, t, "").map_err(|e| SimError::Param {
            key: e.key,
            msg: e.reason,
        })?;
        let p: SimParams = match toml::Value::Table(merged).try_into() {
            Ok(p) => p,
            Err(e) => {
                let e: toml::de::Error = e;
                return Err(SimError::Param {
                    key: bad_leaf(&base.to_table()?, t, "").unwrap_or_default(),
                    msg: e.message().trim().replace('\n', " "),
                });
            }
        };
        p.validate()?;
        Ok(p)
    }

    /// The canonical table of all fields (what the manifest's `params` holds).
    pub fn to_table(&self) -> Result<toml::Table, SimError> {
        toml::Table::try_from(self).map_err(|e| SimError::Param {
            key: String::new(),
            msg: e.to_string(),
        })
    }

    /// sha256 hex of the generator version and the canonical serialisation of every resolved
    /// field (the dataset cache key: `data/sim-<hash>/`).
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let text = serde_json::to_string(self).unwrap_or_default();
        let mut h = Sha256::new();
        h.update(super::GENERATOR_VERSION.as_bytes());
        h.update(b"\n");
        h.update(text.as_bytes());
        hex::encode(h.finalize())
    }

    /// Check every field once, before any work: names the key and the reason.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, msg: String| {
            Err(SimError::Param {
                key: key.to_string(),
                msg,
            })
        };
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
        let m = &self.mat;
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
        let b = &self.bed;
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
        let p = &self.participants;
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
        let y = &self.body;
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
        let c = &self.contact;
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
        let s = &self.sensor;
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
            self.bed
                .margin_taxels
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
                        m.rows, m.cols, self.bed.margin_taxels, s.subsamples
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
        let mo = &self.motion;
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
            if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs() <= 3.2 && hi.abs() <= 3.2)
            {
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
}

/// The dotted key of the first override in `t` (a leaf, under `prefix`) that on its own makes
/// the preset's table `base` fail to deserialise: names the key of a type error.
fn bad_leaf(base: &toml::Table, t: &toml::Table, prefix: &str) -> Option<String> {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if let toml::Value::Table(sub) = v {
            if let Some(found) = bad_leaf(base, sub, &key) {
                return Some(found);
            }
            continue;
        }
        let mut one = base.clone();
        if crate::core::toml_ext::set_dotted(&mut one, &key, v.clone()).is_err() {
            return Some(key);
        }
        if toml::Value::Table(one).try_into::<SimParams>().is_err() {
            return Some(key);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_roundtrip() {
        for name in PRESETS {
            let p = SimParams::preset(name).unwrap();
            p.validate().unwrap();
            let t = p.to_table().unwrap();
            let back: SimParams = toml::Value::Table(t).try_into().unwrap();
            assert_eq!(back, p);
        }
    }

    #[test]
    fn table_overrides_merge_and_unknown_keys_are_named() {
        let t: toml::Table =
            toml::from_str("preset = \"tiny\"\nseed = 5\n[sensor]\nnoise_sd = 0\n").unwrap();
        let p = SimParams::from_table(&t).unwrap();
        assert_eq!(p.seed, 5);
        assert_eq!(p.sensor.noise_sd, 0.0);
        assert_eq!(p.participants.n_cv, 3);
        assert_eq!(p.sensor.subsamples, SimParams::default().sensor.subsamples);

        let t: toml::Table = toml::from_str("[sensor]\nnoize_sd = 1.0\n").unwrap();
        let e = SimParams::from_table(&t).unwrap_err().to_string();
        assert!(
            e.contains("sensor.noize_sd") && e.contains("did you mean `noise_sd`"),
            "{e}"
        );

        let t: toml::Table = toml::from_str("[participants]\nweight_min_kg = -3.0\n").unwrap();
        let e = SimParams::from_table(&t).unwrap_err().to_string();
        assert!(
            e.contains("participants.weight_min_kg") && e.contains("positive"),
            "{e}"
        );

        let t: toml::Table = toml::from_str("[mat]\nrows = 0\n").unwrap();
        let e = SimParams::from_table(&t).unwrap_err().to_string();
        assert!(e.contains("mat.rows"), "{e}");

        let t: toml::Table = toml::from_str("preset = \"papr\"").unwrap();
        let e = SimParams::from_table(&t).unwrap_err().to_string();
        assert!(e.contains("did you mean `paper`"), "{e}");
    }

    #[test]
    fn hash_changes_with_any_field() {
        let a = SimParams::default();
        let mut b = a.clone();
        assert_eq!(a.hash(), b.hash());
        b.sensor.crosstalk += 0.01;
        assert_ne!(a.hash(), b.hash());
    }

    #[test]
    fn size_bounds_are_named_and_checked_without_overflow() {
        let err = |text: &str| {
            let t: toml::Table = toml::from_str(text).unwrap();
            SimParams::from_table(&t).unwrap_err().to_string()
        };
        for (text, key, reason) in [
            ("[mat]\nrows = 100000000000", "`mat.rows`", "MAX_MAT_SIDE"),
            ("[mat]\ncols = 100000000000", "`mat.cols`", "MAX_MAT_SIDE"),
            (
                "[mat]\nrows = 4294967296\ncols = 4294967296",
                "`mat.rows`",
                "MAX_MAT_SIDE",
            ),
            ("[mat]\nrows = 2000\ncols = 2000", "`mat.rows`", "MAX_MAT_TAXELS"),
            ("[mat]\npad = 1000000000000", "`mat.pad`", "MAX_MAT_PAD"),
            (
                "[mat]\nrows = 1000\ncols = 1000\npad = 256",
                "`mat.pad`",
                "MAX_PADDED_TAXELS",
            ),
            ("[bed]\nmargin_taxels = 100000", "`bed.margin_taxels`", "MAX_BED_MARGIN_TAXELS"),
            (
                "[sensor]\nsubsamples = 100000",
                "`sensor.subsamples`",
                "MAX_SENSOR_SUBSAMPLES",
            ),
            (
                "[mat]\nrows = 1000\ncols = 1000\n[sensor]\nsubsamples = 16",
                "`sensor.subsamples`",
                "MAX_CONTACT_SUBPOINTS",
            ),
            (
                "[participants]\nn_cv = 9223372036854775807\nn_design = 9223372036854775807",
                "`participants.n_design`",
                "MAX_PARTICIPANTS",
            ),
            (
                "[participants]\nn_cv = 150\nn_design = 150",
                "`participants.n_cv`",
                "MAX_PARTICIPANTS",
            ),
            (
                "[participants]\nfirst_id = 4000000000",
                "`participants.first_id`",
                "MAX_PARTICIPANT_ID",
            ),
            (
                "[motion]\nleg_air_frames = 9223372036854775807",
                "`motion.leg_air_frames`",
                "MAX_FRAMES_PER_MOTION",
            ),
            (
                "[motion]\narm_sweep_frames = 60000\nelbow_flex_frames = 60000",
                "`motion.arm_sweep_frames`",
                "MAX_FRAMES_PER_SIDE",
            ),
            (
                "[mat]\nrows = 1000\ncols = 1000\npad = 0\n[bed]\nmargin_taxels = 0\n[sensor]\nsubsamples = 1",
                "`motion.arm_sweep_frames`",
                "MAX_STUDY_PRESSURE_VALUES",
            ),
            ("[body]\ntrunk_capsules = 1000", "`body.trunk_capsules`", "MAX_TRUNK_CAPSULES"),
            (
                "[mat]\npitch_m = 0.00001\n[sensor]\ncover_spread_m = 0.01",
                "`sensor.cover_spread_m`",
                "2 taxel pitches",
            ),
            ("[motion.habits]\ntempo = [1.2, 0.9]", "`motion.habits.tempo`", "low < high"),
            ("[motion.habits]\ntempo = [1.0]", "`motion.habits.tempo`", ""),
            ("[body]\nheel_gain = nan", "`body.heel_gain`", "0–50"),
            (
                "[contact]\noverlap_iterations = 1000",
                "`contact.overlap_iterations`",
                "MAX_OVERLAP_ITERATIONS",
            ),
            // A type error names its key too.
            ("[mat]\nrows = 1e11", "`mat.rows`", "expected integer"),
            ("seed = -1", "`seed`", "u64"),
        ] {
            let e = err(text);
            assert!(e.contains(key) && e.contains(reason), "{text}: {e}");
        }
        // The paper's protocol with the most participants allowed fits the study bound.
        let t: toml::Table =
            toml::from_str("[participants]\nn_design = 100\nn_cv = 100\nfirst_id = 2").unwrap();
        SimParams::from_table(&t).unwrap();
    }
}
