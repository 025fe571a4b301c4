//! Importer of the paper's recorded dataset in its original files (
//! docs/original-code.md §1.2 and §2): `<folder>/subject_<S>/p_files/trainval_*.p`, Python 2
//! `cPickle` dicts of per-image lists, read with the safe reader of [`pickle`] and written in the
//! project's dataset format (docs/data-format.md "Dataset format").
//!
//! Mapping (units: pressure in sensor units 0–100, markers in metres, angles in degrees):
//! - `images` (3948 = 84×47 floats, the 64×27 map zero-padded by 10 taxels) → cropped back to
//!   rows 10–73, columns 10–36; every value must lie in [0, 100], nothing is clipped;
//! - `markers_xyz_m` (30 floats) → 10×3, kept in the padded mat frame of §2.2 (the project's frame);
//! - `bed_angle_deg` (one scalar per image) → the per-frame head-rest angle;
//! - posture, motion and side from the frame counts in the file name
//!   (`trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p`: for every movement token,
//!   `count` right-side frames then `count` left-side frames, in token order; `sit` tokens are
//!   seated). When the counts do not add up to the number of images, posture falls back to
//!   bed angle > 10° ⇒ seated, motion to `unknown`, and a warning says so;
//! - a file whose only token is `<n>rllsnow` is the leg-on-mat test set (subset 2), one whose only
//!   token is `<n>rllair` the leg-in-air test set (subset 1); their count is the total, the first
//!   half right leg, the second half left (§7.5). `*_HOGshift.p` files (baseline features, §6)
//!   are skipped;
//! - participant ids from the folder names; roles 2–8 design, 9–18 cv (others cv, with a warning);
//!   `height_m` = the pseudoheights of §5.5; weight and sex are not in the files (placeholders,
//!   recorded as unknown in the manifest's `params`).
//!
//! Everything is read and checked before anything is written; the dataset is then written by
//! [`Dataset::write`] into a staging folder beside `--out` and moved into place by renames, so
//! that a kill at any moment leaves either the old or the new dataset at `--out` (see [`import`]).
//!
//! Hostile input is refused with exit 2 in time and memory linear in the input: the pickle
//! reader's limits are in [`pickle`]; here [`MAX_FILE_BYTES`] bounds a file and
//! [`MAX_NAME_FRAME_COUNT`] a count read from a file name.

pub mod pickle;

use super::{
    DataError, Dataset, Manifest, MatGeometry, MotionInfo, ParticipantData, ParticipantInfo,
    Posture, Role, Subset, N_MARKERS,
};
use ndarray::{Array1, Array3};
use pickle::Value;
use std::path::{Path, PathBuf};

/// Padded working grid of the original code (§2.1).
pub const PADDED_ROWS: usize = 84;
pub const PADDED_COLS: usize = 47;
pub const PAD: usize = 10;
/// Head-rest angle above which a frame counts as seated in the fallback rule (degrees).
pub const SEATED_ANGLE_DEG: f32 = 10.0;
/// Participant "pseudoheights" P1…P18 of `create_dataset.py` (docs/original-code.md §5.5), metres.
pub const PSEUDOHEIGHT_M: [f64; 18] = [
    1.53, 1.42, 1.52, 1.63, 1.66, 1.59, 1.49, 1.53, 1.69, 1.58, 1.64, 1.45, 1.58, 1.67, 1.63, 1.48,
    1.43, 1.54,
];
/// Placeholder weight: the files do not record it (the manifest says `weights_unknown = true`).
pub const WEIGHT_PLACEHOLDER_KG: f64 = 70.0;
/// The dict keys the importer needs; the others (pseudo-markers, IK angles, …) are not used.
pub const REQUIRED_KEYS: [&str; 3] = ["images", "markers_xyz_m", "bed_angle_deg"];

/// Largest `trainval_*.p` file read (bytes). The largest recorded file is about 400 MB (1670
/// images of about 250 KB in protocol 0) and reading one takes about three times its size in
/// memory; 2 GiB leaves five times the largest file. Raise it here on a machine with the memory.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// Largest frame count a file name may give per movement token (`trainval_<count><movement>_…`).
/// The study's largest is 200; a million frames of 3948 values would be a file far above
/// [`MAX_FILE_BYTES`]. Counts are added with checked arithmetic, so no name can wrap a total.
pub const MAX_NAME_FRAME_COUNT: usize = 1_000_000;

/// The movements of the original study (docs/original-code.md §1.2; docs/simulator.md "Motion patterns").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Movement {
    /// `rlh1`: supine arm sweep on the mat.
    ArmSweep,
    /// `rlh2`: supine elbow flexion, upper arm on the mat.
    ElbowFlex,
    /// `rlh3`: supine arm raised off the mat (double inverted pendulum).
    ArmRaised,
    /// `rll`: supine leg abduction sliding on the mat.
    LegMat,
    /// `rllair`: supine leg raised and abducted in the air.
    LegAir,
    /// `sit…rlh`: seated arm reaching.
    SeatedArm,
    /// `sit…rll`: seated knee raise.
    SeatedLeg,
}

impl Movement {
    fn index(self) -> u8 {
        self as u8
    }
    fn name(self) -> &'static str {
        match self {
            Self::ArmSweep => "supine_arm_sweep",
            Self::ElbowFlex => "supine_elbow_flex",
            Self::ArmRaised => "supine_arm_raised",
            Self::LegMat => "supine_leg_abduct_mat",
            Self::LegAir => "supine_leg_abduct_air",
            Self::SeatedArm => "seated_arm_reach",
            Self::SeatedLeg => "seated_knee_raise",
        }
    }
    const ALL: [Movement; 7] = [
        Self::ArmSweep,
        Self::ElbowFlex,
        Self::ArmRaised,
        Self::LegMat,
        Self::LegAir,
        Self::SeatedArm,
        Self::SeatedLeg,
    ];
}

/// Motion id of a movement and side: `2·movement + (0 right, 1 left)`.
pub fn motion_id(m: Movement, left: bool) -> u8 {
    2 * m.index() + left as u8
}
/// Motion id of frames whose movement the file name does not tell.
pub const MOTION_UNKNOWN: u8 = 14;

/// The fixed motion table every import writes (ids are the same for every dataset).
pub fn motion_table() -> Vec<MotionInfo> {
    let mut v = Vec::new();
    for m in Movement::ALL {
        for (left, side) in [(false, "r"), (true, "l")] {
            v.push(MotionInfo {
                id: motion_id(m, left),
                name: format!("{}_{side}", m.name()),
            });
        }
    }
    v.push(MotionInfo {
        id: MOTION_UNKNOWN,
        name: "unknown".into(),
    });
    v
}

/// One run of frames of a file name: `frames` frames of `movement`, right side first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub movement: Movement,
    pub posture: Posture,
    pub subset: Subset,
    /// Right-side frames, then `left` left-side frames.
    pub right: usize,
    pub left: usize,
}

/// What a `trainval_*.p` file name says about its frames.
#[derive(Clone, Debug, PartialEq)]
pub enum FileKind {
    /// Baseline HOG features (`_HOGshift`): not images, skipped.
    HogFeatures,
    /// Images, with the segments the name encodes (`None`: the name could not be read).
    Images(Option<Vec<Segment>>),
}

/// Read a file name such as `trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p`.
/// A name that does not follow the pattern gives `Images(None)` (the bed-angle fallback); a
/// count above [`MAX_NAME_FRAME_COUNT`] is an error (the message says which count).
pub fn parse_file_name(name: &str) -> Result<FileKind, String> {
    let Some(stem) = name
        .strip_prefix("trainval_")
        .and_then(|s| s.strip_suffix(".p"))
    else {
        return Ok(FileKind::Images(None));
    };
    if stem.ends_with("_HOGshift") || stem.contains("HOG") {
        return Ok(FileKind::HogFeatures);
    }
    let tokens: Vec<&str> = stem.split('_').collect();
    let single = tokens.len() == 1;
    let mut segs = Vec::new();
    for t in &tokens {
        let (sit, rest) = match t.strip_prefix("sit") {
            Some(r) => (true, r),
            None => (false, *t),
        };
        let ndig = rest.bytes().take_while(|b| b.is_ascii_digit()).count();
        if ndig == 0 {
            return Ok(FileKind::Images(None));
        }
        let digits = &rest[..ndig];
        let count = match digits.parse::<usize>() {
            Ok(c) if c <= MAX_NAME_FRAME_COUNT => c,
            _ => {
                return Err(format!(
                    "the file name's frame count {digits} (token `{t}`) exceeds the limit MAX_NAME_FRAME_COUNT = {MAX_NAME_FRAME_COUNT} (the study's largest count is 200)"
                ))
            }
        };
        let code = &rest[ndig..];
        let (movement, subset, total) = match (sit, code) {
            (false, "rlh1") => (Movement::ArmSweep, Subset::Main, false),
            (false, "rlh2") => (Movement::ElbowFlex, Subset::Main, false),
            (false, "rlh3") => (Movement::ArmRaised, Subset::Main, false),
            (false, "rll") => (Movement::LegMat, Subset::Main, false),
            (false, "rllsnow") => (Movement::LegMat, Subset::LegMat, true),
            (false, "rllair") if single => (Movement::LegAir, Subset::LegAir, true),
            (false, "rllair") => (Movement::LegAir, Subset::Main, false),
            (true, "rlh") => (Movement::SeatedArm, Subset::Main, false),
            (true, "rll") => (Movement::SeatedLeg, Subset::Main, false),
            _ => return Ok(FileKind::Images(None)),
        };
        let posture = if sit {
            Posture::Seated
        } else {
            Posture::Supine
        };
        let (right, left) = if total {
            (count - count / 2, count / 2)
        } else {
            (count, count)
        };
        segs.push(Segment {
            movement,
            posture,
            subset,
            right,
            left,
        });
    }
    Ok(FileKind::Images(Some(segs)))
}

/// Errors of the importer: each names the file (or folder) and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The reader's error is part of the message (not a `source`, which would print it twice).
    #[error("{path}: not a readable pickle of the supported subset: {error}")]
    Pickle {
        path: PathBuf,
        /// Boxed: the reader's errors carry the limit they hit, and `Result`s stay small.
        error: Box<pickle::PickleError>,
    },
    #[error("{path}: {msg}")]
    Content { path: PathBuf, msg: String },
    #[error("{path}: {msg}")]
    Folder { path: PathBuf, msg: String },
    /// `--out` would replace (delete) the folder the import reads.
    #[error("{src}: the source lies inside --out {out}; writing the dataset there would delete it (choose an --out outside the source)")]
    SourceInsideOut { src: PathBuf, out: PathBuf },
    #[error(transparent)]
    Write(#[from] DataError),
}

impl ImportError {
    /// Everything about the source files is bad input; failing to write the dataset is not.
    pub fn is_input(&self) -> bool {
        match self {
            Self::Write(e) => e.is_input(),
            _ => true,
        }
    }
}

/// The frames of one original file, checked and converted.
#[derive(Clone, Debug, PartialEq)]
pub struct FileFrames {
    pub n: usize,
    /// n×64×27, row-major.
    pub pressure: Vec<f32>,
    /// n×10×3.
    pub markers_m: Vec<f32>,
    pub bed_angle_deg: Vec<f32>,
    pub posture: Vec<u8>,
    pub motion: Vec<u8>,
    pub subset: Vec<u8>,
    /// How posture and motion were assigned: "file name" or "bed angle (counts do not add up)".
    pub layout: String,
    /// Frames with a non-zero value in the zero padding.
    pub padding_nonzero_frames: usize,
}

fn content(path: &Path, msg: impl Into<String>) -> ImportError {
    ImportError::Content {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// A flat vector of numbers from a list of numbers or a numpy array.
fn numbers(v: &Value) -> Result<Vec<f64>, String> {
    match v {
        Value::Array(a) => Ok(a.to_f64()),
        Value::List(items) | Value::Tuple(items) => items
            .iter()
            .enumerate()
            .map(|(i, x)| {
                x.as_f64()
                    .ok_or_else(|| format!("element {i} is a {}, not a number", x.type_name()))
            })
            .collect(),
        other => Err(format!(
            "is a {}, not a list or numpy array of numbers",
            other.type_name()
        )),
    }
}

/// Convert one unpickled `trainval_*.p` dict (`path` names it in errors).
pub fn convert_file(
    path: &Path,
    top: &Value,
    kind: &FileKind,
    mat: &MatGeometry,
) -> Result<(FileFrames, Vec<String>), ImportError> {
    let mut warnings = Vec::new();
    let Value::Dict(items) = top else {
        return Err(content(
            path,
            format!(
                "expected a dict of per-image lists (docs/original-code.md §1.2), found a {}",
                top.type_name()
            ),
        ));
    };
    // The keys the file has, for the message (at most 20 of them: a dict may be huge).
    let keys = || {
        let mut shown: Vec<String> = items
            .iter()
            .take(20)
            .map(|(k, _)| {
                let k = k.as_str().unwrap_or_else(|| format!("<{}>", k.type_name()));
                format!("`{}`", k.chars().take(40).collect::<String>())
            })
            .collect();
        if items.len() > 20 {
            shown.push(format!("… ({} keys in all)", items.len()));
        }
        shown.join(", ")
    };
    let mut lists = Vec::new();
    for key in REQUIRED_KEYS {
        let v = top.get(key).ok_or_else(|| {
            content(
                path,
                format!("missing key `{key}` (the file has {})", keys()),
            )
        })?;
        let Value::List(l) = v else {
            return Err(content(
                path,
                format!(
                    "key `{key}` is a {}, expected a list with one entry per image",
                    v.type_name()
                ),
            ));
        };
        lists.push(l);
    }
    let (images, markers, angles) = (lists[0], lists[1], lists[2]);
    let n = images.len();
    if n == 0 {
        return Err(content(path, "key `images` holds no images"));
    }
    for (key, l) in [("markers_xyz_m", markers), ("bed_angle_deg", angles)] {
        if l.len() != n {
            return Err(content(
                path,
                format!("key `{key}` has {} entries but `images` has {n}", l.len()),
            ));
        }
    }
    let (pr, pc) = (mat.rows + 2 * PAD, mat.cols + 2 * PAD);
    let sat = mat.saturation as f64;
    // Grown as frames pass their checks: `n` entries need not be images at all, so nothing is
    // reserved from `n` alone.
    let mut out = FileFrames {
        n,
        pressure: Vec::new(),
        markers_m: Vec::new(),
        bed_angle_deg: Vec::new(),
        posture: Vec::new(),
        motion: Vec::new(),
        subset: Vec::new(),
        layout: String::new(),
        padding_nonzero_frames: 0,
    };
    for i in 0..n {
        let img = numbers(&images[i])
            .map_err(|m| content(path, format!("frame {i}: `images` entry {m}")))?;
        if img.len() != pr * pc {
            return Err(content(path, format!("frame {i}: `images` entry has {} values, expected {} ({pr}×{pc}: the {}×{} map padded by {PAD})", img.len(), pr * pc, mat.rows, mat.cols)));
        }
        let mut pad_nonzero = false;
        for (j, &v) in img.iter().enumerate() {
            let (r, c) = (j / pc, j % pc);
            if !(v.is_finite() && (0.0..=sat).contains(&v)) {
                return Err(content(path, format!("frame {i}: `images` value {v} at padded row {r}, column {c} is outside [0, {sat}] (the mat's ceiling; nothing is clipped)")));
            }
            let inside = (PAD..PAD + mat.rows).contains(&r) && (PAD..PAD + mat.cols).contains(&c);
            if inside {
                out.pressure.push(v as f32);
            } else if v != 0.0 {
                pad_nonzero = true;
            }
        }
        out.padding_nonzero_frames += pad_nonzero as usize;
        let m = numbers(&markers[i])
            .map_err(|m| content(path, format!("frame {i}: `markers_xyz_m` entry {m}")))?;
        if m.len() != N_MARKERS * 3 {
            return Err(content(path, format!("frame {i}: `markers_xyz_m` entry has {} values, expected {} (10 markers × xyz)", m.len(), N_MARKERS * 3)));
        }
        if let Some(v) = m.iter().find(|v| !v.is_finite() || v.abs() > 10.0) {
            return Err(content(
                path,
                format!("frame {i}: `markers_xyz_m` value {v} is not a position in metres"),
            ));
        }
        out.markers_m.extend(m.iter().map(|&v| v as f32));
        let a = match &angles[i] {
            Value::Array(a) if a.len() == 1 => a.to_f64()[0],
            v => v.as_f64().ok_or_else(|| {
                content(
                    path,
                    format!(
                        "frame {i}: `bed_angle_deg` entry is a {}, not a number",
                        v.type_name()
                    ),
                )
            })?,
        };
        if !(a.is_finite() && (-5.0..=90.0).contains(&a)) {
            return Err(content(
                path,
                format!("frame {i}: `bed_angle_deg` {a} is outside [-5, 90] degrees"),
            ));
        }
        out.bed_angle_deg.push(a as f32);
    }
    if out.padding_nonzero_frames > 0 {
        warnings.push(format!(
            "{}: {} of {n} frames have non-zero values in the 10-taxel padding (dropped by the crop to {}×{})",
            path.display(),
            out.padding_nonzero_frames,
            mat.rows,
            mat.cols
        ));
    }
    // Posture, motion and subset from the file name.
    let segs = match kind {
        FileKind::Images(Some(s)) => Some(s.clone()),
        _ => None,
    };
    // Checked sums: `None` also when a name's counts do not fit (they are bounded, but the
    // number of tokens is not).
    let expected: Option<usize> = segs.as_ref().and_then(|s| {
        s.iter().try_fold(0usize, |acc, g| {
            acc.checked_add(g.right)?.checked_add(g.left)
        })
    });
    match (&segs, expected) {
        (Some(segs), Some(e)) if e == n => {
            for g in segs {
                for (count, left) in [(g.right, false), (g.left, true)] {
                    for _ in 0..count {
                        out.posture.push(g.posture as u8);
                        out.motion.push(motion_id(g.movement, left));
                        out.subset.push(g.subset as u8);
                    }
                }
            }
            out.layout = "file name".into();
        }
        _ => {
            let why = match expected {
                Some(e) => {
                    format!("the file name's frame counts add up to {e}, but it holds {n} images")
                }
                None if segs.is_some() => "the file name's frame counts overflow".into(),
                None => {
                    "the file name does not follow the trainval_<count><movement>_… pattern".into()
                }
            };
            warnings.push(format!(
                "{}: {why}; posture from the bed angle (> {SEATED_ANGLE_DEG}° = seated), motion `unknown`",
                path.display()
            ));
            let subset = match &segs {
                Some(s) if !s.is_empty() && s.iter().all(|g| g.subset == s[0].subset) => {
                    s[0].subset
                }
                _ => Subset::Main,
            };
            for &a in &out.bed_angle_deg {
                out.posture.push(if a > SEATED_ANGLE_DEG {
                    Posture::Seated
                } else {
                    Posture::Supine
                } as u8);
                out.motion.push(MOTION_UNKNOWN);
                out.subset.push(subset as u8);
            }
            out.layout = format!("bed angle ({why})");
        }
    }
    Ok((out, warnings))
}

/// Role of a participant id in the paper (§7.1); `None` if the paper gives it none.
pub fn paper_role(id: u32) -> Option<Role> {
    match id {
        2..=8 => Some(Role::Design),
        9..=18 => Some(Role::Cv),
        _ => None,
    }
}

/// One source file of an import, as recorded in the manifest.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceFile {
    pub participant: u32,
    /// Relative to the source folder.
    pub path: String,
    pub sha256: String,
    pub bytes: u64,
    /// Frames taken (0 for a skipped file).
    pub frames: usize,
    /// Index of its first frame in `p<ID>.npz`.
    pub first_frame: usize,
    pub subset: String,
    pub layout: String,
}

/// Everything an import read, checked, before it is written.
#[derive(Clone, Debug)]
pub struct Imported {
    pub manifest: Manifest,
    pub participants: Vec<ParticipantData>,
    pub files: Vec<SourceFile>,
    pub warnings: Vec<String>,
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

/// The `subject_<S>` folders of `src`, sorted by id.
fn subject_folders(
    src: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<(u32, PathBuf)>, ImportError> {
    let rd = std::fs::read_dir(src).map_err(|source| ImportError::Io {
        path: src.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for e in rd {
        let e = e.map_err(|source| ImportError::Io {
            path: src.to_path_buf(),
            source,
        })?;
        let name = e.file_name().to_string_lossy().to_string();
        if !e.path().is_dir() {
            continue;
        }
        if let Some(rest) = name.strip_prefix("subject_") {
            match rest.parse::<u32>() {
                Ok(id) => out.push((id, e.path())),
                Err(_) => warnings.push(format!(
                    "{}: not a subject_<number> folder, ignored",
                    e.path().display()
                )),
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Read and check every `trainval_*.p` file under `src`; writes nothing.
/// `log` receives one progress line per file.
pub fn read_folder(src: &Path, log: &mut dyn FnMut(&str)) -> Result<Imported, ImportError> {
    read_folder_outside(src, None, log)
}

/// Read one file of at most [`MAX_FILE_BYTES`] (checked before and while reading).
fn read_limited(path: &Path) -> Result<Vec<u8>, ImportError> {
    use std::io::Read;
    let io = |source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    };
    let f = crate::core::fs::open_regular(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let too_big = |len: &str| ImportError::Content {
        path: path.to_path_buf(),
        msg: format!(
            "the file is {len} bytes, more than the limit MAX_FILE_BYTES = {MAX_FILE_BYTES} \
             (5× the largest recorded file; raise it in src/data/import_original/mod.rs on a \
             machine with more memory)"
        ),
    };
    if len > MAX_FILE_BYTES {
        return Err(too_big(&len.to_string()));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    f.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        // The file grew while it was read.
        return Err(too_big(&format!("more than {MAX_FILE_BYTES}")));
    }
    Ok(bytes)
}

/// The canonical form of `path`, or of its parent joined with its name when it does not exist.
pub(crate) fn canonical(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    Some(parent.canonicalize().ok()?.join(path.file_name()?))
}

/// [`read_folder`], refusing any source file that lies inside `forbidden` (the `--out` folder
/// that writing will replace), whichever links lead there.
fn read_folder_outside(
    src: &Path,
    forbidden: Option<(&Path, &Path)>,
    log: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    let mat = MatGeometry::paper();
    let mut warnings = Vec::new();
    if !src.is_dir() {
        return Err(ImportError::Folder {
            path: src.to_path_buf(),
            msg: "is not a folder".into(),
        });
    }
    let subjects = subject_folders(src, &mut warnings)?;
    if subjects.is_empty() {
        return Err(ImportError::Folder {
            path: src.to_path_buf(),
            msg:
                "holds no subject_<S> folders (expected <folder>/subject_<S>/p_files/trainval_*.p)"
                    .into(),
        });
    }
    let mut participants = Vec::new();
    let mut infos = Vec::new();
    let mut files = Vec::new();
    for (id, dir) in subjects {
        let pdir = dir.join("p_files");
        let mut names: Vec<String> = match std::fs::read_dir(&pdir) {
            Ok(rd) => rd
                .filter_map(|e| e.ok())
                // Every `trainval_*.p` entry is read, so that one that is not a regular file
                // (a folder, a FIFO) is refused by name rather than silently left out.
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with("trainval_") && n.ends_with(".p"))
                .collect(),
            Err(_) => Vec::new(),
        };
        if names.is_empty() {
            warnings.push(format!(
                "{}: no p_files/trainval_*.p files, participant {id} skipped",
                dir.display()
            ));
            continue;
        }
        // Main-set files first (by name), then the leg-in-air and leg-on-mat test sets.
        let rank = |n: &str| match parse_file_name(n) {
            Ok(FileKind::Images(Some(s)))
                if !s.is_empty() && s.iter().all(|g| g.subset != Subset::Main) =>
            {
                s[0].subset as u8
            }
            _ => 0,
        };
        names.sort_by(|a, b| (rank(a), a).cmp(&(rank(b), b)));
        let mut parts: Vec<FileFrames> = Vec::new();
        let mut first = 0usize;
        for name in names {
            let path = pdir.join(&name);
            let rel = path
                .strip_prefix(src)
                .unwrap_or(&path)
                .to_string_lossy()
                .to_string();
            if let Some((out, out_canon)) = forbidden {
                if canonical(&path).is_some_and(|p| p.starts_with(out_canon)) {
                    return Err(ImportError::SourceInsideOut {
                        src: path.clone(),
                        out: out.to_path_buf(),
                    });
                }
            }
            let kind = parse_file_name(&name).map_err(|msg| content(&path, msg))?;
            let bytes = read_limited(&path)?;
            let sha256 = sha256_hex(&bytes);
            let nbytes = bytes.len() as u64;
            if kind == FileKind::HogFeatures {
                log(&format!("{rel}: baseline HOG features, skipped"));
                files.push(SourceFile {
                    participant: id,
                    path: rel,
                    sha256,
                    bytes: nbytes,
                    frames: 0,
                    first_frame: first,
                    subset: "skipped (HOG features)".into(),
                    layout: String::new(),
                });
                continue;
            }
            let top = pickle::from_slice(&bytes).map_err(|source| ImportError::Pickle {
                path: path.clone(),
                error: Box::new(source),
            })?;
            drop(bytes);
            let (ff, w) = convert_file(&path, &top, &kind, &mat)?;
            drop(top);
            warnings.extend(w);
            let subsets: std::collections::BTreeSet<u8> = ff.subset.iter().copied().collect();
            let subset = subsets
                .iter()
                .map(|&s| Subset::from_code(s).map_or("?", |s| s.name()))
                .collect::<Vec<_>>()
                .join("+");
            log(&format!(
                "{rel}: {} frames ({subset}; posture and motion from the {})",
                ff.n,
                if ff.layout == "file name" {
                    "file name"
                } else {
                    "bed angle"
                }
            ));
            files.push(SourceFile {
                participant: id,
                path: rel,
                sha256,
                bytes: nbytes,
                frames: ff.n,
                first_frame: first,
                subset,
                layout: ff.layout.clone(),
            });
            first += ff.n;
            parts.push(ff);
        }
        if parts.is_empty() {
            warnings.push(format!(
                "{}: only baseline HOG files, participant {id} skipped",
                dir.display()
            ));
            continue;
        }
        let n: usize = parts.iter().map(|p| p.n).sum();
        let cat = |f: &dyn Fn(&FileFrames) -> &Vec<f32>| {
            parts
                .iter()
                .flat_map(|p| f(p).iter().copied())
                .collect::<Vec<f32>>()
        };
        let catu = |f: &dyn Fn(&FileFrames) -> &Vec<u8>| {
            parts
                .iter()
                .flat_map(|p| f(p).iter().copied())
                .collect::<Vec<u8>>()
        };
        let shape_err = |e: ndarray::ShapeError| ImportError::Folder {
            path: dir.clone(),
            msg: format!("internal shape error: {e}"),
        };
        let pd = ParticipantData {
            id,
            pressure: Array3::from_shape_vec((n, mat.rows, mat.cols), cat(&|p| &p.pressure))
                .map_err(shape_err)?,
            markers: Array3::from_shape_vec((n, N_MARKERS, 3), cat(&|p| &p.markers_m))
                .map_err(shape_err)?,
            bed_angle_deg: Array1::from(cat(&|p| &p.bed_angle_deg)),
            posture: Array1::from(catu(&|p| &p.posture)),
            motion: Array1::from(catu(&|p| &p.motion)),
            subset: Array1::from(catu(&|p| &p.subset)),
            joints_true: None,
            contact: None,
        };
        let role = paper_role(id).unwrap_or_else(|| {
            warnings.push(format!("{}: participant {id} has no role in the paper (2–8 design, 9–18 cross-validation); imported as cv", dir.display()));
            Role::Cv
        });
        let height_m = match id {
            1..=18 => PSEUDOHEIGHT_M[id as usize - 1],
            _ => {
                let mean = PSEUDOHEIGHT_M.iter().sum::<f64>() / PSEUDOHEIGHT_M.len() as f64;
                warnings.push(format!("{}: participant {id} has no pseudoheight in §5.5; height_m set to their mean {mean:.4}", dir.display()));
                mean
            }
        };
        infos.push(ParticipantInfo {
            id,
            role,
            sex: "?".into(),
            height_m,
            weight_kg: WEIGHT_PLACEHOLDER_KG,
            frames: n,
            sha256: String::new(),
        });
        participants.push(pd);
    }
    if participants.is_empty() {
        return Err(ImportError::Folder {
            path: src.to_path_buf(),
            msg: "no participant has trainval_*.p image files".into(),
        });
    }
    let manifest = build_manifest(src, infos, &files, &warnings);
    Ok(Imported {
        manifest,
        participants,
        files,
        warnings,
    })
}

fn build_manifest(
    src: &Path,
    participants: Vec<ParticipantInfo>,
    files: &[SourceFile],
    warnings: &[String],
) -> Manifest {
    use toml::Value as T;
    let mut params = toml::Table::new();
    let s = |x: &str| T::String(x.to_string());
    params.insert(
        "importer".into(),
        s(&format!(
            "bedpose import-original {}",
            env!("CARGO_PKG_VERSION")
        )),
    );
    params.insert(
        "layout".into(),
        s("<folder>/subject_<S>/p_files/trainval_*.p (docs/original-code.md §1.2)"),
    );
    params.insert("height_m_source".into(), s("participant pseudoheights of docs/original-code.md §5.5 (create_dataset.py), not measured heights"));
    params.insert("weights_unknown".into(), T::Boolean(true));
    params.insert(
        "weight_kg_placeholder".into(),
        T::Float(WEIGHT_PLACEHOLDER_KG),
    );
    params.insert("sex_unknown".into(), T::Boolean(true));
    params.insert(
        "frame_order".into(),
        s("per movement token of the file name: `count` right-side frames, then `count` left-side frames; test sets (<n>rllsnow, <n>rllair): first half right, second half left"),
    );
    params.insert("pressure_crop".into(), s("padded 84×47 images cropped to rows 10–73, columns 10–36; values checked in [0, 100], none clipped"));
    let rows: Vec<T> = files
        .iter()
        .map(|f| {
            let mut t = toml::Table::new();
            t.insert("participant".into(), T::Integer(f.participant as i64));
            t.insert("path".into(), s(&f.path));
            t.insert("sha256".into(), s(&f.sha256));
            t.insert("bytes".into(), T::Integer(f.bytes as i64));
            t.insert("frames".into(), T::Integer(f.frames as i64));
            t.insert("first_frame".into(), T::Integer(f.first_frame as i64));
            t.insert("subset".into(), s(&f.subset));
            t.insert("layout".into(), s(&f.layout));
            T::Table(t)
        })
        .collect();
    params.insert("files".into(), T::Array(rows));
    params.insert(
        "warnings".into(),
        T::Array(warnings.iter().map(|w| s(w)).collect()),
    );
    Manifest {
        format_version: super::manifest::FORMAT_VERSION,
        generator: format!("bedpose import-original {}", env!("CARGO_PKG_VERSION")),
        source: src.display().to_string(),
        seed: None,
        mat: MatGeometry::paper(),
        motions: motion_table(),
        participants,
        params,
    }
}

/// Read `src` completely, then write the dataset to `out`. Returns what was written.
pub fn import(
    src: &Path,
    out: &Path,
    force: bool,
    log: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    import_with_stages(src, out, force, log, &mut |_| {})
}

/// The points of [`import_with_stages`] at which `stage` is called, in order:
/// every source file read and checked (nothing written yet), the new dataset complete in its
/// staging folder, the new dataset at `--out` (the old one, if any, not yet removed).
pub const STAGES: [&str; 3] = ["read", "written", "swapped"];

/// The staging folder of a run with process id `pid` for the dataset `out`: a hidden sibling,
/// so that it lies on the same file system (renames) and a kill leaves nothing else behind.
fn staging_dir(out: &Path, pid: u32) -> Option<PathBuf> {
    let name = out.file_name()?.to_string_lossy().to_string();
    Some(out.with_file_name(format!(".{name}.import-{pid}")))
}

/// Remove the staging folders that killed runs left beside `out` in `parent` (their process
/// is gone). A run killed between the two renames of the fallback left `--out` missing and the
/// old dataset in its staging folder: that dataset is put back first.
fn remove_stale_staging(out: &Path, parent: &Path) {
    let Some(name) = out.file_name() else {
        return;
    };
    let prefix = format!(".{}.import-", name.to_string_lossy());
    let Ok(rd) = std::fs::read_dir(parent) else {
        return;
    };
    for e in rd.flatten() {
        let file_name = e.file_name().to_string_lossy().to_string();
        let Some(pid) = file_name
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        if pid as u32 != std::process::id() && !process_alive(pid) {
            let old = e.path().join("old");
            if !out.exists() && old.join("manifest.toml").is_file() {
                let _ = std::fs::rename(&old, out);
            }
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

fn process_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists; nothing is sent.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// Swap two directory entries atomically (Linux `renameat2(RENAME_EXCHANGE)`). `Ok(false)` when
/// the platform or file system cannot, so that the caller falls back to two renames.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<bool> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))
    };
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both arguments are NUL-terminated paths that outlive the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EINVAL | libc::ENOSYS | libc::EOPNOTSUPP) => Ok(false),
        _ => Err(e),
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<bool> {
    Ok(false)
}

/// [`import`], calling `stage` at each point of [`STAGES`] (the binary uses it as a test hook).
///
/// `--out` is replaced by renames only: the dataset is written by [`Dataset::write`] into
/// `<parent>/.<name>.import-<pid>/new`, then exchanged with `--out` in one atomic
/// `renameat2(RENAME_EXCHANGE)` (Linux), and the old dataset removed with the staging folder.
/// A kill at any point leaves `--out` as it was or complete with the new dataset, and at most a
/// staging folder, which the next import beside the same `--out` removes. Where the exchange is
/// not available, the old dataset is first renamed into the staging folder, then the new one to
/// `--out`: a kill between those two renames leaves `--out` missing and the old dataset in
/// `<parent>/.<name>.import-<pid>/old`.
///
/// The source is never deleted: a source folder inside `--out` is refused before anything is
/// read, a source file that links into `--out` before it is read.
pub fn import_with_stages(
    src: &Path,
    out: &Path,
    force: bool,
    log: &mut dyn FnMut(&str),
    stage: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    import_staged(src, out, force, stage, |forbidden| {
        read_folder_outside(src, forbidden, log)
    })
}

/// What an importer read and checked, ready to be written: the manifest and the participants.
pub(crate) trait Staged {
    fn dataset(&mut self) -> (&mut Manifest, &[ParticipantData]);
}

impl Staged for Imported {
    fn dataset(&mut self) -> (&mut Manifest, &[ParticipantData]) {
        (&mut self.manifest, &self.participants)
    }
}

/// The write half of [`import_with_stages`], shared by the importers: check `--out`, call
/// `read` (with `--out` and its canonical form, which no source file may lie in), then write the
/// dataset by staging and swap as documented there, calling `stage` at each of [`STAGES`].
pub(crate) fn import_staged<T: Staged>(
    src: &Path,
    out: &Path,
    force: bool,
    stage: &mut dyn FnMut(&str),
    read: impl FnOnce(Option<(&Path, &Path)>) -> Result<T, ImportError>,
) -> Result<T, ImportError> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    // First, so that a dataset an interrupted run left aside is back before --out is judged.
    remove_stale_staging(out, parent);
    // `None` when --out's parent does not exist yet: then nothing can lie inside it.
    let out_canon = canonical(out);
    if let (Some(oc), Ok(sc)) = (&out_canon, src.canonicalize()) {
        if sc.starts_with(oc) {
            return Err(ImportError::SourceInsideOut {
                src: src.to_path_buf(),
                out: out.to_path_buf(),
            });
        }
    }
    // Fail before reading hundreds of megabytes if the output cannot be written anyway.
    if out.join("manifest.toml").exists() && !force {
        return Err(DataError::Exists {
            path: out.to_path_buf(),
        }
        .into());
    }
    if out.exists() && !out.is_dir() {
        return Err(ImportError::Folder {
            path: out.to_path_buf(),
            msg: "exists and is not a folder: not overwritten".into(),
        });
    }
    if !out.join("manifest.toml").exists()
        && out
            .read_dir()
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        return Err(ImportError::Folder {
            path: out.to_path_buf(),
            msg: "exists, is not empty and is not a dataset: not overwritten".into(),
        });
    }
    let forbidden = out_canon.as_deref().map(|c| (out, c));
    let mut imp = read(forbidden)?;
    stage("read");
    std::fs::create_dir_all(parent).map_err(|source| DataError::Write {
        path: parent.to_path_buf(),
        source,
    })?;
    let staging = staging_dir(out, std::process::id()).ok_or_else(|| ImportError::Folder {
        path: out.to_path_buf(),
        msg: "--out must end in a folder name".into(),
    })?;
    let wr = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ImportError::Write(DataError::Write { path, source })
    };
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(wr(&staging))?;
    }
    std::fs::create_dir(&staging).map_err(wr(&staging))?;
    let result = (|| {
        let new = staging.join("new");
        let (manifest, participants) = imp.dataset();
        *manifest = Dataset::write(&new, manifest, participants, false)?;
        stage("written");
        let replaced = out.exists();
        if replaced && !exchange(&new, out).map_err(wr(out))? {
            // No atomic exchange here: old aside, new in place (a short window without --out).
            std::fs::rename(out, staging.join("old")).map_err(wr(out))?;
            std::fs::rename(&new, out).map_err(wr(out))?;
        } else if !replaced {
            std::fs::rename(&new, out).map_err(wr(out))?;
        }
        stage("swapped");
        Ok(())
    })();
    // The staging folder now holds the old dataset, or a partial new one after a failure.
    let _ = std::fs::remove_dir_all(&staging);
    result.map(|()| imp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_of_the_paper() {
        let FileKind::Images(Some(s)) =
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_150rll_sit175rlh_sit120rll.p")
                .unwrap()
        else {
            panic!()
        };
        let total: usize = s.iter().map(|g| g.right + g.left).sum();
        assert_eq!(total, 1670);
        let supine: usize = s
            .iter()
            .filter(|g| g.posture == Posture::Supine)
            .map(|g| g.right + g.left)
            .sum();
        assert_eq!(supine, 1080);
        assert_eq!(s[4].movement, Movement::SeatedArm);
        let FileKind::Images(Some(s)) =
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_175rllair.p").unwrap()
        else {
            panic!()
        };
        assert_eq!(s.iter().map(|g| g.right + g.left).sum::<usize>(), 1130);
        assert!(s.iter().all(|g| g.subset == Subset::Main));
        assert_eq!(s[3].movement, Movement::LegAir);
        let FileKind::Images(Some(s)) = parse_file_name("trainval_sit175rlh_sit120rll.p").unwrap()
        else {
            panic!()
        };
        assert_eq!(s.iter().map(|g| g.right + g.left).sum::<usize>(), 590);
        assert!(s.iter().all(|g| g.posture == Posture::Seated));
        let FileKind::Images(Some(s)) = parse_file_name("trainval_50rllsnow.p").unwrap() else {
            panic!()
        };
        assert_eq!(
            (s[0].right, s[0].left, s[0].subset),
            (25, 25, Subset::LegMat)
        );
        let FileKind::Images(Some(s)) = parse_file_name("trainval_50rllair.p").unwrap() else {
            panic!()
        };
        assert_eq!(
            (s[0].right, s[0].left, s[0].subset),
            (25, 25, Subset::LegAir)
        );
        assert_eq!(
            parse_file_name("trainval_200rlh1_115rlh2_75rlh3_150rll_HOGshift.p").unwrap(),
            FileKind::HogFeatures
        );
        assert_eq!(
            parse_file_name("trainval_head100.p").unwrap(),
            FileKind::Images(None)
        );
        assert_eq!(
            parse_file_name("trainval_100head.p").unwrap(),
            FileKind::Images(None)
        );
        // Counts near 2^63 (or beyond usize) are refused, never wrapped.
        let e = parse_file_name("trainval_9223372036854775807rlh1_3rlh3.p").unwrap_err();
        assert!(
            e.contains("9223372036854775807") && e.contains("MAX_NAME_FRAME_COUNT"),
            "{e}"
        );
        assert!(parse_file_name("trainval_99999999999999999999999rll.p").is_err());
        assert!(parse_file_name(&format!("trainval_{MAX_NAME_FRAME_COUNT}rll.p")).is_ok());
    }

    #[test]
    fn motion_table_ids_are_unique_and_named() {
        let t = motion_table();
        let ids: std::collections::BTreeSet<u8> = t.iter().map(|m| m.id).collect();
        assert_eq!(ids.len(), t.len());
        assert!(t.iter().any(
            |m| m.id == motion_id(Movement::SeatedLeg, true) && m.name == "seated_knee_raise_l"
        ));
        assert!(t.iter().any(|m| m.id == MOTION_UNKNOWN));
    }

    fn frame_dict(n: usize, img_len: usize, value: f64) -> Value {
        let img = Value::List(
            (0..img_len)
                .map(|j| {
                    let (r, c) = (j / PADDED_COLS, j % PADDED_COLS);
                    let inside = (PAD..PAD + 64).contains(&r) && (PAD..PAD + 27).contains(&c);
                    Value::Float(if inside { value } else { 0.0 })
                })
                .collect(),
        );
        let mk = Value::List((0..30).map(|k| Value::Float(0.01 * k as f64)).collect());
        Value::Dict(vec![
            (Value::Bytes(b"images".to_vec()), Value::List(vec![img; n])),
            (
                Value::Bytes(b"markers_xyz_m".to_vec()),
                Value::List(vec![mk; n]),
            ),
            (
                Value::Bytes(b"bed_angle_deg".to_vec()),
                Value::List(
                    (0..n)
                        .map(|i| Value::Float(if i == 0 { 0.0 } else { 45.0 }))
                        .collect(),
                ),
            ),
        ])
    }

    #[test]
    fn convert_crops_and_assigns_segments() {
        let mat = MatGeometry::paper();
        let p = Path::new("x/trainval_1rlh1.p");
        let kind = parse_file_name("trainval_1rlh1.p").unwrap();
        let (ff, w) = convert_file(p, &frame_dict(2, 3948, 7.0), &kind, &mat).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(ff.pressure.len(), 2 * 64 * 27);
        assert!(ff.pressure.iter().all(|&v| v == 7.0));
        assert_eq!(
            ff.motion,
            vec![
                motion_id(Movement::ArmSweep, false),
                motion_id(Movement::ArmSweep, true)
            ]
        );
        assert_eq!(ff.posture, vec![0, 0]);
        // Counts that do not add up: bed-angle fallback, with a warning.
        let (ff, w) = convert_file(p, &frame_dict(3, 3948, 7.0), &kind, &mat).unwrap();
        assert_eq!(ff.posture, vec![0, 1, 1]);
        assert_eq!(ff.motion, vec![MOTION_UNKNOWN; 3]);
        assert!(w[0].contains("add up to 2, but it holds 3"), "{w:?}");
    }

    #[test]
    fn convert_refuses_bad_content() {
        let mat = MatGeometry::paper();
        let p = Path::new("dir/trainval_1rlh1.p");
        let kind = parse_file_name("trainval_1rlh1.p").unwrap();
        let e = convert_file(p, &frame_dict(2, 3900, 7.0), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("dir/trainval_1rlh1.p")
                && e.contains("frame 0")
                && e.contains("3900 values"),
            "{e}"
        );
        let e = convert_file(p, &frame_dict(2, 3948, 100.5), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(e.contains("100.5") && e.contains("outside [0, 100]"), "{e}");
        let mut d = frame_dict(2, 3948, 1.0);
        if let Value::Dict(items) = &mut d {
            items[2].0 = Value::Str("bed_angle".into());
        }
        let e = convert_file(p, &d, &kind, &mat).unwrap_err().to_string();
        assert!(
            e.contains("missing key `bed_angle_deg`") && e.contains("`bed_angle`"),
            "{e}"
        );
        let e = convert_file(p, &Value::List(vec![]), &kind, &mat)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected a dict"), "{e}");
    }
}
