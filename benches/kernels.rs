//! Criterion benchmarks of the hot kernels (`cargo bench`): HOG of one frame, one KNN query
//! batch, forward kinematics of a batch, one ConvNet training step. These time bedpose alone;
//! the ratios against scikit-learn and PyTorch on the same machine come from `bedpose bench`.

use bedpose::features::hog::{hog_slice, HogParams};
use bedpose::models::knn::{knn_predict, KnnSearch, KnnWeights};
use criterion::{criterion_group, criterion_main, Criterion};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed)
}

/// HOG (8 orientations, 4×4 cells, 1×1 blocks) of one 2×-upsampled frame, 128×54.
fn hog_one_frame(c: &mut Criterion) {
    let mut r = rng(1);
    let img: Vec<f64> = (0..128 * 54).map(|_| r.gen_range(0.0..100.0)).collect();
    let p = HogParams::default();
    c.bench_function("hog one frame 128x54", |b| {
        b.iter(|| hog_slice(black_box(&img), 128, 54, &p))
    });
}

/// KNN (k = 10, distance weights, brute force) of 64 queries against 2,000 training frames of
/// 3,328 HOG features.
fn knn_query_batch(c: &mut Criterion) {
    let mut r = rng(2);
    let x = Array2::from_shape_fn((2000, 3328), |_| r.gen_range(0.0..1.0));
    let y = Array2::from_shape_fn((2000, 30), |_| r.gen_range(0.0..1000.0));
    let q = Array2::from_shape_fn((64, 3328), |_| r.gen_range(0.0..1.0));
    let mut g = c.benchmark_group("knn");
    g.sample_size(10);
    g.bench_function("64 queries x 2000 train x 3328 features", |b| {
        b.iter(|| {
            knn_predict(
                &x,
                &y,
                black_box(&q),
                10,
                KnnWeights::Distance,
                KnnSearch::Brute,
            )
            .expect("knn")
        })
    });
    g.finish();
}

/// Forward kinematics of a batch of 128 poses on burn's flex backend.
fn fk_batch(c: &mut Criterion) {
    use bedpose::models::convnet::kinematics::{forward_kinematics, RightWrist};
    use burn_tensor::{Device, Tensor, TensorData};
    let dev = Device::flex();
    let mut r = rng(3);
    let b = 128;
    let t = |n: usize, lo: f32, hi: f32, r: &mut rand_chacha::ChaCha8Rng| {
        let v: Vec<f32> = (0..b * n).map(|_| r.gen_range(lo..hi)).collect();
        Tensor::<2>::from_data(TensorData::new(v, [b, n]), &dev)
    };
    let angles = t(20, -1.0, 1.0, &mut r);
    let lengths = t(17, 0.1, 0.5, &mut r);
    let root = t(3, 0.3, 1.5, &mut r);
    c.bench_function("forward kinematics batch 128", |bch| {
        bch.iter(|| {
            let out = forward_kinematics(
                angles.clone(),
                lengths.clone(),
                root.clone(),
                RightWrist::Intended,
            );
            black_box(out.joints_m.into_data())
        })
    });
}

/// One training step of the direct ConvNet (forward, loss, backward, Adam) at batch 32, the
/// quick profile's batch, on burn's flex backend.
fn train_step_batch32(c: &mut Criterion) {
    use bedpose::models::convnet::net::Weights;
    use bedpose::models::convnet::train::{train_step, Step};
    use bedpose::models::convnet::{Adam, DirectParams, NetConfig};
    use burn_tensor::Device;
    use ndarray::{Array3, Array4};
    let batch = 32;
    let cfg = NetConfig::direct(&DirectParams::default());
    let mut r = rng(4);
    let mut w = Weights::init(3, 30, 128, 54, &mut r);
    let x = Array4::from_shape_fn((batch, 3, 128, 54), |_| r.gen_range(0.0f32..50.0));
    let y = Array3::from_shape_fn((batch, 10, 3), |_| r.gen_range(0.0f32..1.5));
    let lengths = Array2::zeros((batch, bedpose::models::convnet::kinematics::N_LINKS));
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(1e-3, 5e-4, &sizes);
    let dev = Device::flex().autodiff();
    let step = Step {
        cfg: &cfg,
        x: &x,
        y: &y,
        lengths: &lengths,
        const_lengths: None,
        engine: bedpose::models::convnet::config::TrunkEngine::Cpu,
        loss_rows: batch,
    };
    let mut g = c.benchmark_group("convnet");
    g.sample_size(10);
    g.bench_function("direct train step batch 32", |b| {
        b.iter(|| train_step(&step, &mut w, &mut adam, &mut rng(5), &dev).expect("finite loss"))
    });
    g.finish();
}

criterion_group!(
    benches,
    hog_one_frame,
    knn_query_batch,
    fk_batch,
    train_step_batch32
);
criterion_main!(benches);
