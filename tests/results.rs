//! `bedpose::results` through its public API: the rows `PredictionTable::from_output` builds from
//! a fold's test frames and a model's output (metres in, millimetres out, one Euclidean error per
//! (frame, joint)), and their Parquet round trip.

use bedpose::data::{Frames, Manifest, MatGeometry, MotionInfo, Posture, Subset, MARKER_NAMES};
use bedpose::results::{FoldOutput, PredictionTable};
use ndarray::{Array1, Array2, Array3};

fn manifest() -> Manifest {
    Manifest {
        format_version: 1,
        generator: "hand-made".into(),
        source: String::new(),
        seed: None,
        mat: MatGeometry::paper(),
        motions: ["supine_arm_sweep_right", "seated_still", "leg_air_left"]
            .iter()
            .enumerate()
            .map(|(i, n)| MotionInfo {
                id: i as u8 * 2 + 1,
                name: n.to_string(),
            })
            .collect(),
        participants: vec![],
        params: Default::default(),
    }
}

/// Three frames with markers in metres (uneven values), and an output that misses each joint by a
/// known vector, in millimetres.
fn frames_and_output() -> (Frames, FoldOutput, Array2<f64>) {
    let n = 3;
    let markers_m = Array3::from_shape_fn((n, 10, 3), |(i, j, a)| {
        0.2 + 0.31 * i as f32 + 0.047 * j as f32 + [0.5, 1.1, 0.07][a] + 0.0013 * (i * j) as f32
    });
    let frames = Frames {
        pressure: Array3::zeros((n, 64, 27)),
        markers_m: markers_m.clone(),
        bed_angle_deg: Array1::from(vec![0.0, 60.0, 0.0]),
        posture: Array1::from(vec![0, 1, 0]),
        motion: Array1::from(vec![1, 3, 5]),
        subset: Array1::from(vec![0, 0, 1]),
        participant: Array1::from(vec![4, 4, 9]),
        frame_index: Array1::from(vec![0, 17, 3]),
        height_m: Array1::from(vec![1.6, 1.6, 1.7]),
    };
    // pred = 1000·gt + (3k, −4k, 12k) with k = 1 + i + j: an error of 13k mm.
    let mut want = Array2::<f64>::zeros((n, 10));
    let pred_mm = Array3::from_shape_fn((n, 10, 3), |(i, j, a)| {
        let k = (1 + i + j) as f32;
        markers_m[[i, j, a]] * 1000.0 + [3.0 * k, -4.0 * k, 12.0 * k][a]
    });
    for i in 0..n {
        for j in 0..10 {
            want[[i, j]] = 13.0 * (1 + i + j) as f64;
        }
    }
    let out = FoldOutput {
        pred_mm,
        std_mm: Some(Array2::from_shape_fn((n, 10), |(i, j)| {
            (i * 10 + j) as f32 * 0.5
        })),
        ..Default::default()
    };
    (frames, out, want)
}

#[test]
fn a_dataset_with_2d_labels_is_scored_in_the_mat_plane() {
    let (frames, mut out, _) = frames_and_output();
    let mut m = manifest();
    let labels: toml::Table = toml::from_str("dims = 2\njoint_map = \"slp-lsp14-2d/v1\"").unwrap();
    m.params.insert("labels".into(), toml::Value::Table(labels));
    // Whatever a model predicts for z does not count.
    for i in 0..3 {
        for j in 0..10 {
            out.pred_mm[[i, j, 2]] += 5000.0;
        }
    }
    let t = PredictionTable::from_output(&frames, &out, &m).unwrap();
    let t3 = PredictionTable::from_output(&frames, &out, &manifest()).unwrap();
    for r in 0..t.len() {
        let (g, p) = (t.gt_mm[r], t.pred_mm[r]);
        let e2 = ((g[0] - p[0]).powi(2) + (g[1] - p[1]).powi(2)).sqrt();
        assert_eq!(t.error_mm[r], e2, "row {r}");
        assert!(
            t3.error_mm[r] > t.error_mm[r],
            "row {r}: the 3D error counts z"
        );
    }
}

#[test]
fn from_output_is_millimetres_and_one_euclidean_error_per_row() {
    let (frames, out, want) = frames_and_output();
    let t = PredictionTable::from_output(&frames, &out, &manifest()).unwrap();
    assert_eq!(t.len(), 30);
    for i in 0..3 {
        for j in 0..10 {
            let r = i * 10 + j;
            assert_eq!(t.participant[r], frames.participant[i]);
            assert_eq!(t.frame[r], frames.frame_index[i]);
            assert_eq!(t.joint[r], MARKER_NAMES[j]);
            assert_eq!(t.joint_index[r], j as u32);
            assert_eq!(t.std_mm[r], Some((i * 10 + j) as f64 * 0.5));
            let mut sq = 0.0;
            for a in 0..3 {
                // Ground truth in millimetres: 1000 × the f32 metres, in f64.
                let gt = frames.markers_m[[i, j, a]] as f64 * 1000.0;
                assert_eq!(t.gt_mm[r][a], gt, "row {r} axis {a}");
                assert_eq!(t.pred_mm[r][a], out.pred_mm[[i, j, a]] as f64);
                sq += (t.pred_mm[r][a] - gt).powi(2);
            }
            assert_eq!(t.error_mm[r], sq.sqrt(), "row {r}: ‖pred − 1000·gt‖");
            // The known miss of 13k mm, up to the f32 rounding of the predictions.
            assert!(
                (t.error_mm[r] - want[[i, j]]).abs() < 1e-3,
                "row {r}: {} mm, expected {} mm",
                t.error_mm[r],
                want[[i, j]]
            );
        }
    }
    assert_eq!(
        (t.posture[0], t.posture[10], t.posture[20]),
        (Posture::Supine, Posture::Seated, Posture::Supine)
    );
    assert_eq!(
        (t.subset[0], t.subset[10], t.subset[20]),
        (Subset::Main, Subset::Main, Subset::LegAir)
    );
    assert_eq!(
        (
            t.motion[0].as_str(),
            t.motion[10].as_str(),
            t.motion[29].as_str()
        ),
        ("supine_arm_sweep_right", "seated_still", "leg_air_left")
    );
    // Without MC dropout, no stds.
    let plain = FoldOutput {
        std_mm: None,
        ..out.clone()
    };
    let t2 = PredictionTable::from_output(&frames, &plain, &manifest()).unwrap();
    assert!(t2.std_mm.iter().all(|s| s.is_none()));
    // The Parquet file gives the same rows back.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("fold-x.parquet");
    t.write_parquet(&f).unwrap();
    assert_eq!(PredictionTable::read_parquet(&f).unwrap(), t);
}

#[test]
fn from_output_refuses_an_unknown_posture_code() {
    let (mut frames, out, _) = frames_and_output();
    frames.posture[1] = 7;
    let e = PredictionTable::from_output(&frames, &out, &manifest()).unwrap_err();
    assert!(e.to_string().contains("posture"), "{e}");
}
