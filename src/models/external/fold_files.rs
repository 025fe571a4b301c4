//! The files an outside program gets for one fold (docs/external.md "The fold folder"):
//! `train.npz` (pressure, bed angle, markers, ids, posture) and `test.npz` (the same without the
//! markers), uncompressed NPZ that `numpy.load` reads, and `joints.txt` (the marker order).

use crate::data::{Frames, MARKER_NAMES};
use ndarray_npy::NpzWriter;
use std::path::Path;

/// Write `train.npz`, `test.npz` and `joints.txt` into `dir`.
pub fn write_fold(dir: &Path, train: &Frames, test: &Frames) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    write_frames(&dir.join("train.npz"), train, true)?;
    write_frames(&dir.join("test.npz"), test, false)?;
    let joints = dir.join("joints.txt");
    std::fs::write(&joints, MARKER_NAMES.join("\n") + "\n")
        .map_err(|e| format!("{}: {e}", joints.display()))
}

/// One NPZ: `pressure` (N×rows×cols f32, sensor units), `bed_angle_deg` (N f32), `participant`
/// and `frame` (N u32: the ids a predictions file names), `posture` (N u8: 0 supine, 1 seated),
/// and for training `markers_m` (N×10×3 f32, metres, mat frame).
fn write_frames(path: &Path, f: &Frames, with_markers: bool) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::create(path).map_err(|e| err(&e))?;
    let mut w = NpzWriter::new(std::io::BufWriter::new(file));
    w.add_array("pressure", &f.pressure).map_err(|e| err(&e))?;
    w.add_array("bed_angle_deg", &f.bed_angle_deg)
        .map_err(|e| err(&e))?;
    w.add_array("participant", &f.participant)
        .map_err(|e| err(&e))?;
    w.add_array("frame", &f.frame_index).map_err(|e| err(&e))?;
    w.add_array("posture", &f.posture).map_err(|e| err(&e))?;
    if with_markers {
        w.add_array("markers_m", &f.markers_m)
            .map_err(|e| err(&e))?;
    }
    w.finish().map_err(|e| err(&e))?;
    Ok(())
}
