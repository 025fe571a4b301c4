//! The command line (design.md "CLI"): one file per verb, each with its clap `Args` and `run`.
//! Exit codes: 0 ok, 1 a run failed, 2 bad input.

pub mod simulate;
pub mod import_original;
pub mod inspect;
pub mod features;
pub mod run;
pub mod plan;
pub mod report;
pub mod reproduce;
pub mod bench;
pub mod predict;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "bedpose", version, about = "Reproducible benchmark harness for 3D human pose estimation from a bed's pressure image (Clever et al., IROS 2018)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Generate the physically simulated pressure-mat study.
    Simulate(simulate::Args),
    /// Import the paper's recorded dataset from its original pickle files.
    ImportOriginal(import_original::Args),
    /// Summarise a dataset, or draw one frame as a heat map with its markers.
    Inspect(inspect::Args),
    /// Write the features (HOG) or the network input stack that a model sees.
    Features(features::Args),
    /// Run the units of one or more experiment specs that are not cached yet.
    Run(run::Args),
    /// List the units of one or more specs, their hashes and whether they are cached.
    Plan(plan::Args),
    /// Write the paper's tables and figures from stored results.
    Report(report::Args),
    /// Simulate (if needed), run all six methods and report: the paper, from nothing.
    Reproduce(reproduce::Args),
    /// Time the models against the tools a user would pick instead.
    Bench(bench::Args),
    /// Estimate one frame's pose with a trained ConvNet and print JSON.
    Predict(predict::Args),
}

/// An error that ends the program: bad input (exit 2) or a failed run (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Input(String),
    #[error("{0}")]
    Failed(String),
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Input(_) => 2,
            Self::Failed(_) => 1,
        }
    }
}

impl From<crate::data::DataError> for CliError {
    fn from(e: crate::data::DataError) -> Self {
        match e {
            crate::data::DataError::Io { .. } => CliError::Input(e.to_string()),
            _ => CliError::Input(e.to_string()),
        }
    }
}

pub fn dispatch(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::ImportOriginal(a) => import_original::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Features(a) => features::run(a),
        Command::Run(a) => run::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Report(a) => report::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Predict(a) => predict::run(a),
    }
}
