//! One subject folder of the SLP tree, read and converted: its physique row, its labels
//! (`joints_gt_RGB.mat` through `align_PTr_RGB.npy`, or the 3D joint files), its calibration
//! (`PMcali.npy`) and the pressure frames of each cover. Only the values an import uses are
//! checked: a NaN in the calibration of a pose that has no frame, in another subject's physique
//! row or in a joint that no marker is taken from refuses nothing.

use super::files::{read_file, read_npy, sha256_hex, want_shape, Forbidden};
use super::homography::Homography;
use super::mat5::{self, MatMatrix};
use super::params::Realism;
use super::resample::{self, Grid};
use super::{
    content, folder, joint_map, motion_id, npy, ImportError, Resample, SlpOptions, BP_PITCH_M,
    BP_X_SHIFT_M, BP_Y_TOP_M, COVERS, JOINTS_3D_SUFFIX, MAX_JOINT_M, MAX_PRESSURE_MMHG,
    MMHG_PER_KPA, POSES_PER_SIDE, RAW_CEILING, SLP_COLS, SLP_PITCH_M, SLP_ROWS,
};
use crate::data::{MatGeometry, ParticipantData, ParticipantInfo, Role, N_MARKERS};
use ndarray::{Array1, Array3};
use std::path::{Path, PathBuf};

/// sha256 of `align_PTr_RGB.npy` in the published patch of subject 7, whose original
/// homographies were wrong (ostadabbas/SLP-Dataset-and-Code, `patches/dataLab/00007/`, commit
/// fa7c18c of 2020-09-21, "patches to danaLab/00007 error alignments").
pub const SUBJECT7_ALIGN_RGB_SHA256: &str =
    "1abaaedadde4d32fefabd5fd234dae8a07ff41c217ab1cb3174eb5bc08e3b79f";

/// What every subject is read with.
pub(super) struct Context<'a> {
    pub opts: &'a SlpOptions,
    pub mat: &'a MatGeometry,
    pub grid: &'a Grid,
    pub forbidden: Forbidden<'a>,
    pub src: &'a Path,
    /// `physiqueData.npy` and its array.
    pub phys: (&'a Path, &'a npy::NpyArray),
}

/// One subject, read and converted.
pub(super) struct Subject {
    pub data: ParticipantData,
    pub info: ParticipantInfo,
    pub row: toml::Table,
    pub per_cover: [usize; 3],
    pub saturation: f64,
}

/// Physique of one subject: (sex, height m, weight kg), from its row only.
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

/// Read a subject's `joints_gt_RGB.mat`: the variable `joints_gt`, 3 × 14 × poses (x, y,
/// if_occluded of 14 LSP joints; only x and y are read); returns it and the file's sha256.
pub fn read_joints(path: &Path, forbidden: Forbidden) -> Result<(MatMatrix, String), ImportError> {
    let bytes = read_file(
        path,
        mat5::MAX_MAT_FILE_BYTES,
        "MAX_MAT_FILE_BYTES",
        forbidden,
    )?;
    let sha = sha256_hex(&bytes);
    let joints = mat5::read_matrix(&bytes, "joints_gt").map_err(|m| content(path, m))?;
    let d = &joints.dims;
    if d.len() != 3 || d[0] < 2 || d[1] != 14 || d[2] == 0 {
        return Err(content(
            path,
            format!(
                "variable `joints_gt`: dimensions {d:?}, expected [3, 14, poses] (x, y, if_occluded × 14 LSP joints × poses)"
            ),
        ));
    }
    Ok((joints, sha))
}

/// The 2D labels of a subject and the map onto its mat.
struct Labels {
    jpath: PathBuf,
    joints: MatMatrix,
    hpath: PathBuf,
    h: Homography,
}

impl Labels {
    fn read(
        id: u32,
        dir: &Path,
        forbidden: Forbidden,
        shas: &mut Vec<String>,
    ) -> Result<Labels, ImportError> {
        let jpath = dir.join("joints_gt_RGB.mat");
        let (joints, sha) = read_joints(&jpath, forbidden)?;
        shas.push(sha);
        let hpath = dir.join("align_PTr_RGB.npy");
        let (h, sha) = read_npy(&hpath, forbidden)?;
        if id == 7 && sha != SUBJECT7_ALIGN_RGB_SHA256 {
            return Err(content(
                &hpath,
                format!(
                    "sha256 {sha} is not that of the published patch of subject 7 \
                     ({SUBJECT7_ALIGN_RGB_SHA256}): the dataset's original homographies of \
                     subject 7 are wrong; copy patches/dataLab/00007/align_PTr_RGB.npy of the \
                     SLP authors' repository (ostadabbas/SLP-Dataset-and-Code) over it"
                ),
            ));
        }
        shas.push(sha);
        want_shape(&hpath, "homography", &h, h.shape == [3, 3], "[3, 3]")?;
        let m = [0, 1, 2].map(|r| [0, 1, 2].map(|c| h.at(&[r, c])));
        let h = Homography::new(m, SLP_ROWS, SLP_COLS).map_err(|e| content(&hpath, e))?;
        Ok(Labels {
            jpath,
            joints,
            hpath,
            h,
        })
    }

    fn poses(&self) -> usize {
        self.joints.dims[2]
    }

    /// The mat point (u, v) in metres, from SLP's mat edge, of each marker's joint in pose `f`
    /// (1-based): the 1-based RGB label less one, through the homography to mat pixels, whose
    /// centres lie half a pitch in from the edge.
    fn project(&self, f: usize) -> Result<[[f64; 2]; N_MARKERS], ImportError> {
        let mut out = [[0.0; 2]; N_MARKERS];
        for (o, &j) in out.iter_mut().zip(joint_map::FROM_SLP.iter()) {
            let name = joint_map::SLP_JOINTS[j];
            let x = self.joints.at(&[0, j, f - 1]) - 1.0;
            let y = self.joints.at(&[1, j, f - 1]) - 1.0;
            if !(x.is_finite() && y.is_finite()) {
                return Err(content(
                    &self.jpath,
                    format!("variable `joints_gt`: joint {name} of pose {f} is ({x}, {y}) + 1, not finite"),
                ));
            }
            let Some((px, py)) = self.h.apply(x, y) else {
                return Err(content(
                    &self.hpath,
                    format!("maps joint {name} of pose {f} (from joints_gt_RGB.mat) through the homography's horizon: not a homography onto the mat"),
                ));
            };
            let (u, v) = ((px + 0.5) * SLP_PITCH_M, (py + 0.5) * SLP_PITCH_M);
            if !(u.is_finite() && v.is_finite() && u.abs() <= MAX_JOINT_M && v.abs() <= MAX_JOINT_M)
            {
                return Err(content(
                    &self.hpath,
                    format!(
                        "maps joint {name} of pose {f} (from joints_gt_RGB.mat) to ({u}, {v}) m, outside ±{MAX_JOINT_M} m: not a homography onto the mat"
                    ),
                ));
            }
            *o = [u, v];
        }
        Ok(out)
    }
}

/// A subject's `PMcali.npy`.
struct Calibration {
    path: PathBuf,
    a: npy::NpyArray,
}

impl Calibration {
    fn read(
        dir: &Path,
        forbidden: Forbidden,
        shas: &mut Vec<String>,
    ) -> Result<Calibration, ImportError> {
        let path = dir.join("PMcali.npy");
        let (a, sha) = read_npy(&path, forbidden)?;
        shas.push(sha);
        want_shape(
            &path,
            "calibration",
            &a,
            a.shape.len() == 2 && a.shape[0] == 3,
            "[3, poses] (one row per cover: uncover, cover1, cover2)",
        )?;
        Ok(Calibration { path, a })
    }

    fn poses(&self) -> usize {
        self.a.shape[1]
    }

    /// The factor (kPa per raw unit) of cover `c` and pose `f` (1-based).
    fn factor(&self, c: usize, f: usize) -> Result<f64, ImportError> {
        let i = c * self.poses() + f - 1;
        let k = self.a.data[i];
        let ceiling = RAW_CEILING * k * MMHG_PER_KPA;
        if k.is_finite() && k > 0.0 && ceiling <= MAX_PRESSURE_MMHG {
            Ok(k)
        } else if k.is_finite() && k > 0.0 {
            Err(content(
                &self.path,
                format!(
                    "element {i} (cover {c}, pose {f}) is {k}: it puts the ceiling at {ceiling:e} mmHg, past MAX_PRESSURE_MMHG = {MAX_PRESSURE_MMHG:e}"
                ),
            ))
        } else {
            Err(content(
                &self.path,
                format!(
                    "element {i} (cover {c}, pose {f}) is {k}: a factor must be finite and positive"
                ),
            ))
        }
    }
}

/// The frames read so far.
#[derive(Default)]
struct Frames {
    pressure: Vec<f32>,
    markers: Vec<f32>,
    motion: Vec<u8>,
    per_cover: [usize; 3],
    poses_of: [Vec<i64>; 3],
    saturation: f64,
}

/// The reading of one subject.
struct Reader<'a> {
    id: u32,
    dir: &'a Path,
    ctx: &'a Context<'a>,
    labels: Labels,
    cali: Calibration,
    weight_kg: f64,
    shas: Vec<String>,
    acc: Frames,
}

impl Reader<'_> {
    /// The frames of cover `c` (none, with a warning, when its folder is missing).
    fn cover(
        &mut self,
        c: usize,
        realism: &mut Realism,
        warnings: &mut Vec<String>,
    ) -> Result<(), ImportError> {
        let cover = COVERS[c];
        let cdir = self.dir.join("PMarray").join(cover);
        if !cdir.is_dir() {
            warnings.push(format!(
                "{}: missing: the {cover} session of subject {} is skipped",
                cdir.display(),
                self.id
            ));
            return Ok(());
        }
        for (f, path) in super::files::frame_files(&cdir, warnings)? {
            if f > self.labels.poses() {
                return Err(content(
                    &path,
                    format!(
                        "pose {f} has no label: {} holds {} poses",
                        self.labels.jpath.display(),
                        self.labels.poses()
                    ),
                ));
            }
            if f > self.cali.poses() {
                return Err(content(
                    &path,
                    format!(
                        "pose {f} has no calibration factor: {} holds {} poses",
                        self.cali.path.display(),
                        self.cali.poses()
                    ),
                ));
            }
            let values = self.pressure(c, f, &path, realism)?;
            self.acc.pressure.extend(values.iter().map(|v| *v as f32));
            let ctx = self.ctx;
            let m = match &ctx.opts.joints_3d {
                Some(root) => self.markers_3d(root, c, f)?,
                None => self.markers_2d(f)?,
            };
            self.acc
                .markers
                .extend(m.iter().flatten().map(|v| *v as f32));
            self.acc.motion.push(motion_id(c, (f - 1) / POSES_PER_SIDE));
            self.acc.per_cover[c] += 1;
            self.acc.poses_of[c].push(f as i64);
        }
        Ok(())
    }

    /// The pressure frame of cover `c`, pose `f`, in mmHg on the grid written.
    fn pressure(
        &mut self,
        c: usize,
        f: usize,
        path: &Path,
        realism: &mut Realism,
    ) -> Result<Vec<f64>, ImportError> {
        let (a, sha) = read_npy(path, self.ctx.forbidden)?;
        self.shas.push(sha);
        want_shape(
            path,
            "pressure frame",
            &a,
            a.shape == [SLP_ROWS, SLP_COLS],
            "[192, 84]",
        )?;
        if let Some(i) = a.data.iter().position(|v| !(*v >= 0.0 && v.is_finite())) {
            return Err(content(
                path,
                format!(
                    "element {i} (row {}, column {}) is {}: a raw reading must be finite and not negative",
                    i / SLP_COLS,
                    i % SLP_COLS,
                    a.data[i]
                ),
            ));
        }
        let k = self.cali.factor(c, f)?;
        let scale = k * MMHG_PER_KPA;
        let mmhg: Vec<f64> = a.data.iter().map(|v| v * scale).collect();
        let peak = mmhg.iter().cloned().fold(0.0, f64::max);
        if peak > MAX_PRESSURE_MMHG {
            let i = mmhg
                .iter()
                .position(|&v| v > MAX_PRESSURE_MMHG)
                .unwrap_or(0);
            return Err(content(
                path,
                format!(
                    "element {i} (row {}, column {}) is {}: calibrated, {:e} mmHg, past MAX_PRESSURE_MMHG = {MAX_PRESSURE_MMHG:e}",
                    i / SLP_COLS,
                    i % SLP_COLS,
                    a.data[i],
                    mmhg[i]
                ),
            ));
        }
        self.acc.saturation = self.acc.saturation.max(RAW_CEILING * scale).max(peak);
        let (values, kept) = match self.ctx.opts.resample {
            Resample::Native => (mmhg, 1.0),
            Resample::Paper => {
                let native = Grid {
                    rows: SLP_ROWS,
                    cols: SLP_COLS,
                    pitch_m: SLP_PITCH_M,
                    u0_m: 0.0,
                    v0_m: 0.0,
                };
                resample::resample(&mmhg, &native, self.ctx.grid)
            }
        };
        realism.add(&a.data, k, peak, self.weight_kg, kept);
        debug_assert_eq!(values.len(), self.ctx.mat.rows * self.ctx.mat.cols);
        Ok(values)
    }

    /// Mat point (u, v) from SLP's mat edge → the dataset's mat frame (x, y) in metres.
    fn to_xy(&self, u: f64, v: f64) -> (f64, f64) {
        let (c, r) = self.ctx.grid.col_row(u, v);
        (self.ctx.mat.col_to_x(c), self.ctx.mat.row_to_y(r))
    }

    fn markers_2d(&self, f: usize) -> Result<[[f64; 3]; N_MARKERS], ImportError> {
        let uv = self.labels.project(f)?;
        let mut out = [[0.0f64; 3]; N_MARKERS];
        for (o, [u, v]) in out.iter_mut().zip(uv) {
            let (x, y) = self.to_xy(u, v);
            if !(x.abs() <= MAX_JOINT_M && y.abs() <= MAX_JOINT_M) {
                return Err(content(
                    &self.labels.hpath,
                    format!("maps pose {f} outside ±{MAX_JOINT_M} m"),
                ));
            }
            *o = [x, y, 0.0];
        }
        Ok(out)
    }

    /// The 3D markers of cover `c`, pose `f`, from `<root>/<subject>/<cover>/<pose>_gt_jtr.npy`:
    /// x and y are on BodyPressure's 1 cm-per-pixel convention, so they go back to SLP's mat
    /// pixels first, then onto the mat at its own pitch; z (up from the mat) is kept.
    fn markers_3d(
        &mut self,
        root: &Path,
        c: usize,
        f: usize,
    ) -> Result<[[f64; 3]; N_MARKERS], ImportError> {
        let jp = root
            .join(format!("{:05}", self.id))
            .join(COVERS[c])
            .join(format!("{f:06}{JOINTS_3D_SUFFIX}"));
        let (j3, sha) = read_npy(&jp, self.ctx.forbidden)?;
        self.shas.push(sha);
        want_shape(
            &jp,
            "3D joints",
            &j3,
            j3.shape == [24, 3],
            "[24, 3] (SMPL joints × x, y, z)",
        )?;
        let unit = self.ctx.opts.joints_3d_unit_m;
        let mut out = [[0.0f64; 3]; N_MARKERS];
        for (o, &s) in out.iter_mut().zip(joint_map::FROM_SMPL.iter()) {
            let [xb, yb, zb] = [0, 1, 2].map(|a| j3.at(&[s, a]) * unit);
            let name = joint_map::SMPL_JOINTS[s];
            if ![xb, yb, zb].iter().all(|q| q.is_finite()) {
                return Err(content(
                    &jp,
                    format!("joint {name} is ({xb}, {yb}, {zb}) m, not finite"),
                ));
            }
            let px = (xb + BP_X_SHIFT_M) / BP_PITCH_M;
            let py = (BP_Y_TOP_M - yb) / BP_PITCH_M;
            let (x, y) = self.to_xy((px + 0.5) * SLP_PITCH_M, (py + 0.5) * SLP_PITCH_M);
            if ![x, y, zb].iter().all(|q| q.abs() <= MAX_JOINT_M) {
                return Err(content(&jp, format!(
                    "joint {name} maps to ({x}, {y}, {zb}) m, outside ±{MAX_JOINT_M} m (is --joints-3d-unit right?)"
                )));
            }
            *o = [x, y, zb];
        }
        Ok(out)
    }

    /// The participant, its manifest row and its `[[params.files]]` row.
    fn finish(self, sex: String, height_m: f64) -> Result<Option<Subject>, ImportError> {
        let (id, dir, acc) = (self.id, self.dir, self.acc);
        let n = acc.motion.len();
        if n == 0 {
            return Ok(None);
        }
        let mat = self.ctx.mat;
        let shape_err = |e: ndarray::ShapeError| folder(dir, format!("internal shape error: {e}"));
        let data = ParticipantData {
            id,
            pressure: Array3::from_shape_vec((n, mat.rows, mat.cols), acc.pressure)
                .map_err(shape_err)?,
            markers: Array3::from_shape_vec((n, N_MARKERS, 3), acc.markers).map_err(shape_err)?,
            bed_angle_deg: Array1::zeros(n),
            posture: Array1::zeros(n),
            motion: Array1::from(acc.motion),
            subset: Array1::zeros(n),
            joints_true: None,
            contact: None,
            markers_exact: None,
            label_fault: None,
        };
        let info = ParticipantInfo {
            id,
            role: Role::Cv,
            sex,
            height_m,
            weight_kg: self.weight_kg,
            frames: n,
            sha256: String::new(),
        };
        use toml::Value as T;
        let mut row = toml::Table::new();
        row.insert("participant".into(), T::Integer(id as i64));
        let rel = dir.strip_prefix(self.ctx.src).unwrap_or(dir);
        row.insert(
            "folder".into(),
            T::String(rel.to_string_lossy().to_string()),
        );
        row.insert("files".into(), T::Integer(self.shas.len() as i64));
        row.insert(
            "sha256".into(),
            T::String(sha256_hex(self.shas.join("\n").as_bytes())),
        );
        for (c, cover) in COVERS.iter().enumerate() {
            let poses = acc.poses_of[c].iter().map(|v| T::Integer(*v)).collect();
            row.insert(format!("poses_{cover}"), T::Array(poses));
        }
        Ok(Some(Subject {
            data,
            info,
            row,
            per_cover: acc.per_cover,
            saturation: acc.saturation,
        }))
    }
}

/// Read and convert one subject folder; `None` (with a warning) when it has no frames.
pub(super) fn read_subject(
    id: u32,
    dir: &Path,
    ctx: &Context,
    realism: &mut Realism,
    warnings: &mut Vec<String>,
) -> Result<Option<Subject>, ImportError> {
    let (sex, height_m, weight_kg) = physique(ctx.phys.0, ctx.phys.1, id)?;
    let mut shas = Vec::new();
    let labels = Labels::read(id, dir, ctx.forbidden, &mut shas)?;
    let cali = Calibration::read(dir, ctx.forbidden, &mut shas)?;
    let mut r = Reader {
        id,
        dir,
        ctx,
        labels,
        cali,
        weight_kg,
        shas,
        acc: Frames::default(),
    };
    for c in 0..COVERS.len() {
        r.cover(c, realism, warnings)?;
    }
    let s = r.finish(sex, height_m)?;
    if s.is_none() {
        warnings.push(format!(
            "{}: no PMarray/<cover>/<frame>.npy files, subject {id} skipped",
            dir.display()
        ));
    }
    Ok(s)
}
