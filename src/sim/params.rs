//! `SimParams`: every quantity of docs/simulator.md as a typed, documented parameter (units in the
//! names), the `[simulate]` TOML table (preset + overrides, merged table by table, unknown keys
//! named with a did-you-mean) and the cache hash. The presets are in `presets`, validation and
//! its size bounds in `validate`, the third version's measurement parameters (left out of the
//! serialisation while off, so the earlier presets keep their hashes) in `measurement`.

mod measurement;
mod presets;
mod validate;

pub use measurement::MeasurementParams;
pub use presets::PRESETS;
pub use validate::{
    MAX_BED_MARGIN_TAXELS, MAX_CONTACT_SUBPOINTS, MAX_FRAMES_PER_MOTION, MAX_FRAMES_PER_SIDE,
    MAX_MAT_PAD, MAX_MAT_SIDE, MAX_MAT_TAXELS, MAX_OVERLAP_ITERATIONS, MAX_PADDED_TAXELS,
    MAX_PARTICIPANTS, MAX_PARTICIPANT_ID, MAX_SENSOR_SUBSAMPLES, MAX_STUDY_PRESSURE_VALUES,
    MAX_TRUNK_CAPSULES,
};

use super::SimError;
use serde::{Deserialize, Serialize};

/// The whole simulated study: mat, bed, participants, body, contact, sensor and motions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimParams {
    /// The preset these parameters start from (one of [`PRESETS`]); recorded as the source.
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
    /// How the labels are measured (the third version); left out of the serialisation, and so
    /// of the hash, while every source is off.
    #[serde(default, skip_serializing_if = "MeasurementParams::is_off")]
    pub measurement: MeasurementParams,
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
    /// Stretch the drawn cohort so that its shortest and tallest lie at `height_min_m` and
    /// `height_max_m` and its lightest and heaviest at `weight_min_kg` and `weight_max_kg`
    /// (the paper states these as its participants' ranges). Off: clip to the ranges only.
    #[serde(default, skip_serializing_if = "measurement::is_false")]
    pub span_ranges: bool,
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
    /// Hysteresis: a taxel reads this share of the drop below its recent peak too high; the
    /// peak fades with time constant `hysteresis_tau_s` (s). 0 = none.
    #[serde(default, skip_serializing_if = "measurement::is_zero")]
    pub hysteresis: f64,
    #[serde(default, skip_serializing_if = "measurement::is_zero")]
    pub hysteresis_tau_s: f64,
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
            span_ranges: false,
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
            hysteresis: 0.0,
            hysteresis_tau_s: 0.0,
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
            measurement: MeasurementParams::default(),
        }
    }
}

impl SimParams {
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
        let mut merged = base.full_table()?;
        crate::core::toml_ext::merge_known(&mut merged, t, "").map_err(|e| SimError::Param {
            key: e.key,
            msg: e.reason,
        })?;
        // The `preset` field is the study's own name, not the name it was asked for by: two
        // names of one study (`paper` and `paper-v3`; `paper-v2` and the earlier `paper`) give
        // the same parameters, hash and caches.
        merged.insert("preset".into(), toml::Value::String(base.preset.clone()));
        let p: SimParams = match toml::Value::Table(merged).try_into() {
            Ok(p) => p,
            Err(e) => {
                let e: toml::de::Error = e;
                return Err(SimError::Param {
                    key: bad_leaf(&base.full_table()?, t, "").unwrap_or_default(),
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
mod tests;
