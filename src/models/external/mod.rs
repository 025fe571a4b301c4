//! Methods from outside the harness, judged under the same protocol as the built-in six
//! (docs/external.md):
//!
//! - `kind = "predictions"`: predictions someone else made, read from files
//!   ([`table`]); each fold takes the rows of its test frames. `bedpose evaluate` writes such a
//!   spec for a user.
//! - `kind = "command"`: an outside program run once per fold ([`command`]): it gets the fold's
//!   training and test frames as NPZ files and writes a predictions file back.
//!
//! Both are ordinary units: cached by a hash that covers the sha256 of every file the spec names
//! (the predictions, the script), resumable, and reported beside the built-in methods.

pub mod command;
pub mod fold_files;
pub mod table;

pub use command::{CommandModel, CommandParams};
pub use table::{Predictions, TableError};

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Files a spec names for hashing may be at most this large (the predictions-table limit).
pub const MAX_HASHED_FILE_BYTES: u64 = crate::results::table::MAX_TABLE_BYTES;

/// `[model] kind = "predictions"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictionsParams {
    /// Predictions files (CSV or Parquet), relative to the working directory.
    pub files: Vec<PathBuf>,
    /// The sha256 of each file, in order. Filled in when the spec is loaded, so that the unit
    /// hash covers the files' content; a value given in the spec pins the file (a different
    /// file is refused).
    #[serde(default)]
    pub sha256: Vec<String>,
}

impl PredictionsParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.files.is_empty() {
            return Err(ParamError::new(
                "files",
                "give at least one predictions file (CSV or Parquet)",
            ));
        }
        check_pins(&self.files, &self.sha256)
    }
}

/// The sha256 (hex) of a file of at most [`MAX_HASHED_FILE_BYTES`].
pub fn file_sha256(path: &Path) -> Result<String, String> {
    let f = crate::core::fs::open_regular(path).map_err(|e| e.to_string())?;
    let len = f.metadata().map_err(|e| e.to_string())?.len();
    if len > MAX_HASHED_FILE_BYTES {
        return Err(format!(
            "{len} bytes: larger than the limit MAX_HASHED_FILE_BYTES = {MAX_HASHED_FILE_BYTES}"
        ));
    }
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut r = f.take(MAX_HASHED_FILE_BYTES);
    loop {
        let k = r.read(&mut buf).map_err(|e| e.to_string())?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
    }
    Ok(hex::encode(h.finalize()))
}

/// A pinned list, if given, has one 64-digit hex sha256 per file.
fn check_pins(files: &[PathBuf], pins: &[String]) -> Result<(), ParamError> {
    if !pins.is_empty() && pins.len() != files.len() {
        return Err(ParamError::new(
            "sha256",
            format!(
                "{} values for {} files: give one per file, or none",
                pins.len(),
                files.len()
            ),
        ));
    }
    for (i, s) in pins.iter().enumerate() {
        if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(ParamError::new(
                format!("sha256[{i}]"),
                "expected 64 hexadecimal digits",
            ));
        }
    }
    Ok(())
}

/// Hash `files` into `pins` (key `files_key`, `pins_key` relative to `[model]`): every file
/// must be readable, and a pinned hash must match.
pub fn resolve_hashes(
    files: &[PathBuf],
    pins: &mut Vec<String>,
    files_key: &str,
    pins_key: &str,
) -> Result<(), ParamError> {
    let mut got = Vec::with_capacity(files.len());
    for (i, f) in files.iter().enumerate() {
        let h = file_sha256(f).map_err(|e| {
            ParamError::new(format!("{files_key}[{i}]"), format!("{}: {e}", f.display()))
        })?;
        if let Some(pin) = pins.get(i) {
            if !pin.eq_ignore_ascii_case(&h) {
                return Err(ParamError::new(
                    format!("{pins_key}[{i}]"),
                    format!(
                        "{} has sha256 {h}, not the pinned {pin}: the file changed",
                        f.display()
                    ),
                ));
            }
        }
        got.push(h);
    }
    *pins = got;
    Ok(())
}

/// The model of `kind = "predictions"`: no fitting; each fold's test frames are looked up.
pub struct FromPredictions {
    pub params: PredictionsParams,
}

impl PoseModel for FromPredictions {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        ctx.progress.phase("read predictions", 1);
        let t0 = std::time::Instant::now();
        let p = Predictions::read(&self.params.files).map_err(|e| ModelError::Data(e.0))?;
        let (pred, std) = p
            .for_frames(fold.test, false)
            .map_err(|e| ModelError::Data(e.0))?;
        ctx.progress.inc(1);
        Ok(outside_output(pred, std, t0.elapsed().as_secs_f64(), None))
    }
}

/// A [`FoldOutput`] of outside predictions: exact millimetres, the std if given, the timing.
pub(crate) fn outside_output(
    pred: ndarray::Array3<f64>,
    std: Option<ndarray::Array2<f32>>,
    seconds: f64,
    fit_s: Option<f64>,
) -> FoldOutput {
    let mut info = serde_json::Map::new();
    info.insert("outside".into(), true.into());
    FoldOutput {
        pred_mm: pred.mapv(|v| v as f32),
        exact_pred_mm: Some(pred),
        std_mm: std,
        timings: crate::results::Timings {
            fit_s,
            predict_s: Some(seconds),
        },
        info,
        ..FoldOutput::default()
    }
}
