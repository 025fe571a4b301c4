//! What an SLP import records about itself: the realism diagnostics gathered while the frames
//! are read (docs/slp.md "Realism diagnostics") and the manifest, with the mapping rules, the
//! geometry, the files' hashes and the warnings in `[params]`.

use super::resample::Grid;
use super::RAW_CEILING;
use super::{joint_map, motion_table, Resample, SlpOptions, SLP_COLS, SLP_PITCH_M, SLP_ROWS};
use crate::data::{Manifest, MatGeometry, ParticipantInfo};
use std::path::Path;

/// Standard gravity for the force-over-weight diagnostic (m/s²).
pub const GRAVITY_M_S2: f64 = 9.81;

/// Accumulated realism diagnostics, on SLP's native grid.
#[derive(Clone, Debug, Default)]
pub(super) struct Realism {
    pub frames: usize,
    pub peak_sum: f64,
    pub peak_max: f64,
    pub ceiling_taxels: usize,
    pub taxels: usize,
    pub contact_m2_sum: f64,
    pub force_ratio_sum: f64,
    pub kept_sum: f64,
    pub kept_min: f64,
}

impl Realism {
    /// Add one frame: its raw readings, calibration factor `k` (kPa per unit), peak (mmHg),
    /// the participant's weight and the fraction of force the resampling kept.
    pub fn add(&mut self, raw: &[f64], k: f64, peak: f64, weight_kg: f64, kept: f64) {
        let area = SLP_PITCH_M * SLP_PITCH_M;
        self.frames += 1;
        self.peak_sum += peak;
        self.peak_max = self.peak_max.max(peak);
        self.ceiling_taxels += raw.iter().filter(|v| **v >= RAW_CEILING).count();
        self.taxels += raw.len();
        self.contact_m2_sum += raw.iter().filter(|v| **v > 0.0).count() as f64 * area;
        let force_n = raw.iter().sum::<f64>() * k * 1000.0 * area;
        self.force_ratio_sum += force_n / (weight_kg * GRAVITY_M_S2);
        self.kept_sum += kept;
        self.kept_min = if self.frames == 1 {
            kept
        } else {
            self.kept_min.min(kept)
        };
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn build_manifest(
    src: &Path,
    mat: &MatGeometry,
    opts: &SlpOptions,
    participants: Vec<ParticipantInfo>,
    rows: Vec<toml::Table>,
    phys_sha: &str,
    grid: &Grid,
    r: &Realism,
    warnings: &[String],
) -> Manifest {
    use toml::Value as T;
    let s = |x: &str| T::String(x.to_string());
    let f = T::Float;
    let three_d = opts.joints_3d.is_some();
    let mut params = toml::Table::new();
    params.insert(
        "importer".into(),
        s(&format!("bedpose import-slp {}", env!("CARGO_PKG_VERSION"))),
    );
    params.insert(
        "layout".into(),
        s("SLP danaLab: <subject>/PMarray/{uncover,cover1,cover2}/<pose>.npy, PMcali.npy, joints_gt_RGB.mat, align_PTr_RGB.npy; physiqueData.npy (docs/slp.md)"),
    );
    params.insert("physique_sha256".into(), s(phys_sha));
    params.insert("pressure_unit".into(), s("mmHg"));
    params.insert(
        "pressure_conversion".into(),
        s("raw PMarray value × PMcali[cover, pose] = kPa; × 7.500615758 = mmHg"),
    );
    params.insert(
        "saturation_rule".into(),
        s("mat.saturation = the largest per-frame ceiling 255 × PMcali × 7.5006 mmHg/kPa over the import (the ceiling differs per frame)"),
    );
    params.insert(
        "frame_order".into(),
        s("per participant: the uncover session, then cover1, then cover2; poses ascending within each"),
    );
    params.insert(
        "posture_rule".into(),
        s("flat bed: bed angle 0, posture code 0 (supine, i.e. not seated) for every frame; the lying side (poses 1–15 supine, 16–30 left side, 31–45 right side) and the cover are in the motion name"),
    );
    params.insert("roles".into(), s("every participant is `cv`; the protocols (slp-lopo, slp-80-22, slp-90-12) choose the splits"));
    params.insert(
        "pitch_rule".into(),
        s("SLP's taxel pitch is 1.02 cm (the dataset authors' calibration PMcali divides each frame's force by a taxel area of 0.0102² m²): mat size, markers and resampling use it; 3D joint files on BodyPressure's 1 cm-per-pixel convention go back to pixels first"),
    );
    let mut labels = toml::Table::new();
    labels.insert("dims".into(), T::Integer(if three_d { 3 } else { 2 }));
    labels.insert(
        "joint_map".into(),
        s(if three_d {
            joint_map::JOINT_MAP_3D
        } else {
            joint_map::JOINT_MAP_2D
        }),
    );
    labels.insert(
        "map".into(),
        T::Array(
            joint_map::rows(three_d)
                .into_iter()
                .map(|(m, src)| s(&format!("{m} <- {src}")))
                .collect(),
        ),
    );
    labels.insert(
        "coordinates".into(),
        s(if three_d {
            "3D SMPL joints from BodyPressure's mat frame (1 cm per SLP pixel), back to SLP pixels, then into this mat frame at 1.02 cm per pixel; z up from the mat"
        } else {
            "joints_gt_RGB (x, y; the if_occluded row is not read) through align_PTr_RGB onto the mat plane at 1.02 cm per pixel; x, y in the mat frame (m), z = 0: errors are 2D"
        }),
    );
    if let Some(root) = &opts.joints_3d {
        labels.insert("joints_3d_folder".into(), s(&root.display().to_string()));
        labels.insert("joints_3d_unit_m".into(), f(opts.joints_3d_unit_m));
    }
    params.insert("labels".into(), T::Table(labels));
    let mut geo = toml::Table::new();
    geo.insert("source_rows".into(), T::Integer(SLP_ROWS as i64));
    geo.insert("source_cols".into(), T::Integer(SLP_COLS as i64));
    geo.insert("source_pitch_m".into(), f(SLP_PITCH_M));
    geo.insert(
        "resample".into(),
        s(match opts.resample {
            Resample::Native => "none (SLP's own 192×84 at 1.02 cm)",
            Resample::Paper => "paper: 64×27 at 2.86 cm, centred, area-weighted (force-conserving over the covered part)",
        }),
    );
    geo.insert("grid_u0_m".into(), f(grid.u0_m));
    geo.insert("grid_v0_m".into(), f(grid.v0_m));
    params.insert("geometry".into(), T::Table(geo));
    let n = r.frames.max(1) as f64;
    let mut real = toml::Table::new();
    real.insert("frames".into(), T::Integer(r.frames as i64));
    real.insert("peak_mmhg_mean".into(), f(r.peak_sum / n));
    real.insert("peak_mmhg_max".into(), f(r.peak_max));
    real.insert(
        "raw_ceiling_fraction".into(),
        f(r.ceiling_taxels as f64 / r.taxels.max(1) as f64),
    );
    real.insert("contact_area_m2_mean".into(), f(r.contact_m2_sum / n));
    real.insert("force_over_weight_mean".into(), f(r.force_ratio_sum / n));
    real.insert("force_kept_mean".into(), f(r.kept_sum / n));
    real.insert("force_kept_min".into(), f(r.kept_min));
    real.insert(
        "note".into(),
        s("on SLP's native grid (1.02 cm taxels), before any resampling; ceiling = raw reading 255; force over weight with g = 9.81 m/s² (the authors' calibration used 9.8, so it gives 0.999)"),
    );
    params.insert("realism".into(), T::Table(real));
    params.insert(
        "files".into(),
        T::Array(rows.into_iter().map(T::Table).collect()),
    );
    params.insert(
        "warnings".into(),
        T::Array(warnings.iter().map(|w| s(w)).collect()),
    );
    Manifest {
        format_version: crate::data::manifest::FORMAT_VERSION,
        generator: format!("bedpose import-slp {}", env!("CARGO_PKG_VERSION")),
        source: src.display().to_string(),
        seed: None,
        mat: *mat,
        motions: motion_table(),
        participants,
        params,
    }
}
