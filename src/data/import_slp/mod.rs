//! Importer of the SLP pressure dataset ("Simultaneously-collected multimodal Lying Pose",
//! Liu et al.; docs/slp.md) in its distributed layout, written in the project's dataset format
//! (docs/data-format.md "Dataset format").
//!
//! Layout read (`<folder>` is the `danaLab` folder or the folder that holds it):
//! - `physiqueData.npy`: one row per subject, columns gender (0 female, 1 male), height (cm),
//!   weight (kg), then girths (unused);
//! - `<00001…>/PMarray/{uncover,cover1,cover2}/<000001…000045>.npy`: 192×84 raw pressure
//!   frames (uint8), row 0 at the head end;
//! - `<subject>/PMcali.npy`: 3 × 45 factors, raw × factor = kPa, one per cover and pose;
//! - `<subject>/joints_gt_RGB.mat`: variable `joints_gt`, 3 × 14 × 45 (x, y, if_occluded, the
//!   last 1 for an occluded joint and not read here) of 14 LSP joints in 1-based RGB image
//!   coordinates, shared by the three covers;
//! - `<subject>/align_PTr_RGB.npy`: the 3×3 homography from (0-based) RGB image coordinates to
//!   pressure-mat pixel coordinates (x along the 84 columns, y along the 192 rows), checked
//!   for degeneracy ([`homography`]); subject 7's must be the dataset's published patch
//!   ([`subject::SUBJECT7_ALIGN_RGB_SHA256`]).
//!
//! Mapping: every cover condition is a session of the participant, named in the motion table
//! together with the lying side (poses 1–15 supine, 16–30 on the left side, 31–45 on the right
//! side); the bed is flat (angle 0, no head rest, posture code 0 "supine" for every frame, which
//! here means "not seated"); pressure is converted to mmHg, the harness's unit (the simulated
//! mat's), by raw × `PMcali` × [`MMHG_PER_KPA`]; the labels go through the declared
//! [`joint_map`] into mat-plane positions in metres at [`SLP_PITCH_M`] per mat pixel (z = 0 and
//! `labels.dims = 2` in the manifest) or, with 3D joint files, into 3D positions
//! (`labels.dims = 3`).
//!
//! Everything is read and checked before anything is written, then written by the original
//! importer's staging and swap (a kill leaves the old or the new dataset at `--out`). Each
//! file is opened only when it is a regular file and read with a bounded reader ([`npy`],
//! [`mat5`]); a refusal names the file and the reason, and is bad input (exit 2). Only the
//! values an import uses are checked ([`subject`]).
//!
//! Modules: [`files`] (the tree and the bounded reading of one file), [`subject`] (one subject
//! folder), [`homography`], [`params`] (diagnostics and the manifest), [`resample`],
//! [`joint_map`], and the readers [`npy`] and [`mat5`].

pub mod files;
pub mod homography;
pub mod joint_map;
pub mod mat5;
pub mod npy;
pub mod params;
pub mod resample;
pub mod subject;

use super::import_original::{canonical, import_staged, ImportError, Staged};
use super::{Dataset, Manifest, MatGeometry, MotionInfo, ParticipantData};
use resample::Grid;
use std::path::{Path, PathBuf};

/// SLP's mat: 192 rows (along the bed) × 84 columns.
pub const SLP_ROWS: usize = 192;
pub const SLP_COLS: usize = 84;
/// SLP's taxel pitch, 1.02 cm (so the mat is 1.958 m × 0.857 m). The dataset authors'
/// calibration `PMcali` was made by normalising each frame's force to the body weight with a
/// taxel area of 0.0102² m² (SLP's README and loader, ostadabbas/SLP-Dataset-and-Code); the
/// sensor's nominal spacing is 0.4 in (1.016 cm). Using this pitch keeps pressure × area equal
/// to the force the calibration was made for, and the marker positions in true metres.
pub const SLP_PITCH_M: f64 = 0.0102;
/// Poses per cover condition, and per lying side.
pub const POSES: usize = 45;
pub const POSES_PER_SIDE: usize = 15;
/// The cover conditions, in the order of `PMcali.npy`'s rows and of the frames in `p<ID>.npz`.
pub const COVERS: [&str; 3] = ["uncover", "cover1", "cover2"];
/// The lying sides of poses 1–15, 16–30, 31–45.
pub const SIDES: [&str; 3] = ["supine", "left_side", "right_side"];
/// The raw reading's ceiling (uint8).
pub const RAW_CEILING: f64 = 255.0;
/// mmHg per kPa (1000 / 133.322 387 415).
pub const MMHG_PER_KPA: f64 = 7.500_615_758;
/// The largest pressure (mmHg) an import accepts, after calibration: a ceiling or a reading past
/// it comes from a corrupt `PMcali.npy` or frame (a real mat reads a few hundred mmHg; 10⁶ is
/// some 1,300 atmospheres), and past f32's range it would reach the dataset as infinity.
pub const MAX_PRESSURE_MMHG: f64 = 1e6;
/// Zero padding of the working grid, taxels per side (as on the paper's mat).
pub const PAD: usize = 10;
/// Largest subject number read (five-digit folder names).
pub const MAX_SUBJECT: u32 = 99_999;
/// Largest absolute coordinate a mapped joint may have (m): the dataset format's marker bound.
/// A joint just off the mat is kept (SLP's labels put a few, about 0.7 %, just beyond its
/// edge: a hand or foot past the sensor).
pub const MAX_JOINT_M: f64 = 10.0;
/// The 3D joint files (`--joints-3d`) name: `<root>/<subject>/<cover>/<frame>_gt_jtr.npy`.
pub const JOINTS_3D_SUFFIX: &str = "_gt_jtr.npy";

/// The 3D joints' frame: BodyPressure's mat frame, which takes SLP's pixels as 1 cm
/// ([`BP_PITCH_M`], its mat being "1.92 × 0.84"): its origin lies (0.84 − 27·0.0286) m to the
/// left of SLP's column 0 centre line, and its y runs from 64·0.0286 m at pixel row 0 toward
/// the feet (the 2D marker rule of BodyPressure's SLP loader). A joint is taken back to SLP
/// pixels by that rule, then placed at [`SLP_PITCH_M`].
pub const BP_PITCH_M: f64 = 0.01;
const BP_X_SHIFT_M: f64 = 0.84 - 27.0 * 0.0286;
const BP_Y_TOP_M: f64 = 64.0 * 0.0286;

/// The grid the dataset is written on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Resample {
    /// SLP's own 192×84 at 1.02 cm.
    #[default]
    Native,
    /// The paper's 64×27 at 2.86 cm, area-weighted ([`resample`]).
    Paper,
}

/// Import options.
#[derive(Clone, Debug, Default)]
pub struct SlpOptions {
    pub resample: Resample,
    /// A folder of 3D joint files (`<subject>/<cover>/<frame>_gt_jtr.npy`, 24 SMPL joints × 3).
    pub joints_3d: Option<PathBuf>,
    /// Metres per unit of the 3D joint files (0.001 for millimetres).
    pub joints_3d_unit_m: f64,
}

/// Everything an import read and checked, before it is written.
#[derive(Clone, Debug)]
pub struct SlpImport {
    pub manifest: Manifest,
    pub participants: Vec<ParticipantData>,
    pub warnings: Vec<String>,
    /// Frames per cover over all subjects.
    pub frames_per_cover: [usize; 3],
}

impl Staged for SlpImport {
    fn dataset(&mut self) -> (&mut Manifest, &[ParticipantData]) {
        (&mut self.manifest, &self.participants)
    }
}

/// Motion id of a cover and lying side.
pub fn motion_id(cover: usize, side: usize) -> u8 {
    (3 * cover + side) as u8
}

/// The motion table every SLP import writes: `<cover>_<side>`.
pub fn motion_table() -> Vec<MotionInfo> {
    let mut v = Vec::new();
    for (c, cover) in COVERS.iter().enumerate() {
        for (s, side) in SIDES.iter().enumerate() {
            v.push(MotionInfo {
                id: motion_id(c, s),
                name: format!("{cover}_{side}"),
            });
        }
    }
    v
}

fn content(path: &Path, msg: impl Into<String>) -> ImportError {
    ImportError::Content {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

fn folder(path: &Path, msg: impl Into<String>) -> ImportError {
    ImportError::Folder {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// The mat written, and the grid it lies on within SLP's mat.
fn geometry(resample: Resample) -> (MatGeometry, Grid) {
    let (rows, cols, pitch) = match resample {
        Resample::Native => (SLP_ROWS, SLP_COLS, SLP_PITCH_M),
        Resample::Paper => {
            let p = MatGeometry::paper();
            (p.rows, p.cols, p.pitch_m)
        }
    };
    let grid = Grid::centred(
        rows,
        cols,
        pitch,
        SLP_ROWS as f64 * SLP_PITCH_M,
        SLP_COLS as f64 * SLP_PITCH_M,
    );
    let mat = MatGeometry {
        rows,
        cols,
        pitch_m: pitch,
        pad: PAD,
        head_rest_rows: 0,
        saturation: 1.0,
    };
    (mat, grid)
}

fn check_joints_3d(opts: &SlpOptions) -> Result<(), ImportError> {
    if let Some(root) = &opts.joints_3d {
        if !root.is_dir() {
            return Err(folder(root, "--joints-3d: is not a folder"));
        }
        if !(opts.joints_3d_unit_m.is_finite() && opts.joints_3d_unit_m > 0.0) {
            return Err(folder(
                root,
                format!(
                    "--joints-3d-unit: {} m per unit is not positive",
                    opts.joints_3d_unit_m
                ),
            ));
        }
    }
    Ok(())
}

/// Read and check the SLP tree under `src`; writes nothing. `forbidden` is `--out` (and its
/// canonical form), which no source file may lie in.
pub fn read_folder(
    src: &Path,
    opts: &SlpOptions,
    forbidden: Option<(&Path, &Path)>,
    log: &mut dyn FnMut(&str),
) -> Result<SlpImport, ImportError> {
    if !src.is_dir() {
        return Err(folder(src, "is not a folder"));
    }
    let dana = if src.join("danaLab").is_dir() {
        src.join("danaLab")
    } else {
        src.to_path_buf()
    };
    check_joints_3d(opts)?;
    let mut warnings = Vec::new();
    let subjects = files::subject_folders(&dana, MAX_SUBJECT, &mut warnings)?;
    if subjects.is_empty() {
        return Err(folder(
            &dana,
            "holds no subject folders (expected <danaLab>/<00001…>/PMarray/<cover>/<000001…>.npy)",
        ));
    }
    let ppath = dana.join("physiqueData.npy");
    if std::fs::symlink_metadata(&ppath).is_err() {
        return Err(folder(
            &ppath,
            "missing: SLP's physique table (height, weight, sex per subject) is needed",
        ));
    }
    let (phys, phys_sha) = files::read_npy(&ppath, forbidden)?;
    let (mut mat, grid) = geometry(opts.resample);
    let ctx = subject::Context {
        opts,
        mat: &mat,
        grid: &grid,
        forbidden,
        src,
        phys: (&ppath, &phys),
    };
    let mut realism = params::Realism::default();
    let (mut participants, mut infos, mut rows) = (Vec::new(), Vec::new(), Vec::new());
    let mut per_cover = [0usize; 3];
    let mut saturation = 0.0f64;
    for (id, dir) in subjects {
        let s = subject::read_subject(id, &dir, &ctx, &mut realism, &mut warnings)?;
        let Some(s) = s else { continue };
        log(&format!(
            "{}: {} frames (uncover {}, cover1 {}, cover2 {})",
            dir.strip_prefix(src).unwrap_or(&dir).display(),
            s.info.frames,
            s.per_cover[0],
            s.per_cover[1],
            s.per_cover[2]
        ));
        for c in 0..3 {
            per_cover[c] += s.per_cover[c];
        }
        saturation = saturation.max(s.saturation);
        participants.push(s.data);
        infos.push(s.info);
        rows.push(s.row);
    }
    if participants.is_empty() {
        return Err(folder(&dana, "no subject has PMarray frames"));
    }
    mat.saturation = (saturation as f32).max(f32::MIN_POSITIVE);
    let manifest = params::build_manifest(
        src, &mat, opts, infos, rows, &phys_sha, &grid, &realism, &warnings,
    );
    manifest
        .validate()
        .map_err(|e| folder(src, format!("the imported manifest is invalid: {e}")))?;
    Ok(SlpImport {
        manifest,
        participants,
        warnings,
        frames_per_cover: per_cover,
    })
}

/// Read `src` completely, then write the dataset to `out` by staging and swap (see
/// [`super::import_original::import_with_stages`]); `stage` is called at each of its stages.
pub fn import_with_stages(
    src: &Path,
    out: &Path,
    force: bool,
    opts: &SlpOptions,
    log: &mut dyn FnMut(&str),
    stage: &mut dyn FnMut(&str),
) -> Result<SlpImport, ImportError> {
    import_staged(src, out, force, stage, |forbidden| {
        read_folder(src, opts, forbidden, log)
    })
}

/// [`import_with_stages`] without stage hooks.
pub fn import(
    src: &Path,
    out: &Path,
    force: bool,
    opts: &SlpOptions,
    log: &mut dyn FnMut(&str),
) -> Result<Dataset, ImportError> {
    import_with_stages(src, out, force, opts, log, &mut |_| {})?;
    Ok(Dataset::load(out)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motions_name_cover_and_side() {
        let t = motion_table();
        assert_eq!(t.len(), 9);
        assert_eq!(t[motion_id(0, 0) as usize].name, "uncover_supine");
        assert_eq!(t[motion_id(2, 1) as usize].name, "cover2_left_side");
        assert_eq!((16 - 1) / POSES_PER_SIDE, 1);
        assert_eq!((45 - 1) / POSES_PER_SIDE, 2);
    }
}
