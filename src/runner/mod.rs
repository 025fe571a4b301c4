//! The fold runner (docs/cache.md): planning, hashing, the results cache,
//! parallel execution and provenance.
//!
//! - [`plan`]: a spec file's points × folds become *units*, each with a content hash; nothing runs.
//! - [`exec`]: runs the units not yet cached, in parallel (rayon), each in its own thread pool,
//!   locked (one writer per unit), atomic (a unit's folder appears whole or not at all),
//!   resumable (an interrupted unit's work folder, `<hash>.partial/`, is reused).
//! - [`lock`]: per-unit lock files (`O_EXCL`, pid + host, stale when the pid is dead on this host).
//! - [`provenance`]: git revision and dirty flag, crate versions, host, threads, peak memory.
//! - [`collect`]: the stored folds of specs or results folders, loaded for a report.
//!
//! The code version in a unit's hash is `CARGO_PKG_VERSION` plus [`RESULTS_EPOCH`], *not* the git
//! revision: a docs commit must not invalidate the cache. Bump `RESULTS_EPOCH` in a change that
//! alters results (it also re-keys the simulated datasets in `data/sim-<hash>/`). The git revision and dirty flag are recorded in each unit's provenance only.
//!
//! Folds follow docs/original-code.md §7.1: leave-one-participant-out over the cross-validation
//! participants, training on the *other cross-validation participants only* (the design
//! participants are not in the training set of any fold); the `design` scheme trains on the
//! design participants except `design_test` and tests on it ("leave_out 4").

pub mod collect;
pub mod emit;
pub mod evaluate;
pub mod exec;
pub mod lock;
pub mod plan;
pub mod provenance;

pub use exec::{run_specs, RunOptions, RunSummary, UnitOutcome, UnitStatus};
pub use plan::{plan_specs, PlannedStage, PlannedUnit};

use std::path::PathBuf;

/// Bump when a change alters results: every cached unit is then recomputed.
pub const RESULTS_EPOCH: u32 = 2;

/// The code version that enters every unit hash: `<crate version>+epoch<RESULTS_EPOCH>`.
pub fn code_version() -> String {
    format!("{}+epoch{}", env!("CARGO_PKG_VERSION"), RESULTS_EPOCH)
}

/// Errors of the runner. `is_input()` tells bad input (exit 2) from a failed run (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    #[error(transparent)]
    Spec(#[from] crate::spec::SpecError),
    #[error("{path}: {msg}")]
    Data { path: PathBuf, msg: String },
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    #[error("no pending or cached unit has hash `{0}` (see `bedpose plan`)")]
    NoSuchUnit(String),
    #[error("unit hash prefix `{0}` is ambiguous: {1}")]
    AmbiguousUnit(String, String),
    #[error(transparent)]
    Store(#[from] crate::results::StoreError),
    #[error(transparent)]
    Pool(#[from] crate::core::pool::PoolError),
    /// An outside predictions file that cannot be scored (the message names file, row, column).
    #[error("{0}")]
    Predictions(String),
}

impl RunnerError {
    pub fn io(path: impl Into<PathBuf>, e: impl std::fmt::Display) -> Self {
        Self::Io {
            path: path.into(),
            msg: e.to_string(),
        }
    }
    /// Bad input (a spec, a dataset, a unit hash) rather than a failure while running.
    pub fn is_input(&self) -> bool {
        match self {
            Self::Store(e) => e.is_input(),
            other => matches!(
                other,
                Self::Spec(_)
                    | Self::Data { .. }
                    | Self::NoSuchUnit(_)
                    | Self::AmbiguousUnit(..)
                    | Self::Predictions(_)
            ),
        }
    }
}
