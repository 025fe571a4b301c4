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
//!
//! Here: the options, outcomes, progress and errors of a run, and the scheduling of its units;
//! `prepare` makes the datasets and runs the stages, `unit` computes one unit, `publish` moves a
//! finished work folder into place.

mod prepare;
mod publish;
mod unit;

pub use prepare::ensure_dataset;
pub use unit::pick_showcase;

use unit::run_unit;

use super::lock::{lock_timeout_from_env, Holder};
use super::plan::{plan_specs, PlannedUnit};
use super::RunnerError;
use crate::data::Dataset;
use crate::models::Progress;
use crate::results::Unverified;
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

fn panic_msg(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into())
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

/// The datasets of the pending units, by folder, each made or loaded once (a `BTreeMap`:
/// deterministic order).
type Datasets = BTreeMap<PathBuf, Result<Arc<Dataset>, Arc<UnitError>>>;
/// The pre-training stages of the pending units, by folder, each run once.
type Stages = BTreeMap<PathBuf, Result<(), Arc<UnitError>>>;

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
    let datasets = prepare::datasets(units, &pending, rep, lock_timeout);
    // Stages, once each, before the folds that need them.
    let stages = prepare::stages(units, &pending, &datasets, cores, rep, lock_timeout);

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
                let status = run_pending(u, &datasets, &stages, threads, rep, lock_timeout);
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

/// Run one pending unit on its prepared dataset and stage, or fail it with the reason they are
/// missing; a status other than done is logged.
fn run_pending(
    u: &PlannedUnit,
    datasets: &Datasets,
    stages: &Stages,
    threads: usize,
    rep: &Reporter,
    lock_timeout: Duration,
) -> UnitStatus {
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
        (None, _) => UnitStatus::Failed(format!("dataset {}: not prepared", u.data.dir.display())),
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
    status
}
