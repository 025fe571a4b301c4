//! `bedpose bench simulate`: time `simulate --preset paper` (the simulation in memory, then the
//! writing of the dataset to a temporary folder) and print frames per second against the
//! issue's target (the paper preset in under a minute on 2 cores). A benchmark, not a test.
//! There is no Python tool that does this, so the comparison is with the target.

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

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let p = bedpose::sim::SimParams::preset(&args.preset)?;
    let frames = bedpose::sim::study::total_frames(&p);
    let mut best = f64::INFINITY;
    let mut best_write = f64::INFINITY;
    for _ in 0..args.reps.max(1) {
        let t0 = Instant::now();
        let (m, data) = bedpose::sim::simulate(&p)?;
        let dt = t0.elapsed().as_secs_f64();
        let n: usize = data.iter().map(|d| d.n_frames()).sum();
        debug_assert_eq!(n, frames);
        best = best.min(dt);
        let dir = tempfile::tempdir()?;
        let t1 = Instant::now();
        bedpose::data::Dataset::write(&dir.path().join("ds"), &m, &data, false)?;
        best_write = best_write.min(t1.elapsed().as_secs_f64());
    }
    let total = best + best_write;
    println!(
        "simulate --preset {}: {} frames simulated in {:.2} s = {:.0} frames/s, written in {:.2} s; total {:.2} s = {:.2}× the 60 s target ({} rayon threads; best of {})",
        args.preset,
        frames,
        best,
        frames as f64 / best,
        best_write,
        total,
        total / 60.0,
        rayon::current_num_threads(),
        args.reps.max(1)
    );
    Ok(())
}
