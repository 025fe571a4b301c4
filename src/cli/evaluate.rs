//! `bedpose evaluate <SPEC> <PREDICTIONS>… [--json FILE]`: score predictions made outside the
//! harness under SPEC's data, folds and test frames, as units of their own (docs/external.md).
//! Prints overall, supine and seated MPJPE; exit 2 on a bad file (naming the row and column),
//! 1 when a unit failed.

use super::CliError;
use bedpose::runner::evaluate::{default_name, evaluate};
use bedpose::runner::{RunOptions, UnitStatus};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spec whose data, folds and test frames the predictions are scored under (its model is
    /// replaced by the predictions).
    pub spec: PathBuf,
    /// Predictions files, CSV or Parquet: one row per (participant, frame, joint) with
    /// `participant, frame, joint, pred_x_mm, pred_y_mm, pred_z_mm` and optionally `std_mm`
    /// (docs/data-format.md "Outside predictions").
    #[arg(required = true)]
    pub predictions: Vec<PathBuf>,
    /// The method's name in the results and reports [default: outside-<first file's stem>].
    #[arg(long)]
    pub name: Option<String>,
    /// Where to write the evaluation's spec, for `bedpose report` [default: <results>/<name>.toml].
    #[arg(long)]
    pub spec_out: Option<PathBuf>,
    /// Also write the numbers as JSON (`overall_mpjpe_mm`, `supine_mpjpe_mm`,
    /// `seated_mpjpe_mm`, per joint, per fold).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// No progress output.
    #[arg(long, short = 'q')]
    pub quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| default_name(&args.predictions));
    let spec_out = args
        .spec_out
        .clone()
        .unwrap_or_else(|| args.results.join(format!("{name}.toml")));
    let opts = RunOptions {
        results_root: args.results.clone(),
        quiet: args.quiet,
        ..RunOptions::default()
    };
    let e = evaluate(&args.spec, &args.predictions, &name, &spec_out, &opts)?;
    for o in &e.summary.outcomes {
        if let UnitStatus::Failed(msg) = &o.status {
            println!("failed: fold {} ({}): {msg}", o.fold_id, o.hash);
        }
    }
    let mm = |k: &str| {
        e.json[k]
            .as_f64()
            .map(|v| format!("{v:.2} mm"))
            .unwrap_or_else(|| "—".into())
    };
    println!(
        "{}: {} folds; MPJPE overall {}, supine {}, seated {}",
        e.name,
        e.json["folds"],
        mm("overall_mpjpe_mm"),
        mm("supine_mpjpe_mm"),
        mm("seated_mpjpe_mm")
    );
    if e.unscored_rows > 0 {
        println!(
            "{} rows predict frames outside every fold's test frames and were not scored",
            e.unscored_rows
        );
    }
    println!(
        "spec of this evaluation: {} (report it with `bedpose report <specs…> {}`)",
        e.spec_path.display(),
        e.spec_path.display()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&e.json)
            .map_err(|err| CliError::failed(path.display().to_string(), err))?;
        bedpose::core::write_atomic(path, text.as_bytes())
            .map_err(|err| CliError::failed(path.display().to_string(), err))?;
    }
    if e.summary.all_ok() {
        Ok(())
    } else if e.summary.interrupted {
        Err(CliError::Interrupted.into())
    } else {
        Err(CliError::UnitsFailed {
            failed: e.summary.n_failed(),
            total: e.summary.outcomes.len(),
        }
        .into())
    }
}
