//! `bedpose report <spec or results folder>… --out <dir>`: the paper's tables and figures (or an
//! ablation's) from stored fold results only; never trains (`report::build`).
//! With `--html` also `index.html`, the browsable page (`report::html`).
//! Exit 2 when an input does not exist or nothing is stored for it.

use bedpose::report::build::{build, ReportOptions};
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
    /// Also write index.html: the tables, figures, a case browser of the test frames, the
    /// dataset diagnostics and the provenance, in one page that opens offline (paper's report only).
    #[arg(long)]
    pub html: bool,
    /// Also compute the realism diagnostics of the dataset the first spec ran on (its folder must
    /// be there, as after `bedpose run`) and show them in the report (paper's report only).
    #[arg(long)]
    pub diagnostics: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let collected = bedpose::runner::collect::collect(&args.inputs, &args.results)?;
    let realism = if args.diagnostics && !collected.has_sweep {
        realism_of(&args.inputs)?
    } else {
        None
    };
    let opts = ReportOptions {
        realism,
        inputs: args.inputs,
        out: args.out.clone(),
        baseline: args.baseline,
        html: args.html,
        results: Some(args.results.clone()),
    };
    let summary = build(&collected, &opts)?;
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
    if args.html && summary.ablation {
        eprintln!("warning: --html: the browsable page is written for the paper's report only, not for an ablation");
    }
    println!(
        "report ({}) from {} fold(s): {} file(s) in {}",
        if summary.ablation {
            "ablation"
        } else {
            "paper"
        },
        summary.n_folds,
        summary.files.len(),
        args.out.display()
    );
    if let Some(p) = &summary.html {
        println!("browsable page: {}", p.display());
    }
    Ok(())
}

/// The realism diagnostics of the dataset of the first spec among `inputs` (None when no input
/// is a spec); the dataset must be on disk.
fn realism_of(inputs: &[PathBuf]) -> anyhow::Result<Option<bedpose::eval::realism::Realism>> {
    let Some(spec_path) = inputs.iter().find(|p| p.is_file()) else {
        return Ok(None);
    };
    let spec = bedpose::spec::load(spec_path)?;
    let Some(point) = spec.points.first() else {
        return Ok(None);
    };
    let data = bedpose::runner::plan::resolve_data(&point.spec, spec_path)?;
    if !data.dir.join("manifest.toml").is_file() {
        return Err(super::CliError::failed(
            data.dir.display().to_string(),
            "--diagnostics: the dataset is not there; run the spec first (`bedpose run`)",
        )
        .into());
    }
    let ds = bedpose::data::Dataset::load(&data.dir)?;
    Ok(Some(bedpose::eval::realism::diagnose(&ds, 4)))
}
