//! The convolutional trunk of [`super::net`] (conv1 … conv4 with ReLU, dropout and the max-pool,
//! up to the flattened features) on the CPU, forward and backward, in the project's own kernels
//! ([`super::kernels`]). It is what the flex backend trains and estimates with; the linear layer,
//! the heads and the losses stay burn code, chained to this at the features: the trunk's output
//! enters burn's autodiff as a leaf, and the leaf's gradient comes back here.
//!
//! Why not burn's own ops: burn 0.22's flex backward passes of convolution and pooling cost 4–9×
//! PyTorch's (`bedpose bench convnet --profile`), and its dispatch tensor has no public way to
//! register a custom backward for one backend only. The GPU backends keep burn's kernels
//! ([`super::net::forward`]); both paths draw the same dropout masks ([`kernels::Dropout`]).
//!
//! Threads: a batch is split into fixed groups of [`GROUP`] images, whose columns sit side by
//! side in one GEMM per layer; groups run in parallel on the current rayon pool, each on one
//! thread. The weight gradients are summed within a group by its GEMM and across groups in order,
//! so the result bits do not depend on the thread count.

use super::kernels::{self, ConvGeom, Dropout, PoolGeom};
use super::net::Weights;
use rayon::prelude::*;

/// Images that share one GEMM per layer (forward and backward); the weight gradients are summed
/// within a group by its GEMM and across groups in order.
pub const GROUP: usize = 4;

/// The layer numbers that key the dropout masks (after conv1 … conv4).
const DROP_LAYERS: [u64; 4] = [1, 2, 3, 4];

/// Shapes of the trunk for an input of `in_ch × h × w`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shapes {
    pub conv: [ConvGeom; 4],
    pub pool: PoolGeom,
}

impl Shapes {
    pub fn new(in_ch: usize, h: usize, w: usize) -> Self {
        let c1 = ConvGeom {
            c_in: in_ch,
            c_out: 64,
            h,
            w,
            k: 7,
            stride: 2,
            pad: 3,
        };
        let pool = PoolGeom {
            c: 64,
            h: c1.h_out(),
            w: c1.w_out(),
            k: 3,
            stride: 2,
        };
        let c2 = ConvGeom {
            c_in: 64,
            c_out: 64,
            h: pool.h_out(),
            w: pool.w_out(),
            k: 3,
            stride: 1,
            pad: 0,
        };
        let c3 = ConvGeom {
            c_in: 64,
            c_out: 128,
            h: c2.h_out(),
            w: c2.w_out(),
            k: 3,
            stride: 1,
            pad: 0,
        };
        let c4 = ConvGeom {
            c_in: 128,
            c_out: 128,
            h: c3.h_out(),
            w: c3.w_out(),
            k: 3,
            stride: 1,
            pad: 0,
        };
        Self {
            conv: [c1, c2, c3, c4],
            pool,
        }
    }
    pub fn in_len(&self) -> usize {
        self.conv[0].in_len()
    }
    /// Flattened features per image.
    pub fn flat(&self) -> usize {
        self.conv[3].out_len()
    }
}

/// What the backward pass of one image needs: each layer's input and output.
pub struct ImageCache {
    /// conv1's output after ReLU and dropout (the pool's input).
    a1: Vec<f32>,
    pool_argmax: Vec<u32>,
    /// The pool's output (conv2's input).
    pooled: Vec<f32>,
    a2: Vec<f32>,
    a3: Vec<f32>,
    /// conv4's output: the image's features.
    pub a4: Vec<f32>,
}

/// The forward pass of a batch: one cache per image, and for a training step each group's
/// im2col matrices of conv1 … conv4 (the backward pass's GEMMs read them again).
pub struct Forward {
    pub shapes: Shapes,
    pub images: Vec<ImageCache>,
    /// Per group of [`GROUP`] images, the four layers' forward GEMM buffers, whose first
    /// `kdim · n·p` values are the layer's im2col matrix (empty: not kept, the backward pass
    /// builds them again). Dropping the `Forward` hands them to the next step.
    cols: Vec<Vec<Vec<f32>>>,
    drop: Dropout,
}

impl Forward {
    /// The features of all images, row-major `n × flat`.
    pub fn features(&self) -> Vec<f32> {
        let mut f = Vec::with_capacity(self.images.len() * self.shapes.flat());
        for im in &self.images {
            f.extend_from_slice(&im.a4);
        }
        f
    }
}

thread_local! {
    /// This thread's GEMM scratch for the layers whose im2col matrices are not kept (inference,
    /// MC passes, the backward pass): reused from call to call, so that it is zero-filled once
    /// per thread instead of once per layer and group (see [`kernels::conv_relu_forward`]).
    static SCRATCH: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Run `f` on this thread's scratch (a fresh one if it is already in use further up the stack).
fn with_scratch<T>(f: impl FnOnce(&mut Vec<f32>) -> T) -> T {
    let mut buf = SCRATCH.take();
    let out = f(&mut buf);
    SCRATCH.set(buf);
    out
}

/// The im2col buffers of earlier training steps, per layer, which [`Forward`] hands back when it
/// is dropped: the next step's layer takes one of the same length, which is then not zero-filled
/// again. At most [`KEPT_PER_LAYER`] are kept per layer.
static KEPT_COLS: std::sync::Mutex<[Vec<Vec<f32>>; 4]> =
    std::sync::Mutex::new([Vec::new(), Vec::new(), Vec::new(), Vec::new()]);
const KEPT_PER_LAYER: usize = 64;

fn kept_cols() -> std::sync::MutexGuard<'static, [Vec<Vec<f32>>; 4]> {
    // A panic elsewhere cannot leave a pool of plain buffers inconsistent.
    KEPT_COLS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Run layer `layer`'s forward GEMM `f` on its scratch. When `cols` is `Some` (a training step,
/// which keeps the im2col matrices), that is a buffer of an earlier step's, appended to `cols`
/// afterwards: its first `kdim · n·p` values are the im2col matrix, and the rest, the GEMM's
/// output, stays allocated for the buffer's next use. Otherwise it is this thread's scratch.
fn on_forward_scratch(
    layer: usize,
    cols: &mut Option<Vec<Vec<f32>>>,
    f: impl FnOnce(&mut Vec<f32>),
) {
    match cols {
        Some(kept) => {
            let mut col = kept_cols()[layer].pop().unwrap_or_default();
            f(&mut col);
            kept.push(col);
        }
        None => with_scratch(f),
    }
}

impl Drop for Forward {
    fn drop(&mut self) {
        if self.cols.is_empty() {
            return;
        }
        let mut pool = kept_cols();
        for group in self.cols.drain(..) {
            for (l, buf) in group.into_iter().enumerate() {
                if pool[l].len() < KEPT_PER_LAYER {
                    pool[l].push(buf);
                }
            }
        }
    }
}

/// conv1 + ReLU of a group of images (the deterministic prefix, before any dropout).
pub fn prefix_group(s: &Shapes, w: &Weights, xs: &[&[f32]]) -> Vec<Vec<f32>> {
    prefix_group_cols(s, w, xs, &mut None)
}

/// [`prefix_group`], which also hands back conv1's im2col matrix when `cols` is `Some`.
fn prefix_group_cols(
    s: &Shapes,
    w: &Weights,
    xs: &[&[f32]],
    cols: &mut Option<Vec<Vec<f32>>>,
) -> Vec<Vec<f32>> {
    let mut a1 = vec![Vec::new(); xs.len()];
    on_forward_scratch(0, cols, |col| {
        kernels::conv_relu_forward(
            &s.conv[0],
            xs,
            &w.tensors[0],
            &w.tensors[1],
            &Dropout::none(),
            0,
            0,
            col,
            &mut a1,
        )
    });
    a1
}

/// The rest of a group's forward from conv1's ReLU outputs `a1` (before their dropout);
/// `first_image` is the batch index of the group's first image, which with `drop` decides the
/// masks.
/// When `cols` is `Some`, conv2 … conv4's im2col matrices are appended to it.
fn suffix_group(
    s: &Shapes,
    w: &Weights,
    mut a1: Vec<Vec<f32>>,
    first_image: usize,
    drop: &Dropout,
    cols: &mut Option<Vec<Vec<f32>>>,
) -> Vec<ImageCache> {
    let n = a1.len();
    let mut pooled = vec![vec![0.0; s.pool.out_len()]; n];
    let mut argmax = vec![vec![0u32; s.pool.out_len()]; n];
    for (i, a) in a1.iter_mut().enumerate() {
        let base = ((first_image + i) * a.len()) as u64;
        kernels::apply_mask(drop, DROP_LAYERS[0], base, a);
        kernels::max_pool_forward(&s.pool, a, &mut pooled[i], &mut argmax[i]);
    }
    let mut run = |l: usize, xs: &[Vec<f32>]| {
        let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let mut outs = vec![Vec::new(); n];
        on_forward_scratch(l, cols, |col| {
            kernels::conv_relu_forward(
                &s.conv[l],
                &refs,
                &w.tensors[2 * l],
                &w.tensors[2 * l + 1],
                drop,
                DROP_LAYERS[l],
                first_image,
                col,
                &mut outs,
            )
        });
        outs
    };
    let a2 = run(1, &pooled);
    let a3 = run(2, &a2);
    let a4 = run(3, &a3);
    let mut out = Vec::with_capacity(n);
    for (((((a1, pool_argmax), pooled), a2), a3), a4) in a1
        .into_iter()
        .zip(argmax)
        .zip(pooled)
        .zip(a2)
        .zip(a3)
        .zip(a4)
    {
        out.push(ImageCache {
            a1,
            pool_argmax,
            pooled,
            a2,
            a3,
            a4,
        });
    }
    out
}

/// The images of a batch of `n`, in the fixed groups of [`GROUP`] that share GEMMs.
fn groups(n: usize) -> impl IndexedParallelIterator<Item = std::ops::Range<usize>> {
    (0..n.div_ceil(GROUP))
        .into_par_iter()
        .map(move |g| g * GROUP..((g + 1) * GROUP).min(n))
}

/// Forward of a batch `x` (`n × in_len`, NCHW) with dropout `drop`, for inference: what
/// [`backward`] needs is kept but for the im2col matrices (it builds them again if called).
pub fn forward(s: &Shapes, w: &Weights, x: &[f32], drop: Dropout) -> Forward {
    forward_keeping(s, w, x, drop, false)
}

/// Forward of a training step: also keeps every layer's im2col matrix for [`backward`]
/// (3.1 MB an image at the paper's input size), which then does not build them again.
pub fn forward_train(s: &Shapes, w: &Weights, x: &[f32], drop: Dropout) -> Forward {
    forward_keeping(s, w, x, drop, true)
}

fn forward_keeping(s: &Shapes, w: &Weights, x: &[f32], drop: Dropout, keep: bool) -> Forward {
    let n = x.len() / s.in_len();
    let per: Vec<(Vec<ImageCache>, Vec<Vec<f32>>)> = groups(n)
        .map(|r| {
            let xs: Vec<&[f32]> = r
                .clone()
                .map(|b| &x[b * s.in_len()..(b + 1) * s.in_len()])
                .collect();
            let mut cols = keep.then(Vec::new);
            let a1 = prefix_group_cols(s, w, &xs, &mut cols);
            let ims = suffix_group(s, w, a1, r.start, &drop, &mut cols);
            (ims, cols.unwrap_or_default())
        })
        .collect();
    let (images, cols): (Vec<Vec<ImageCache>>, Vec<Vec<Vec<f32>>>) = per.into_iter().unzip();
    Forward {
        shapes: *s,
        images: images.into_iter().flatten().collect(),
        cols: if keep { cols } else { Vec::new() },
        drop,
    }
}

/// The MC passes of one image from its prefix `h1`: `passes` forwards with the masks of
/// "images" 0 … passes − 1 under `drop` (the same as a batch of `passes` copies); their
/// features, row-major `passes × flat`.
pub fn mc_features(s: &Shapes, w: &Weights, h1: &[f32], passes: usize, drop: Dropout) -> Vec<f32> {
    let per: Vec<Vec<ImageCache>> = groups(passes)
        .map(|r| suffix_group(s, w, vec![h1.to_vec(); r.len()], r.start, &drop, &mut None))
        .collect();
    let mut f = Vec::with_capacity(passes * s.flat());
    for im in per.iter().flatten() {
        f.extend_from_slice(&im.a4);
    }
    f
}

/// Backward of [`forward`] from the gradient of the features (`n × flat`): the gradients of
/// conv1 … conv4's weights and biases, in `param_shapes` order (8 arrays).
pub fn backward(f: &Forward, w: &Weights, x: &[f32], dfeat: &[f32]) -> Vec<Vec<f32>> {
    let s = &f.shapes;
    let n = f.images.len();
    let zeros = || -> Vec<Vec<f32>> { (0..8).map(|i| vec![0.0; w.tensors[i].len()]).collect() };
    let partial: Vec<Vec<Vec<f32>>> = groups(n)
        .map(|r| {
            let mut g = zeros();
            let xs: Vec<&[f32]> = r
                .clone()
                .map(|b| &x[b * s.in_len()..(b + 1) * s.in_len()])
                .collect();
            let ims: Vec<&ImageCache> = r.clone().map(|b| &f.images[b]).collect();
            let cols = f.cols.get(r.start / GROUP).map(|c| c.as_slice());
            let d: Vec<Vec<f32>> = r
                .map(|b| dfeat[b * s.flat()..(b + 1) * s.flat()].to_vec())
                .collect();
            with_scratch(|col| backward_group(s, w, &ims, &xs, cols, d, f.drop.scale, &mut g, col));
            g
        })
        .collect();
    let mut total = zeros();
    for g in partial {
        for (t, gi) in total.iter_mut().zip(g) {
            t.iter_mut().zip(gi).for_each(|(a, b)| *a += b);
        }
    }
    total
}

/// `cols`: the group's four im2col matrices from [`forward_train`], or None to build them here;
/// `col`: GEMM scratch.
fn backward_group(
    s: &Shapes,
    w: &Weights,
    ims: &[&ImageCache],
    x: &[&[f32]],
    cols: Option<&[Vec<f32>]>,
    mut d: Vec<Vec<f32>>,
    scale: f32,
    g: &mut [Vec<f32>],
    col: &mut Vec<f32>,
) {
    // Layer l's im2col matrix of the group: the kept one, or built from its inputs.
    let cols_of = |l: usize, inputs: &[&[f32]]| -> std::borrow::Cow<'_, [f32]> {
        match cols {
            Some(c) => {
                let g = &s.conv[l];
                std::borrow::Cow::Borrowed(&c[l][..g.kdim() * inputs.len() * g.p()])
            }
            None => std::borrow::Cow::Owned(kernels::group_im2col(&s.conv[l], inputs)),
        }
    };
    for l in (1..4).rev() {
        let geo = &s.conv[l];
        let (inputs, outputs): (Vec<&[f32]>, Vec<&[f32]>) = ims
            .iter()
            .map(|im| match l {
                1 => (im.pooled.as_slice(), im.a2.as_slice()),
                2 => (im.a2.as_slice(), im.a3.as_slice()),
                _ => (im.a3.as_slice(), im.a4.as_slice()),
            })
            .unzip();
        for (di, o) in d.iter_mut().zip(&outputs) {
            kernels::relu_dropout_backward(o, di, scale);
        }
        let mut dx = vec![vec![0.0; geo.in_len()]; ims.len()];
        let refs: Vec<&[f32]> = d.iter().map(|v| v.as_slice()).collect();
        let (dw, rest) = g[2 * l..].split_at_mut(1);
        kernels::conv_backward_cols(
            geo,
            &cols_of(l, &inputs),
            &w.tensors[2 * l],
            &refs,
            col,
            &mut dw[0],
            &mut rest[0],
            Some(&mut dx),
        );
        d = dx;
    }
    // d now holds the pool outputs' gradients.
    let mut da1 = vec![vec![0.0; s.pool.c * s.pool.h * s.pool.w]; ims.len()];
    for ((da, di), im) in da1.iter_mut().zip(&d).zip(ims) {
        kernels::max_pool_backward(&im.pool_argmax, di, da);
        kernels::relu_dropout_backward(&im.a1, da, scale);
    }
    let refs: Vec<&[f32]> = da1.iter().map(|v| v.as_slice()).collect();
    let (dw, rest) = g[0..].split_at_mut(1);
    // conv1's input is the image: no input gradient.
    kernels::conv_backward_cols(
        &s.conv[0],
        &cols_of(0, x),
        &w.tensors[0],
        &refs,
        col,
        &mut dw[0],
        &mut rest[0],
        None,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::convnet::net;
    use burn_tensor::{Device, Tensor, TensorData};
    use rand::{Rng, SeedableRng};

    fn setup(n: usize, h: usize, wd: usize) -> (Weights, Vec<f32>, Vec<f32>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let w = Weights::init(3, 30, h, wd, &mut rng);
        let x: Vec<f32> = (0..n * 3 * h * wd)
            .map(|_| rng.gen_range(0.0f32..5.0))
            .collect();
        let u: Vec<f32> = (0..n * net::flat_features(h, wd))
            .map(|_| rng.gen_range(-1.0f32..1.0))
            .collect();
        (w, x, u)
    }

    fn rel_close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 2e-5 * scale,
                "{what}[{i}]: {x} vs {y} (scale {scale})"
            );
        }
    }

    /// Forward features and all eight gradients against burn's own ops (the GPU path's code),
    /// with the same dropout masks, on the network's input size.
    #[test]
    fn trunk_equals_burns_ops_forward_and_backward() {
        let (n, h, wd) = (3, 128, 54);
        let (w, x, u) = setup(n, h, wd);
        let s = Shapes::new(3, h, wd);
        assert_eq!(s.flat(), 22_400);
        let drop = Dropout::new(0.1, 77);
        let f = forward(&s, &w, &x, drop);
        let ours = backward(&f, &w, &x, &u);

        let dev = Device::flex().autodiff();
        let p = w.to_params(&dev, true);
        let xt = Tensor::<4>::from_data(TensorData::new(x.clone(), [n, 3, h, wd]), &dev);
        let feats = net::trunk(&p, xt, Some(&drop));
        let ut = Tensor::<2>::from_data(TensorData::new(u.clone(), [n, s.flat()]), &dev);
        let fb = feats
            .clone()
            .inner()
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        rel_close(&f.features(), &fb, "features");
        let grads = (feats * ut).sum().backward();
        let theirs = crate::models::convnet::optimiser::grads_of(&p, &grads);
        for i in 0..8 {
            rel_close(
                &ours[i],
                &theirs[i],
                &format!("grad {}", net::param_shapes(3, 30, 22_400)[i].0),
            );
        }
    }

    /// The training forward's kept im2col matrices give the backward pass the same bits as
    /// building them again.
    #[test]
    fn kept_columns_change_no_gradient_bit() {
        let (n, h, wd) = (6, 48, 32);
        let (w, x, u) = setup(n, h, wd);
        let s = Shapes::new(3, h, wd);
        let drop = Dropout::new(0.2, 8);
        let kept = forward_train(&s, &w, &x, drop);
        let rebuilt = forward(&s, &w, &x, drop);
        assert_eq!(kept.cols.len(), n.div_ceil(GROUP));
        assert!(rebuilt.cols.is_empty());
        assert_eq!(kept.features(), rebuilt.features());
        assert_eq!(backward(&kept, &w, &x, &u), backward(&rebuilt, &w, &x, &u));
    }

    #[test]
    fn gradients_do_not_depend_on_the_thread_count() {
        let (n, h, wd) = (9, 48, 32);
        let (w, x, u) = setup(n, h, wd);
        let s = Shapes::new(3, h, wd);
        let run = |t: usize| {
            crate::core::pool::install(t, || {
                let f = forward(&s, &w, &x, Dropout::new(0.2, 5));
                (f.features(), backward(&f, &w, &x, &u))
            })
            .unwrap()
        };
        assert_eq!(run(1), run(2));
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn mc_passes_equal_batch_images_with_the_same_masks() {
        let (h, wd) = (48, 32);
        let (w, x, _) = setup(1, h, wd);
        let s = Shapes::new(3, h, wd);
        let drop = Dropout::new(0.3, 9);
        let h1 = prefix_group(&s, &w, &[&x]).remove(0);
        let mc = mc_features(&s, &w, &h1, 3, drop);
        let x3: Vec<f32> = x.iter().chain(&x).chain(&x).copied().collect();
        assert_eq!(mc, forward(&s, &w, &x3, drop).features());
        let flat = s.flat();
        assert_ne!(
            mc[..flat],
            mc[flat..2 * flat],
            "passes draw different masks"
        );
    }
}
