//! `bedpose bench <what>`: timings against the tools a user would pick instead, printed as a
//! comparison with the ratio. Speed claims live here, never in tests.

use super::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// Fit and predict of KNN, ridge and kernel ridge on one fold's size, against scikit-learn.
    Baselines(crate::models::bench_baselines::BenchArgs),
    /// One training step at batch 128 and one frame × 25 MC passes, against PyTorch.
    Convnet(crate::models::convnet::bench::BenchArgs),
    /// Time `simulate --preset paper`.
    Simulate(crate::sim::bench::BenchArgs),
}

pub fn run(args: Args) -> Result<(), CliError> {
    match args.what {
        What::Baselines(a) => crate::models::bench_baselines::run(a),
        What::Convnet(a) => crate::models::convnet::bench::run(a),
        What::Simulate(a) => crate::sim::bench::run(a),
    }
}
