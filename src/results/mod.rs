//! The results of the harness, below everything that makes or reads them: what a model returns
//! for a fold ([`FoldOutput`]), the stored prediction table ([`PredictionTable`], one Parquet file
//! per fold) and unit record ([`UnitRecord`], one JSON file per fold), the file manifest of a
//! finished folder ([`UnitManifest`], `unit.json`), and their reading and writing. The runner writes them, `eval` and `report` read them; this module depends only on
//! `data` and `core` (docs/data-format.md "Results format").

pub mod load;
pub mod manifest;
pub mod output;
pub mod record;
pub mod table;

pub use load::{load_fold, scan_fold_records, FoldResult};
pub use manifest::{verify_folder, FileEntry, UnitManifest, Unverified, MANIFEST_FILE};
pub use output::{FoldOutput, LossPoint, McSamples, Timings};
pub use record::{Provenance, Showcase, UnitRecord};
pub use table::PredictionTable;

use std::path::PathBuf;

/// A stored result that cannot be written or read, naming the file and, where it applies, the
/// column.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    /// A record's value that cannot be used (the key is dotted from the record's top level).
    #[error("{path}: key `{key}`: {msg}")]
    Key {
        path: PathBuf,
        key: String,
        msg: String,
    },
    #[error("{path}: column `{column}`: {msg}")]
    Column {
        path: PathBuf,
        column: String,
        msg: String,
    },
    #[error("the fold's frames carry an unknown {what} code {code}")]
    Code { what: &'static str, code: u8 },
    #[error("{path}: the fold's Parquet file is missing (an interrupted run?)")]
    MissingTable { path: PathBuf },
}

impl StoreError {
    /// A stored file that is missing or unreadable is bad input to whoever reads it.
    pub fn is_input(&self) -> bool {
        !matches!(self, Self::Code { .. })
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::write_atomic;
    use crate::data::{Posture, Subset};

    fn table() -> PredictionTable {
        PredictionTable {
            participant: vec![9, 9],
            frame: vec![0, 1],
            posture: vec![Posture::Supine, Posture::Seated],
            subset: vec![Subset::Main, Subset::LegAir],
            motion: vec!["arm_sweep_r".into(), "leg_air_l".into()],
            joint: vec!["head".into(), "chest".into()],
            joint_index: vec![0, 1],
            gt_mm: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]],
            pred_mm: vec![[1.5, 2.0, 3.0], [4.0, 5.0, 7.0]],
            std_mm: vec![None, Some(3.25)],
            error_mm: vec![0.5, 0.5],
        }
    }

    #[test]
    fn parquet_round_trip_and_atomic_overwrite() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("fold-a.parquet");
        let t = table();
        t.write_parquet(&p).unwrap();
        assert_eq!(PredictionTable::read_parquet(&p).unwrap(), t);
        let mut t2 = t.clone();
        t2.error_mm = vec![1.0, 2.0];
        t2.write_parquet(&p).unwrap();
        assert_eq!(PredictionTable::read_parquet(&p).unwrap(), t2);
        // Only the file itself is left: no temporary files.
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
        let e = PredictionTable::read_parquet(&d.path().join("nope.parquet"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope.parquet"), "{e}");
    }

    fn sample_record() -> UnitRecord {
        UnitRecord {
            hash: "0123456789abcdef".into(),
            spec_name: "quick/knn".into(),
            point: "".into(),
            fold_id: "p9".into(),
            model_kind: "knn".into(),
            profile: "quick".into(),
            description: "".into(),
            train_participants: vec![10, 11],
            test_participants: vec![9],
            n_train_frames: 10,
            n_test_frames: 5,
            epochs: None,
            seed: 1,
            dataset_hash: "abc".into(),
            dataset_kind: "simulated".into(),
            dataset_source: "preset tiny".into(),
            code_version: "0.1.0+epoch1".into(),
            spec: serde_json::json!({"seed": 1}),
            provenance: Provenance::default(),
            loss_curve: vec![LossPoint {
                epoch: 1,
                train_loss: 0.5,
                seconds: 1.0,
                test_mpjpe_mm: Some(80.0),
            }],
            timings: crate::results::Timings {
                fit_s: Some(2.0),
                predict_s: None,
            },
            info: Default::default(),
            showcase: vec![],
        }
    }

    #[test]
    fn record_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/fold-p9.json");
        let r = sample_record();
        r.write(&p).unwrap();
        assert_eq!(UnitRecord::read(&p).unwrap(), r);
        write_atomic(&p, b"not json").unwrap();
        assert!(UnitRecord::read(&p).is_err());
        // The record of another fold under this file's name.
        let mut other = r.clone();
        other.fold_id = "p10".into();
        other.write(&p).unwrap();
        let e = UnitRecord::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("fold-p9.json") && e.contains("key `fold_id`") && e.contains("p10"),
            "{e}"
        );
        // Any other name holds any fold.
        let q = d.path().join("record.json");
        other.write(&q).unwrap();
        assert_eq!(UnitRecord::read(&q).unwrap(), other);
    }

    fn showcase(rows: usize, cols: usize, n: usize) -> crate::results::Showcase {
        crate::results::Showcase {
            participant: 9,
            frame: 0,
            posture: "supine".into(),
            motion: "m".into(),
            pressure: vec![0.0; n],
            rows,
            cols,
            gt_mm: vec![[0.0; 3]; 10],
            pred_mm: vec![[0.0; 3]; 10],
            extra_joint_names: vec![],
            extra_pred_mm: vec![],
            mc: None,
        }
    }

    #[test]
    fn showcase_images_beyond_the_mat_bounds_are_refused_naming_the_key() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("fold-p9.json");
        let mut r = sample_record();
        r.showcase = vec![showcase(64, 27, 64 * 27)];
        r.write(&p).unwrap();
        assert_eq!(UnitRecord::read(&p).unwrap(), r);
        for (sc, key, why) in [
            (
                showcase(1, 500_000, 500_000),
                "showcase[1].cols",
                "MAX_PADDED_TAXELS",
            ),
            (
                showcase(500_000, 1, 500_000),
                "showcase[1].rows",
                "MAX_PADDED_TAXELS",
            ),
            (
                showcase(2000, 2000, 0),
                "showcase[1].rows",
                "MAX_MAT_TAXELS",
            ),
            (showcase(usize::MAX, 2, 0), "showcase[1].rows", "overflows"),
            (showcase(0, 27, 0), "showcase[1].rows", "at least one row"),
            (
                showcase(64, 27, 5),
                "showcase[1].pressure",
                "5 values for a 64×27 image",
            ),
        ] {
            let mut bad = r.clone();
            bad.showcase.push(sc);
            bad.write(&p).unwrap();
            let e = UnitRecord::read(&p).unwrap_err();
            assert!(e.is_input());
            let e = e.to_string();
            assert!(
                e.contains("fold-p9.json")
                    && e.contains(&format!("key `{key}`"))
                    && e.contains(why),
                "{key}: {e}"
            );
        }
    }

    #[test]
    fn oversized_records_and_tables_are_refused_by_their_size() {
        let d = tempfile::tempdir().unwrap();
        for (name, limit) in [
            ("fold-p9.json", "MAX_RECORD_BYTES"),
            ("fold-p9.parquet", "MAX_TABLE_BYTES"),
        ] {
            let p = d.path().join(name);
            std::fs::write(&p, b"    ").unwrap();
            // Sparse: nothing of it is read.
            std::fs::OpenOptions::new()
                .write(true)
                .open(&p)
                .unwrap()
                .set_len(2 << 30)
                .unwrap();
            let e = if name.ends_with(".json") {
                UnitRecord::read(&p).unwrap_err()
            } else {
                PredictionTable::read_parquet(&p).unwrap_err()
            };
            let e = e.to_string();
            assert!(e.contains(name) && e.contains(limit), "{e}");
        }
    }
}
