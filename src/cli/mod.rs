//! The command line: one file per verb, each with its clap `Args` and `run`. Exit codes: 0 ok,
//! 1 a run failed, 2 bad input; [`exit_code`] decides by the types in the error's chain.

pub mod bench;
pub mod errors;
pub mod evaluate;
pub mod features;
pub mod import_original;
pub mod import_slp;
pub mod inspect;
pub mod plan;
pub mod predict;
pub mod report;
pub mod reproduce;
pub mod run;
pub mod simulate;
pub mod verify;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "bedpose",
    version,
    about = "Reproducible benchmark harness for 3D human pose estimation from a bed's pressure image (Clever et al., IROS 2018)"
)]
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
    /// Import the SLP pressure dataset (danaLab) from its distributed files.
    ImportSlp(import_slp::Args),
    /// Summarise a dataset, or draw one frame as a heat map with its markers.
    Inspect(inspect::Args),
    /// Write the features (HOG) or the network input stack that a model sees.
    Features(features::Args),
    /// Run the units of one or more experiment specs that are not cached yet.
    Run(run::Args),
    /// List the units of one or more specs, their hashes and whether they are cached.
    Plan(plan::Args),
    /// Score predictions made outside the harness under a spec's protocol, as a method of its own.
    Evaluate(evaluate::Args),
    /// Write the paper's tables and figures from stored results.
    Report(report::Args),
    /// Simulate (if needed), run all six methods and report: the paper, from nothing.
    Reproduce(reproduce::Args),
    /// Time the models against the tools a user would pick instead.
    Bench(bench::Args),
    /// Estimate one frame's pose with a trained ConvNet and print JSON.
    Predict(predict::Args),
    /// Check dataset folders explicitly (manifest, every file's sha256, every array); one line per problem.
    Verify(verify::Args),
}

/// Failures and bad arguments that the binary itself finds (the library's errors say for
/// themselves whether they are bad input).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A flag, an argument or an input file that cannot be used; exit 2.
    #[error("{reason}")]
    BadArgument { reason: String },
    /// The user stopped the run; finished work is kept; exit 1.
    #[error("interrupted: finished units are kept; run again to resume")]
    Interrupted,
    /// Some units failed (each is listed above); exit 1.
    #[error("{failed} of {total} units failed")]
    UnitsFailed { failed: usize, total: usize },
    /// A step of the binary's own failed (writing an output, a child process); exit 1.
    #[error("{what}: {reason}")]
    Failed { what: String, reason: String },
}

impl CliError {
    /// Bad input found by the binary (the message names the flag or file and the reason).
    pub fn arg(reason: impl Into<String>) -> Self {
        Self::BadArgument {
            reason: reason.into(),
        }
    }
    /// A failed step of the binary's own.
    pub fn failed(what: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Failed {
            what: what.into(),
            reason: reason.to_string(),
        }
    }
    pub fn is_input(&self) -> bool {
        matches!(self, Self::BadArgument { .. })
    }
}

pub use errors::exit_code;

pub fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::ImportOriginal(a) => import_original::run(a),
        Command::ImportSlp(a) => import_slp::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Features(a) => features::run(a),
        Command::Run(a) => run::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Evaluate(a) => evaluate::run(a),
        Command::Report(a) => report::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Verify(a) => verify::run(a),
    }
}
