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
use bedpose::models::convnet::net::{self, Dropout, Weights};
use bedpose::models::convnet::train::{train_step, Step};
use bedpose::models::convnet::trunk;
use bedpose::models::convnet::{apply_head, batch_loss, t3, t4, Adam, DirectParams, NetConfig};
use bedpose::models::NoProgress;
use burn::tensor::{Device, Tensor};
use ndarray::{Array3, Array4};
use rand::{Rng, SeedableRng};
use std::time::Instant;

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
        let mut prof = bedpose::core::pool::install(all, || profile_cpu(&a))?;
        prof.extend(bedpose::core::pool::install(all, || profile_burn(&a))?);
        let tprof = torch_big
            .as_ref()
            .and_then(|r| r.as_ref().ok())
            .map(|t| t.profile.clone())
            .unwrap_or_default();
        print_profile(&prof, &tprof);
    }
    Ok(())
}

/// The profile table: burn ms, PyTorch ms where the same piece was timed there, and the ratio.
fn print_profile(burn: &[(String, f64)], torch: &[(String, f64)]) {
    if burn.is_empty() {
        return;
    }
    println!("profile of one training step (median ms; layers alone at the step's shapes):");
    println!(
        "  {:<34} {:>10} {:>10} {:>8}",
        "piece", "burn", "pytorch", "ratio"
    );
    for (name, b) in burn {
        match torch.iter().find(|(n, _)| n == name) {
            Some((_, t)) => println!("  {name:<34} {b:>10.1} {t:>10.1} {:>7.2}×", b / t),
            None => println!("  {name:<34} {b:>10.1} {:>10} {:>8}", "-", "-"),
        }
    }
}

/// Read one element back: forces the computation of `t` without copying all of it.
fn sync<const D: usize>(t: &Tensor<D>) {
    let n: usize = t.dims().iter().product();
    let _ = t.clone().reshape([n]).narrow(0, 0, 1).into_data();
}

fn ms(t0: Instant) -> f64 {
    t0.elapsed().as_secs_f64() * 1000.0
}

/// Medians of forward and backward of one layer. `fwd` builds fresh leaves and returns the
/// output and a function that reads back one of the gradients.
fn fwd_bwd<const D: usize>(
    reps: usize,
    g: &Tensor<D>,
    fwd: impl Fn() -> (Tensor<D>, SyncGrad),
) -> (f64, f64) {
    let (mut tf, mut tb) = (Vec::new(), Vec::new());
    for r in 0..reps + 1 {
        let t0 = Instant::now();
        let (y, sg) = fwd();
        sync(&y);
        let f = ms(t0);
        let loss = (y * g.clone()).sum();
        sync(&loss);
        let t1 = Instant::now();
        let grads = loss.backward();
        sg(&grads);
        let b = ms(t1);
        if r > 0 {
            tf.push(f);
            tb.push(b);
        }
    }
    (median(tf), median(tb))
}

type SyncGrad = Box<dyn Fn(&burn::tensor::Gradients)>;

fn grad_sync<const D: usize>(t: &Tensor<D>) -> SyncGrad {
    let t = t.clone();
    Box::new(move |g| {
        if let Some(gr) = t.grad(g) {
            sync(&gr);
        }
    })
}

/// The `--profile` pieces of the CPU kernels' step: trunk forward, the burn part (features
/// upload, linear layer, head, loss and their backward), trunk backward.
pub fn profile_cpu(a: &BenchArgs) -> Vec<(String, f64)> {
    let b = a.batch;
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let w = Weights::init(3, 30, 128, 54, &mut rng);
    let x: Vec<f32> = (0..b * 3 * 128 * 54)
        .map(|_| rng.gen_range(0.0f32..50.0))
        .collect();
    let y = Array3::from_shape_fn((b, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let s = trunk::Shapes::new(3, 128, 54);
    let dev = Device::flex().autodiff();
    let mut t: [Vec<f64>; 3] = Default::default();
    for r in 0..a.steps + 1 {
        let t0 = Instant::now();
        let f = trunk::forward_train(&s, &w, &x, Dropout::new(0.1, r as u64));
        let t_f = ms(t0);
        let t1 = Instant::now();
        let p = w.to_params(&dev, true);
        let feats = Tensor::<2>::from_data(
            burn::tensor::TensorData::new(f.features(), [b, s.flat()]),
            &dev,
        )
        .require_grad();
        let loss = batch_loss(
            &cfg,
            apply_head(&cfg, net::fc(&p, feats.clone()), None),
            t3(&y, &dev),
            None,
        );
        let grads = loss.backward();
        let dfeat: Vec<f32> = feats
            .grad(&grads)
            .and_then(|g| g.into_data().try_into_vec_as::<f32>().ok())
            .unwrap_or_default();
        let t_h = ms(t1);
        let t2 = Instant::now();
        let g = trunk::backward(&f, &w, &x, &dfeat);
        std::hint::black_box(&g);
        let t_b = ms(t2);
        if r > 0 {
            for (k, v) in [t_f, t_h, t_b].into_iter().enumerate() {
                t[k].push(v);
            }
        }
    }
    [
        "cpu: trunk forward (fused masks)",
        "cpu: linear + head + loss, fwd + bwd (burn)",
        "cpu: trunk backward",
    ]
    .iter()
    .zip(t)
    .map(|(n, v)| (n.to_string(), median(v)))
    .collect()
}

/// The `--profile` pieces on flex, in print order (names shared with `bench_torch.py`).
pub fn profile_burn(a: &BenchArgs) -> Vec<(String, f64)> {
    use burn::tensor::activation::relu;
    use burn::tensor::module::{conv2d, linear, max_pool2d};
    use burn::tensor::ops::{ConvOptions, MaxPoolOptions};
    use burn::tensor::TensorData;
    let reps = a.steps;
    let b = a.batch;
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut w = Weights::init(3, 30, 128, 54, &mut rng);
    let x = Array4::from_shape_fn((b, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let y = Array3::from_shape_fn((b, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(2e-5, 5e-4, &sizes);
    let dev = Device::flex().autodiff();
    let mut out: Vec<(String, f64)> = Vec::new();

    // 1. The real step, split.
    let names = [
        "step: params upload",
        "step: forward + loss (with masks)",
        "step: backward",
        "step: grads download",
        "step: adam update (host)",
    ];
    let mut t: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for s in 0..reps + 1 {
        let t0 = Instant::now();
        let p = w.to_params(&dev, true);
        sync(&p.fc.0);
        let t_up = ms(t0);
        let t1 = Instant::now();
        let o = net::forward(&p, t4(&x, &dev), Some(&Dropout::new(0.1, s as u64)));
        let loss = batch_loss(&cfg, apply_head(&cfg, o, None), t3(&y, &dev), None);
        sync(&loss);
        let t_f = ms(t1);
        let t2 = Instant::now();
        let grads = loss.backward();
        sync(
            &p.convs[0]
                .1
                .grad(&grads)
                .unwrap_or_else(|| p.convs[0].1.clone()),
        );
        let t_b = ms(t2);
        let t3_ = Instant::now();
        let g: Vec<Vec<f32>> = p
            .list()
            .iter()
            .map(|r| {
                match r {
                    net::ParamRef::R1(t) => t.grad(&grads).map(|g| g.into_data()),
                    net::ParamRef::R2(t) => t.grad(&grads).map(|g| g.into_data()),
                    net::ParamRef::R4(t) => t.grad(&grads).map(|g| g.into_data()),
                }
                .and_then(|d| d.try_into_vec_as::<f32>().ok())
                .unwrap_or_default()
            })
            .collect();
        let t_d = ms(t3_);
        let t4_ = Instant::now();
        adam.step(&mut w.tensors, &g);
        let t_a = ms(t4_);
        if s > 0 {
            for (k, v) in [t_up, t_f, t_b, t_d, t_a].into_iter().enumerate() {
                t[k].push(v);
            }
        }
    }
    for (k, n) in names.iter().enumerate() {
        out.push((n.to_string(), median(t[k].clone())));
    }

    // 2. Dropout masks alone (hashed on the host + upload), the four masks of one step.
    let shapes = [
        [b, 64, 64, 27],
        [b, 64, 29, 11],
        [b, 128, 27, 9],
        [b, 128, 25, 7],
    ];
    let mut tm = Vec::new();
    for r in 0..reps + 1 {
        let d = Dropout::new(0.1, r as u64);
        let t0 = Instant::now();
        for (l, sh) in shapes.into_iter().enumerate() {
            sync(&net::mask(sh, &d, l as u64 + 1, &dev));
        }
        if r > 0 {
            tm.push(ms(t0));
        }
    }
    out.push(("dropout masks (host hash, 4)".into(), median(tm)));

    // 3. Each layer alone, on the real activations of this input.
    let pdev = Device::flex();
    let p = w.to_params(&pdev, false);
    let x0 = t4(&x, &pdev);
    let a1 = relu(conv2d(
        x0.clone(),
        p.convs[0].0.clone(),
        Some(p.convs[0].1.clone()),
        ConvOptions::new([2, 2], [3, 3], [1, 1], 1),
    ));
    let a1p = max_pool2d(a1.clone(), MaxPoolOptions::new([3, 3]).with_stride([2, 2]));
    let c = |x: Tensor<4>, i: usize| {
        relu(conv2d(
            x,
            p.convs[i].0.clone(),
            Some(p.convs[i].1.clone()),
            ConvOptions::new([1, 1], [0, 0], [1, 1], 1),
        ))
    };
    let a2 = c(a1p.clone(), 1);
    let a3 = c(a2.clone(), 2);
    let a4 = c(a3.clone(), 3);
    let flat: Tensor<2> = a4.clone().flatten(1, 3);
    let data4 = |t: &Tensor<4>| (t.to_data(), t.dims());
    let leaf4 = |d: &(TensorData, [usize; 4]), grad: bool| {
        let t = Tensor::<4>::from_data(d.0.clone(), &dev);
        if grad {
            t.require_grad()
        } else {
            t
        }
    };
    let wdata: Vec<TensorData> = p
        .list()
        .iter()
        .map(|r| match r {
            net::ParamRef::R1(t) => t.to_data(),
            net::ParamRef::R2(t) => t.to_data(),
            net::ParamRef::R4(t) => t.to_data(),
        })
        .collect();
    let wleaf4 = |i: usize| Tensor::<4>::from_data(wdata[i].clone(), &dev).require_grad();
    let wleaf1 = |i: usize| Tensor::<1>::from_data(wdata[i].clone(), &dev).require_grad();
    let upstream4 = |dims: [usize; 4], rng: &mut rand_chacha::ChaCha8Rng| {
        let n: usize = dims.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        Tensor::<4>::from_data(TensorData::new(v, dims), &dev)
    };
    let convs: [(
        &str,
        usize,
        (TensorData, [usize; 4]),
        [usize; 4],
        usize,
        usize,
        bool,
    ); 4] = [
        ("conv1 7x7/2 3->64", 0, data4(&x0), a1.dims(), 2, 3, false),
        ("conv2 3x3 64->64", 2, data4(&a1p), a2.dims(), 1, 0, true),
        ("conv3 3x3 64->128", 4, data4(&a2), a3.dims(), 1, 0, true),
        ("conv4 3x3 128->128", 6, data4(&a3), a4.dims(), 1, 0, true),
    ];
    for (name, wi, xin, odims, stride, pad, xgrad) in convs {
        let g = upstream4(odims, &mut rng);
        let (f, bw) = fwd_bwd(reps, &g, || {
            let xi = leaf4(&xin, xgrad);
            let wt = wleaf4(wi);
            let bt = wleaf1(wi + 1);
            let sg = grad_sync(&wt);
            let y = conv2d(
                xi,
                wt,
                Some(bt),
                ConvOptions::new([stride, stride], [pad, pad], [1, 1], 1),
            );
            (y, sg)
        });
        out.push((format!("{name} fwd"), f));
        out.push((format!("{name} bwd"), bw));
    }
    // Max-pool 3×3/2 on conv1's activation.
    let a1d = data4(&a1);
    let g = upstream4(a1p.dims(), &mut rng);
    let (f, bw) = fwd_bwd(reps, &g, || {
        let xi = leaf4(&a1d, true);
        let sg = grad_sync(&xi);
        (
            max_pool2d(xi, MaxPoolOptions::new([3, 3]).with_stride([2, 2])),
            sg,
        )
    });
    out.push(("maxpool 3x3/2 fwd".into(), f));
    out.push(("maxpool 3x3/2 bwd".into(), bw));
    // ReLU + dropout product on conv1's output (the largest activation).
    let m = net::mask(a1.dims(), &Dropout::new(0.1, 9), 1, &dev);
    let g = upstream4(a1.dims(), &mut rng);
    let (f, bw) = fwd_bwd(reps, &g, || {
        let xi = leaf4(&a1d, true);
        let sg = grad_sync(&xi);
        (relu(xi) * m.clone(), sg)
    });
    out.push(("relu+dropout (conv1 out) fwd".into(), f));
    out.push(("relu+dropout (conv1 out) bwd".into(), bw));
    // Linear 22,400 → 30.
    let fd = flat.to_data();
    let gv: Vec<f32> = (0..b * 30).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let g = Tensor::<2>::from_data(TensorData::new(gv, [b, 30]), &dev);
    let (f, bw) = fwd_bwd(reps, &g, || {
        let xi = Tensor::<2>::from_data(fd.clone(), &dev).require_grad();
        let wt = Tensor::<2>::from_data(wdata[8].clone(), &dev).require_grad();
        let bt = wleaf1(9);
        let sg = grad_sync(&wt);
        (linear(xi, wt, Some(bt)), sg)
    });
    out.push(("linear 22400->30 fwd".into(), f));
    out.push(("linear 22400->30 bwd".into(), bw));
    out
}
