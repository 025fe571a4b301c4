//! Dataset format (docs/data-format.md "Dataset format"): a folder with `manifest.toml` and one
//! `p<ID>.npz` per participant. Coordinates are metres in the original dataset's padded mat
//! frame (docs/original-code.md §2.2): unpadded taxel (r, c) has its centre at
//! x = (c + pad)·d, y = (rows + pad − 1 − r)·d, z = height above the flat mat.

pub mod frames;
pub mod import_original;
pub mod manifest;
pub mod npz;

pub use frames::{FrameFilter, Frames};
pub use manifest::{Manifest, MotionInfo, ParticipantInfo, Role};
pub use npz::{Dataset, ParticipantData};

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
    /// Check the geometry; the error's key is relative to the `[mat]` table.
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
        if !(self.pitch_m.is_finite() && self.pitch_m > 0.0) {
            return Err(ParamError::new(
                "pitch_m",
                format!("must be positive (got {})", self.pitch_m),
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
        Ok(())
    }
}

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
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot encode: {msg}")]
    Encode { path: PathBuf, msg: String },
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
