//! `bedpose bench convnet`: times one training step of the paper's net at batch 128 (forward,
//! loss, backward, Adam with weight decay) and one frame's 25-pass MC dropout on flex, and in the
//! same run the same two things in PyTorch (`tools/bench_torch.py`) when `torch` imports; prints
//! the ratio. Net as original-method.md §4.1 (direct head, 30 outputs). Units: milliseconds.

use super::net::{self, Weights};
use super::train::{apply_head, batch_loss, t3, t4, Adam, NetConfig};
use super::DirectParams;
use crate::cli::CliError;
use crate::models::NoProgress;
use burn::tensor::Device;
use ndarray::{Array3, Array4};
use rand::{Rng, SeedableRng};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Timed training steps (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// Batch size of a training step.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// MC-dropout passes per frame.
    #[arg(long, default_value_t = 25)]
    pub passes: usize,
    /// Timed MC-dropout repetitions.
    #[arg(long, default_value_t = 5)]
    pub mc_reps: usize,
    /// Skip the PyTorch comparison.
    #[arg(long)]
    pub no_torch: bool,
    /// Python interpreter for the comparison.
    #[arg(long, default_value = "python3")]
    pub python: String,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

/// (train step ms, MC ms) medians on flex.
pub fn time_burn(a: &BenchArgs) -> (f64, f64) {
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut w = Weights::init(3, 30, 128, 54, &mut rng);
    let x = Array4::from_shape_fn((a.batch, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let y = Array3::from_shape_fn((a.batch, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(2e-5, 5e-4, &sizes);
    let dev = Device::flex().autodiff();
    let mut times = Vec::new();
    for s in 0..a.steps + 1 {
        let t0 = Instant::now();
        let p = w.to_params(&dev, true);
        let mut drng = rand_chacha::ChaCha8Rng::seed_from_u64(s as u64);
        let out = net::forward(&p, t4(&x, &dev), Some((0.1, &mut drng)));
        let loss = batch_loss(&cfg, apply_head(&cfg, out, None), t3(&y, &dev), None);
        let grads = loss.backward();
        let g: Vec<Vec<f32>> = p
            .list()
            .iter()
            .map(|r| {
                match r {
                    net::ParamRef::R1(t) => t
                        .grad(&grads)
                        .map(|g| g.to_data().try_to_vec::<f32>().unwrap_or_default()),
                    net::ParamRef::R2(t) => t
                        .grad(&grads)
                        .map(|g| g.to_data().try_to_vec::<f32>().unwrap_or_default()),
                    net::ParamRef::R4(t) => t
                        .grad(&grads)
                        .map(|g| g.to_data().try_to_vec::<f32>().unwrap_or_default()),
                }
                .unwrap_or_default()
            })
            .collect();
        adam.step(&mut w.tensors, &g);
        if s > 0 {
            times.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
    }
    let pdev = Device::flex();
    let x1 = Array4::from_shape_fn((1, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let mut mc = Vec::new();
    for r in 0..a.mc_reps + 1 {
        let t0 = Instant::now();
        let _ = super::mc::mc_estimate(
            &cfg,
            &w,
            &x1,
            None,
            a.passes,
            r as u64,
            &[],
            &pdev,
            &NoProgress,
        );
        if r > 0 {
            mc.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
    }
    (median(times), median(mc))
}

/// Run `tools/bench_torch.py`: Ok((train ms, mc ms)) or Err(why not).
fn time_torch(a: &BenchArgs) -> Result<(f64, f64), String> {
    let ok = std::process::Command::new(&a.python)
        .args(["-c", "import torch"])
        .env("OPENBLAS_CORETYPE", "Haswell")
        .output()
        .map_err(|e| format!("{}: {e}", a.python))?;
    if !ok.status.success() {
        return Err("torch is missing (`python3 -c \"import torch\"` failed)".into());
    }
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench_torch.py");
    let out = std::process::Command::new(&a.python)
        .arg(&script)
        .args([
            "--steps",
            &a.steps.to_string(),
            "--batch",
            &a.batch.to_string(),
            "--passes",
            &a.passes.to_string(),
            "--mc-reps",
            &a.mc_reps.to_string(),
        ])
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
    match (v["train_step_ms"].as_f64(), v["mc_ms"].as_f64()) {
        (Some(t), Some(m)) => Ok((t, m)),
        _ => Err(format!("bad output of {}", script.display())),
    }
}

pub fn run(a: BenchArgs) -> Result<(), CliError> {
    if a.steps == 0 || a.batch == 0 || a.passes == 0 || a.mc_reps == 0 {
        return Err(CliError::Input(
            "--steps, --batch, --passes and --mc-reps must be ≥ 1".into(),
        ));
    }
    let threads = rayon::current_num_threads();
    println!("convnet benchmark: paper net (§4.1, direct head), train step at batch {}, MC dropout {} passes on one frame; {threads} threads", a.batch, a.passes);
    let (bt, bm) = time_burn(&a);
    println!(
        "burn flex : train step {bt:9.1} ms   MC {} passes {bm:8.1} ms",
        a.passes
    );
    if a.no_torch {
        println!("pytorch   : skipped (--no-torch)");
        return Ok(());
    }
    match time_torch(&a) {
        Ok((tt, tm)) => {
            println!(
                "pytorch   : train step {tt:9.1} ms   MC {} passes {tm:8.1} ms",
                a.passes
            );
            println!(
                "ratio burn/pytorch: train {:.2}×, MC {:.2}×",
                bt / tt,
                bm / tm
            );
        }
        Err(why) => println!("pytorch   : not compared: {why}"),
    }
    Ok(())
}
