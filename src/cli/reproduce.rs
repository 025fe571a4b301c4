//! `bedpose reproduce [--profile quick|quick-v2|quick-v1|full]`: the paper from nothing, in one command. It runs
//! every spec of `experiments/<profile>/` through the runner (which simulates the study on first
//! use and caches every finished fold), then writes the report to `paper-figures/`, with its
//! browsable page `index.html` (unless `--no-html`).
//!
//! It is deliberately a composition of the public verbs (`run`, then `report`) so that what it
//! does is exactly what a user can do by hand, step by step.

use super::{Cli, CliError};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// `quick`: every method on a CPU budget, all ten folds (minutes; the tables say so on their
    /// face). `quick-v2`: the previous quick budget (three folds) on the second version of the
    /// simulated study; `quick-v1`: the quick budget on the first. `full`: the paper's settings
    /// (300 epochs per network and fold: hours on a GPU).
    #[arg(long, default_value = "quick", value_parser = ["quick", "quick-v2", "quick-v1", "full"])]
    pub profile: String,
    /// Folder of the experiment specs; the profile's subfolder is used.
    #[arg(long, default_value = "experiments")]
    pub experiments: PathBuf,
    /// Where the cached fold results live.
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// Where the tables and figures go.
    #[arg(long, default_value = "paper-figures")]
    pub out: PathBuf,
    /// Units run at once (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Only report what is already cached (no training).
    #[arg(long)]
    pub report_only: bool,
    /// Do not write the browsable page (index.html); it is written by default.
    #[arg(long)]
    pub no_html: bool,
}

/// The spec folder of a profile (`full` is the paper's settings, kept in `experiments/paper/`).
pub fn profile_dir(experiments: &Path, profile: &str) -> PathBuf {
    experiments.join(if profile == "full" { "paper" } else { profile })
}

/// The profile's specs, sorted by file name so that the order is stable.
pub fn profile_specs(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        CliError::arg(format!(
            "{}: cannot read the experiment folder: {e}",
            dir.display()
        ))
    })?;
    let mut specs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    if specs.is_empty() {
        return Err(CliError::arg(format!(
            "{}: no experiment specs (*.toml) here",
            dir.display()
        ))
        .into());
    }
    Ok(specs)
}

fn verb(args: Vec<String>) -> anyhow::Result<()> {
    let cli = Cli::try_parse_from(args).map_err(|e| CliError::failed("internal", e))?;
    super::dispatch(cli)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let specs = profile_specs(&profile_dir(&args.experiments, &args.profile))?;
    let spec_args: Vec<String> = specs.iter().map(|p| p.display().to_string()).collect();
    eprintln!(
        "reproduce --profile {}: {} specs: {}",
        args.profile,
        specs.len(),
        spec_args.join(" ")
    );
    if args.profile == "full" {
        eprintln!(
            "note: the full profile is the paper's settings (300 epochs for each ConvNet and fold, \
             kernel ridge on ~15,500 images per fold, 10 folds each). On the CPU this takes days; \
             with a GPU backend (cargo feature `cuda` or `wgpu`, `[train] backend`), hours. \
             Finished folds are cached: interrupt and rerun at any time."
        );
    }

    let mut run_error = None;
    if !args.report_only {
        let mut a = vec![
            "bedpose".to_string(),
            "run".into(),
            "--results".into(),
            args.results.display().to_string(),
        ];
        if let Some(j) = args.jobs {
            a.push("--jobs".into());
            a.push(j.to_string());
        }
        a.extend(spec_args.iter().cloned());
        // A failed unit must not hide the others' results: report what finished, then fail.
        if let Err(e) = verb(a) {
            eprintln!("reproduce: some units failed: {e}");
            run_error = Some(e);
        }
    }
    let run_s = started.elapsed().as_secs_f64();

    let mut a = vec![
        "bedpose".to_string(),
        "report".into(),
        "--results".into(),
        args.results.display().to_string(),
        "--out".into(),
        args.out.display().to_string(),
    ];
    if !args.no_html {
        a.push("--html".into());
    }
    a.push("--diagnostics".into());
    a.extend(spec_args);
    verb(a)?;
    let total_s = started.elapsed().as_secs_f64();
    eprintln!(
        "reproduce --profile {}: runs {:.0} s, total {:.0} s; report in {}",
        args.profile,
        run_s,
        total_s,
        args.out.display()
    );
    match run_error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
