//! The named starting points of `[simulate]`: `paper` (the third version of the study, also
//! named `paper-v3`), `paper-v2` (the second version), `paper-v1` (the first version), and `tiny`
//! and `tiny-v3` (tests, on the second and third versions).

use super::{HabitRanges, MeasurementParams, SimParams};
use crate::sim::SimError;

/// The names `SimParams::preset` accepts.
pub const PRESETS: [&str; 6] = [
    "paper", "paper-v1", "paper-v2", "paper-v3", "tiny", "tiny-v3",
];

impl SimParams {
    /// `paper`: the original study's protocol (17 participants, 28,890 main frames plus 100
    /// uncertainty-set frames per cross-validation participant) as the third version simulates
    /// it ([`SimParams::paper_v3`]: measured labels, the paper's cohort range, the mat's display
    /// floor and hysteresis). `paper-v3` is the same parameters, `preset` field included, so the
    /// same hash and bytes. `paper-v2`: the second version ([`SimParams::paper_v2`], variation
    /// between people and sessions, exact labels); its `preset` field still reads `paper`, the
    /// name it was simulated under, so its hash, caches and bytes are those of the earlier
    /// default. `paper-v1`: the same protocol as the first version simulated it (every new
    /// source of variation off). `tiny` and `tiny-v3`: `paper` and `paper-v3`
    /// with 2 design (ids 2–3) + 3 cross-validation (ids 4–6) participants and a few frames per
    /// pattern, for tests.
    pub fn preset(name: &str) -> Result<SimParams, SimError> {
        match name {
            "paper" | "paper-v3" => Ok(SimParams::paper_v3()),
            "paper-v2" => Ok(SimParams::paper_v2()),
            "paper-v1" => Ok(SimParams::default()),
            "tiny" => Ok(tiny(SimParams {
                preset: "tiny".into(),
                ..SimParams::paper_v2()
            })),
            "tiny-v3" => Ok(tiny(SimParams {
                preset: "tiny-v3".into(),
                ..SimParams::paper_v3()
            })),
            other => Err(SimError::Param {
                key: "preset".into(),
                msg: format!(
                    "unknown preset `{other}`{}",
                    crate::core::names::suggestion(other, &PRESETS)
                ),
            }),
        }
    }

    /// The third version of the study (docs/simulator.md "The third version" gives the source
    /// of each value): the second version, with labels that are measured rather than known
    /// (marker placement and soft-tissue artefact, the session's registration, the hinge's
    /// bend, the pairing lag and the mat's scan, label faults), a cohort spanning the paper's
    /// stated ranges, and the mat's display floor and hysteresis.
    pub fn paper_v3() -> SimParams {
        let mut p = SimParams {
            preset: "paper-v3".into(),
            measurement: MeasurementParams::paper_v3(),
            ..SimParams::paper_v2()
        };
        p.participants.span_ranges = true;
        let s = &mut p.sensor;
        s.dead_band = 5.0;
        s.hysteresis = 0.1;
        s.hysteresis_tau_s = 1.0;
        p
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
}

/// The tiny preset's sizes on `p`: 2 design and 3 cross-validation participants, a few frames
/// per pattern, one-second cycles.
fn tiny(mut p: SimParams) -> SimParams {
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
    p
}
