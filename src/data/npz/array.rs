//! The arrays of a `p<ID>.npz` participant file: writing them (with `ndarray_npy`, whose bytes
//! the datasets' sha256 and the golden results depend on), and reading them back checked.

use super::npy::{self, NpyHeader};
use super::{first_problem, open_regular, zip, ParticipantData};
#[cfg(doc)]
use crate::data::MAX_ARRAY_BYTES;
use crate::data::{DataError, Manifest, MatGeometry, Posture, Subset, N_MARKERS};
use ndarray::ArrayD;
use ndarray_npy::NpzWriter;
use std::fs::File;
use std::path::Path;

/// Write one participant's arrays (deflate-compressed, fixed zip timestamps: same data, same bytes).
pub fn write_participant(path: &Path, p: &ParticipantData) -> Result<(), DataError> {
    let file = File::create(path).map_err(|source| DataError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let err = |array: &str, e: ndarray_npy::WriteNpzError| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg: e.to_string(),
    };
    let mut w = NpzWriter::new_compressed(std::io::BufWriter::new(file));
    w.add_array("pressure", &p.pressure)
        .map_err(|e| err("pressure", e))?;
    w.add_array("markers", &p.markers)
        .map_err(|e| err("markers", e))?;
    w.add_array("bed_angle_deg", &p.bed_angle_deg)
        .map_err(|e| err("bed_angle_deg", e))?;
    w.add_array("posture", &p.posture)
        .map_err(|e| err("posture", e))?;
    w.add_array("motion", &p.motion)
        .map_err(|e| err("motion", e))?;
    w.add_array("subset", &p.subset)
        .map_err(|e| err("subset", e))?;
    if let Some(j) = &p.joints_true {
        w.add_array("joints_true", j)
            .map_err(|e| err("joints_true", e))?;
    }
    if let Some(c) = &p.contact {
        w.add_array("contact", c).map_err(|e| err("contact", e))?;
    }
    // Only where the labels are measured: earlier files keep their bytes.
    if let Some(m) = &p.markers_exact {
        w.add_array("markers_exact", m)
            .map_err(|e| err("markers_exact", e))?;
    }
    if let Some(f) = &p.label_fault {
        w.add_array("label_fault", f)
            .map_err(|e| err("label_fault", e))?;
    }
    w.finish().map_err(|e| err("(zip)", e))?;
    Ok(())
}

/// Read and check one participant file against the manifest's mat, frame count and motions
/// (its sha256 is checked by [`Dataset::load`], not here).
pub fn read_participant(
    path: &Path,
    id: u32,
    mat: &MatGeometry,
    manifest: &Manifest,
) -> Result<ParticipantData, DataError> {
    let (file, _) = open_regular(path)?;
    let mut problems = Vec::new();
    match read_checked(path, file, id, mat, manifest, false, &mut problems) {
        Some(p) if problems.is_empty() => Ok(p),
        _ => Err(first_problem(problems, path)),
    }
}

/// The arrays of the format; any other member is refused.
pub(super) const KNOWN_ARRAYS: [&str; 10] = [
    "pressure",
    "markers",
    "bed_angle_deg",
    "posture",
    "motion",
    "subset",
    "joints_true",
    "contact",
    "markers_exact",
    "label_fault",
];

/// One axis of an expected shape.
#[derive(Clone, Copy)]
pub(super) enum Dim {
    /// The participant's frame count, from the manifest.
    Frames,
    Fixed(usize),
    /// Any length (the joints of `joints_true`, the segments of `contact`); bounded by
    /// [`MAX_ARRAY_BYTES`] and the member's declared size.
    Free,
}

/// Check a declared `shape` (`text` as printed) against `dims`, `n` being the frame count.
fn check_dims(dims: &[Dim], n: usize, shape: &[u64], text: &str) -> Result<(), String> {
    let expected: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Frames => n.to_string(),
            Dim::Fixed(k) => k.to_string(),
            Dim::Free => "*".into(),
        })
        .collect();
    for (i, (d, &got)) in dims.iter().zip(shape).enumerate() {
        let want = match d {
            Dim::Frames => n as u64,
            Dim::Fixed(k) => *k as u64,
            Dim::Free => continue,
        };
        if got == want {
            continue;
        }
        return Err(if dims.len() == 1 {
            format!("length {got}, expected {n} (one per frame)")
        } else if i == 0 {
            format!(
                "shape {text}: {got} frames, but the manifest says {n} (expected {})",
                expected.join("×")
            )
        } else {
            format!("shape {text}, expected {}", expected.join("×"))
        });
    }
    Ok(())
}

/// Read and check one participant file. Every problem goes to `problems`; with `all` false the
/// reading stops at the first. Returns the data when every required array could be read.
pub(super) fn read_checked(
    path: &Path,
    file: File,
    id: u32,
    mat: &MatGeometry,
    manifest: &Manifest,
    all: bool,
    problems: &mut Vec<DataError>,
) -> Option<ParticipantData> {
    let bad = |array: &str, msg: String| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg,
    };
    let Some(n) = manifest.participant(id).map(|i| i.frames) else {
        problems.push(DataError::NoManifestRow { id });
        return None;
    };
    let mut npz = match zip::Npz::open(file) {
        Ok(z) => z,
        Err(msg) => {
            problems.push(bad("(zip)", format!("not a readable npz file: {msg}")));
            return None;
        }
    };
    for m in &npz.members {
        if !KNOWN_ARRAYS.contains(&m.array.as_str()) {
            problems.push(bad(
                &m.array,
                "unexpected array (not in the dataset format)".into(),
            ));
            if !all {
                return None;
            }
        }
    }
    let mut failed = false;
    macro_rules! get {
        ($name:literal, $t:ty, $dims:expr, $required:expr) => {{
            let dims = $dims;
            let check = |h: &NpyHeader, text: &str| check_dims(&dims, n, &h.shape, text);
            let r: Result<Option<ArrayD<$t>>, String> =
                npy::read_array(&mut npz, $name, dims.len(), &check);
            match r {
                Ok(Some(a)) => Some(a),
                Ok(None) => {
                    if $required {
                        problems.push(bad($name, "missing".into()));
                        failed = true;
                        if !all {
                            return None;
                        }
                    }
                    None
                }
                Err(msg) => {
                    problems.push(bad($name, msg));
                    failed = true;
                    if !all {
                        return None;
                    }
                    None
                }
            }
        }};
    }
    use Dim::{Fixed, Frames, Free};
    let pressure = get!(
        "pressure",
        f32,
        [Frames, Fixed(mat.rows), Fixed(mat.cols)],
        true
    );
    let markers = get!("markers", f32, [Frames, Fixed(N_MARKERS), Fixed(3)], true);
    let bed_angle_deg = get!("bed_angle_deg", f32, [Frames], true);
    let posture = get!("posture", u8, [Frames], true);
    let motion = get!("motion", u8, [Frames], true);
    let subset = get!("subset", u8, [Frames], true);
    let joints_true = get!("joints_true", f32, [Frames, Free, Fixed(3)], false);
    let contact = get!("contact", u8, [Frames, Free], false);
    let markers_exact = get!(
        "markers_exact",
        f32,
        [Frames, Fixed(N_MARKERS), Fixed(3)],
        false
    );
    let label_fault = get!("label_fault", u8, [Frames, Fixed(N_MARKERS)], false);
    // Ranges (shapes are exact by now).
    for (array, msg) in label_record_problems(&markers_exact, &label_fault)
        .into_iter()
        .chain(range_problems(
            mat,
            manifest,
            [&pressure, &markers, &joints_true, &bed_angle_deg],
            [&posture, &subset, &motion],
        ))
    {
        problems.push(bad(array, msg));
        failed = true;
    }
    if failed {
        return None;
    }
    let (
        Some(pressure),
        Some(markers),
        Some(bed_angle_deg),
        Some(posture),
        Some(motion),
        Some(subset),
    ) = (pressure, markers, bed_angle_deg, posture, motion, subset)
    else {
        return None; // each missing array was reported
    };
    let mut fix_problem = None;
    let data = assemble(
        id,
        [pressure, markers, bed_angle_deg],
        [posture, motion, subset],
        [joints_true, markers_exact],
        [contact, label_fault],
        &mut |array: &'static str, e: ndarray::ShapeError| {
            fix_problem = Some(bad(array, format!("wrong rank: {e}")))
        },
    );
    problems.extend(fix_problem);
    data
}

/// The third version's record of the labels: exact markers that are positions in metres, fault
/// codes 0–2; as (array, message).
fn label_record_problems(
    markers_exact: &Option<ArrayD<f32>>,
    label_fault: &Option<ArrayD<u8>>,
) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    if let Some(v) = markers_exact
        .iter()
        .flatten()
        .find(|v| !v.is_finite() || v.abs() > 10.0)
    {
        out.push((
            "markers_exact",
            format!("value {v} is not a plausible position in metres"),
        ));
    }
    if let Some(v) = label_fault.iter().flatten().find(|v| **v > 2) {
        out.push((
            "label_fault",
            format!("code {v} is not 0 (none), 1 (swapped) or 2 (held)"),
        ));
    }
    out
}

/// The checked arrays at their fixed ranks: pressure, markers and bed angle; posture, motion
/// and subset; the optional joints_true and markers_exact; contact and label_fault. The first
/// array of the wrong rank goes to `wrong_rank` and gives None.
fn assemble(
    id: u32,
    [pressure, markers, bed_angle_deg]: [ArrayD<f32>; 3],
    [posture, motion, subset]: [ArrayD<u8>; 3],
    [joints_true, markers_exact]: [Option<ArrayD<f32>>; 2],
    [contact, label_fault]: [Option<ArrayD<u8>>; 2],
    wrong_rank: &mut dyn FnMut(&'static str, ndarray::ShapeError),
) -> Option<ParticipantData> {
    fn fix<T, D: ndarray::Dimension>(
        name: &'static str,
        a: ArrayD<T>,
        wrong_rank: &mut dyn FnMut(&'static str, ndarray::ShapeError),
    ) -> Option<ndarray::Array<T, D>> {
        a.into_dimensionality()
            .map_err(|e| wrong_rank(name, e))
            .ok()
    }
    fn fix_opt<T, D: ndarray::Dimension>(
        name: &'static str,
        a: Option<ArrayD<T>>,
        wrong_rank: &mut dyn FnMut(&'static str, ndarray::ShapeError),
    ) -> Option<Option<ndarray::Array<T, D>>> {
        match a {
            Some(a) => fix(name, a, wrong_rank).map(Some),
            None => Some(None),
        }
    }
    Some(ParticipantData {
        id,
        pressure: fix("pressure", pressure, wrong_rank)?,
        markers: fix("markers", markers, wrong_rank)?,
        bed_angle_deg: fix("bed_angle_deg", bed_angle_deg, wrong_rank)?,
        posture: fix("posture", posture, wrong_rank)?,
        motion: fix("motion", motion, wrong_rank)?,
        subset: fix("subset", subset, wrong_rank)?,
        joints_true: fix_opt("joints_true", joints_true, wrong_rank)?,
        contact: fix_opt("contact", contact, wrong_rank)?,
        markers_exact: fix_opt("markers_exact", markers_exact, wrong_rank)?,
        label_fault: fix_opt("label_fault", label_fault, wrong_rank)?,
    })
}

/// The range problems of the arrays read (in this order: pressure, markers, joints_true,
/// bed_angle_deg; posture, subset, motion), as (array, message).
fn range_problems(
    mat: &MatGeometry,
    manifest: &Manifest,
    floats: [&Option<ArrayD<f32>>; 4],
    codes: [&Option<ArrayD<u8>>; 3],
) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let mut range = |array: &'static str, msg: Option<String>| out.extend(msg.map(|m| (array, m)));
    let [pressure, markers, joints_true, bed_angle_deg] = floats;
    let [posture, subset, motion] = codes;
    if let Some(a) = pressure {
        range(
            "pressure",
            a.iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite() || **v < 0.0 || **v > mat.saturation)
                .map(|(i, v)| {
                    format!(
                        "value {v} at flat index {i} is outside [0, {}]",
                        mat.saturation
                    )
                }),
        );
    }
    if let Some(a) = markers {
        range(
            "markers",
            a.iter()
                .find(|v| !v.is_finite() || v.abs() > 10.0)
                .map(|v| format!("value {v} is not a plausible position in metres")),
        );
    }
    if let Some(a) = joints_true {
        range(
            "joints_true",
            a.iter()
                .find(|v| !v.is_finite() || v.abs() > 10.0)
                .map(|v| format!("value {v} is not a plausible position in metres")),
        );
    }
    if let Some(a) = bed_angle_deg {
        range(
            "bed_angle_deg",
            a.iter()
                .find(|v| !v.is_finite() || **v < -5.0 || **v > 90.0)
                .map(|v| format!("angle {v} is outside [-5, 90] degrees")),
        );
    }
    if let Some(a) = posture {
        range(
            "posture",
            a.iter()
                .find(|v| Posture::from_code(**v).is_none())
                .map(|v| format!("code {v} is not 0 (supine) or 1 (seated)")),
        );
    }
    if let Some(a) = subset {
        range(
            "subset",
            a.iter()
                .find(|v| Subset::from_code(**v).is_none())
                .map(|v| format!("code {v} is not 0, 1 or 2")),
        );
    }
    if let Some(a) = motion {
        range(
            "motion",
            a.iter()
                .find(|v| !manifest.motions.iter().any(|m| m.id == **v))
                .map(|v| format!("motion id {v} is not named in the manifest")),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::npz::test_util::{data, manifest};
    use ndarray::Array;

    fn expect_err(p: &ParticipantData, array: &str, what: &str) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        write_participant(&path, p).unwrap();
        let m = manifest(p.n_frames());
        let e = read_participant(&path, 9, &m.mat, &m).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("p9.npz") && text.contains(&format!("`{array}`")) && text.contains(what),
            "{text}"
        );
    }

    #[test]
    fn reader_names_the_file_and_array_that_is_wrong() {
        let mut p = data(3);
        p.pressure[[1, 2, 3]] = 150.0;
        expect_err(&p, "pressure", "outside");
        let mut p = data(3);
        p.pressure[[0, 0, 0]] = f32::NAN;
        expect_err(&p, "pressure", "outside");
        let mut p = data(3);
        p.pressure = Array::zeros((3, 64, 28));
        expect_err(&p, "pressure", "shape");
        let mut p = data(3);
        p.markers = Array::zeros((3, 9, 3));
        expect_err(&p, "markers", "shape");
        let mut p = data(3);
        p.posture[2] = 4;
        expect_err(&p, "posture", "code 4");
        let mut p = data(3);
        p.subset[0] = 9;
        expect_err(&p, "subset", "code 9");
        let mut p = data(3);
        p.motion[0] = 7;
        expect_err(&p, "motion", "not named");
        let mut p = data(3);
        p.bed_angle_deg = Array::zeros(2);
        expect_err(&p, "bed_angle_deg", "length 2");
        let mut p = data(3);
        p.bed_angle_deg[1] = 120.0;
        expect_err(&p, "bed_angle_deg", "outside");

        // A wrong dtype and a missing array.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        let p = data(2);
        {
            let mut w = NpzWriter::new(File::create(&path).unwrap());
            w.add_array("pressure", &p.pressure.mapv(|v| v as f64))
                .unwrap();
            w.add_array("markers", &p.markers).unwrap();
            w.finish().unwrap();
        }
        let m = manifest(2);
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("p9.npz") && e.contains("`pressure`") && e.contains("dtype"),
            "{e}"
        );
        {
            let mut w = NpzWriter::new(File::create(&path).unwrap());
            w.add_array("pressure", &p.pressure).unwrap();
            w.finish().unwrap();
        }
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`markers`") && e.contains("missing"), "{e}");
        std::fs::write(&path, b"garbage").unwrap();
        let e = read_participant(&path, 9, &m.mat, &m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("p9.npz") && e.contains("npz"), "{e}");
    }

    #[test]
    fn numpy_loads_what_we_write() {
        if !crate::core::reference::available("numpy_loads_what_we_write", &["numpy"]) {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p9.npz");
        write_participant(&path, &data(3)).unwrap();
        let script = format!(
            "import numpy as np\nz = np.load(r'{}')\nprint(sorted(z.files), z['pressure'].dtype, z['pressure'].shape, float(z['pressure'][2, 5, 7]), z['motion'].tolist(), z['contact'].dtype)",
            path.display()
        );
        let o = std::process::Command::new("python3")
            .args(["-c", &script])
            .env("OPENBLAS_CORETYPE", "Haswell")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).trim().to_string();
        let v = data(3).pressure[[2, 5, 7]];
        assert_eq!(
            text,
            format!("['bed_angle_deg', 'contact', 'joints_true', 'markers', 'motion', 'posture', 'pressure', 'subset'] float32 (3, 64, 27) {v:?} [0, 0, 3] uint8")
        );
    }

    #[test]
    fn reads_what_numpy_writes() {
        if !crate::core::reference::available("reads_what_numpy_writes", &["numpy"]) {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.npz"), dir.path().join("b.npz"));
        let script = format!(
            "import numpy as np\n\
             n = 3\n\
             f = (np.arange(n*64*27, dtype=np.float32) % 101).reshape(n, 64, 27)\n\
             m = np.asfortranarray(np.arange(n*10*3, dtype=np.float32).reshape(n, 10, 3) / 100)\n\
             kw = dict(pressure=f, markers=m, bed_angle_deg=np.zeros(n, np.float32), \
             posture=np.array([0, 1, 0], np.uint8), motion=np.array([0, 3, 3], np.uint8), \
             subset=np.zeros(n, np.uint8))\n\
             np.savez_compressed(r'{}', **kw)\n\
             np.savez(r'{}', **kw)\n",
            a.display(),
            b.display()
        );
        let o = std::process::Command::new("python3")
            .args(["-c", &script])
            .env("OPENBLAS_CORETYPE", "Haswell")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m = manifest(3);
        for path in [a, b] {
            let p = read_participant(&path, 9, &m.mat, &m).unwrap();
            assert_eq!(
                p.pressure[[2, 5, 7]],
                ((2 * 1728 + 5 * 27 + 7) % 101) as f32
            );
            assert_eq!(p.markers[[1, 2, 1]], (30 + 2 * 3 + 1) as f32 / 100.0);
            assert_eq!(p.motion.to_vec(), vec![0, 3, 3]);
            assert!(p.joints_true.is_none());
        }
    }
}
