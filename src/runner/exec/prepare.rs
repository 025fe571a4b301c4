//! What the units need before they run: their datasets (simulated once, under a lock, or
//! loaded and checked against the plan) and their pre-training stages (run once on the design
//! participants, locked and atomic).

use super::publish::{publish, seal, Published};
use super::{
    holder_msg, interrupted, io_err, panic_msg, Datasets, Reporter, Stages, UnitError, UnitProgress,
};
use crate::data::{Dataset, FrameFilter, Frames};
use crate::models::ModelContext;
use crate::results::Unverified;
use crate::runner::lock::lock_wait;
use crate::runner::plan::{check_stage, sibling, DataRef, DataSource, PlannedStage, PlannedUnit};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Make sure a unit's dataset is on disk (simulating it once, under a lock) and load it.
pub fn ensure_dataset(
    d: &DataRef,
    rep: &Reporter,
    lock_timeout: Duration,
) -> Result<Dataset, UnitError> {
    match &d.source {
        DataSource::Simulated(params) => {
            // One simulating process per dataset; the others wait and then load it.
            let _lock = lock_wait(
                &sibling(&d.dir, ".lock"),
                &|h| rep.log(&holder_msg(&d.dir.display().to_string(), h, lock_timeout)),
                &interrupted,
                lock_timeout,
            )
            .map_err(|source| UnitError::Lock {
                path: d.dir.clone(),
                source,
            })?
            .ok_or(UnitError::Interrupted)?;
            if !d.dir.join("manifest.toml").is_file() {
                rep.log(&format!(
                    "simulating preset {} ({}) into {}",
                    params.preset,
                    &d.hash[..16.min(d.hash.len())],
                    d.dir.display()
                ));
            }
            crate::sim::materialise(params, &d.dir).map_err(|source| UnitError::Sim {
                path: d.dir.clone(),
                source,
            })
        }
        DataSource::Folder => {
            let ds = Dataset::load(&d.dir)?;
            if ds.manifest.content_hash() != d.hash {
                return Err(UnitError::DatasetChanged {
                    path: d.dir.clone(),
                });
            }
            Ok(ds)
        }
    }
}

/// The dataset of every pending unit, made or loaded once each (a failure is logged and kept
/// for the units that need it).
pub(super) fn datasets(
    units: &[PlannedUnit],
    pending: &[usize],
    rep: &Reporter,
    lock_timeout: Duration,
) -> Datasets {
    let mut datasets: Datasets = BTreeMap::new();
    for &i in pending {
        let d = &units[i].data;
        if !datasets.contains_key(&d.dir) {
            let r = ensure_dataset(d, rep, lock_timeout)
                .map(Arc::new)
                .map_err(Arc::new);
            if let Err(e) = &r {
                rep.log(&format!("dataset {}: {e}", d.dir.display()));
            }
            datasets.insert(d.dir.clone(), r);
        }
    }
    datasets
}

/// The stage of every pending unit that needs one, run once each on `cores` threads before the
/// folds (a failure is logged and kept for the units that need it).
pub(super) fn stages(
    units: &[PlannedUnit],
    pending: &[usize],
    datasets: &Datasets,
    cores: usize,
    rep: &Reporter,
    lock_timeout: Duration,
) -> Stages {
    let mut stages: Stages = BTreeMap::new();
    for &i in pending {
        let u = &units[i];
        let Some(st) = &u.stage else { continue };
        if stages.contains_key(&st.dir) {
            continue;
        }
        let r = match datasets.get(&u.data.dir) {
            Some(Ok(ds)) => run_stage(st, u, ds, cores, rep, lock_timeout).map_err(Arc::new),
            Some(Err(e)) => Err(e.clone()),
            None => continue,
        };
        if let Err(e) = &r {
            rep.log(&format!(
                "stage {} ({}): failed: {e}",
                st.spec.name, st.hash
            ));
        }
        stages.insert(st.dir.clone(), r);
    }
    stages
}

/// Run a stage once (locked, atomic); Ok when its folder is complete.
pub(super) fn run_stage(
    st: &PlannedStage,
    u: &PlannedUnit,
    ds: &Dataset,
    threads: usize,
    rep: &Reporter,
    lock_timeout: Duration,
) -> Result<(), UnitError> {
    let label = format!("stage {} ({})", st.spec.name, st.hash);
    let Some(_lock) = lock_wait(
        &sibling(&st.dir, ".lock"),
        &|h| rep.log(&holder_msg(&label, h, lock_timeout)),
        &interrupted,
        lock_timeout,
    )
    .map_err(|source| UnitError::Lock {
        path: st.dir.clone(),
        source,
    })?
    else {
        return Err(UnitError::Interrupted);
    };
    match st.cache_check() {
        Ok(()) => return Ok(()),
        Err(Unverified::Absent) => {}
        Err(why) => rep.log(&format!("stage {}: {why}; recomputing", st.hash)),
    }
    let partial = sibling(&st.dir, ".partial");
    std::fs::create_dir_all(&partial).map_err(io_err(&partial))?;
    // Every main-set frame of the design participants: the model's own stage parameters (e.g.
    // `pretrain.stride`) subsample them; `data.train_stride` applies to the folds only.
    let frames = Frames::gather(
        ds,
        &st.participants,
        FrameFilter {
            stride: 1,
            main: true,
            uncertainty_sets: false,
        },
    )?;
    let model = u.spec.model.build();
    let progress = UnitProgress {
        bar: rep.bar(&label),
        label: label.clone(),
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
        stage_dir: None,
        showcase: &[],
        trained_dir: None,
    };
    rep.log(&format!(
        "{label}: start on participants {:?} ({} frames)",
        st.participants,
        frames.len()
    ));
    let t0 = Instant::now();
    let started = crate::runner::provenance::utc_now();
    let res = crate::core::pool::install(threads, || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            model.run_stage(&frames, &ctx)
        }))
    })?
    .map_err(|p| UnitError::Panic(panic_msg(p)))?;
    if let Some(b) = &progress.bar {
        b.finish_and_clear();
    }
    if interrupted() {
        return Err(UnitError::Interrupted);
    }
    let info = res?;
    let rec = serde_json::json!({
        "name": st.spec.name,
        "hash": st.hash,
        "identity": st.spec.identity,
        "participants": st.participants,
        "n_frames": frames.len(),
        "info": info,
        "provenance": crate::runner::provenance::collect(threads, started, t0.elapsed().as_secs_f64()),
    });
    let text = serde_json::to_string_pretty(&rec)?;
    let stage_json = partial.join("stage.json");
    crate::core::write_atomic(&stage_json, text.as_bytes()).map_err(io_err(&stage_json))?;
    seal(&partial, "stage", &st.hash)?;
    let check = |d: &Path| check_stage(d, &st.hash);
    if publish(&partial, &st.dir, &check, rep, &label)? == Published::KeptExisting {
        rep.log(&format!(
            "{label}: finished by another run meanwhile; kept its folder"
        ));
    }
    rep.log(&format!(
        "{label}: done in {:.1} s",
        t0.elapsed().as_secs_f64()
    ));
    Ok(())
}
