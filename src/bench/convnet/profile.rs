//! `bedpose bench convnet --profile`: a training step split into its pieces, each synchronised
//! by reading a value back before the clock stops, on the project's CPU kernels and on burn's
//! own ops (the step's parts, the dropout masks, and each layer alone at the step's shapes).

use super::{median, BenchArgs};
use bedpose::models::convnet::net::{self, Dropout, Weights};
use bedpose::models::convnet::trunk;
use bedpose::models::convnet::{apply_head, batch_loss, t3, t4, Adam, DirectParams, NetConfig};
use burn_tensor::{Device, Tensor};
use ndarray::{Array3, Array4};
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// The profile table: burn ms, PyTorch ms where the same piece was timed there, and the ratio.
pub(super) fn print_profile(burn: &[(String, f64)], torch: &[(String, f64)]) {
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

type SyncGrad = Box<dyn Fn(&burn_tensor::Gradients)>;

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
            burn_tensor::TensorData::new(f.features(), [b, s.flat()]),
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

/// The `--profile` pieces on flex, in print order (names shared with `bench_torch.py`): the
/// real step split, the dropout masks alone, then each layer alone.
pub fn profile_burn(a: &BenchArgs) -> Vec<(String, f64)> {
    let reps = a.steps;
    let b = a.batch;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut w = Weights::init(3, 30, 128, 54, &mut rng);
    let x = Array4::from_shape_fn((b, 3, 128, 54), |_| rng.gen_range(0.0f32..50.0));
    let y = Array3::from_shape_fn((b, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let dev = Device::flex().autodiff();
    let mut out = profile_burn_step(reps, &mut w, &x, &y, &dev);
    out.push((
        "dropout masks (host hash, 4)".into(),
        profile_burn_masks(reps, b, &dev),
    ));
    out.extend(profile_burn_layers(reps, &w, &x, &mut rng, &dev));
    out
}

/// The real training step on flex, split into its pieces (Adam updates `w` as the step does).
fn profile_burn_step(
    reps: usize,
    w: &mut Weights,
    x: &Array4<f32>,
    y: &Array3<f32>,
    dev: &Device,
) -> Vec<(String, f64)> {
    let cfg = NetConfig::direct(&DirectParams::default());
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(2e-5, 5e-4, &sizes);
    let mut out: Vec<(String, f64)> = Vec::new();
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
        let p = w.to_params(dev, true);
        sync(&p.fc.0);
        let t_up = ms(t0);
        let t1 = Instant::now();
        let o = net::forward(&p, t4(x, dev), Some(&Dropout::new(0.1, s as u64)));
        let loss = batch_loss(&cfg, apply_head(&cfg, o, None), t3(y, dev), None);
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
    out
}

/// Dropout masks alone (hashed on the host + upload), the four masks of one step: the median
/// time.
fn profile_burn_masks(reps: usize, b: usize, dev: &Device) -> f64 {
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
            sync(&net::mask(sh, &d, l as u64 + 1, dev));
        }
        if r > 0 {
            tm.push(ms(t0));
        }
    }
    median(tm)
}

/// Each layer alone, forward and backward, on the real activations of the input `x` (the
/// upstream gradients drawn from `rng`).
fn profile_burn_layers(
    reps: usize,
    w: &Weights,
    x: &Array4<f32>,
    rng: &mut rand_chacha::ChaCha8Rng,
    dev: &Device,
) -> Vec<(String, f64)> {
    use burn_tensor::activation::relu;
    use burn_tensor::module::{conv2d, linear, max_pool2d};
    use burn_tensor::ops::{ConvOptions, MaxPoolOptions};
    use burn_tensor::TensorData;
    let b = x.dim().0;
    let mut out: Vec<(String, f64)> = Vec::new();
    let pdev = Device::flex();
    let p = w.to_params(&pdev, false);
    let x0 = t4(x, &pdev);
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
        let t = Tensor::<4>::from_data(d.0.clone(), dev);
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
    let wleaf4 = |i: usize| Tensor::<4>::from_data(wdata[i].clone(), dev).require_grad();
    let wleaf1 = |i: usize| Tensor::<1>::from_data(wdata[i].clone(), dev).require_grad();
    let upstream4 = |dims: [usize; 4], rng: &mut rand_chacha::ChaCha8Rng| {
        let n: usize = dims.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        Tensor::<4>::from_data(TensorData::new(v, dims), dev)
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
        let g = upstream4(odims, rng);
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
    let g = upstream4(a1p.dims(), rng);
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
    let m = net::mask(a1.dims(), &Dropout::new(0.1, 9), 1, dev);
    let g = upstream4(a1.dims(), rng);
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
    let g = Tensor::<2>::from_data(TensorData::new(gv, [b, 30]), dev);
    let (f, bw) = fwd_bwd(reps, &g, || {
        let xi = Tensor::<2>::from_data(fd.clone(), dev).require_grad();
        let wt = Tensor::<2>::from_data(wdata[8].clone(), dev).require_grad();
        let bt = wleaf1(9);
        let sg = grad_sync(&wt);
        (linear(xi, wt, Some(bt)), sg)
    });
    out.push(("linear 22400->30 fwd".into(), f));
    out.push(("linear 22400->30 bwd".into(), bw));
    out
}
