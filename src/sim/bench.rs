//! `bedpose bench simulate`: time `simulate --preset paper` (in memory, no writing) and print
//! frames per second. A benchmark, not a test.

use crate::cli::CliError;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Preset to time.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 1)]
    pub reps: usize,
}

pub fn run(args: BenchArgs) -> Result<(), CliError> {
    let p = super::SimParams::preset(&args.preset).map_err(|e| CliError::Input(e.to_string()))?;
    let frames = super::study::total_frames(&p);
    let mut best = f64::INFINITY;
    for _ in 0..args.reps.max(1) {
        let t0 = Instant::now();
        let (_, data) = super::simulate(&p).map_err(|e| CliError::Failed(e.to_string()))?;
        let dt = t0.elapsed().as_secs_f64();
        let n: usize = data.iter().map(|d| d.n_frames()).sum();
        debug_assert_eq!(n, frames);
        best = best.min(dt);
    }
    println!(
        "simulate --preset {}: {} frames in {:.2} s = {:.0} frames/s ({} rayon threads; best of {})",
        args.preset,
        frames,
        best,
        frames as f64 / best,
        rayon::current_num_threads(),
        args.reps.max(1)
    );
    Ok(())
}
