//! `bedpose plan <spec>…`: every unit (spec point × fold) with its hash and whether it is cached;
//! nothing runs. `--emit shell` prints one `bedpose run --unit <hash> <spec>` line per
//! pending unit (for GNU parallel); `--emit slurm` a submit script for Slurm: a job that prepares
//! the datasets and stages, then a dependent job array of the pending units, with the resources
//! of the `--slurm-*` flags.

use bedpose::runner::emit::{emit_shell, emit_slurm, EmitContext, EmitError, SlurmOptions};
use bedpose::runner::plan::plan_specs;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    /// A table: hash, state, spec, fold, point.
    Table,
    /// One self-contained `bedpose run --unit` command per pending unit.
    Shell,
    /// A Slurm submit script (run it with bash): a prepare job, then a job array of the units.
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
    /// Slurm: the partition (default: the cluster's default partition).
    #[arg(long)]
    pub slurm_partition: Option<String>,
    /// Slurm: CPUs per job; each unit runs on all of them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub slurm_cpus: u32,
    /// Slurm: memory per job (`--mem`, e.g. 8G).
    #[arg(long)]
    pub slurm_mem: Option<String>,
    /// Slurm: time limit per job (`--time`, e.g. 4:00:00).
    #[arg(long)]
    pub slurm_time: Option<String>,
    /// Slurm: GPUs per unit task (`--gpus`; the prepare job gets none).
    #[arg(long)]
    pub slurm_gpus: Option<u32>,
    /// Slurm: a further sbatch option for both jobs, one argument each, e.g. `--account=lab`
    /// (repeatable).
    #[arg(
        long = "slurm-option",
        value_name = "OPTION",
        allow_hyphen_values = true
    )]
    pub slurm_options: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let units = plan_specs(&args.specs, &args.results)?;
    let ctx = EmitContext::current(&args.results);
    let mut out = String::new();
    match args.emit {
        Emit::Shell => out = emit_shell(&units, &ctx).map_err(|e| bad_value("shell", e))?,
        Emit::Slurm => {
            let opts = SlurmOptions {
                partition: args.slurm_partition.clone(),
                cpus_per_task: args.slurm_cpus as usize,
                mem: args.slurm_mem.clone(),
                time: args.slurm_time.clone(),
                gpus: args.slurm_gpus,
                extra: args.slurm_options.clone(),
            };
            out = emit_slurm(&units, &ctx, &opts).map_err(|e| bad_value("slurm", e))?
        }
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

/// A path or a `--slurm-*` value that the emitted commands cannot carry: bad input (exit 2).
fn bad_value(emit: &str, e: EmitError) -> super::CliError {
    super::CliError::arg(format!("plan --emit {emit}: {e}"))
}
