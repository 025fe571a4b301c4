//! `bedpose bench backend --backend wgpu|cuda`: does a GPU backend compute what the CPU does, and
//! how fast? Both networks' training step (loss and gradients) and MC estimate on the backend
//! against flex, through burn's own ops on both sides with the same weights, batch and dropout
//! masks ([`bedpose::models::convnet::parity`]); then the time of a training step and of one
//! frame's MC passes on each, burn's ops on both (flex's own CPU kernels are timed by
//! `bench convnet`). Exits 1 when a difference is outside the stated tolerance.

use crate::bench::convnet::{time_mc, time_step};
use crate::cli::CliError;
use bedpose::models::convnet::config::{device_for, TrunkEngine};
use bedpose::models::convnet::parity::{self, ParityRun};
use bedpose::models::Backend;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    Wgpu,
    Cuda,
    /// flex against itself (checks the comparison; every difference is 0).
    Flex,
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// The backend to compare with flex (compiled in with `--features wgpu` or `cuda`).
    #[arg(long, value_enum)]
    pub backend: Which,
    /// Images in the compared batch.
    #[arg(long, default_value_t = 2)]
    pub parity_batch: usize,
    /// Batch size of the timed training step (0: no timing).
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Timed training steps (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// MC-dropout passes per frame.
    #[arg(long, default_value_t = 25)]
    pub passes: usize,
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let backend = match a.backend {
        Which::Wgpu => Backend::Wgpu,
        Which::Cuda => Backend::Cuda,
        Which::Flex => Backend::Flex,
    };
    let name = format!("{backend:?}").to_lowercase();
    let dev = device_for(backend).map_err(|e| CliError::arg(format!("--backend {name}: {e}")))?;
    if a.parity_batch == 0 || a.passes == 0 {
        return Err(CliError::arg("--parity-batch and --passes must be at least 1").into());
    }
    let run = ParityRun {
        batch: a.parity_batch,
        mc_passes: a.passes,
        ..Default::default()
    };
    // A GPU backend that finds no adapter panics in its device thread; say so plainly.
    let found = std::panic::catch_unwind(|| parity::compare(backend, &run)).map_err(|_| {
        CliError::failed(
            format!("bench backend --backend {name}"),
            "the backend could not start on this machine (no adapter; its panic is printed above)",
        )
    })??;
    println!(
        "{name} against flex: burn's ops on both, the same weights, {} images of {}×{} and dropout masks; MC with V = {}",
        run.batch, run.height, run.width, run.mc_passes
    );
    println!(
        "{:<16} {:>12} {:>12} {:>10} {:>10}  {:<22} {:>10} {:>10}  ok",
        "net",
        "loss flex",
        format!("loss {name}"),
        "Δ rel",
        "grad Δ rel",
        "(worst tensor)",
        "MC mean Δ",
        "MC std Δ"
    );
    for p in &found {
        println!(
            "{:<16} {:>12.6} {:>12.6} {:>10.2e} {:>10.2e}  {:<22} {:>7.4} mm {:>7.4} mm  {}",
            p.net,
            p.loss[0],
            p.loss[1],
            p.loss_rel,
            p.grad_rel,
            if p.grad_rel > 0.0 { p.grad_worst } else { "-" },
            p.mc_mean_mm,
            p.mc_std_mm,
            if p.within_tolerance() { "yes" } else { "NO" }
        );
    }
    println!(
        "tolerance: loss {:.0e} relative, each gradient tensor {:.0e} of its largest element, MC {} mm",
        parity::LOSS_REL_TOL,
        parity::GRAD_REL_TOL,
        parity::MC_MM_TOL
    );
    if a.batch > 0 {
        let conv = crate::bench::convnet::BenchArgs {
            steps: a.steps.max(1),
            batch: a.batch,
            small_batch: a.batch,
            passes: a.passes,
            mc_reps: a.steps.max(1),
            no_torch: true,
            no_burn_ops: false,
            python: String::new(),
            profile: false,
        };
        let flex = device_for(Backend::Flex)?;
        let step = [&flex, &dev].map(|d| time_step(&conv, a.batch, TrunkEngine::Burn, d));
        let mc = [&flex, &dev].map(|d| time_mc(&conv, TrunkEngine::Burn, d));
        println!(
            "training step at batch {} (direct net, burn's ops, median of {}): flex {:.0} ms, {name} {:.0} ms ({:.2}× flex)",
            a.batch,
            conv.steps,
            step[0],
            step[1],
            step[1] / step[0]
        );
        println!(
            "one frame × {} MC passes: flex {:.1} ms, {name} {:.1} ms ({:.2}× flex); flex on {} threads",
            a.passes,
            mc[0],
            mc[1],
            mc[1] / mc[0],
            rayon::current_num_threads()
        );
    }
    if let Some(p) = found.iter().find(|p| !p.within_tolerance()) {
        return Err(CliError::failed(
            format!("bench backend --backend {name}"),
            format!("the {} net differs from flex beyond the tolerance", p.net),
        )
        .into());
    }
    Ok(())
}
