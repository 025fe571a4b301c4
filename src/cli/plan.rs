//! `bedpose plan <spec>…`: every unit (spec point × fold) with its hash and whether it is cached;
//! nothing runs. `--emit shell` prints one `bedpose run --unit <hash> <spec>` line per
//! pending unit (for GNU parallel); `--emit slurm` an sbatch job-array script running them.

use bedpose::runner::plan::{emit_shell, emit_slurm, plan_specs, EmitContext};
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    /// A table: hash, state, spec, point, fold.
    Table,
    /// One self-contained `bedpose run --unit` command per pending unit.
    Shell,
    /// An sbatch job-array script.
    Slurm,
    /// One JSON object per unit.
    Json,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Spec files (TOML).
    #[arg(required = true)]
    pub specs: Vec<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// Output form.
    #[arg(long, value_enum, default_value = "table")]
    pub emit: Emit,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let units = plan_specs(&args.specs, &args.results)?;
    let ctx = EmitContext::current(&args.results);
    let mut out = String::new();
    match args.emit {
        Emit::Shell => out = emit_shell(&units, &ctx),
        Emit::Slurm => out = emit_slurm(&units, &ctx),
        Emit::Json => {
            for u in &units {
                let v = serde_json::json!({
                    "hash": u.hash, "cached": u.cached, "spec": u.spec_name, "spec_path": u.spec_path,
                    "point": u.point_label, "fold": u.fold_id, "train": u.train, "test": u.test,
                    "dir": u.dir, "dataset_hash": u.data.hash,
                    "stage": u.stage.as_ref().map(|s| serde_json::json!({"name": s.spec.name, "hash": s.hash, "cached": s.cached})),
                });
                out.push_str(&v.to_string());
                out.push('\n');
            }
        }
        Emit::Table => {
            let w = units
                .iter()
                .map(|u| u.spec_name.len())
                .max()
                .unwrap_or(4)
                .max(4);
            out.push_str(&format!(
                "{:<16}  {:<7}  {:<w$}  {:<10}  point\n",
                "hash", "state", "spec", "fold"
            ));
            for u in &units {
                let state = if u.cached { "cached" } else { "pending" };
                out.push_str(&format!(
                    "{:<16}  {:<7}  {:<w$}  {:<10}  {}\n",
                    u.hash, state, u.spec_name, u.fold_id, u.point_label
                ));
            }
            let cached = units.iter().filter(|u| u.cached).count();
            let mut stages: Vec<(&str, &str, bool)> = units
                .iter()
                .filter_map(|u| {
                    u.stage
                        .as_ref()
                        .map(|s| (s.spec.name.as_str(), s.hash.as_str(), s.cached))
                })
                .collect();
            stages.sort();
            stages.dedup();
            for (name, hash, cached) in stages {
                out.push_str(&format!(
                    "stage {name} {hash}: {}\n",
                    if cached { "cached" } else { "pending" }
                ));
            }
            out.push_str(&format!(
                "{} units: {} cached, {} pending\n",
                units.len(),
                cached,
                units.len() - cached
            ));
        }
    }
    print!("{out}");
    Ok(())
}
