//! `bedpose bench <what>`: timings against the tools a user would pick instead, printed as a
//! comparison with the ratio. Speed claims live here, never in tests.

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// A GPU backend (wgpu, cuda) against flex: both networks' training step and MC estimate
    /// compared number for number, then timed on each.
    Backend(crate::bench::backend::BenchArgs),
    /// Fit and predict of KNN, ridge and kernel ridge on one fold's size, against scikit-learn.
    Baselines(crate::bench::baselines::BenchArgs),
    /// One training step at batch 128 and one frame × 25 MC passes, against PyTorch.
    Convnet(crate::bench::convnet::BenchArgs),
    /// Time `simulate --preset paper`.
    Simulate(crate::bench::simulate::BenchArgs),
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Backend(a) => crate::bench::backend::run(a),
        What::Baselines(a) => crate::bench::baselines::run(a),
        What::Convnet(a) => crate::bench::convnet::run(a),
        What::Simulate(a) => crate::bench::simulate::run(a),
    }
}
