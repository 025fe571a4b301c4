//! Reading and writing `p<ID>.npz` files, with every shape, dtype and range checked on load.

use super::manifest::{Manifest, FORMAT_VERSION};
use super::{DataError, MatGeometry, Posture, Subset, N_MARKERS};
use ndarray::{Array1, Array2, Array3};
use ndarray_npy::{NpzReader, NpzWriter};
use std::fs::File;
use std::path::{Path, PathBuf};

/// All frames of one participant (docs/data-format.md "Dataset format").
#[derive(Clone, Debug, PartialEq)]
pub struct ParticipantData {
    pub id: u32,
    /// N×rows×cols taxel values, sensor units.
    pub pressure: Array3<f32>,
    /// N×10×3 markers, metres, mat frame, paper order.
    pub markers: Array3<f32>,
    /// N head-rest angles (degrees).
    pub bed_angle_deg: Array1<f32>,
    /// N posture codes (`Posture`).
    pub posture: Array1<u8>,
    /// N motion ids (named in the manifest).
    pub motion: Array1<u8>,
    /// N subset codes (`Subset`).
    pub subset: Array1<u8>,
    /// Optional, simulator only: N×J×3 true joint centres (names in manifest params `joints_true_names`).
    pub joints_true: Option<Array3<f32>>,
    /// Optional, simulator only: N×S contact flags per body segment.
    pub contact: Option<Array2<u8>>,
}

impl ParticipantData {
    pub fn n_frames(&self) -> usize {
        self.pressure.shape()[0]
    }
    pub fn file_name(id: u32) -> String {
        format!("p{id}.npz")
    }
}

/// A loaded dataset: its manifest and its participants (sorted by id).
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub manifest: Manifest,
    pub participants: Vec<ParticipantData>,
}

impl Dataset {
    pub fn participant(&self, id: u32) -> Option<&ParticipantData> {
        self.participants.iter().find(|p| p.id == id)
    }

    /// Load and check a dataset folder.
    pub fn load(dir: &Path) -> Result<Self, DataError> {
        let manifest = Manifest::read(dir)?;
        let mut participants = Vec::with_capacity(manifest.participants.len());
        for info in &manifest.participants {
            let path = dir.join(ParticipantData::file_name(info.id));
            let p = read_participant(&path, info.id, &manifest.mat, &manifest)?;
            if p.n_frames() != info.frames {
                return Err(DataError::Array {
                    path,
                    array: "pressure".into(),
                    msg: format!(
                        "{} frames, but the manifest says {}",
                        p.n_frames(),
                        info.frames
                    ),
                });
            }
            participants.push(p);
        }
        participants.sort_by_key(|p| p.id);
        Ok(Self {
            root: dir.to_path_buf(),
            manifest,
            participants,
        })
    }

    /// Write a dataset folder atomically: everything goes to a temporary sibling folder that is
    /// renamed into place at the end, so an interrupted write leaves no half dataset.
    /// Fills in the per-file sha256 and frame counts of the manifest.
    pub fn write(
        dir: &Path,
        manifest: &Manifest,
        participants: &[ParticipantData],
        force: bool,
    ) -> Result<Manifest, DataError> {
        if dir.join("manifest.toml").exists() && !force {
            return Err(DataError::Exists {
                path: dir.to_path_buf(),
            });
        }
        if dir.exists()
            && !dir.join("manifest.toml").exists()
            && dir
                .read_dir()
                .map(|mut d| d.next().is_some())
                .unwrap_or(false)
        {
            return Err(DataError::NotEmpty {
                path: dir.to_path_buf(),
            });
        }
        let parent = dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|source| DataError::Write {
            path: parent.to_path_buf(),
            source,
        })?;
        let tmp = tempfile::Builder::new()
            .prefix(".bedpose-dataset-")
            .tempdir_in(parent)
            .map_err(|source| DataError::Write {
                path: parent.to_path_buf(),
                source,
            })?;
        let mut manifest = manifest.clone();
        manifest.format_version = FORMAT_VERSION;
        // Compress the participants' files in parallel (each file depends only on its data, and
        // the results are collected in order, so the bytes do not depend on the thread count).
        use rayon::prelude::*;
        let shas: Vec<Result<String, DataError>> = participants
            .par_iter()
            .map(|p| {
                let path = tmp.path().join(ParticipantData::file_name(p.id));
                write_participant(&path, p)?;
                let bytes = std::fs::read(&path).map_err(|source| DataError::Write {
                    path: path.clone(),
                    source,
                })?;
                use sha2::{Digest, Sha256};
                Ok(hex::encode(Sha256::digest(&bytes)))
            })
            .collect();
        for (p, sha) in participants.iter().zip(shas) {
            let sha = sha?;
            let info = manifest
                .participants
                .iter_mut()
                .find(|i| i.id == p.id)
                .ok_or(DataError::NoManifestRow { id: p.id })?;
            info.sha256 = sha;
            info.frames = p.n_frames();
        }
        manifest.validate().map_err(|e| DataError::Manifest {
            path: dir.join("manifest.toml"),
            msg: e.to_string(),
        })?;
        let text = toml::to_string(&manifest).map_err(|e| DataError::Encode {
            path: dir.join("manifest.toml"),
            msg: e.to_string(),
        })?;
        let mpath = tmp.path().join("manifest.toml");
        std::fs::write(&mpath, text).map_err(|source| DataError::Write {
            path: mpath,
            source,
        })?;
        let tmp_path = tmp.keep();
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|source| DataError::Write {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        std::fs::rename(&tmp_path, dir).map_err(|source| DataError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(manifest)
    }
}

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
    w.finish().map_err(|e| err("(zip)", e))?;
    Ok(())
}

/// Read and check one participant file against the manifest's mat and motions.
pub fn read_participant(
    path: &Path,
    id: u32,
    mat: &MatGeometry,
    manifest: &Manifest,
) -> Result<ParticipantData, DataError> {
    let file = File::open(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |array: &str, msg: String| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg,
    };
    let mut npz = NpzReader::new(std::io::BufReader::new(file))
        .map_err(|e| bad("(zip)", format!("not a readable npz file: {e}")))?;
    let names = npz.names().map_err(|e| bad("(zip)", e.to_string()))?;
    macro_rules! get {
        ($name:literal, $t:ty, $d:ty) => {{
            if !names.iter().any(|n| n == $name) {
                return Err(bad($name, "missing".into()));
            }
            npz.by_name::<ndarray::OwnedRepr<$t>, $d>($name)
                .map_err(|e| bad($name, format!("wrong dtype or rank, or truncated: {e}")))?
        }};
    }
    let pressure: Array3<f32> = get!("pressure", f32, ndarray::Ix3);
    let markers: Array3<f32> = get!("markers", f32, ndarray::Ix3);
    let bed_angle_deg: Array1<f32> = get!("bed_angle_deg", f32, ndarray::Ix1);
    let posture: Array1<u8> = get!("posture", u8, ndarray::Ix1);
    let motion: Array1<u8> = get!("motion", u8, ndarray::Ix1);
    let subset: Array1<u8> = get!("subset", u8, ndarray::Ix1);
    let joints_true: Option<Array3<f32>> = if names.iter().any(|n| n == "joints_true") {
        Some(get!("joints_true", f32, ndarray::Ix3))
    } else {
        None
    };
    let contact: Option<Array2<u8>> = if names.iter().any(|n| n == "contact") {
        Some(get!("contact", u8, ndarray::Ix2))
    } else {
        None
    };

    let n = pressure.shape()[0];
    if pressure.shape()[1..] != [mat.rows, mat.cols] {
        return Err(bad(
            "pressure",
            format!(
                "shape {:?}, expected N×{}×{}",
                pressure.shape(),
                mat.rows,
                mat.cols
            ),
        ));
    }
    if markers.shape() != [n, N_MARKERS, 3] {
        return Err(bad(
            "markers",
            format!(
                "shape {:?}, expected {}×{}×3",
                markers.shape(),
                n,
                N_MARKERS
            ),
        ));
    }
    for (name, len) in [
        ("bed_angle_deg", bed_angle_deg.len()),
        ("posture", posture.len()),
        ("motion", motion.len()),
        ("subset", subset.len()),
    ] {
        if len != n {
            return Err(bad(
                name,
                format!("length {len}, expected {n} (one per frame)"),
            ));
        }
    }
    if let Some(j) = &joints_true {
        if j.shape()[0] != n || j.shape()[2] != 3 {
            return Err(bad(
                "joints_true",
                format!("shape {:?}, expected {n}×J×3", j.shape()),
            ));
        }
    }
    if let Some(c) = &contact {
        if c.shape()[0] != n {
            return Err(bad(
                "contact",
                format!("shape {:?}, expected {n}×S", c.shape()),
            ));
        }
    }
    if let Some((i, v)) = pressure
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite() || **v < 0.0 || **v > mat.saturation)
    {
        return Err(bad(
            "pressure",
            format!(
                "value {v} at flat index {i} is outside [0, {}]",
                mat.saturation
            ),
        ));
    }
    if let Some(v) = markers.iter().find(|v| !v.is_finite() || v.abs() > 10.0) {
        return Err(bad(
            "markers",
            format!("value {v} is not a plausible position in metres"),
        ));
    }
    if let Some(v) = bed_angle_deg
        .iter()
        .find(|v| !v.is_finite() || **v < -5.0 || **v > 90.0)
    {
        return Err(bad(
            "bed_angle_deg",
            format!("angle {v} is outside [-5, 90] degrees"),
        ));
    }
    if let Some(v) = posture.iter().find(|v| Posture::from_code(**v).is_none()) {
        return Err(bad(
            "posture",
            format!("code {v} is not 0 (supine) or 1 (seated)"),
        ));
    }
    if let Some(v) = subset.iter().find(|v| Subset::from_code(**v).is_none()) {
        return Err(bad("subset", format!("code {v} is not 0, 1 or 2")));
    }
    if let Some(v) = motion
        .iter()
        .find(|v| !manifest.motions.iter().any(|m| m.id == **v))
    {
        return Err(bad(
            "motion",
            format!("motion id {v} is not named in the manifest"),
        ));
    }
    Ok(ParticipantData {
        id,
        pressure,
        markers,
        bed_angle_deg,
        posture,
        motion,
        subset,
        joints_true,
        contact,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{MotionInfo, ParticipantInfo, Role};
    use ndarray::Array;

    fn manifest(n_frames: usize) -> Manifest {
        Manifest {
            format_version: FORMAT_VERSION,
            generator: "test".into(),
            source: String::new(),
            seed: Some(1),
            mat: MatGeometry::paper(),
            motions: vec![
                MotionInfo {
                    id: 0,
                    name: "a".into(),
                },
                MotionInfo {
                    id: 3,
                    name: "b".into(),
                },
            ],
            participants: vec![ParticipantInfo {
                id: 9,
                role: Role::Cv,
                sex: "F".into(),
                height_m: 1.6,
                weight_kg: 55.0,
                frames: n_frames,
                sha256: String::new(),
            }],
            params: toml::Table::new(),
        }
    }

    fn data(n: usize) -> ParticipantData {
        ParticipantData {
            id: 9,
            pressure: Array::from_shape_fn((n, 64, 27), |(f, r, c)| {
                ((f * 7 + r * 3 + c) % 101) as f32
            }),
            markers: Array::from_shape_fn((n, 10, 3), |(f, m, k)| 0.1 * (f + m + k) as f32),
            bed_angle_deg: Array::from_shape_fn(n, |f| if f % 2 == 0 { 0.0 } else { 60.0 }),
            posture: Array::from_shape_fn(n, |f| (f % 2) as u8),
            motion: Array::from_shape_fn(n, |f| if f < 2 { 0 } else { 3 }),
            subset: Array::from_shape_fn(n, |f| (f % 3) as u8),
            joints_true: Some(Array::zeros((n, 5, 3))),
            contact: Some(Array::ones((n, 16))),
        }
    }

    #[test]
    fn dataset_round_trip_is_exact_and_atomic() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        let m = Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        assert_eq!(m.participants[0].sha256.len(), 64);
        let ds = Dataset::load(&out).unwrap();
        assert_eq!(ds.participants, vec![data(4)]);
        assert_eq!(ds.manifest, m);
        // Same data, same bytes.
        let a = std::fs::read(out.join("p9.npz")).unwrap();
        assert!(matches!(
            Dataset::write(&out, &manifest(4), &[data(4)], false),
            Err(DataError::Exists { .. })
        ));
        Dataset::write(&out, &manifest(4), &[data(4)], true).unwrap();
        assert_eq!(a, std::fs::read(out.join("p9.npz")).unwrap());
        // Nothing but the dataset is left in the parent.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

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
    fn frame_count_must_match_the_manifest() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        Dataset::write(&out, &manifest(4), &[data(4)], false).unwrap();
        let text = std::fs::read_to_string(out.join("manifest.toml"))
            .unwrap()
            .replace("frames = 4", "frames = 5");
        std::fs::write(out.join("manifest.toml"), text).unwrap();
        let e = Dataset::load(&out).unwrap_err().to_string();
        assert!(e.contains("p9.npz") && e.contains("manifest says 5"), "{e}");
        std::fs::write(out.join("manifest.toml"), "format_version = 1\n").unwrap();
        let e = Dataset::load(&out).unwrap_err().to_string();
        assert!(e.contains("manifest.toml"), "{e}");
        assert!(matches!(
            Dataset::load(dir.path()),
            Err(DataError::NotADataset { .. })
        ));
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
}
