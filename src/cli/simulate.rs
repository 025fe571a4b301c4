//! `bedpose simulate`: generate the simulated study of docs/simulator.md into a dataset folder
//! (docs/data-format.md "Dataset format"). Parameters: a preset (`paper` = `paper-v2`,
//! `paper-v1`, `paper-v3`, `tiny`, `tiny-v3`), then a TOML file's `[simulate]` table (or the
//! whole file), then `--seed` and `--set key=value` overrides.

use super::CliError;
use bedpose::sim::SimParams;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset to start from: `paper` (the original study, 17 participants; its second version,
    /// also `paper-v2`), `paper-v1`, `paper-v3` (measured labels), `tiny` or `tiny-v3` (tests).
    /// [default: paper, or the config file's `preset`]
    #[arg(long)]
    pub preset: Option<String>,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// TOML file with overrides: its `[simulate]` table, or the whole file when it has none.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Study seed (overrides the preset's and the config's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override one parameter, e.g. `--set sensor.noise_sd=0` (the value is TOML); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Replace an existing dataset at `--out`.
    #[arg(long)]
    pub force: bool,
    /// Print only errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Resolve the parameters of `args` (preset, config file, --seed, --set), validated.
pub fn resolve(args: &Args) -> anyhow::Result<SimParams> {
    let mut table = toml::Table::new();
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::arg(format!("{}: {e}", path.display())))?;
        let mut t: toml::Table = toml::from_str(&text)
            .map_err(|e| CliError::arg(format!("{}: {}", path.display(), e.message())))?;
        let t = match t.remove("simulate") {
            Some(toml::Value::Table(s)) => s,
            Some(_) => {
                return Err(CliError::arg(format!(
                    "{}: `simulate` must be a table",
                    path.display()
                ))
                .into())
            }
            None => t,
        };
        table = t;
    }
    if let Some(preset) = &args.preset {
        table.insert("preset".into(), toml::Value::String(preset.clone()));
    }
    if let Some(seed) = args.seed {
        let seed = i64::try_from(seed)
            .map_err(|_| CliError::arg(format!("--seed {seed}: at most {}", i64::MAX)))?;
        table.insert("seed".into(), toml::Value::Integer(seed));
    }
    for kv in &args.set {
        let (key, value) = kv
            .split_once('=')
            .ok_or_else(|| CliError::arg(format!("--set `{kv}`: expected KEY=VALUE")))?;
        let key = key.trim();
        let value: toml::Value =
            match toml::from_str::<toml::Table>(&format!("v = {}", value.trim())) {
                Ok(mut t) => t
                    .remove("v")
                    .unwrap_or(toml::Value::String(value.to_string())),
                Err(_) => toml::Value::String(value.trim().to_string()),
            };
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(CliError::arg(format!("--set `{kv}`: empty key part")).into());
        }
        let mut t = &mut table;
        for p in &parts[..parts.len() - 1] {
            let slot = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            t = match slot {
                toml::Value::Table(tt) => tt,
                _ => {
                    return Err(CliError::arg(format!("--set `{kv}`: `{p}` is not a table")).into())
                }
            };
        }
        t.insert(parts[parts.len() - 1].to_string(), value);
    }
    Ok(SimParams::from_table(&table)?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let p = resolve(&args)?;
    if args.out.join("manifest.toml").exists() && !args.force {
        return Err(CliError::arg(format!(
            "{}: holds a dataset already (use --force to overwrite)",
            args.out.display()
        ))
        .into());
    }
    let total = bedpose::sim::study::total_frames(&p);
    let t0 = std::time::Instant::now();
    let bar = if !args.quiet && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(total as u64);
        if let Ok(s) =
            indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({eta})")
        {
            b.set_style(s);
        }
        b.set_message(format!("simulating {}", p.preset));
        Some(b)
    } else {
        None
    };
    if !args.quiet && bar.is_none() {
        eprintln!(
            "simulating preset {} (seed {}): {} participants, {total} frames",
            p.preset,
            p.seed,
            p.participants.n_design + p.participants.n_cv
        );
    }
    let progress = |k: usize| {
        if let Some(b) = &bar {
            b.inc(k as u64);
        }
    };
    let (m, data) = bedpose::sim::simulate_with_progress(&p, &progress)?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let sim_s = t0.elapsed().as_secs_f64();
    let m = bedpose::data::Dataset::write(&args.out, &m, &data, args.force)?;
    if !args.quiet {
        let frames: usize = m.participants.iter().map(|x| x.frames).sum();
        println!(
            "wrote {}: {} participants, {frames} frames (simulated in {sim_s:.2} s, written in {:.2} s); params hash {}",
            args.out.display(),
            m.participants.len(),
            t0.elapsed().as_secs_f64() - sim_s,
            &p.hash()[..16]
        );
    }
    Ok(())
}
