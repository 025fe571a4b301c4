//! Execution: runs the planned units that are not cached. Units run in parallel
//! (`min(jobs, pending)` at once, each in its own rayon pool of `max(1, cores / running)` threads
//! so that a model's nested rayon stays inside its share); one unit's failure (error or panic) is
//! reported and the others go on. Each unit is locked ([`super::lock`]), computes in its
//! `<hash>.partial/` work folder (checkpoints survive an interruption and are reused), writes its
//! Parquet and JSON there, then its file manifest (`unit.json`, last), and is renamed into
//! `<hash>/` at the end: a result folder is whole or absent. A unit counts as cached only when its
//! folder verifies against its manifest; one that does not is reported and recomputed, and
//! publishing never deletes a finished unit: a verified folder already in place is kept (the work
//! folder is discarded), an unverified one is moved aside to `<hash>.bad-<n>/`. SIGINT sets a
//! flag that `Progress::cancelled` reports; a cancelled unit writes nothing. A second SIGINT exits
//! at once (130).
//!
//! Stages (`PoseModel::stage`, the kinematic pre-training) run once on the design participants
//! before the folds that need them, cached in `results/_stages/<name>-<hash>/` the same way. A
//! stage gets every main-set frame of the design participants (`data.train_stride` applies to
//! the folds only; the stage's own parameters, e.g. `pretrain.stride`, subsample).
//! Simulated datasets are materialised once into `data/sim-<hash>/` (or `$BEDPOSE_DATA_DIR`).

use super::lock::{lock_timeout_from_env, lock_wait, Holder, LockGuard};
use super::plan::{
    check_stage, plan_specs, sibling, DataRef, DataSource, PlannedStage, PlannedUnit,
};
use super::RunnerError;
use crate::core::test_hooks::{kill_point, pause_point_until};
use crate::data::{Dataset, FrameFilter, Frames, Posture, Subset, N_MARKERS};
use crate::models::{FoldInput, FoldOutput, ModelContext, Progress};
use crate::results::{PredictionTable, Showcase, UnitManifest, UnitRecord, Unverified};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Units at once; 0 = all cores.
    pub jobs: usize,
    pub results_root: PathBuf,
    /// Run exactly this unit (hash or unique prefix), cached or not.
    pub only_unit: Option<String>,
    /// No progress output at all.
    pub quiet: bool,
    /// How long a lock held from another host may show no sign of life before its unit fails;
    /// `None`: `BEDPOSE_LOCK_TIMEOUT`, else the default (see `lock`).
    pub lock_timeout: Option<Duration>,
    /// Only make the pending units' datasets and pre-training stages (a cluster's first job,
    /// before the array of units that need them).
    pub prepare_only: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            jobs: 0,
            results_root: PathBuf::from("results"),
            only_unit: None,
            quiet: false,
            lock_timeout: None,
            prepare_only: false,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum UnitStatus {
    /// Computed and written now.
    Done,
    /// Found complete in the cache (nothing done).
    Cached,
    Failed(String),
    /// Stopped by SIGINT (or never started because of it); nothing written.
    Interrupted,
    /// Its dataset and stage are ready; the unit itself was not run (`prepare_only`).
    Prepared,
}

#[derive(Clone, Debug)]
pub struct UnitOutcome {
    pub hash: String,
    pub spec_name: String,
    pub point_label: String,
    pub fold_id: String,
    pub dir: PathBuf,
    pub status: UnitStatus,
    pub seconds: f64,
}

#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub outcomes: Vec<UnitOutcome>,
    pub interrupted: bool,
}

impl RunSummary {
    fn count(&self, f: impl Fn(&UnitStatus) -> bool) -> usize {
        self.outcomes.iter().filter(|o| f(&o.status)).count()
    }
    pub fn n_done(&self) -> usize {
        self.count(|s| *s == UnitStatus::Done)
    }
    pub fn n_cached(&self) -> usize {
        self.count(|s| *s == UnitStatus::Cached)
    }
    pub fn n_failed(&self) -> usize {
        self.count(|s| matches!(s, UnitStatus::Failed(_)))
    }
    pub fn n_prepared(&self) -> usize {
        self.count(|s| *s == UnitStatus::Prepared)
    }
    pub fn n_interrupted(&self) -> usize {
        self.count(|s| *s == UnitStatus::Interrupted)
    }
    /// Every unit is done or cached.
    pub fn all_ok(&self) -> bool {
        self.n_failed() == 0 && self.n_interrupted() == 0 && !self.interrupted
    }
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    if INTERRUPTED.swap(true, Ordering::SeqCst) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(130) }
    }
}

/// Route SIGINT and SIGTERM to the cancellation flag (once per process).
pub fn install_signal_handler() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: the handler only touches an atomic and calls _exit.
        unsafe {
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        }
    });
}

/// Has SIGINT been received?
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Where progress goes: bars on a terminal, log lines otherwise, nothing when quiet.
pub struct Reporter {
    multi: Option<MultiProgress>,
    quiet: bool,
}

impl Reporter {
    pub fn new(quiet: bool) -> Self {
        let multi = (!quiet && std::io::stderr().is_terminal()).then(MultiProgress::new);
        Self { multi, quiet }
    }
    pub fn log(&self, msg: &str) {
        if self.quiet {
            return;
        }
        match &self.multi {
            Some(m) => {
                let _ = m.println(msg);
            }
            None => eprintln!("{msg}"),
        }
    }
    fn bar(&self, label: &str) -> Option<ProgressBar> {
        let m = self.multi.as_ref()?;
        let b = m.add(ProgressBar::new(1));
        let style =
            ProgressStyle::with_template("{prefix} {msg:>12} [{bar:30}] {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
        b.set_style(style.progress_chars("=> "));
        b.set_prefix(label.to_string());
        Some(b)
    }
}

/// `models::Progress` for one unit: a bar or log lines, and the SIGINT flag.
pub struct UnitProgress<'a> {
    bar: Option<ProgressBar>,
    label: String,
    rep: &'a Reporter,
}

impl Progress for UnitProgress<'_> {
    fn phase(&self, name: &str, len: u64) {
        match &self.bar {
            Some(b) => {
                b.set_length(len.max(1));
                b.set_position(0);
                b.set_message(name.to_string());
            }
            None => self.rep.log(&format!("{}: {name}", self.label)),
        }
    }
    fn inc(&self, n: u64) {
        if let Some(b) = &self.bar {
            b.inc(n);
        }
    }
    fn cancelled(&self) -> bool {
        interrupted()
    }
}

fn unit_label(u: &PlannedUnit) -> String {
    let point = if u.point_label.is_empty() {
        String::new()
    } else {
        format!(" [{}]", u.point_label)
    };
    format!("{}{} fold {} ({})", u.spec_name, point, u.fold_id, u.hash)
}

fn holder_msg(what: &str, h: &Holder, lock_timeout: Duration) -> String {
    if !h.host.is_empty() && h.host != super::lock::hostname() {
        format!(
            "{what}: locked by {}; waiting (given up after {:.0} s without a sign of life)",
            h.describe(),
            lock_timeout.as_secs_f64()
        )
    } else {
        format!("{what}: locked by {}; waiting", h.describe())
    }
}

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
    if out.pred_mm.iter().any(|v| !v.is_finite()) {
        return Err(UnitError::BadOutput("non-finite predictions".into()));
    }
    Ok(())
}

fn panic_msg(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into())
}

/// What [`publish`] did.
#[derive(Clone, Debug, PartialEq)]
enum Published {
    /// The work folder is now the finished folder.
    New,
    /// A finished folder that verifies was already in place (another process finished first):
    /// kept, and the work folder discarded.
    KeptExisting,
}

/// The first `<dir><tag><n>` (n = 1, 2, …) that does not exist.
fn free_sibling(dir: &Path, tag: &str) -> PathBuf {
    (1u64..)
        .map(|n| sibling(dir, &format!("{tag}{n}")))
        .find(|p| std::fs::symlink_metadata(p).is_err())
        .unwrap_or_else(|| sibling(dir, tag))
}

/// Move a finished work folder into place: `dir` appears whole. Never deletes a finished
/// folder: one already at `dir` that verifies (`check`) is kept and `partial` discarded; one that
/// does not verify is moved aside to `<dir>.bad-<n>` first.
fn publish(
    partial: &Path,
    dir: &Path,
    check: &dyn Fn(&Path) -> Result<(), Unverified>,
    rep: &Reporter,
    label: &str,
) -> Result<Published, UnitError> {
    for _ in 0..3 {
        if std::fs::symlink_metadata(dir).is_ok() {
            match check(dir) {
                Ok(()) => {
                    if let Err(e) = std::fs::remove_dir_all(partial) {
                        rep.log(&format!(
                            "{label}: could not remove {}: {e}",
                            partial.display()
                        ));
                    }
                    return Ok(Published::KeptExisting);
                }
                Err(why) => {
                    let aside = free_sibling(dir, ".bad-");
                    std::fs::rename(dir, &aside).map_err(io_err(dir))?;
                    rep.log(&format!(
                        "{label}: {} did not verify ({why}); moved it to {}",
                        dir.display(),
                        aside.display()
                    ));
                }
            }
        }
        match std::fs::rename(partial, dir) {
            Ok(()) => {
                if let Some(parent) = dir.parent() {
                    crate::core::fs::sync_dir(parent);
                }
                return Ok(Published::New);
            }
            // A folder appeared at `dir` meanwhile: look at it again.
            Err(e)
                if matches!(e.raw_os_error(), Some(libc::ENOTEMPTY) | Some(libc::EEXIST))
                    && std::fs::symlink_metadata(dir).is_ok() => {}
            Err(e) => {
                return Err(UnitError::Io {
                    path: dir.to_path_buf(),
                    source: e,
                })
            }
        }
    }
    Err(UnitError::Io {
        path: dir.to_path_buf(),
        source: std::io::Error::other("another folder keeps appearing in its place"),
    })
}

/// Remove temporary files a killed atomic write left in a work folder (`.tmp*`, as
/// `tempfile` names them), so that they are not published.
fn remove_stray_temporaries(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        let is_tmp = e
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(".tmp"));
        match e.file_type() {
            Ok(t) if t.is_dir() => remove_stray_temporaries(&p),
            Ok(t) if t.is_file() && is_tmp => {
                let _ = std::fs::remove_file(&p);
            }
            _ => {}
        }
    }
}

/// Write the file manifest of a finished work folder (last, just before publishing).
fn seal(partial: &Path, kind: &str, hash: &str) -> Result<(), UnitError> {
    remove_stray_temporaries(partial);
    UnitManifest::of_folder(partial, kind, hash, &super::code_version())?.write(partial)?;
    Ok(())
}

/// Why a unit or a stage did not finish.
#[derive(Debug, thiserror::Error)]
pub enum UnitError {
    #[error(transparent)]
    Model(#[from] crate::models::ModelError),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error("{path}: {source}")]
    Sim {
        path: PathBuf,
        source: crate::sim::SimError,
    },
    #[error(transparent)]
    Store(#[from] crate::results::StoreError),
    #[error(transparent)]
    Pool(#[from] crate::core::pool::PoolError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Lock {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: the dataset changed since it was planned")]
    DatasetChanged { path: PathBuf },
    #[error("the model panicked: {0}")]
    Panic(String),
    #[error("the model returned {0}")]
    BadOutput(String),
    #[error("empty fold: {train} training and {test} test frames")]
    EmptyFold { train: usize, test: usize },
    #[error("encoding the stage record: {0}")]
    Encode(#[from] serde_json::Error),
    #[error("interrupted")]
    Interrupted,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> UnitError + '_ {
    move |source| UnitError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Run a stage once (locked, atomic); Ok when its folder is complete.
fn run_stage(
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
    let started = super::provenance::utc_now();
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
        "provenance": super::provenance::collect(threads, started, t0.elapsed().as_secs_f64()),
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

/// Run one unit (locked, atomic).
fn run_unit(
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
    let train = Frames::gather(
        ds,
        &u.train,
        FrameFilter {
            stride: u.spec.data.train_stride,
            main: true,
            uncertainty_sets: false,
        },
    )?;
    let test = Frames::gather(
        ds,
        &u.test,
        FrameFilter {
            stride: u.spec.data.test_stride,
            main: true,
            uncertainty_sets: true,
        },
    )?;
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
    let started = super::provenance::utc_now();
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
        code_version: super::code_version(),
        spec: u.spec.to_json(),
        provenance: super::provenance::collect(threads, started, wall),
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
    let check = |d: &Path| super::plan::check_unit(d, &u.hash, &u.fold_id);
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

fn outcome(u: &PlannedUnit, status: UnitStatus, seconds: f64) -> UnitOutcome {
    UnitOutcome {
        hash: u.hash.clone(),
        spec_name: u.spec_name.clone(),
        point_label: u.point_label.clone(),
        fold_id: u.fold_id.clone(),
        dir: u.dir.clone(),
        status,
        seconds,
    }
}

/// Plan `spec_paths` and run every unit that is not cached (or exactly `opts.only_unit`).
/// Bad input (specs, datasets, an unknown unit) is an `Err`; failures of units are in the summary.
pub fn run_specs(spec_paths: &[PathBuf], opts: &RunOptions) -> Result<RunSummary, RunnerError> {
    install_signal_handler();
    let units = plan_specs(spec_paths, &opts.results_root)?;
    let selected: Vec<PlannedUnit> = match &opts.only_unit {
        Some(h) => vec![super::plan::find_unit(&units, h)?.clone()],
        None => units,
    };
    let rep = Reporter::new(opts.quiet);
    run_units(&selected, opts, &rep)
}

/// Run planned units (see [`run_specs`]).
pub fn run_units(
    units: &[PlannedUnit],
    opts: &RunOptions,
    rep: &Reporter,
) -> Result<RunSummary, RunnerError> {
    install_signal_handler();
    let lock_timeout = match opts.lock_timeout {
        Some(t) => t,
        None => lock_timeout_from_env().map_err(|msg| RunnerError::Data {
            path: PathBuf::from("BEDPOSE_LOCK_TIMEOUT"),
            msg,
        })?,
    };
    let mut slots: Vec<Option<UnitOutcome>> = vec![None; units.len()];
    let mut pending: Vec<usize> = Vec::new();
    for (i, u) in units.iter().enumerate() {
        match u.cache_check() {
            Ok(()) => {
                rep.log(&format!("{}: cached", unit_label(u)));
                slots[i] = Some(outcome(u, UnitStatus::Cached, 0.0));
            }
            Err(why) => {
                if why != Unverified::Absent {
                    rep.log(&format!("unit {}: {why}; recomputing", u.hash));
                }
                pending.push(i);
            }
        }
    }
    let cores = crate::core::pool::available_cores();
    let jobs = if opts.jobs == 0 { cores } else { opts.jobs };
    let running = jobs.min(pending.len()).max(1);
    let threads = (cores / running).max(1);

    // Datasets, once each (BTreeMap: deterministic order).
    let mut datasets: BTreeMap<PathBuf, Result<Arc<Dataset>, Arc<UnitError>>> = BTreeMap::new();
    for &i in &pending {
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
    // Stages, once each, before the folds that need them.
    let mut stages: BTreeMap<PathBuf, Result<(), Arc<UnitError>>> = BTreeMap::new();
    for &i in &pending {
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

    if opts.prepare_only {
        for &i in &pending {
            let u = &units[i];
            let status = match (
                datasets.get(&u.data.dir),
                u.stage.as_ref().and_then(|st| stages.get(&st.dir)),
            ) {
                (Some(Err(e)), _) => UnitStatus::Failed(format!("dataset: {e}")),
                (_, Some(Err(e))) if matches!(**e, UnitError::Interrupted) => {
                    UnitStatus::Interrupted
                }
                (_, Some(Err(e))) => UnitStatus::Failed(format!("stage: {e}")),
                _ => UnitStatus::Prepared,
            };
            slots[i] = Some(outcome(u, status, 0.0));
        }
    }
    let pending: Vec<usize> = if opts.prepare_only {
        Vec::new()
    } else {
        pending
    };
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(usize, UnitStatus, f64)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..running {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&i) = pending.get(k) else { break };
                let u = &units[i];
                let t0 = Instant::now();
                let status = match (
                    datasets.get(&u.data.dir),
                    u.stage.as_ref().map(|st| (st, stages.get(&st.dir))),
                ) {
                    (Some(Err(e)), _) => UnitStatus::Failed(format!("dataset: {e}")),
                    (_, Some((_, Some(Err(e))))) if matches!(**e, UnitError::Interrupted) => {
                        UnitStatus::Interrupted
                    }
                    (_, Some((_, Some(Err(e))))) => UnitStatus::Failed(format!("stage: {e}")),
                    (Some(Ok(ds)), st) => run_unit(
                        u,
                        ds,
                        st.map(|(st, _)| st.dir.as_path()),
                        threads,
                        rep,
                        lock_timeout,
                    ),
                    (None, _) => UnitStatus::Failed(format!(
                        "dataset {}: not prepared",
                        u.data.dir.display()
                    )),
                };
                match &status {
                    UnitStatus::Failed(e) => rep.log(&format!("{}: FAILED: {e}", unit_label(u))),
                    UnitStatus::Interrupted => {
                        rep.log(&format!("{}: interrupted (nothing written)", unit_label(u)))
                    }
                    UnitStatus::Cached => rep.log(&format!(
                        "{}: cached (finished by another run)",
                        unit_label(u)
                    )),
                    UnitStatus::Done | UnitStatus::Prepared => {}
                }
                if let Ok(mut r) = results.lock() {
                    r.push((i, status, t0.elapsed().as_secs_f64()));
                }
            });
        }
    });
    for (i, status, secs) in results.into_inner().unwrap_or_default() {
        slots[i] = Some(outcome(&units[i], status, secs));
    }
    let outcomes: Vec<UnitOutcome> = slots
        .into_iter()
        .enumerate()
        .map(|(i, o)| o.unwrap_or_else(|| outcome(&units[i], UnitStatus::Interrupted, 0.0)))
        .collect();
    Ok(RunSummary {
        outcomes,
        interrupted: interrupted(),
    })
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
