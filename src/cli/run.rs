//! `bedpose run <spec>…`: run the units that are not cached yet, folds in parallel
//! (`--jobs`, default all cores), a bar per unit on a terminal and log lines otherwise. One
//! unit's failure does not stop the others; the exit code is 1 when any unit failed or the run
//! was interrupted (SIGINT; finished units are kept, the next run resumes), 2 on bad input.
//! `--unit <hash>` runs exactly one unit into the shared results folder.

use super::CliError;
use bedpose::runner::{run_specs, RunOptions, UnitStatus};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Spec files (TOML).
    #[arg(required = true)]
    pub specs: Vec<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// Units at once (0 = all cores); each gets cores / running threads.
    #[arg(long, short = 'j', default_value_t = 0)]
    pub jobs: usize,
    /// Run exactly this unit (its hash, or a unique prefix, from `bedpose plan`).
    #[arg(long)]
    pub unit: Option<String>,
    /// No progress output.
    #[arg(long, short = 'q')]
    pub quiet: bool,
    /// Seconds to wait for a unit's lock held from another host that shows no sign of life
    /// (no heartbeat) before that unit fails naming the lock and its holder [default:
    /// BEDPOSE_LOCK_TIMEOUT, else 600]. A live holder on this host is always waited for.
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
    pub lock_timeout: Option<std::time::Duration>,
    /// Only make the datasets and pre-training stages that the pending units need (the first
    /// job of a cluster run, before the array of units); no unit runs.
    #[arg(long, conflicts_with = "unit")]
    pub prepare_only: bool,
}

/// A number of seconds ≥ 0 (fractions allowed).
fn parse_seconds(s: &str) -> Result<std::time::Duration, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v >= 0.0)
        .map(std::time::Duration::from_secs_f64)
        .ok_or_else(|| format!("expected a number of seconds (>= 0), got `{s}`"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let opts = RunOptions {
        jobs: args.jobs,
        results_root: args.results.clone(),
        only_unit: args.unit.clone(),
        quiet: args.quiet,
        lock_timeout: args.lock_timeout,
        prepare_only: args.prepare_only,
    };
    let summary = run_specs(&args.specs, &opts)?;
    if args.prepare_only {
        println!(
            "{} units: {} prepared (datasets and stages ready), {} cached, {} failed, {} interrupted",
            summary.outcomes.len(),
            summary.n_prepared(),
            summary.n_cached(),
            summary.n_failed(),
            summary.n_interrupted()
        );
    }
    let (done, cached, failed, stopped) = (
        summary.n_done(),
        summary.n_cached(),
        summary.n_failed(),
        summary.n_interrupted(),
    );
    if !args.prepare_only {
        println!(
            "{} units: {done} run, {cached} cached, {failed} failed, {stopped} interrupted",
            summary.outcomes.len()
        );
    }
    for o in &summary.outcomes {
        if let UnitStatus::Failed(e) = &o.status {
            println!(
                "failed: {} fold {} ({}): {e}",
                o.spec_name, o.fold_id, o.hash
            );
        }
    }
    if summary.all_ok() {
        Ok(())
    } else if summary.interrupted {
        Err(CliError::Interrupted.into())
    } else {
        Err(CliError::UnitsFailed {
            failed,
            total: summary.outcomes.len(),
        }
        .into())
    }
}
