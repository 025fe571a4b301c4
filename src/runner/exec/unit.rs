//! One unit: its frames gathered, the model run on the fold in the unit's own thread pool
//! (locked, in its work folder; a panic is the unit's failure), the output checked, the
//! prediction table, the unit record and the showcase frames written, and the folder published.

use super::publish::{publish, seal, Published};
use super::{
    holder_msg, interrupted, io_err, panic_msg, unit_label, Reporter, UnitError, UnitProgress,
    UnitStatus,
};
use crate::core::test_hooks::{kill_point, pause_point_until};
use crate::data::{Dataset, Frames, Posture, Subset, N_MARKERS};
use crate::models::{FoldInput, FoldOutput, ModelContext};
use crate::results::{PredictionTable, Showcase, UnitRecord};
use crate::runner::lock::{lock_wait, LockGuard};
use crate::runner::plan::{sibling, PlannedUnit};
use std::path::Path;
use std::time::{Duration, Instant};

/// Run one unit (locked, atomic).
pub(super) fn run_unit(
    u: &PlannedUnit,
    ds: &Dataset,
    stage_dir: Option<&Path>,
    threads: usize,
    rep: &Reporter,
    lock_timeout: Duration,
) -> UnitStatus {
    let label = unit_label(u);
    if interrupted() {
        return UnitStatus::Interrupted;
    }
    let lock_unit = |path: &Path| -> Result<LockGuard, UnitStatus> {
        match lock_wait(
            path,
            &|h| rep.log(&holder_msg(&label, h, lock_timeout)),
            &interrupted,
            lock_timeout,
        ) {
            Ok(Some(g)) => Ok(g),
            Ok(None) => Err(UnitStatus::Interrupted),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                Err(UnitStatus::Failed(e.to_string()))
            }
            Err(e) => Err(UnitStatus::Failed(format!("{}: {e}", path.display()))),
        }
    };
    let lock = match lock_unit(&u.lock_path()) {
        Ok(g) => g,
        Err(status) => return status,
    };
    if u.is_cached() {
        return UnitStatus::Cached;
    }
    // Units that share a training (they differ only in evaluation-only keys) run one at a
    // time: the first trains, the others find its weights.
    let _trained_lock = match &u.trained_dir {
        None => None,
        Some(d) => {
            let lock_path = sibling(d, ".lock");
            if let Some(parent) = lock_path.parent() {
                if let Err(e) = std::fs::create_dir_all(parent) {
                    return UnitStatus::Failed(format!("{}: {e}", parent.display()));
                }
            }
            match lock_unit(&lock_path) {
                Ok(g) => Some(g),
                Err(status) => return status,
            }
        }
    };
    let status = match compute_unit(u, ds, stage_dir, threads, rep, &label) {
        Ok(Published::New) => UnitStatus::Done,
        Ok(Published::KeptExisting) => UnitStatus::Cached,
        Err(_) if interrupted() => UnitStatus::Interrupted,
        Err(e) => UnitStatus::Failed(e.to_string()),
    };
    drop(lock);
    status
}

fn compute_unit(
    u: &PlannedUnit,
    ds: &Dataset,
    stage_dir: Option<&Path>,
    threads: usize,
    rep: &Reporter,
    label: &str,
) -> Result<Published, UnitError> {
    let partial = u.partial_dir();
    std::fs::create_dir_all(&partial).map_err(io_err(&partial))?;
    let train = Frames::gather(ds, &u.train, u.train_filter())?;
    let test = Frames::gather(ds, &u.test, u.test_filter())?;
    if train.is_empty() || test.is_empty() {
        return Err(UnitError::EmptyFold {
            train: train.len(),
            test: test.len(),
        });
    }
    let picks = pick_showcase(&test);
    let model = u.spec.model.build();
    let progress = UnitProgress {
        bar: rep.bar(label),
        label: label.to_string(),
        rep,
    };
    let ctx = ModelContext {
        seed: u.spec.seed,
        mat: &ds.manifest.mat,
        augment: &u.spec.augment,
        train: &u.spec.train,
        work_dir: &partial,
        threads,
        progress: &progress,
        stage_dir,
        showcase: &picks,
        trained_dir: u.trained_dir.as_deref(),
    };
    if progress.bar.is_none() {
        rep.log(&format!(
            "{label}: start ({} train, {} test frames, {threads} threads)",
            train.len(),
            test.len()
        ));
    }
    let started = crate::runner::provenance::utc_now();
    let t0 = Instant::now();
    let res = crate::core::pool::install(threads, || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            model.run_fold(
                &FoldInput {
                    train: &train,
                    test: &test,
                },
                &ctx,
            )
        }))
    })?;
    if let Some(b) = &progress.bar {
        b.finish_and_clear();
    }
    let out = res.map_err(|p| UnitError::Panic(panic_msg(p)))??;
    pause_point_until("unit-computed", interrupted);
    if interrupted() {
        return Err(UnitError::Interrupted);
    }
    check_output(&out, test.len())?;
    let wall = t0.elapsed().as_secs_f64();
    let table = PredictionTable::from_output(&test, &out, &ds.manifest)?;
    let record = UnitRecord {
        hash: u.hash.clone(),
        spec_name: u.spec_name.clone(),
        point: u.point_label.clone(),
        fold_id: u.fold_id.clone(),
        model_kind: u.spec.model.kind().to_string(),
        profile: u.spec.profile.clone(),
        description: u.spec.description.clone(),
        train_participants: u.train.clone(),
        test_participants: u.test.clone(),
        n_train_frames: train.len(),
        n_test_frames: test.len(),
        epochs: (!out.loss_curve.is_empty()).then_some(out.loss_curve.len()),
        seed: u.spec.seed,
        dataset_hash: u.data.hash.clone(),
        dataset_kind: u.data.kind().to_string(),
        dataset_source: ds.manifest.source.clone(),
        code_version: crate::runner::code_version(),
        spec: u.spec.to_json(),
        provenance: crate::runner::provenance::collect(threads, started, wall),
        loss_curve: out.loss_curve.clone(),
        timings: out.timings,
        info: out.info.clone(),
        showcase: showcases(&test, &out, &picks, ds),
    };
    table.write_parquet(&partial.join(format!("fold-{}.parquet", u.fold_id)))?;
    kill_point("unit-parquet");
    record.write(&partial.join(format!("fold-{}.json", u.fold_id)))?;
    kill_point("unit-record");
    seal(&partial, "unit", &u.hash)?;
    kill_point("unit-manifest");
    let check = |d: &Path| crate::runner::plan::check_unit(d, &u.hash, &u.fold_id);
    let published = publish(&partial, &u.dir, &check, rep, label)?;
    if published == Published::KeptExisting {
        return Ok(published);
    }
    let mpjpe = if table.is_empty() {
        f64::NAN
    } else {
        table.error_mm.iter().sum::<f64>() / table.len() as f64
    };
    rep.log(&format!(
        "{label}: done in {wall:.1} s, MPJPE {mpjpe:.1} mm"
    ));
    Ok(published)
}

/// Deterministic showcase frames: 2 supine and 2 seated main-set frames, 1 leg-in-air frame.
pub fn pick_showcase(test: &Frames) -> Vec<usize> {
    let mut out = Vec::new();
    let cats: [(&dyn Fn(usize) -> bool, usize); 3] = [
        (
            &|i| test.subset[i] == Subset::Main as u8 && test.posture[i] == Posture::Supine as u8,
            2,
        ),
        (
            &|i| test.subset[i] == Subset::Main as u8 && test.posture[i] == Posture::Seated as u8,
            2,
        ),
        (&|i| test.subset[i] == Subset::LegAir as u8, 1),
    ];
    for (pred, n) in cats {
        let idx: Vec<usize> = (0..test.len()).filter(|&i| pred(i)).collect();
        for k in 0..n.min(idx.len()) {
            let i = idx[idx.len() * (k + 1) / (n + 1)];
            if !out.contains(&i) {
                out.push(i);
            }
        }
    }
    out
}

fn showcases(test: &Frames, out: &FoldOutput, picks: &[usize], ds: &Dataset) -> Vec<Showcase> {
    let (rows, cols) = (test.pressure.shape()[1], test.pressure.shape()[2]);
    picks
        .iter()
        .map(|&i| {
            let xyz = |a: &ndarray::Array3<f32>, j: usize, scale: f32| {
                [
                    a[[i, j, 0]] * scale,
                    a[[i, j, 1]] * scale,
                    a[[i, j, 2]] * scale,
                ]
            };
            let (extra_joint_names, extra_pred_mm) = match &out.extra_joints {
                Some((names, a)) => (
                    names.clone(),
                    (0..a.shape()[1]).map(|j| xyz(a, j, 1.0)).collect(),
                ),
                None => (Vec::new(), Vec::new()),
            };
            Showcase {
                participant: test.participant[i],
                frame: test.frame_index[i],
                posture: Posture::from_code(test.posture[i])
                    .map(|p| p.name())
                    .unwrap_or("unknown")
                    .to_string(),
                motion: ds.manifest.motion_name(test.motion[i]).to_string(),
                pressure: test
                    .pressure
                    .index_axis(ndarray::Axis(0), i)
                    .iter()
                    .copied()
                    .collect(),
                rows,
                cols,
                gt_mm: (0..N_MARKERS)
                    .map(|j| xyz(&test.markers_m, j, 1000.0))
                    .collect(),
                pred_mm: (0..N_MARKERS).map(|j| xyz(&out.pred_mm, j, 1.0)).collect(),
                extra_joint_names,
                extra_pred_mm,
                mc: out.mc_samples.iter().find(|m| m.test_index == i).cloned(),
            }
        })
        .collect()
}

fn check_output(out: &FoldOutput, n: usize) -> Result<(), UnitError> {
    if out.pred_mm.shape() != [n, N_MARKERS, 3] {
        return Err(UnitError::BadOutput(format!(
            "predictions of shape {:?}, expected [{n}, {N_MARKERS}, 3]",
            out.pred_mm.shape()
        )));
    }
    if let Some(s) = &out.std_mm {
        if s.shape() != [n, N_MARKERS] {
            return Err(UnitError::BadOutput(format!(
                "std_mm of shape {:?}, expected [{n}, {N_MARKERS}]",
                s.shape()
            )));
        }
    }
    if let Some((names, a)) = &out.extra_joints {
        if a.shape() != [n, names.len(), 3] {
            return Err(UnitError::BadOutput(format!(
                "extra joints of shape {:?}, expected [{n}, {}, 3]",
                a.shape(),
                names.len()
            )));
        }
    }
    if let Some(e) = &out.exact_pred_mm {
        if e.shape() != out.pred_mm.shape() || e.iter().any(|v| !v.is_finite()) {
            return Err(UnitError::BadOutput(format!(
                "exact predictions of shape {:?} (or not finite), expected [{n}, {N_MARKERS}, 3]",
                e.shape()
            )));
        }
    }
    if out.pred_mm.iter().any(|v| !v.is_finite()) {
        return Err(UnitError::BadOutput("non-finite predictions".into()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array3};

    #[test]
    fn showcase_picks_are_deterministic_and_per_posture() {
        let n = 20;
        let mut f = Frames {
            pressure: Array3::zeros((n, 2, 2)),
            markers_m: Array3::zeros((n, N_MARKERS, 3)),
            ..Default::default()
        };
        f.posture = Array1::from_shape_fn(n, |i| if i < 10 { 0 } else { 1 });
        f.subset = Array1::from_shape_fn(n, |i| if i >= 18 { 1 } else { 0 });
        let p = pick_showcase(&f);
        assert_eq!(p, pick_showcase(&f));
        assert_eq!(p.len(), 5);
        assert_eq!(
            p.iter()
                .filter(|&&i| f.posture[i] == 0 && f.subset[i] == 0)
                .count(),
            2
        );
        assert_eq!(
            p.iter()
                .filter(|&&i| f.posture[i] == 1 && f.subset[i] == 0)
                .count(),
            2
        );
        assert_eq!(p.iter().filter(|&&i| f.subset[i] == 1).count(), 1);
        f.subset.fill(0);
        f.posture.fill(0);
        assert_eq!(pick_showcase(&f).len(), 2);
    }

    #[test]
    fn output_shapes_are_checked() {
        let mut out = FoldOutput {
            pred_mm: Array3::zeros((3, N_MARKERS, 3)),
            ..Default::default()
        };
        assert!(check_output(&out, 3).is_ok());
        assert!(check_output(&out, 4)
            .unwrap_err()
            .to_string()
            .contains("[4, 10, 3]"));
        out.pred_mm[[0, 0, 0]] = f32::NAN;
        assert!(check_output(&out, 3)
            .unwrap_err()
            .to_string()
            .contains("non-finite"));
    }
}
