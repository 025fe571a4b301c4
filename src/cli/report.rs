//! `bedpose report <spec or results folder>… --out <dir>`: the paper's tables and figures (or an
//! ablation's) from stored fold results only; never trains (issue 7, issue 8; `report::build`).
//! Exit 2 when an input does not exist or nothing is stored for it.

use super::CliError;
use crate::report::build::{build, ReportOptions};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Spec files (their units are looked up under --results) or results folders (scanned for fold-*.json).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder for the tables, figures and README.md.
    #[arg(long, default_value = "paper-figures")]
    pub out: PathBuf,
    /// Where specs' results are stored.
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// Ablations: the row every other row is compared with (a sweep point label); default the first.
    #[arg(long)]
    pub baseline: Option<String>,
}

pub fn run(args: Args) -> Result<(), CliError> {
    let opts = ReportOptions {
        inputs: args.inputs,
        out: args.out.clone(),
        results_root: args.results,
        baseline: args.baseline,
    };
    let summary = build(&opts).map_err(|e| {
        if e.is_input() {
            CliError::Input(e.to_string())
        } else {
            CliError::Failed(e.to_string())
        }
    })?;
    for m in &summary.missing {
        eprintln!("warning: {m}");
    }
    if !summary.missing.is_empty() {
        eprintln!(
            "warning: {} unit(s) missing or unreadable; listed in {}",
            summary.missing.len(),
            args.out.join("README.md").display()
        );
    }
    println!(
        "report ({}) from {} fold(s): {} file(s) in {}",
        if summary.ablation { "ablation" } else { "paper" },
        summary.n_folds,
        summary.files.len(),
        args.out.display()
    );
    Ok(())
}
