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
//! - `<subject>/joints_gt_RGB.mat`: variable `joints_gt`, 3 × 14 × 45 (x, y, visibility) of 14
//!   LSP joints in 1-based RGB image coordinates, shared by the three covers;
//! - `<subject>/align_PTr_RGB.npy`: the 3×3 homography from (0-based) RGB image coordinates to
//!   pressure-mat pixel coordinates (x along the 84 columns, y along the 192 rows).
//!
//! Mapping: every cover condition is a session of the participant, named in the motion table
//! together with the lying side (poses 1–15 supine, 16–30 on the left side, 31–45 on the right
//! side); the bed is flat (angle 0, no head rest, posture code 0 "supine" for every frame, which
//! here means "not seated"); pressure is converted to mmHg, the harness's unit (the simulated
//! mat's), by raw × `PMcali` × [`MMHG_PER_KPA`]; the labels go through the declared
//! [`joint_map`] into mat-plane positions in metres (z = 0 and `labels.dims = 2` in the manifest)
//! or, with 3D joint files, into 3D positions (`labels.dims = 3`).
//!
//! Everything is read and checked before anything is written, then written by the original
//! importer's staging and swap (a kill leaves the old or the new dataset at `--out`). Each
//! file is read with a bounded reader ([`npy`], [`mat5`]); a refusal names the file and the
//! reason, and is bad input (exit 2).

pub mod joint_map;
pub mod mat5;
pub mod npy;
pub mod resample;

use super::import_original::{canonical, import_staged, ImportError, Staged};
use super::{
    Dataset, Manifest, MatGeometry, MotionInfo, ParticipantData, ParticipantInfo, Role, N_MARKERS,
};
use ndarray::{Array1, Array3};
use resample::Grid;
use std::path::{Path, PathBuf};

/// SLP's mat: 192 rows (along the bed) × 84 columns at 1 cm (1.92 m × 0.84 m).
pub const SLP_ROWS: usize = 192;
pub const SLP_COLS: usize = 84;
pub const SLP_PITCH_M: f64 = 0.01;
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
/// Zero padding of the working grid, taxels per side (as on the paper's mat).
pub const PAD: usize = 10;
/// Largest subject number read (five-digit folder names).
pub const MAX_SUBJECT: u32 = 99_999;
/// Largest absolute coordinate a mapped joint may have (m): the dataset format's marker bound.
pub const MAX_JOINT_M: f64 = 10.0;
/// The 3D joint files (`--joints-3d`) name: `<root>/<subject>/<cover>/<frame>_gt_jtr.npy`.
pub const JOINTS_3D_SUFFIX: &str = "_gt_jtr.npy";

/// The 3D joints' frame: BodyPressure's mat frame, whose origin lies (0.84 − 27·0.0286) m to the
/// left of SLP's column 0 edge's 0.5-pixel centre line and whose y runs from 64·0.0286 m at
/// pixel row 0 toward the feet (the 2D marker rule of BodyPressure's SLP loader).
const BP_X_SHIFT_M: f64 = 0.84 - 27.0 * 0.0286;
const BP_Y_TOP_M: f64 = 64.0 * 0.0286;

/// The grid the dataset is written on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Resample {
    /// SLP's own 192×84 at 1 cm.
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

/// Read `path` with the `.npy` reader, checking it lies outside `--out`.
fn read_npy(
    path: &Path,
    forbidden: Option<(&Path, &Path)>,
) -> Result<(npy::NpyArray, String), ImportError> {
    check_outside(path, forbidden)?;
    let bytes = npy::read_bounded(path, npy::MAX_NPY_FILE_BYTES, "MAX_NPY_FILE_BYTES")
        .map_err(|m| content(path, m))?;
    let sha = sha256_hex(&bytes);
    let a = npy::parse(&bytes).map_err(|m| content(path, m))?;
    if let Some(i) = a.data.iter().position(|v| !v.is_finite()) {
        return Err(content(
            path,
            format!("element {i} is not finite ({})", a.data[i]),
        ));
    }
    Ok((a, sha))
}

fn check_outside(path: &Path, forbidden: Option<(&Path, &Path)>) -> Result<(), ImportError> {
    if let Some((out, out_canon)) = forbidden {
        if canonical(path).is_some_and(|p| p.starts_with(out_canon)) {
            return Err(ImportError::SourceInsideOut {
                src: path.to_path_buf(),
                out: out.to_path_buf(),
            });
        }
    }
    Ok(())
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

fn want_shape(
    path: &Path,
    what: &str,
    a: &npy::NpyArray,
    ok: bool,
    expected: &str,
) -> Result<(), ImportError> {
    if ok {
        Ok(())
    } else {
        Err(content(
            path,
            format!("{what}: shape {:?}, expected {expected}", a.shape),
        ))
    }
}

/// The subject folders (`00001` … five digits) of the danaLab folder, sorted.
fn subject_folders(
    dana: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<(u32, PathBuf)>, ImportError> {
    let rd = std::fs::read_dir(dana).map_err(|source| ImportError::Io {
        path: dana.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !e.path().is_dir() {
            continue;
        }
        if name.len() == 5 && name.bytes().all(|b| b.is_ascii_digit()) {
            match name.parse::<u32>() {
                Ok(id) if (1..=MAX_SUBJECT).contains(&id) => out.push((id, e.path())),
                _ => warnings.push(format!(
                    "{}: subject 0 does not exist, ignored",
                    e.path().display()
                )),
            }
        } else {
            warnings.push(format!(
                "{}: not a five-digit subject folder, ignored",
                e.path().display()
            ));
        }
    }
    out.sort();
    Ok(out)
}

/// The frame numbers of a `PMarray/<cover>` folder (`000001.npy` …), sorted; other names are
/// reported as warnings.
fn frame_files(
    dir: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<(usize, PathBuf)>, ImportError> {
    let rd = std::fs::read_dir(dir).map_err(|source| ImportError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let num = name
            .strip_suffix(".npy")
            .filter(|s| s.len() == 6 && s.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|s| s.parse::<usize>().ok());
        match num {
            Some(n) if (1..=POSES).contains(&n) => out.push((n, e.path())),
            Some(n) => {
                return Err(content(
                    &e.path(),
                    format!("frame number {n} is outside SLP's poses 1–{POSES}"),
                ))
            }
            None => warnings.push(format!(
                "{}: not a <000001…000045>.npy frame, ignored",
                e.path().display()
            )),
        }
    }
    out.sort();
    Ok(out)
}

/// Physique of one subject: (sex, height m, weight kg).
fn physique(path: &Path, a: &npy::NpyArray, id: u32) -> Result<(String, f64, f64), ImportError> {
    want_shape(
        path,
        "physique table",
        a,
        a.shape.len() == 2 && a.shape[1] >= 3,
        "[subjects, ≥3] (gender, height cm, weight kg, …)",
    )?;
    let row = id as usize - 1;
    if row >= a.shape[0] {
        return Err(content(
            path,
            format!("has {} rows; subject {id} needs row {row}", a.shape[0]),
        ));
    }
    let (g, h, w) = (a.at(&[row, 0]), a.at(&[row, 1]), a.at(&[row, 2]));
    let sex = if g == 0.0 {
        "F"
    } else if g == 1.0 {
        "M"
    } else {
        return Err(content(
            path,
            format!("row {row} (subject {id}), column 0 (gender): {g}, expected 0 or 1"),
        ));
    };
    if !(50.0..=250.0).contains(&h) {
        return Err(content(
            path,
            format!("row {row} (subject {id}), column 1 (height, cm): {h} is outside 50–250"),
        ));
    }
    if !(10.0..=400.0).contains(&w) {
        return Err(content(
            path,
            format!("row {row} (subject {id}), column 2 (weight, kg): {w} is outside 10–400"),
        ));
    }
    Ok((sex.to_string(), h / 100.0, w))
}

/// Accumulated realism diagnostics (docs/slp.md "Realism"), on SLP's native grid.
#[derive(Clone, Debug, Default)]
struct Realism {
    frames: usize,
    peak_sum: f64,
    peak_max: f64,
    ceiling_taxels: usize,
    taxels: usize,
    contact_m2_sum: f64,
    force_ratio_sum: f64,
    kept_sum: f64,
    kept_min: f64,
}

/// One subject, read and converted.
struct Subject {
    data: ParticipantData,
    info: ParticipantInfo,
    row: toml::Table,
    per_cover: [usize; 3],
    saturation: f64,
}

/// Read and convert one subject folder.
fn read_subject(
    id: u32,
    dir: &Path,
    phys: (&Path, &npy::NpyArray),
    opts: &SlpOptions,
    mat: &MatGeometry,
    grid: &Grid,
    forbidden: Option<(&Path, &Path)>,
    src: &Path,
    realism: &mut Realism,
    warnings: &mut Vec<String>,
) -> Result<Option<Subject>, ImportError> {
    let (sex, height_m, weight_kg) = physique(phys.0, phys.1, id)?;
    let mut shas: Vec<String> = Vec::new();
    // Joints.
    let jpath = dir.join("joints_gt_RGB.mat");
    check_outside(&jpath, forbidden)?;
    let jbytes = npy::read_bounded(&jpath, mat5::MAX_MAT_FILE_BYTES, "MAX_MAT_FILE_BYTES")
        .map_err(|m| content(&jpath, m))?;
    shas.push(sha256_hex(&jbytes));
    let joints = mat5::read_matrix(&jbytes, "joints_gt").map_err(|m| content(&jpath, m))?;
    drop(jbytes);
    if joints.dims.len() != 3 || joints.dims[0] < 2 || joints.dims[1] != 14 || joints.dims[2] == 0 {
        return Err(content(
            &jpath,
            format!(
                "variable `joints_gt`: dimensions {:?}, expected [3, 14, frames] (x, y, visibility × 14 LSP joints × poses)",
                joints.dims
            ),
        ));
    }
    if let Some(i) = joints.data.iter().position(|v| !v.is_finite()) {
        return Err(content(
            &jpath,
            format!("variable `joints_gt`: element {i} is not finite"),
        ));
    }
    let n_labels = joints.dims[2];
    // Homography.
    let hpath = dir.join("align_PTr_RGB.npy");
    let (h, sha) = read_npy(&hpath, forbidden)?;
    shas.push(sha);
    want_shape(&hpath, "homography", &h, h.shape == [3, 3], "[3, 3]")?;
    // Calibration.
    let cpath = dir.join("PMcali.npy");
    let (cali, sha) = read_npy(&cpath, forbidden)?;
    shas.push(sha);
    want_shape(
        &cpath,
        "calibration",
        &cali,
        cali.shape.len() == 2 && cali.shape[0] == 3,
        "[3, poses] (one row per cover: uncover, cover1, cover2)",
    )?;
    if let Some(i) = cali.data.iter().position(|v| *v <= 0.0) {
        return Err(content(
            &cpath,
            format!(
                "element {i} (cover {}, pose {}) is {} (a factor must be positive)",
                i / cali.shape[1],
                i % cali.shape[1] + 1,
                cali.data[i]
            ),
        ));
    }
    // Project the 2D labels of pose `f` (1-based) to mat coordinates (u, v) in metres.
    let project = |f: usize| -> Result<[[f64; 2]; 14], ImportError> {
        let mut out = [[0.0; 2]; 14];
        for (j, o) in out.iter_mut().enumerate() {
            let x = joints.at(&[0, j, f - 1]) - 1.0;
            let y = joints.at(&[1, j, f - 1]) - 1.0;
            let px = h.at(&[0, 0]) * x + h.at(&[0, 1]) * y + h.at(&[0, 2]);
            let py = h.at(&[1, 0]) * x + h.at(&[1, 1]) * y + h.at(&[1, 2]);
            let w = h.at(&[2, 0]) * x + h.at(&[2, 1]) * y + h.at(&[2, 2]);
            let (px, py) = (px / w, py / w);
            let (u, v) = ((px + 0.5) * SLP_PITCH_M, (py + 0.5) * SLP_PITCH_M);
            if !(u.is_finite() && v.is_finite() && u.abs() <= MAX_JOINT_M && v.abs() <= MAX_JOINT_M)
            {
                return Err(content(
                    &hpath,
                    format!(
                        "maps joint {} of pose {f} (from joints_gt_RGB.mat) to ({u}, {v}) m, outside ±{MAX_JOINT_M} m: not a homography onto the mat",
                        joint_map::SLP_JOINTS[j]
                    ),
                ));
            }
            *o = [u, v];
        }
        Ok(out)
    };
    let to_xy = |u: f64, v: f64| {
        let (c, r) = grid.col_row(u, v);
        (mat.col_to_x(c), mat.row_to_y(r))
    };
    let native = Grid {
        rows: SLP_ROWS,
        cols: SLP_COLS,
        pitch_m: SLP_PITCH_M,
        u0_m: 0.0,
        v0_m: 0.0,
    };
    let taxels = mat.rows * mat.cols;
    let mut pressure: Vec<f32> = Vec::new();
    let mut markers: Vec<f32> = Vec::new();
    let mut motion: Vec<u8> = Vec::new();
    let mut per_cover = [0usize; 3];
    let mut frames_of: [Vec<i64>; 3] = Default::default();
    let mut saturation = 0.0f64;
    for (c, cover) in COVERS.iter().enumerate() {
        let cdir = dir.join("PMarray").join(cover);
        if !cdir.is_dir() {
            warnings.push(format!(
                "{}: missing: the {cover} session of subject {id} is skipped",
                cdir.display()
            ));
            continue;
        }
        for (f, path) in frame_files(&cdir, warnings)? {
            if f > n_labels {
                return Err(content(
                    &path,
                    format!(
                        "pose {f} has no label: {} holds {n_labels} poses",
                        jpath.display()
                    ),
                ));
            }
            if f > cali.shape[1] {
                return Err(content(
                    &path,
                    format!(
                        "pose {f} has no calibration factor: {} holds {} poses",
                        cpath.display(),
                        cali.shape[1]
                    ),
                ));
            }
            let (a, sha) = read_npy(&path, forbidden)?;
            shas.push(sha);
            want_shape(
                &path,
                "pressure frame",
                &a,
                a.shape == [SLP_ROWS, SLP_COLS],
                "[192, 84]",
            )?;
            if let Some(i) = a.data.iter().position(|v| *v < 0.0) {
                return Err(content(
                    &path,
                    format!(
                        "element {i} (row {}, column {}) is negative ({})",
                        i / SLP_COLS,
                        i % SLP_COLS,
                        a.data[i]
                    ),
                ));
            }
            let k = cali.at(&[c, f - 1]);
            let scale = k * MMHG_PER_KPA;
            saturation = saturation.max(RAW_CEILING * scale);
            let mmhg: Vec<f64> = a.data.iter().map(|v| v * scale).collect();
            // Diagnostics on the native grid.
            let peak = mmhg.iter().cloned().fold(0.0, f64::max);
            saturation = saturation.max(peak);
            realism.frames += 1;
            realism.peak_sum += peak;
            realism.peak_max = realism.peak_max.max(peak);
            realism.ceiling_taxels += a.data.iter().filter(|v| **v >= RAW_CEILING).count();
            realism.taxels += a.data.len();
            realism.contact_m2_sum +=
                a.data.iter().filter(|v| **v > 0.0).count() as f64 * SLP_PITCH_M * SLP_PITCH_M;
            let force_n = a.data.iter().sum::<f64>() * k * 1000.0 * SLP_PITCH_M * SLP_PITCH_M;
            realism.force_ratio_sum += force_n / (weight_kg * 9.81);
            let values = match opts.resample {
                Resample::Native => {
                    realism.kept_sum += 1.0;
                    realism.kept_min = if realism.frames == 1 {
                        1.0
                    } else {
                        realism.kept_min.min(1.0)
                    };
                    mmhg
                }
                Resample::Paper => {
                    let (out, kept) = resample::resample(&mmhg, &native, grid);
                    realism.kept_sum += kept;
                    realism.kept_min = if realism.frames == 1 {
                        kept
                    } else {
                        realism.kept_min.min(kept)
                    };
                    out
                }
            };
            debug_assert_eq!(values.len(), taxels);
            pressure.extend(values.iter().map(|v| *v as f32));
            // Labels.
            let m = if let Some(root) = &opts.joints_3d {
                let jp = root
                    .join(format!("{id:05}"))
                    .join(cover)
                    .join(format!("{f:06}{JOINTS_3D_SUFFIX}"));
                let (j3, sha) = read_npy(&jp, forbidden)?;
                shas.push(sha);
                want_shape(
                    &jp,
                    "3D joints",
                    &j3,
                    j3.shape == [24, 3],
                    "[24, 3] (SMPL joints × x, y, z)",
                )?;
                let mut out = [[0.0f64; 3]; N_MARKERS];
                for (kk, o) in out.iter_mut().enumerate() {
                    let s = joint_map::FROM_SMPL[kk];
                    let xb = j3.at(&[s, 0]) * opts.joints_3d_unit_m;
                    let yb = j3.at(&[s, 1]) * opts.joints_3d_unit_m;
                    let zb = j3.at(&[s, 2]) * opts.joints_3d_unit_m;
                    let u = xb + BP_X_SHIFT_M + 0.5 * SLP_PITCH_M;
                    let v = BP_Y_TOP_M - yb + 0.5 * SLP_PITCH_M;
                    let (x, y) = to_xy(u, v);
                    if ![x, y, zb]
                        .iter()
                        .all(|q| q.is_finite() && q.abs() <= MAX_JOINT_M)
                    {
                        return Err(content(&jp, format!(
                            "joint {} maps to ({x}, {y}, {zb}) m, outside ±{MAX_JOINT_M} m (is --joints-3d-unit right?)",
                            joint_map::SMPL_JOINTS[s]
                        )));
                    }
                    *o = [x, y, zb];
                }
                out
            } else {
                let uv = project(f)?;
                let mut out = [[0.0f64; 3]; N_MARKERS];
                for (kk, o) in out.iter_mut().enumerate() {
                    let [u, v] = uv[joint_map::FROM_SLP[kk]];
                    let (x, y) = to_xy(u, v);
                    if !(x.abs() <= MAX_JOINT_M && y.abs() <= MAX_JOINT_M) {
                        return Err(content(
                            &hpath,
                            format!("maps pose {f} outside ±{MAX_JOINT_M} m"),
                        ));
                    }
                    *o = [x, y, 0.0];
                }
                out
            };
            markers.extend(m.iter().flatten().map(|v| *v as f32));
            motion.push(motion_id(c, (f - 1) / POSES_PER_SIDE));
            per_cover[c] += 1;
            frames_of[c].push(f as i64);
        }
    }
    let n = motion.len();
    if n == 0 {
        warnings.push(format!(
            "{}: no PMarray/<cover>/<frame>.npy files, subject {id} skipped",
            dir.display()
        ));
        return Ok(None);
    }
    let shape_err = |e: ndarray::ShapeError| folder(dir, format!("internal shape error: {e}"));
    let data = ParticipantData {
        id,
        pressure: Array3::from_shape_vec((n, mat.rows, mat.cols), pressure).map_err(shape_err)?,
        markers: Array3::from_shape_vec((n, N_MARKERS, 3), markers).map_err(shape_err)?,
        bed_angle_deg: Array1::zeros(n),
        posture: Array1::zeros(n),
        motion: Array1::from(motion),
        subset: Array1::zeros(n),
        joints_true: None,
        contact: None,
    };
    let info = ParticipantInfo {
        id,
        role: Role::Cv,
        sex,
        height_m,
        weight_kg,
        frames: n,
        sha256: String::new(),
    };
    use toml::Value as T;
    let mut row = toml::Table::new();
    row.insert("participant".into(), T::Integer(id as i64));
    let rel = dir
        .strip_prefix(src)
        .unwrap_or(dir)
        .to_string_lossy()
        .to_string();
    row.insert("folder".into(), T::String(rel));
    row.insert("files".into(), T::Integer(shas.len() as i64));
    row.insert(
        "sha256".into(),
        T::String(sha256_hex(shas.join("\n").as_bytes())),
    );
    for (c, cover) in COVERS.iter().enumerate() {
        row.insert(
            format!("poses_{cover}"),
            T::Array(frames_of[c].iter().map(|v| T::Integer(*v)).collect()),
        );
    }
    Ok(Some(Subject {
        data,
        info,
        row,
        per_cover,
        saturation,
    }))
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
    let mut warnings = Vec::new();
    let subjects = subject_folders(&dana, &mut warnings)?;
    if subjects.is_empty() {
        return Err(folder(
            &dana,
            "holds no subject folders (expected <danaLab>/<00001…>/PMarray/<cover>/<000001…>.npy)",
        ));
    }
    let ppath = dana.join("physiqueData.npy");
    if !ppath.is_file() {
        return Err(folder(
            &ppath,
            "missing: SLP's physique table (height, weight, sex per subject) is needed",
        ));
    }
    let (phys, phys_sha) = read_npy(&ppath, forbidden)?;
    let (mat_rows, mat_cols, pitch) = match opts.resample {
        Resample::Native => (SLP_ROWS, SLP_COLS, SLP_PITCH_M),
        Resample::Paper => {
            let p = MatGeometry::paper();
            (p.rows, p.cols, p.pitch_m)
        }
    };
    let grid = Grid::centred(
        mat_rows,
        mat_cols,
        pitch,
        SLP_ROWS as f64 * SLP_PITCH_M,
        SLP_COLS as f64 * SLP_PITCH_M,
    );
    let mut mat = MatGeometry {
        rows: mat_rows,
        cols: mat_cols,
        pitch_m: pitch,
        pad: PAD,
        head_rest_rows: 0,
        saturation: 1.0,
    };
    let mut realism = Realism::default();
    let mut participants = Vec::new();
    let mut infos = Vec::new();
    let mut rows = Vec::new();
    let mut per_cover = [0usize; 3];
    let mut saturation = 0.0f64;
    for (id, dir) in subjects {
        let s = read_subject(
            id,
            &dir,
            (&ppath, &phys),
            opts,
            &mat,
            &grid,
            forbidden,
            src,
            &mut realism,
            &mut warnings,
        )?;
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
    let manifest = build_manifest(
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

fn build_manifest(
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
            "3D SMPL joints from BodyPressure's mat frame, moved into this mat frame; z up from the mat"
        } else {
            "joints_gt_RGB through align_PTr_RGB onto the mat plane; x, y in the mat frame (m), z = 0: errors are 2D"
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
            Resample::Native => "none (SLP's own 192×84 at 1 cm)",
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
        s("on SLP's native grid, before any resampling; ceiling = raw reading 255"),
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
        format_version: super::manifest::FORMAT_VERSION,
        generator: format!("bedpose import-slp {}", env!("CARGO_PKG_VERSION")),
        source: src.display().to_string(),
        seed: None,
        mat: *mat,
        motions: motion_table(),
        participants,
        params,
    }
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
