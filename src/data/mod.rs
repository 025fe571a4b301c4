//! Dataset format (docs/data-format.md "Dataset format"): a folder with `manifest.toml` and one
//! `p<ID>.npz` per participant. Coordinates are metres in the original dataset's padded mat
//! frame (docs/original-code.md §2.2): unpadded taxel (r, c) has its centre at
//! x = (c + pad)·d, y = (rows + pad − 1 − r)·d, z = height above the flat mat.

pub mod frames;
pub mod import_original;
pub mod import_slp;
pub mod manifest;
pub mod npz;

pub use frames::{FrameFilter, Frames};
pub use manifest::{Manifest, MotionInfo, ParticipantInfo, Role};
pub use npz::{Dataset, HashCheck, ParticipantData, VERIFIED_FILE};

use crate::core::ParamError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The 10 motion-capture markers, in the paper's (and the original code's) order.
pub const N_MARKERS: usize = 10;
pub const MARKER_NAMES: [&str; N_MARKERS] = [
    "head", "chest", "r_elbow", "l_elbow", "r_wrist", "l_wrist", "r_knee", "l_knee", "r_ankle",
    "l_ankle",
];
/// Plot labels of `final_graphs.py`.
pub const MARKER_LABELS: [&str; N_MARKERS] = [
    "Head",
    "Chest",
    "Right Elbow",
    "Left Elbow",
    "Right Wrist",
    "Left Wrist",
    "Right Knee",
    "Left Knee",
    "Right Ankle",
    "Left Ankle",
];
/// Marker pairs swapped by a left–right flip (docs/original-code.md §3.4).
pub const FLIP_PAIRS: [(usize, usize); 4] = [(2, 3), (4, 5), (6, 7), (8, 9)];

/// Posture codes stored in the `posture` array.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Posture {
    Supine = 0,
    Seated = 1,
}
impl Posture {
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Self::Supine),
            1 => Some(Self::Seated),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Supine => "supine",
            Self::Seated => "seated",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        [Self::Supine, Self::Seated]
            .into_iter()
            .find(|p| p.name() == s)
    }
}

/// Subset codes stored in the `subset` array.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Subset {
    /// The training / evaluation set.
    Main = 0,
    /// The 50 "leg in the air" frames of the uncertainty test (§7.5).
    LegAir = 1,
    /// The 50 "leg on the mat" frames of the uncertainty test.
    LegMat = 2,
}
impl Subset {
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Self::Main),
            1 => Some(Self::LegAir),
            2 => Some(Self::LegMat),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Main => "main",
            Self::LegAir => "leg_air",
            Self::LegMat => "leg_mat",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        [Self::Main, Self::LegAir, Self::LegMat]
            .into_iter()
            .find(|x| x.name() == s)
    }
}

/// Geometry of the pressure mat and of the two-plane bed (docs/simulator.md "Frame and bed").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatGeometry {
    /// Taxel rows, row 0 at the head end.
    pub rows: usize,
    /// Taxel columns, column 0 on the participant's right.
    pub cols: usize,
    /// Distance between taxel centres (m).
    pub pitch_m: f64,
    /// Zero padding of the original working grid, in taxels per side (10 in the original).
    pub pad: usize,
    /// Number of rows (from row 0) that lie on the head rest; the hinge is after the last one.
    pub head_rest_rows: usize,
    /// Sensor ceiling (sensor units): the value the original code clips to.
    pub saturation: f32,
}

impl MatGeometry {
    /// The 64×27 Boditrak mat of the paper.
    pub fn paper() -> Self {
        Self {
            rows: 64,
            cols: 27,
            pitch_m: 0.0286,
            pad: 10,
            head_rest_rows: 25,
            saturation: 100.0,
        }
    }
    pub fn padded_rows(&self) -> usize {
        self.rows + 2 * self.pad
    }
    pub fn padded_cols(&self) -> usize {
        self.cols + 2 * self.pad
    }
    /// x (m) of the centre of unpadded column `c` (fractional columns allowed).
    pub fn col_to_x(&self, c: f64) -> f64 {
        (c + self.pad as f64) * self.pitch_m
    }
    /// y (m) of the centre of unpadded row `r`.
    pub fn row_to_y(&self, r: f64) -> f64 {
        ((self.rows + self.pad - 1) as f64 - r) * self.pitch_m
    }
    /// Inverse of `col_to_x`.
    pub fn x_to_col(&self, x: f64) -> f64 {
        x / self.pitch_m - self.pad as f64
    }
    /// Inverse of `row_to_y`.
    pub fn y_to_row(&self, y: f64) -> f64 {
        (self.rows + self.pad - 1) as f64 - y / self.pitch_m
    }
    /// A left–right flip maps x to `flip_mirror_x_m() − x` (1.3156 m on the paper's mat).
    pub fn flip_mirror_x_m(&self) -> f64 {
        (self.padded_cols() - 1) as f64 * self.pitch_m
    }
    /// y (m) of the head-rest hinge line (between the last head-rest row and the next).
    pub fn hinge_y_m(&self) -> f64 {
        self.row_to_y(self.head_rest_rows as f64 - 0.5)
    }
    /// Check the geometry; the error's key is relative to the `[mat]` table. Every product is
    /// computed with checked arithmetic, so that a product that wraps around cannot pass, and
    /// every size has an upper bound ([`MAX_MAT_TAXELS`], [`MAX_PADDED_TAXELS`], [`MAX_MAT_PAD`],
    /// [`MAX_PITCH_M`], [`MAX_SATURATION`]), so that a hostile manifest fails here rather than in
    /// an allocation far away.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.rows == 0 || self.cols == 0 {
            let key = if self.rows == 0 { "rows" } else { "cols" };
            return Err(ParamError::new(
                key,
                format!(
                    "the mat must have at least one row and column (got {}×{})",
                    self.rows, self.cols
                ),
            ));
        }
        match self.rows.checked_mul(self.cols) {
            None => {
                return Err(ParamError::new(
                    "rows",
                    format!(
                        "rows × cols = {} × {} overflows (at most {MAX_MAT_TAXELS} taxels, \
                         `MAX_MAT_TAXELS`)",
                        self.rows, self.cols
                    ),
                ))
            }
            Some(n) if n > MAX_MAT_TAXELS => {
                return Err(ParamError::new(
                    "rows",
                    format!(
                        "rows × cols = {} × {} = {n} taxels exceeds the maximum of \
                         {MAX_MAT_TAXELS} (`MAX_MAT_TAXELS`)",
                        self.rows, self.cols
                    ),
                ))
            }
            Some(_) => {}
        }
        if self.pad > MAX_MAT_PAD {
            return Err(ParamError::new(
                "pad",
                format!(
                    "{} taxels of padding exceeds the maximum of {MAX_MAT_PAD} (`MAX_MAT_PAD`)",
                    self.pad
                ),
            ));
        }
        let padded = |n: usize| self.pad.checked_mul(2).and_then(|p2| n.checked_add(p2));
        match padded(self.rows)
            .zip(padded(self.cols))
            .and_then(|(r, c)| r.checked_mul(c))
        {
            Some(n) if n <= MAX_PADDED_TAXELS => {}
            n => {
                let what = n.map_or("overflows".to_string(), |n| format!("= {n} taxels exceeds"));
                return Err(ParamError::new(
                    "pad",
                    format!(
                        "the padded grid (rows + 2·pad) × (cols + 2·pad) of {}×{} with pad {} \
                         {what} the maximum of {MAX_PADDED_TAXELS} (`MAX_PADDED_TAXELS`)",
                        self.rows, self.cols, self.pad
                    ),
                ));
            }
        }
        if !(self.pitch_m.is_finite() && self.pitch_m > 0.0) {
            return Err(ParamError::new(
                "pitch_m",
                format!("must be positive (got {})", self.pitch_m),
            ));
        }
        if self.pitch_m > MAX_PITCH_M {
            return Err(ParamError::new(
                "pitch_m",
                format!(
                    "{} m exceeds the maximum taxel pitch of {MAX_PITCH_M} m (`MAX_PITCH_M`)",
                    self.pitch_m
                ),
            ));
        }
        if self.head_rest_rows > self.rows {
            return Err(ParamError::new(
                "head_rest_rows",
                format!("{} exceeds rows {}", self.head_rest_rows, self.rows),
            ));
        }
        if !(self.saturation.is_finite() && self.saturation > 0.0) {
            return Err(ParamError::new(
                "saturation",
                format!("must be positive (got {})", self.saturation),
            ));
        }
        if self.saturation > MAX_SATURATION {
            return Err(ParamError::new(
                "saturation",
                format!(
                    "{} exceeds the maximum of {MAX_SATURATION} sensor units (`MAX_SATURATION`)",
                    self.saturation
                ),
            ));
        }
        Ok(())
    }

    /// Taxels per frame, `rows × cols`; `None` when the product overflows.
    pub fn taxels(&self) -> Option<usize> {
        self.rows.checked_mul(self.cols)
    }
}

/// Upper bound on a mat's `rows × cols` (taxels per frame, checked arithmetic). 10⁶ is 580 times
/// the paper's 1728 taxels, and the same bound as the simulator's; a frame of 10⁶ taxels is
/// already 4 MB of float32.
pub const MAX_MAT_TAXELS: usize = 1_000_000;
/// Upper bound on a mat's `pad` (zero taxels on every side of the working grid; 10 in the paper).
pub const MAX_MAT_PAD: usize = 256;
/// Upper bound on the padded grid, `(rows + 2·pad) × (cols + 2·pad)` taxels (checked
/// arithmetic): the size of every padded image the features build per frame (84×47 = 3948 on
/// the paper's mat).
pub const MAX_PADDED_TAXELS: usize = 4_000_000;
/// Upper bound on a mat's `pitch_m` (m between taxel centres; 0.0286 m in the paper).
pub const MAX_PITCH_M: f64 = 1.0;
/// Upper bound on a mat's `saturation` (sensor units; 100 in the paper).
pub const MAX_SATURATION: f32 = 1.0e9;
/// Upper bound on a participant's frame count (`frames` in the manifest, the first axis of every
/// array of `p<ID>.npz`): 10⁷ frames is 350 times the paper's whole study.
pub const MAX_FRAMES: usize = 10_000_000;
/// Upper bound on the data of one array of a `p<ID>.npz` file, in bytes (its declared shape's
/// element count × element size, checked arithmetic): 4 GiB, 340 times the `pressure` array of
/// a cross-validation participant of the paper (1820 × 64 × 27 float32 = 12.6 MB). Reading an
/// array holds up to about twice its size while it is decoded.
pub const MAX_ARRAY_BYTES: u64 = 4 << 30;
/// Upper bound on the header of one `.npy` member (its magic, version, length and dictionary),
/// in bytes; NumPy itself refuses headers over 10,000 bytes by default.
pub const MAX_NPY_HEADER_BYTES: usize = 65_536;
/// Upper bound on the number of members of a `p<ID>.npz` file (the format has 8 arrays).
pub const MAX_NPZ_MEMBERS: usize = 64;
/// Upper bound on `manifest.toml`, in bytes (an imported dataset's manifest, with one row per
/// source file and its warnings, is a few hundred kB).
pub const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// Errors of the dataset module: each names the file and, where it applies, the array.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a dataset folder (no manifest.toml)")]
    NotADataset { path: PathBuf },
    #[error("{path}: {msg}")]
    Manifest { path: PathBuf, msg: String },
    #[error("{path}: array `{array}`: {msg}")]
    Array {
        path: PathBuf,
        array: String,
        msg: String,
    },
    #[error("{path}: holds a dataset already (use --force to overwrite)")]
    Exists { path: PathBuf },
    #[error("{path}: folder exists and is not empty (and is not a dataset)")]
    NotEmpty { path: PathBuf },
    #[error("{path}: exists and is not a folder")]
    NotAFolder { path: PathBuf },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot encode: {msg}")]
    Encode { path: PathBuf, msg: String },
    #[error("{path}: sha256 {actual} does not match the manifest's {expected} (the file changed after the manifest was written)")]
    Checksum {
        path: PathBuf,
        expected: String,
        actual: String,
    },
    #[error("{path}: participant {id} is not in the dataset")]
    NoParticipant { id: u32, path: PathBuf },
    #[error("participant {id} has data but no manifest row")]
    NoManifestRow { id: u32 },
}

impl DataError {
    /// Bad input (a missing, malformed or unexpected dataset) rather than a failed write.
    pub fn is_input(&self) -> bool {
        !matches!(
            self,
            Self::Write { .. } | Self::Encode { .. } | Self::NoManifestRow { .. }
        )
    }
}
