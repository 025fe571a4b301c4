//! The folder scan: the `subject_<S>/p_files/trainval_*.p` layout, every file read within its
//! limit and converted, each participant assembled, and the manifest that records the import.

use super::convert::{convert_file, FileFrames};
use super::error::{content, ImportError};
use super::names::{motion_table, parse_file_name, FileKind};
use super::{pickle, MAX_FILE_BYTES, PSEUDOHEIGHT_M, WEIGHT_PLACEHOLDER_KG};
use crate::data::{
    Manifest, MatGeometry, ParticipantData, ParticipantInfo, Role, Subset, N_MARKERS,
};
use ndarray::{Array1, Array3};
use std::path::{Path, PathBuf};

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
pub(super) fn read_folder_outside(
    src: &Path,
    forbidden: Option<(&Path, &Path)>,
    log: &mut dyn FnMut(&str),
) -> Result<Imported, ImportError> {
    let source = Source {
        src,
        forbidden,
        mat: MatGeometry::paper(),
    };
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
        let names = trainval_names(&pdir);
        if names.is_empty() {
            warnings.push(format!(
                "{}: no p_files/trainval_*.p files, participant {id} skipped",
                dir.display()
            ));
            continue;
        }
        let mut parts: Vec<FileFrames> = Vec::new();
        let mut first = 0usize;
        for name in names {
            let (file, frames) = source.read_file(id, &pdir, &name, first, log)?;
            files.push(file);
            if let Some((ff, w)) = frames {
                warnings.extend(w);
                first += ff.n;
                parts.push(ff);
            }
        }
        if parts.is_empty() {
            warnings.push(format!(
                "{}: only baseline HOG files, participant {id} skipped",
                dir.display()
            ));
            continue;
        }
        let (pd, info) = assemble_participant(id, &dir, &parts, &source.mat, &mut warnings)?;
        infos.push(info);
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

/// The `trainval_*.p` names in `pdir` (none when it cannot be read): main-set files first (by
/// name), then the leg-in-air and leg-on-mat test sets.
fn trainval_names(pdir: &Path) -> Vec<String> {
    let mut names: Vec<String> = match std::fs::read_dir(pdir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            // Every `trainval_*.p` entry is read, so that one that is not a regular file
            // (a folder, a FIFO) is refused by name rather than silently left out.
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| n.starts_with("trainval_") && n.ends_with(".p"))
            .collect(),
        Err(_) => Vec::new(),
    };
    let rank = |n: &str| match parse_file_name(n) {
        Ok(FileKind::Images(Some(s)))
            if !s.is_empty() && s.iter().all(|g| g.subset != Subset::Main) =>
        {
            s[0].subset as u8
        }
        _ => 0,
    };
    names.sort_by(|a, b| (rank(a), a).cmp(&(rank(b), b)));
    names
}

/// What the files of one import are read against: the source folder, the `--out` folder that
/// no source file may lie in (with its canonical form), and the mat the files were recorded on.
struct Source<'a> {
    src: &'a Path,
    forbidden: Option<(&'a Path, &'a Path)>,
    mat: MatGeometry,
}

impl Source<'_> {
    /// Read, check and convert `pdir/name` of participant `id`, whose first frame in the
    /// participant's file is `first`: its row of the manifest, and its frames with their
    /// warnings (`None` for a file of baseline HOG features, which is skipped).
    fn read_file(
        &self,
        id: u32,
        pdir: &Path,
        name: &str,
        first: usize,
        log: &mut dyn FnMut(&str),
    ) -> Result<(SourceFile, Option<(FileFrames, Vec<String>)>), ImportError> {
        let path = pdir.join(name);
        let rel = path
            .strip_prefix(self.src)
            .unwrap_or(&path)
            .to_string_lossy()
            .to_string();
        if let Some((out, out_canon)) = self.forbidden {
            if canonical(&path).is_some_and(|p| p.starts_with(out_canon)) {
                return Err(ImportError::SourceInsideOut {
                    src: path.clone(),
                    out: out.to_path_buf(),
                });
            }
        }
        let kind = parse_file_name(name).map_err(|msg| content(&path, msg))?;
        let bytes = read_limited(&path)?;
        let sha256 = sha256_hex(&bytes);
        let nbytes = bytes.len() as u64;
        if kind == FileKind::HogFeatures {
            log(&format!("{rel}: baseline HOG features, skipped"));
            let file = SourceFile {
                participant: id,
                path: rel,
                sha256,
                bytes: nbytes,
                frames: 0,
                first_frame: first,
                subset: "skipped (HOG features)".into(),
                layout: String::new(),
            };
            return Ok((file, None));
        }
        let top = pickle::from_slice(&bytes).map_err(|source| ImportError::Pickle {
            path: path.clone(),
            error: Box::new(source),
        })?;
        drop(bytes);
        let (ff, w) = convert_file(&path, &top, &kind, &self.mat)?;
        drop(top);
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
        let file = SourceFile {
            participant: id,
            path: rel,
            sha256,
            bytes: nbytes,
            frames: ff.n,
            first_frame: first,
            subset,
            layout: ff.layout.clone(),
        };
        Ok((file, Some((ff, w))))
    }
}

/// Participant `id` (folder `dir`) from the frames of its files, in order, and its row of the
/// manifest; warns of an id without a role or a pseudoheight in the paper.
fn assemble_participant(
    id: u32,
    dir: &Path,
    parts: &[FileFrames],
    mat: &MatGeometry,
    warnings: &mut Vec<String>,
) -> Result<(ParticipantData, ParticipantInfo), ImportError> {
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
        path: dir.to_path_buf(),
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
        markers_exact: None,
        label_fault: None,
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
    let info = ParticipantInfo {
        id,
        role,
        sex: "?".into(),
        height_m,
        weight_kg: WEIGHT_PLACEHOLDER_KG,
        frames: n,
        sha256: String::new(),
    };
    Ok((pd, info))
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
        format_version: crate::data::manifest::FORMAT_VERSION,
        generator: format!("bedpose import-original {}", env!("CARGO_PKG_VERSION")),
        source: src.display().to_string(),
        seed: None,
        mat: MatGeometry::paper(),
        motions: motion_table(),
        participants,
        params,
    }
}
