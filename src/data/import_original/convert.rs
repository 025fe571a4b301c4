//! The conversion of one unpickled file: its per-image lists checked, the images cropped, and
//! posture, motion and subset assigned to every frame.

use super::error::{content, ImportError};
use super::names::{motion_id, FileKind, MOTION_UNKNOWN};
use super::pickle::Value;
use super::{PAD, REQUIRED_KEYS, SEATED_ANGLE_DEG};
use crate::data::{MatGeometry, Posture, Subset, N_MARKERS};
use std::path::Path;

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
    let [images, markers, angles] = per_image_lists(path, top)?;
    let n = images.len();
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
        convert_frame(
            path,
            i,
            [&images[i], &markers[i], &angles[i]],
            mat,
            &mut out,
        )?;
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
    assign_layout(path, kind, &mut out, &mut warnings);
    Ok((out, warnings))
}

/// The lists of [`REQUIRED_KEYS`] of the file's dict, checked to hold the same number of
/// entries, at least one.
fn per_image_lists<'a>(path: &Path, top: &'a Value) -> Result<[&'a [Value]; 3], ImportError> {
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
    let mut lists: [&[Value]; 3] = [&[]; 3];
    for (slot, key) in lists.iter_mut().zip(REQUIRED_KEYS) {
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
        *slot = l.as_slice();
    }
    let n = lists[0].len();
    if n == 0 {
        return Err(content(path, "key `images` holds no images"));
    }
    for (key, l) in [("markers_xyz_m", lists[1]), ("bed_angle_deg", lists[2])] {
        if l.len() != n {
            return Err(content(
                path,
                format!("key `{key}` has {} entries but `images` has {n}", l.len()),
            ));
        }
    }
    Ok(lists)
}

/// Check frame `i` (its `images`, `markers_xyz_m` and `bed_angle_deg` entries) and append it to
/// `out`: the image cropped to the mat, the markers and the angle as they are.
fn convert_frame(
    path: &Path,
    i: usize,
    [image, markers, angle]: [&Value; 3],
    mat: &MatGeometry,
    out: &mut FileFrames,
) -> Result<(), ImportError> {
    let (pr, pc) = (mat.rows + 2 * PAD, mat.cols + 2 * PAD);
    let sat = mat.saturation as f64;
    let img =
        numbers(image).map_err(|m| content(path, format!("frame {i}: `images` entry {m}")))?;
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
    let m = numbers(markers)
        .map_err(|m| content(path, format!("frame {i}: `markers_xyz_m` entry {m}")))?;
    if m.len() != N_MARKERS * 3 {
        return Err(content(
            path,
            format!(
                "frame {i}: `markers_xyz_m` entry has {} values, expected {} (10 markers × xyz)",
                m.len(),
                N_MARKERS * 3
            ),
        ));
    }
    if let Some(v) = m.iter().find(|v| !v.is_finite() || v.abs() > 10.0) {
        return Err(content(
            path,
            format!("frame {i}: `markers_xyz_m` value {v} is not a position in metres"),
        ));
    }
    out.markers_m.extend(m.iter().map(|&v| v as f32));
    let a = match angle {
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
    Ok(())
}

/// Posture, motion and subset of every frame of `out`: from the file name's segments when their
/// counts add up to the frames, otherwise from the bed angle (with a warning).
fn assign_layout(path: &Path, kind: &FileKind, out: &mut FileFrames, warnings: &mut Vec<String>) {
    let n = out.n;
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
}
