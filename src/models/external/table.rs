//! Predictions made outside the harness (docs/data-format.md "Outside predictions"): one row per
//! (participant, frame, joint) with `participant, frame, joint, pred_x_mm, pred_y_mm, pred_z_mm`
//! and optionally `std_mm`, as CSV or Parquet; other columns (the harness's own `fold-*.parquet`
//! has several) are ignored. Read strictly: every problem names the file, the row (1-based, data
//! rows only) and the column, so that a user can fix the script that wrote it.

use crate::data::{Frames, MARKER_NAMES, N_MARKERS};
use crate::results::table::MAX_TABLE_BYTES;
use ndarray::{Array2, Array3};
use polars::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The columns a predictions file must have.
pub const REQUIRED_COLUMNS: [&str; 6] = [
    "participant",
    "frame",
    "joint",
    "pred_x_mm",
    "pred_y_mm",
    "pred_z_mm",
];

/// Below this (mm) in every coordinate, a file is taken to be in metres: the mat is about
/// 0.9 × 1.9 m and its frame's origin lies at a corner, so real predictions in millimetres reach
/// hundreds of millimetres.
pub const METRES_SUSPECT_MM: f64 = 20.0;

/// A problem with a predictions file, already phrased for the user (file, row, column, reason).
#[derive(Debug, Clone, PartialEq)]
pub struct TableError(pub String);

impl std::fmt::Display for TableError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// One prediction and where it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct PredRow {
    pub participant: u32,
    pub frame: u32,
    pub joint: usize,
    pub pred_mm: [f64; 3],
    pub std_mm: Option<f64>,
    /// Index into `Predictions::files`.
    pub file: usize,
    /// 1-based data row in its file.
    pub row: usize,
}

/// The rows of one or more predictions files, indexed by (participant, frame, joint).
#[derive(Clone, Debug, Default)]
pub struct Predictions {
    pub files: Vec<PathBuf>,
    pub rows: Vec<PredRow>,
    index: HashMap<(u32, u32, usize), usize>,
}

impl Predictions {
    /// Read and check every file (CSV unless the name ends in `.parquet`); a (participant,
    /// frame, joint) given twice, in one file or across files, is refused.
    pub fn read(files: &[PathBuf]) -> Result<Self, TableError> {
        let mut p = Predictions {
            files: files.to_vec(),
            ..Default::default()
        };
        for (k, path) in files.iter().enumerate() {
            let rows = if is_parquet(path) {
                read_parquet(path, k)?
            } else {
                read_csv(path, k)?
            };
            for r in rows {
                p.push(r)?;
            }
        }
        if p.rows.is_empty() {
            return Err(TableError(format!(
                "{}: no prediction rows",
                files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        p.check_units()?;
        p.check_std_everywhere_or_nowhere()?;
        Ok(p)
    }

    fn push(&mut self, r: PredRow) -> Result<(), TableError> {
        let key = (r.participant, r.frame, r.joint);
        if let Some(&first) = self.index.get(&key) {
            let q = &self.rows[first];
            return Err(TableError(format!(
                "{}: row {}: participant {}, frame {}, joint `{}` is given twice (first at {} row {})",
                self.files[r.file].display(),
                r.row,
                r.participant,
                r.frame,
                MARKER_NAMES[r.joint],
                self.files[q.file].display(),
                q.row
            )));
        }
        self.index.insert(key, self.rows.len());
        self.rows.push(r);
        Ok(())
    }

    /// Where `(participant, frame, joint)` is predicted.
    pub fn get(&self, participant: u32, frame: u32, joint: usize) -> Option<&PredRow> {
        self.index
            .get(&(participant, frame, joint))
            .map(|&i| &self.rows[i])
    }

    /// The place of a row, for messages: `file: row N`.
    pub fn place(&self, r: &PredRow) -> String {
        format!("{}: row {}", self.files[r.file].display(), r.row)
    }

    /// Millimetres, not metres: a file whose every coordinate lies within ±[`METRES_SUSPECT_MM`]
    /// is refused, naming the row with the largest value.
    fn check_units(&self) -> Result<(), TableError> {
        let (mut worst, mut at) = (0.0f64, 0usize);
        for (i, r) in self.rows.iter().enumerate() {
            for v in r.pred_mm {
                if v.abs() > worst {
                    worst = v.abs();
                    at = i;
                }
            }
        }
        if worst < METRES_SUSPECT_MM {
            let r = &self.rows[at];
            return Err(TableError(format!(
                "{}, columns `pred_x_mm`, `pred_y_mm`, `pred_z_mm`: every coordinate lies within ±{METRES_SUSPECT_MM} (the largest, {worst}, is at this row): these look like metres; the columns are millimetres",
                self.place(r)
            )));
        }
        Ok(())
    }

    /// `std_mm` on every row or on none: a half-filled column would leave the uncertainty
    /// figures drawn from a part of the frames without saying which.
    fn check_std_everywhere_or_nowhere(&self) -> Result<(), TableError> {
        let with = self.rows.iter().find(|r| r.std_mm.is_some());
        let without = self.rows.iter().find(|r| r.std_mm.is_none());
        if let (Some(a), Some(b)) = (with, without) {
            return Err(TableError(format!(
                "{}, column `std_mm`: empty, but {} has one: give `std_mm` on every row or on none",
                self.place(b),
                self.place(a)
            )));
        }
        Ok(())
    }

    /// The predictions of `test`'s frames, in its order: millimetres (exact, f64) and the std if
    /// the file has one. Every test frame must be predicted. With `only_these` every row must be
    /// one of the test frames (an outside program's answer for one fold); without it rows of
    /// other frames are ignored (a file of all folds, or of every frame where the protocol
    /// tests every n-th).
    pub fn for_frames(
        &self,
        test: &Frames,
        only_these: bool,
    ) -> Result<(Array3<f64>, Option<Array2<f32>>), TableError> {
        let n = test.len();
        let mut pred = Array3::<f64>::zeros((n, N_MARKERS, 3));
        let has_std = self.rows.first().is_some_and(|r| r.std_mm.is_some());
        let mut std = has_std.then(|| Array2::<f32>::zeros((n, N_MARKERS)));
        let mut wanted = std::collections::HashSet::new();
        for i in 0..n {
            let (p, f) = (test.participant[i], test.frame_index[i]);
            wanted.insert((p, f));
            for j in 0..N_MARKERS {
                let r = self.get(p, f, j).ok_or_else(|| {
                    TableError(format!(
                        "{}: no row for participant {p}, frame {f}, joint `{}`, a test frame of this fold",
                        self.files_text(),
                        MARKER_NAMES[j]
                    ))
                })?;
                for a in 0..3 {
                    pred[[i, j, a]] = r.pred_mm[a];
                }
                if let (Some(s), Some(v)) = (std.as_mut(), r.std_mm) {
                    s[[i, j]] = v as f32;
                }
            }
        }
        if only_these {
            if let Some(r) = self
                .rows
                .iter()
                .find(|r| !wanted.contains(&(r.participant, r.frame)))
            {
                return Err(TableError(format!(
                    "{}: participant {}, frame {} is not a test frame of this fold",
                    self.place(r),
                    r.participant,
                    r.frame
                )));
            }
        }
        if let Some(s) = &mut std {
            s.mapv_inplace(|v| v.max(0.0));
        }
        Ok((pred, std))
    }

    fn files_text(&self) -> String {
        self.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn is_parquet(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("parquet"))
}

/// Open a regular file no larger than the table limit.
fn open_bounded(path: &Path) -> Result<std::fs::File, TableError> {
    let io = |e: String| TableError(format!("{}: {e}", path.display()));
    let file = crate::core::fs::open_regular(path).map_err(|e| io(e.to_string()))?;
    let bytes = file.metadata().map_err(|e| io(e.to_string()))?.len();
    if bytes > MAX_TABLE_BYTES {
        return Err(io(format!(
            "{bytes} bytes: larger than the limit MAX_TABLE_BYTES = {MAX_TABLE_BYTES} bytes"
        )));
    }
    Ok(file)
}

/// Check one row's values, naming the column of the first bad one.
fn check_row(
    path: &Path,
    row: usize,
    file: usize,
    participant: i64,
    frame: i64,
    joint: &str,
    xyz: [f64; 3],
    std_mm: Option<f64>,
) -> Result<PredRow, TableError> {
    let bad = |col: &str, msg: String| {
        TableError(format!(
            "{}: row {row}, column `{col}`: {msg}",
            path.display()
        ))
    };
    let id = |col: &str, v: i64| -> Result<u32, TableError> {
        u32::try_from(v).map_err(|_| bad(col, format!("{v} is not an id (0 to {})", u32::MAX)))
    };
    let participant = id("participant", participant)?;
    let frame = id("frame", frame)?;
    let joint_index = MARKER_NAMES
        .iter()
        .position(|n| *n == joint)
        .ok_or_else(|| {
            bad(
                "joint",
                format!(
                    "unknown joint `{}` (the joints: {})",
                    joint.chars().take(64).collect::<String>(),
                    MARKER_NAMES.join(", ")
                ),
            )
        })?;
    for (a, v) in xyz.iter().enumerate() {
        if !v.is_finite() {
            return Err(bad(
                REQUIRED_COLUMNS[3 + a],
                format!("{v} is not a finite number"),
            ));
        }
    }
    if let Some(s) = std_mm {
        if !s.is_finite() || s < 0.0 {
            return Err(bad("std_mm", format!("{s} is not a finite number ≥ 0")));
        }
    }
    Ok(PredRow {
        participant,
        frame,
        joint: joint_index,
        pred_mm: xyz,
        std_mm,
        file,
        row,
    })
}

fn read_csv(path: &Path, file: usize) -> Result<Vec<PredRow>, TableError> {
    let f = open_bounded(path)?;
    let err = |msg: String| TableError(format!("{}: {msg}", path.display()));
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(f);
    let header = rdr
        .headers()
        .map_err(|e| err(format!("header: {e}")))?
        .clone();
    let col = |name: &str| header.iter().position(|h| h == name);
    let mut at = [0usize; 6];
    for (k, name) in REQUIRED_COLUMNS.iter().enumerate() {
        at[k] = col(name).ok_or_else(|| {
            err(format!(
                "column `{name}` is missing (the header has: {})",
                header.iter().take(32).collect::<Vec<_>>().join(", ")
            ))
        })?;
    }
    let std_at = col("std_mm");
    let mut out = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let row = i + 1;
        let rec = rec.map_err(|e| err(format!("row {row}: {e}")))?;
        let field = |k: usize| rec.get(k).unwrap_or("");
        let bad = |c: &str, msg: String| {
            TableError(format!(
                "{}: row {row}, column `{c}`: {msg}",
                path.display()
            ))
        };
        let int = |k: usize| -> Result<i64, TableError> {
            let s = field(at[k]);
            s.parse::<i64>().map_err(|_| {
                bad(
                    REQUIRED_COLUMNS[k],
                    format!("`{}` is not an integer", clip(s)),
                )
            })
        };
        let num = |k: usize, name: &str| -> Result<f64, TableError> {
            let s = field(k);
            s.parse::<f64>()
                .map_err(|_| bad(name, format!("`{}` is not a number", clip(s))))
        };
        let xyz = [
            num(at[3], REQUIRED_COLUMNS[3])?,
            num(at[4], REQUIRED_COLUMNS[4])?,
            num(at[5], REQUIRED_COLUMNS[5])?,
        ];
        let std_mm = match std_at {
            Some(k) if !field(k).is_empty() => Some(num(k, "std_mm")?),
            _ => None,
        };
        out.push(check_row(
            path,
            row,
            file,
            int(0)?,
            int(1)?,
            field(at[2]),
            xyz,
            std_mm,
        )?);
    }
    Ok(out)
}

fn clip(s: &str) -> String {
    s.chars().take(40).collect()
}

fn read_parquet(path: &Path, file: usize) -> Result<Vec<PredRow>, TableError> {
    let f = open_bounded(path)?;
    let err = |msg: String| TableError(format!("{}: {msg}", path.display()));
    let df = ParquetReader::new(f)
        .finish()
        .map_err(|e| err(e.to_string()))?;
    let column = |name: &str, to: &DataType| -> Result<Column, TableError> {
        let c = df.column(name).map_err(|_| {
            err(format!(
                "column `{name}` is missing (the file has: {})",
                df.get_column_names()
                    .iter()
                    .take(32)
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        c.cast(to).map_err(|e| err(format!("column `{name}`: {e}")))
    };
    let ints = |name: &str| -> Result<Vec<Option<i64>>, TableError> {
        let c = column(name, &DataType::Int64)?;
        let ca = c.i64().map_err(|e| err(format!("column `{name}`: {e}")))?;
        Ok(ca.iter().collect())
    };
    let floats = |name: &str| -> Result<Vec<Option<f64>>, TableError> {
        let c = column(name, &DataType::Float64)?;
        let ca = c.f64().map_err(|e| err(format!("column `{name}`: {e}")))?;
        Ok(ca.iter().collect())
    };
    let participant = ints("participant")?;
    let frame = ints("frame")?;
    let joint: Vec<Option<String>> = {
        let c = column("joint", &DataType::String)?;
        let ca = c.str().map_err(|e| err(format!("column `joint`: {e}")))?;
        ca.iter().map(|v| v.map(str::to_string)).collect()
    };
    let (x, y, z) = (
        floats("pred_x_mm")?,
        floats("pred_y_mm")?,
        floats("pred_z_mm")?,
    );
    let std_mm = if df.column("std_mm").is_ok() {
        Some(floats("std_mm")?)
    } else {
        None
    };
    let mut out = Vec::with_capacity(participant.len());
    for i in 0..participant.len() {
        let row = i + 1;
        let null = |c: &str| {
            TableError(format!(
                "{}: row {row}, column `{c}`: empty",
                path.display()
            ))
        };
        let p = participant[i].ok_or_else(|| null("participant"))?;
        let f = frame[i].ok_or_else(|| null("frame"))?;
        let j = joint[i].as_deref().ok_or_else(|| null("joint"))?;
        let xyz = [
            x[i].ok_or_else(|| null("pred_x_mm"))?,
            y[i].ok_or_else(|| null("pred_y_mm"))?,
            z[i].ok_or_else(|| null("pred_z_mm"))?,
        ];
        let s = std_mm.as_ref().and_then(|s| s[i]);
        out.push(check_row(path, row, file, p, f, j, xyz, s)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array1;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn csv_of(rows: &[(u32, u32, &str, [f64; 3])]) -> String {
        let mut s = String::from("participant,frame,joint,pred_x_mm,pred_y_mm,pred_z_mm\n");
        for (p, f, j, v) in rows {
            s.push_str(&format!("{p},{f},{j},{},{},{}\n", v[0], v[1], v[2]));
        }
        s
    }

    fn full(p: u32, frames: &[u32]) -> Vec<(u32, u32, &'static str, [f64; 3])> {
        let mut v = Vec::new();
        for &f in frames {
            for j in MARKER_NAMES {
                v.push((p, f, j, [400.0 + f as f64, 900.0, 100.0]));
            }
        }
        v
    }

    fn frames(p: u32, idx: &[u32]) -> Frames {
        Frames {
            participant: Array1::from_elem(idx.len(), p),
            frame_index: Array1::from_vec(idx.to_vec()),
            markers_m: Array3::zeros((idx.len(), N_MARKERS, 3)),
            pressure: Array3::zeros((idx.len(), 1, 1)),
            ..Default::default()
        }
    }

    #[test]
    fn reads_csv_and_picks_the_test_frames() {
        let d = tempfile::tempdir().unwrap();
        let f = write(d.path(), "a.csv", &csv_of(&full(9, &[0, 1, 2])));
        let p = Predictions::read(&[f]).unwrap();
        let (pred, std) = p.for_frames(&frames(9, &[2, 0]), false).unwrap();
        assert_eq!(pred[[0, 0, 0]], 402.0);
        assert_eq!(pred[[1, 9, 0]], 400.0);
        assert!(std.is_none());
        let e = p.for_frames(&frames(9, &[2]), true).unwrap_err().0;
        assert!(e.contains("row 1") && e.contains("not a test frame"), "{e}");
        let e = p.for_frames(&frames(9, &[3]), false).unwrap_err().0;
        assert!(e.contains("frame 3") && e.contains("`head`"), "{e}");
    }

    #[test]
    fn every_bad_value_names_its_row_and_column() {
        let d = tempfile::tempdir().unwrap();
        let good = csv_of(&full(9, &[0]));
        let cases: Vec<(String, &str)> = vec![
            (
                good.replacen("400,900", "NaN,900", 1),
                "row 1, column `pred_x_mm`",
            ),
            (
                good.replacen(",900,100\n", ",900,inf\n", 1),
                "row 1, column `pred_z_mm`",
            ),
            (
                good.replacen("9,0,chest", "9,0,nose", 1),
                "row 2, column `joint`",
            ),
            (
                good.replacen("9,0,chest", "-1,0,chest", 1),
                "row 2, column `participant`",
            ),
            (
                good.replacen("9,0,chest", "9,x,chest", 1),
                "row 2, column `frame`",
            ),
            (
                good.replacen("9,0,chest", "9,0,head", 1),
                "row 2: participant 9, frame 0, joint `head` is given twice",
            ),
            (
                good.replace("pred_y_mm", "y"),
                "column `pred_y_mm` is missing",
            ),
            (
                good.replace("400,900,100", "0.4,0.9,0.1"),
                "look like metres",
            ),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let f = write(d.path(), &format!("c{i}.csv"), text);
            let e = Predictions::read(&[f]).unwrap_err().0;
            assert!(e.contains(want), "case {i}: {e}");
        }
    }

    #[test]
    fn std_is_all_or_nothing_and_duplicates_across_files_are_named() {
        let d = tempfile::tempdir().unwrap();
        let mut s = String::from("participant,frame,joint,pred_x_mm,pred_y_mm,pred_z_mm,std_mm\n");
        s.push_str("9,0,head,400,900,100,3\n9,0,chest,400,900,100,\n");
        let f = write(d.path(), "s.csv", &s);
        let e = Predictions::read(&[f]).unwrap_err().0;
        assert!(e.contains("row 2, column `std_mm`"), "{e}");
        let a = write(d.path(), "a.csv", &csv_of(&full(9, &[0])));
        let b = write(d.path(), "b.csv", &csv_of(&full(9, &[0])));
        let e = Predictions::read(&[a, b]).unwrap_err().0;
        assert!(
            e.contains("b.csv: row 1") && e.contains("a.csv row 1"),
            "{e}"
        );
    }

    #[test]
    fn reads_the_harness_own_parquet() {
        use crate::data::{Posture, Subset};
        use crate::results::PredictionTable;
        let d = tempfile::tempdir().unwrap();
        let n = N_MARKERS;
        let t = PredictionTable {
            participant: vec![9; n],
            frame: vec![4; n],
            posture: vec![Posture::Supine; n],
            subset: vec![Subset::Main; n],
            motion: vec!["m".into(); n],
            joint: MARKER_NAMES.iter().map(|s| s.to_string()).collect(),
            joint_index: (0..n as u32).collect(),
            gt_mm: vec![[0.0; 3]; n],
            pred_mm: (0..n).map(|j| [100.0 + j as f64, 2.5, 3.0]).collect(),
            std_mm: vec![Some(1.5); n],
            error_mm: vec![0.0; n],
        };
        let f = d.path().join("fold-9.parquet");
        t.write_parquet(&f).unwrap();
        let p = Predictions::read(&[f]).unwrap();
        let (pred, std) = p.for_frames(&frames(9, &[4]), true).unwrap();
        assert_eq!(pred[[0, 7, 0]], 107.0);
        assert_eq!(std.unwrap()[[0, 3]], 1.5);
    }
}
