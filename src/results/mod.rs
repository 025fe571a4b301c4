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

    #[test]
    fn record_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/fold-a.json");
        let r = UnitRecord {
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
        };
        r.write(&p).unwrap();
        assert_eq!(UnitRecord::read(&p).unwrap(), r);
        write_atomic(&p, b"not json").unwrap();
        assert!(UnitRecord::read(&p).is_err());
    }
}
