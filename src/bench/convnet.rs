//! `bedpose bench convnet`: the paper's net (docs/original-code.md §4.1, direct head, 30 outputs)
//! timed three ways in one run, each against PyTorch (`benches/bench_torch.py`, when `torch`
//! imports) with the same net, loss and optimiser: a training step (forward, loss, backward, Adam
//! with weight decay) at batch 128 on all cores, one at batch 32 on one core (what a unit of the
//! quick profile runs), and one frame's 25-pass MC dropout. Each is run with the trunk on the
//! project's CPU kernels (what flex trains with) and on burn's own ops (what the GPU backends
//! run), and reported in ms, as a share of the machine's nominal f32 peak, and as a ratio to
//! PyTorch's time. Units: milliseconds.
//!
//! `--profile` also splits a training step into its pieces, each synchronised by reading a value
//! back (`into_data`) before the clock stops: the split of the real step (parameter upload,
//! dropout masks, forward + loss, backward, gradient download, Adam), and forward / backward of
//! each layer alone at the step's shapes (conv1–conv4, max-pool, ReLU + dropout, linear). A
//! layer's backward is timed on `sum(y ⊙ g)` for a fixed random g, so it includes that small
//! elementwise product's backward.

use crate::cli::CliError;
use bedpose::models::convnet::config::TrunkEngine;
use bedpose::models::convnet::net::Weights;
use bedpose::models::convnet::train::{train_step, Step};
use bedpose::models::convnet::trunk;
use bedpose::models::convnet::{Adam, DirectParams, NetConfig};
use bedpose::models::NoProgress;
use burn_tensor::Device;
use ndarray::{Array3, Array4};
use rand::{Rng, SeedableRng};
use std::time::Instant;

mod profile;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Timed training steps (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// Batch size of the all-cores training step.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Batch size of the one-core training step (what a quick-profile unit runs).
    #[arg(long, default_value_t = 32)]
    pub small_batch: usize,
    /// MC-dropout passes per frame.
    #[arg(long, default_value_t = 25)]
    pub passes: usize,
    /// Timed MC-dropout repetitions.
    #[arg(long, default_value_t = 5)]
    pub mc_reps: usize,
    /// Skip the PyTorch comparison.
    #[arg(long)]
    pub no_torch: bool,
    /// Skip the timing of burn's own ops (the GPU backends' trunk, run on flex).
    #[arg(long)]
    pub no_burn_ops: bool,
    /// Python interpreter for the comparison.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Also time the pieces of a training step separately (see the module docs).
    #[arg(long)]
    pub profile: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

/// FLOPs of the net per image: (training step: forward + backward without conv1's input
/// gradient, one MC pass after the shared conv1, conv1 alone).
pub fn flops_per_image() -> (f64, f64, f64) {
    let s = trunk::Shapes::new(3, 128, 54);
    let conv: Vec<f64> = s
        .conv
        .iter()
        .map(|g| 2.0 * (g.c_out * g.kdim() * g.p()) as f64)
        .collect();
    let fc = 2.0 * (s.flat() * 30) as f64;
    let forward: f64 = conv.iter().sum::<f64>() + fc;
    let backward = conv[0] + 2.0 * conv[1..].iter().sum::<f64>() + 2.0 * fc;
    (forward + backward, forward - conv[0], conv[0])
}

/// The machine's nominal f32 peak in GFLOP/s on `threads` cores: cores × clock (first `cpu MHz`
/// of /proc/cpuinfo) × FLOPs per cycle of its widest FMA (AVX-512: 2 × 16 × 2, AVX2: 2 × 8 × 2).
pub fn nominal_peak_gflops(threads: usize) -> Option<f64> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let mhz: f64 = info
        .lines()
        .find(|l| l.starts_with("cpu MHz"))?
        .split(':')
        .nth(1)?
        .trim()
        .parse()
        .ok()?;
    let flags = info.lines().find(|l| l.starts_with("flags"))?;
    let per_cycle = if flags.contains(" avx512f") {
        64.0
    } else if flags.contains(" fma") {
        32.0
    } else {
        8.0
    };
    Some(threads as f64 * mhz / 1000.0 * per_cycle)
}

/// Median ms of a training step at batch `batch` on the current pool, with the trunk on `engine`,
/// on `dev` (a backend's plain device; the step runs on its autodiff twin).
pub fn time_step(a: &BenchArgs, batch: usize, engine: TrunkEngine, dev: &Device) -> f64 {
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut w = Weights::init(3, 30, 128, 54, &mut rng);
    let x = Array4::from_shape_fn((batch, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let y = Array3::from_shape_fn((batch, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(2e-5, 5e-4, &sizes);
    let dev = dev.clone().autodiff();
    let lengths = ndarray::Array2::zeros((batch, bedpose::models::convnet::kinematics::N_LINKS));
    let step = Step {
        cfg: &cfg,
        x: &x,
        y: &y,
        lengths: &lengths,
        const_lengths: None,
        engine,
        loss_rows: batch,
    };
    let mut times = Vec::new();
    for s in 0..a.steps + 1 {
        let t0 = Instant::now();
        let mut drng = rand_chacha::ChaCha8Rng::seed_from_u64(s as u64);
        let _ = train_step(&step, &mut w, &mut adam, &mut drng, &dev);
        if s > 0 {
            times.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
    }
    median(times)
}

/// Median ms of one frame's MC dropout (`passes` passes) on the current pool, on `pdev`.
pub fn time_mc(a: &BenchArgs, engine: TrunkEngine, pdev: &Device) -> f64 {
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let w = Weights::init(3, 30, 128, 54, &mut rng);
    let x1 = Array4::from_shape_fn((1, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let mut mc = Vec::new();
    for r in 0..a.mc_reps + 1 {
        let t0 = Instant::now();
        let _ = bedpose::models::convnet::mc::mc_estimate(
            &cfg,
            &w,
            &x1,
            None,
            a.passes,
            r as u64,
            &[],
            pdev,
            engine,
            &NoProgress,
        );
        if r > 0 {
            mc.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
    }
    median(mc)
}

/// What PyTorch's run of `benches/bench_torch.py` measured.
struct TorchTimes {
    train_ms: f64,
    mc_ms: f64,
    profile: Vec<(String, f64)>,
}

/// Run `benches/bench_torch.py` at `batch` on `threads` threads, or say why not.
fn time_torch(
    a: &BenchArgs,
    batch: usize,
    threads: usize,
    profile: bool,
) -> Result<TorchTimes, String> {
    let ok = std::process::Command::new(&a.python)
        .args(["-c", "import torch"])
        .env("OPENBLAS_CORETYPE", "Haswell")
        .output()
        .map_err(|e| format!("{}: {e}", a.python))?;
    if !ok.status.success() {
        return Err("torch is missing (`python3 -c \"import torch\"` failed)".into());
    }
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/bench_torch.py");
    let out = std::process::Command::new(&a.python)
        .arg(&script)
        .args([
            "--steps",
            &a.steps.to_string(),
            "--batch",
            &batch.to_string(),
            "--threads",
            &threads.to_string(),
            "--passes",
            &a.passes.to_string(),
            "--mc-reps",
            &a.mc_reps.to_string(),
        ])
        .args(if profile { &["--profile"][..] } else { &[][..] })
        .env("OPENBLAS_CORETYPE", "Haswell")
        .output()
        .map_err(|e| format!("{}: {e}", script.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("bad output of {}: {e}", script.display()))?;
    let profile = v["profile"]
        .as_array()
        .map(|rows| {
            rows.iter()
                .filter_map(|r| Some((r[0].as_str()?.to_string(), r[1].as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    match (v["train_step_ms"].as_f64(), v["mc_ms"].as_f64()) {
        (Some(train_ms), Some(mc_ms)) => Ok(TorchTimes {
            train_ms,
            mc_ms,
            profile,
        }),
        _ => Err(format!("bad output of {}", script.display())),
    }
}

/// One row of the result table: ms per tool, and the share of the nominal peak.
fn print_row(what: &str, flop: f64, peak: Option<f64>, times: &[(&str, Option<f64>)]) {
    let torch = times
        .iter()
        .find(|(n, _)| *n == "pytorch")
        .and_then(|(_, t)| *t);
    println!("{what}  ({:.2} GFLOP)", flop / 1e9);
    for (name, t) in times {
        let Some(t) = t else { continue };
        let share = peak
            .map(|p| format!("{:5.1} % of peak", 100.0 * flop / (t / 1000.0) / (p * 1e9)))
            .unwrap_or_default();
        let ratio = match torch {
            Some(tt) if *name != "pytorch" => format!("{:.2}× PyTorch's time", t / tt),
            _ => String::new(),
        };
        println!("  {name:<22} {t:9.1} ms  {share}  {ratio}");
    }
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    if a.steps == 0 || a.batch == 0 || a.small_batch == 0 || a.passes == 0 || a.mc_reps == 0 {
        return Err(CliError::arg(
            "--steps, --batch, --small-batch, --passes and --mc-reps must be ≥ 1",
        )
        .into());
    }
    let all = bedpose::core::pool::available_cores();
    let (train_flop, pass_flop, conv1_flop) = flops_per_image();
    println!(
        "convnet benchmark: the paper's net (§4.1, direct head), forward + loss + backward + Adam; \
         {all} cores; nominal f32 peak {}",
        nominal_peak_gflops(1)
            .map(|p| format!("{p:.0} GFLOP/s per core"))
            .unwrap_or_else(|| "unknown".into())
    );
    let pool = |t: usize, f: &(dyn Fn() -> f64 + Sync)| -> anyhow::Result<f64> {
        Ok(bedpose::core::pool::install(t, f)?)
    };
    let engines: Vec<(&str, TrunkEngine)> = if a.no_burn_ops {
        vec![("bedpose cpu kernels", TrunkEngine::Cpu)]
    } else {
        vec![
            ("bedpose cpu kernels", TrunkEngine::Cpu),
            ("burn 0.22 flex ops", TrunkEngine::Burn),
        ]
    };
    let torch_big = (!a.no_torch).then(|| time_torch(&a, a.batch, all, a.profile));
    let torch_small = (!a.no_torch).then(|| time_torch(&a, a.small_batch, 1, false));
    for t in [&torch_big, &torch_small].into_iter().flatten() {
        if let Err(why) = t {
            println!("pytorch: not compared: {why}");
        }
    }
    let tt = |t: &Option<Result<TorchTimes, String>>, f: fn(&TorchTimes) -> f64| {
        t.as_ref().and_then(|r| r.as_ref().ok()).map(f)
    };
    let cases: [(String, usize, usize); 2] = [
        (
            format!("training step, batch {}, {all} cores", a.batch),
            a.batch,
            all,
        ),
        (
            format!("training step, batch {}, 1 core", a.small_batch),
            a.small_batch,
            1,
        ),
    ];
    for (k, (what, batch, threads)) in cases.iter().enumerate() {
        let mut times: Vec<(&str, Option<f64>)> = Vec::new();
        for (name, e) in &engines {
            times.push((
                name,
                Some(pool(*threads, &|| {
                    time_step(&a, *batch, *e, &Device::flex())
                })?),
            ));
        }
        let torch = if k == 0 { &torch_big } else { &torch_small };
        times.push(("pytorch", tt(torch, |t| t.train_ms)));
        print_row(
            what,
            train_flop * *batch as f64,
            nominal_peak_gflops(*threads),
            &times,
        );
    }
    let mut times: Vec<(&str, Option<f64>)> = Vec::new();
    for (name, e) in &engines {
        times.push((name, Some(pool(all, &|| time_mc(&a, *e, &Device::flex()))?)));
    }
    times.push(("pytorch", tt(&torch_big, |t| t.mc_ms)));
    print_row(
        &format!("MC dropout, one frame × {} passes, {all} cores", a.passes),
        conv1_flop + pass_flop * a.passes as f64,
        nominal_peak_gflops(all),
        &times,
    );
    if a.profile {
        let mut prof = bedpose::core::pool::install(all, || profile::profile_cpu(&a))?;
        prof.extend(bedpose::core::pool::install(all, || {
            profile::profile_burn(&a)
        })?);
        let tprof = torch_big
            .as_ref()
            .and_then(|r| r.as_ref().ok())
            .map(|t| t.profile.clone())
            .unwrap_or_default();
        profile::print_profile(&prof, &tprof);
    }
    Ok(())
}
