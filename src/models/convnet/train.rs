//! Training of the ConvNets (original-method.md §4.4; paper §IV-C): Adam with L2 weight decay
//! added to the gradient (PyTorch-0.3 semantics), batches shuffled per epoch, the per-batch
//! augmentation order of §3.2 (scale → flip → shift, crop, upsample, then noise for the direct
//! model only), link-length labels (§5.5) scaled by the scale factor and swapped on a flip (§3.3–3.4).
//!
//! Determinism: every random draw comes from a `crate::seed` stream named by what it is and where
//! it is (`shuffle/e3`, `augment/e3/i17`, `dropout/e3/b2`), so a run resumed from a checkpoint
//! draws exactly what an uninterrupted run would. Checkpoints (`checkpoint.npz` + `checkpoint.json`
//! in `ctx.work_dir`) hold the weights, Adam's moments and step, the position (epoch, batch) and the
//! loss curve so far.
//!
//! Units: labels and losses in metres.

use super::kinematics::{self, RightWrist, LINK_FLIP_PAIRS, N_KIN_OUT, N_LINKS, ROOT_OFFSET_M};
use super::loss::{self, KinWeights};
use super::net::{self, ParamRef, Params, Weights};
use super::{
    Channels, DirectParams, KinematicParams, Lengths, LossKind, PretrainParams, PRETRAINED_FILE,
    WEIGHTS_FILE,
};
use crate::data::Frames;
use crate::features::augment::augment_frame;
use crate::features::preprocess::{network_input, padded_stack};
use crate::models::{FoldInput, FoldOutput, LossPoint, ModelContext, ModelError};
use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{Array2, Array3, Array4, Axis};
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// What head the net has and how it is trained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Head {
    Direct {
        loss: LossKind,
    },
    Kinematic {
        lengths: Lengths,
        weights: KinWeightsSer,
        wrist: RightWrist,
    },
}

/// `KinWeights` in a serialisable form.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct KinWeightsSer {
    pub kind: LossKind,
    pub alpha: f64,
    pub beta: f64,
    pub torso_weight: f64,
}
impl From<KinWeightsSer> for KinWeights {
    fn from(w: KinWeightsSer) -> Self {
        KinWeights {
            kind: w.kind,
            alpha: w.alpha,
            beta: w.beta,
            torso_weight: w.torso_weight,
        }
    }
}

/// Everything about the network that training and estimation need.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NetConfig {
    pub head: Head,
    pub dropout: f64,
    pub mc_passes: usize,
    pub channels: Channels,
    /// Per-pixel noise augmentation (direct model, §3.6), if `[augment] noise` is on.
    pub noise_allowed: bool,
    /// Use the pretrain stage's weights as the initialisation.
    pub from_pretrain: bool,
}

impl NetConfig {
    pub fn direct(p: &DirectParams) -> Self {
        Self {
            head: Head::Direct { loss: p.loss },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            noise_allowed: true,
            from_pretrain: false,
        }
    }
    pub fn kinematic(p: &KinematicParams) -> Self {
        let weights = KinWeightsSer {
            kind: p.loss,
            alpha: p.alpha,
            beta: p.beta(),
            torso_weight: p.torso_weight,
        };
        Self {
            head: Head::Kinematic {
                lengths: p.lengths,
                weights,
                wrist: p.right_wrist,
            },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            noise_allowed: false,
            from_pretrain: p.pretrain.enabled,
        }
    }
    /// The pre-training network: regressed lengths, the pretrain α and β.
    pub fn pretrain(p: &KinematicParams) -> Self {
        let weights = KinWeightsSer {
            kind: p.loss,
            alpha: p.pretrain.alpha,
            beta: p.pretrain.beta,
            torso_weight: p.torso_weight,
        };
        Self {
            head: Head::Kinematic {
                lengths: Lengths::Regressed,
                weights,
                wrist: p.right_wrist,
            },
            dropout: p.dropout,
            mc_passes: p.mc_passes,
            channels: p.channels,
            noise_allowed: false,
            from_pretrain: false,
        }
    }
    pub fn n_out(&self) -> usize {
        match self.head {
            Head::Direct { .. } => 30,
            Head::Kinematic { .. } => N_KIN_OUT,
        }
    }
    pub fn in_ch(&self) -> usize {
        self.channels.indices().len()
    }
    pub fn is_kinematic(&self) -> bool {
        matches!(self.head, Head::Kinematic { .. })
    }
}

/// The head's output: joints [B, 10, 3] m, the network's lengths [B, 17] m (kinematic), and the
/// unlabelled joints [B, 8, 3] m (kinematic).
pub struct HeadOut {
    pub joints_m: Tensor<3>,
    pub lengths_m: Option<Tensor<2>>,
    pub extra_m: Option<Tensor<3>>,
}

/// Apply the head to the raw linear outputs. `const_lengths` [1, 17] is used by the FK of the
/// constant-length variant.
pub fn apply_head(
    cfg: &NetConfig,
    out: Tensor<2>,
    const_lengths: Option<&[f32; N_LINKS]>,
) -> HeadOut {
    let b = out.dims()[0];
    let dev = out.device();
    match &cfg.head {
        Head::Direct { .. } => {
            let off: Vec<f32> = (0..30).map(|i| ROOT_OFFSET_M[i % 3] as f32).collect();
            let off = Tensor::<2>::from_data(TensorData::new(off, [1, 30]), &dev);
            HeadOut {
                joints_m: (out + off).reshape([b, 10, 3]),
                lengths_m: None,
                extra_m: None,
            }
        }
        Head::Kinematic { lengths, wrist, .. } => {
            let d = kinematics::decode(out);
            let fk_len = match (lengths, const_lengths) {
                (Lengths::Constant, Some(c)) => {
                    Tensor::<2>::from_data(TensorData::new(c.to_vec(), [1, N_LINKS]), &dev)
                        .repeat_dim(0, b)
                }
                _ => d.lengths_m.clone(),
            };
            let fk = kinematics::forward_kinematics(d.angles_rad, fk_len, d.root_m, *wrist);
            HeadOut {
                joints_m: fk.joints_m,
                lengths_m: Some(d.lengths_m),
                extra_m: Some(fk.extra_m),
            }
        }
    }
}

/// The loss of a batch.
pub fn batch_loss(
    cfg: &NetConfig,
    h: HeadOut,
    target_m: Tensor<3>,
    lengths_gt_m: Option<Tensor<2>>,
) -> Tensor<1> {
    match (&cfg.head, h.lengths_m, lengths_gt_m) {
        (Head::Direct { loss }, _, _) => loss::direct_loss(*loss, h.joints_m, target_m),
        (Head::Kinematic { weights, .. }, Some(lp), Some(lg)) => {
            loss::kinematic_loss((*weights).into(), h.joints_m, target_m, lp, lg)
        }
        (Head::Kinematic { weights, .. }, _, _) => {
            let w = KinWeights {
                beta: 0.0,
                ..(*weights).into()
            };
            let b = target_m.dims()[0];
            let z = Tensor::<2>::zeros([b, N_LINKS], &target_m.device());
            loss::kinematic_loss(w, h.joints_m, target_m, z.clone(), z)
        }
    }
}

/// The device of a backend.
pub fn device_for(b: crate::spec::Backend) -> Result<Device, ModelError> {
    match b {
        crate::spec::Backend::Flex => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        crate::spec::Backend::Cuda => Ok(Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        crate::spec::Backend::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[allow(unreachable_patterns)]
        other => Err(ModelError::Other(format!(
            "backend {other:?} is not compiled in (build with `--features {}`)",
            format!("{other:?}").to_lowercase()
        ))),
    }
}

/// Select channels of an (N, 3, H, W) stack.
pub fn select_channels(x: &Array4<f32>, ch: Channels) -> Array4<f32> {
    let idx = ch.indices();
    if idx.len() == x.shape()[1] {
        return x.clone();
    }
    x.select(Axis(1), &idx)
}

/// Training set prepared once: padded stacks, markers, ground-truth lengths.
pub struct TrainSet {
    pub padded: Vec<ndarray::Array3<f32>>,
    pub markers_m: Array3<f32>,
    pub lengths_m: Array2<f32>,
    pub posture: Vec<u8>,
    pub bed_angle_deg: Vec<f32>,
}

impl TrainSet {
    pub fn new(f: &Frames, mat: &crate::data::MatGeometry) -> Self {
        let n = f.len();
        let padded: Vec<_> = (0..n)
            .into_par_iter()
            .map(|i| padded_stack(f.pressure.index_axis(Axis(0), i), f.bed_angle_deg[i], mat))
            .collect();
        let lengths_m = kinematics::link_lengths_gt(
            &f.markers_m,
            &f.height_m.to_vec(),
            &f.bed_angle_deg.to_vec(),
        );
        Self {
            padded,
            markers_m: f.markers_m.clone(),
            lengths_m,
            posture: f.posture.to_vec(),
            bed_angle_deg: f.bed_angle_deg.to_vec(),
        }
    }
    pub fn len(&self) -> usize {
        self.padded.len()
    }
    pub fn is_empty(&self) -> bool {
        self.padded.is_empty()
    }
    /// Mean ground-truth lengths (the constant-length variant's l*).
    pub fn mean_lengths(&self) -> [f32; N_LINKS] {
        let mut out = [0f32; N_LINKS];
        if let Some(m) = self.lengths_m.mean_axis(Axis(0)) {
            for k in 0..N_LINKS {
                out[k] = m[k];
            }
        }
        out
    }
}

/// One augmented batch on the host: inputs (B, C, H, W), markers (B, 10, 3), lengths (B, 17).
pub fn make_batch(
    set: &TrainSet,
    idx: &[usize],
    epoch: usize,
    first_pos: usize,
    cfg: &NetConfig,
    ctx: &ModelContext,
) -> (Array4<f32>, Array3<f32>, Array2<f32>) {
    let noise = cfg.noise_allowed && ctx.augment.noise;
    let items: Vec<_> = idx
        .par_iter()
        .enumerate()
        .map(|(k, &i)| {
            let mut rng =
                crate::seed::rng(ctx.seed, &format!("augment/e{epoch}/i{}", first_pos + k));
            let a = augment_frame(
                &set.padded[i],
                set.markers_m.index_axis(Axis(0), i),
                set.bed_angle_deg[i],
                set.posture[i],
                ctx.augment,
                ctx.mat,
                &mut rng,
                noise,
            );
            let mut l = set.lengths_m.row(i).to_owned();
            l.mapv_inplace(|v| v * a.scale as f32);
            if a.flipped {
                for &(p, q) in &LINK_FLIP_PAIRS {
                    l.swap(p, q);
                }
            }
            (a.stack, a.markers_m, l)
        })
        .collect();
    let (h, w) = (items[0].0.shape()[1], items[0].0.shape()[2]);
    let chans = cfg.channels.indices();
    let b = idx.len();
    let mut x = Array4::<f32>::zeros((b, chans.len(), h, w));
    let mut y = Array3::<f32>::zeros((b, 10, 3));
    let mut l = Array2::<f32>::zeros((b, N_LINKS));
    for (k, (st, mk, ln)) in items.into_iter().enumerate() {
        for (c, &ci) in chans.iter().enumerate() {
            x.index_axis_mut(Axis(0), k)
                .index_axis_mut(Axis(0), c)
                .assign(&st.index_axis(Axis(0), ci));
        }
        y.index_axis_mut(Axis(0), k).assign(&mk);
        l.row_mut(k).assign(&ln);
    }
    (x, y, l)
}

pub fn t4(a: &Array4<f32>, dev: &Device) -> Tensor<4> {
    let s = a.shape();
    Tensor::from_data(
        TensorData::new(
            a.iter().copied().collect::<Vec<f32>>(),
            [s[0], s[1], s[2], s[3]],
        ),
        dev,
    )
}
pub fn t3(a: &Array3<f32>, dev: &Device) -> Tensor<3> {
    let s = a.shape();
    Tensor::from_data(
        TensorData::new(a.iter().copied().collect::<Vec<f32>>(), [s[0], s[1], s[2]]),
        dev,
    )
}
pub fn t2(a: &Array2<f32>, dev: &Device) -> Tensor<2> {
    let s = a.shape();
    Tensor::from_data(
        TensorData::new(a.iter().copied().collect::<Vec<f32>>(), [s[0], s[1]]),
        dev,
    )
}

/// Adam with L2 weight decay added to the gradient (PyTorch 0.3 `Adam(weight_decay=…)`).
pub struct Adam {
    pub lr: f64,
    pub wd: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub t: u64,
    /// First and second moments, host arrays in parameter order.
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    pub fn new(lr: f64, wd: f64, sizes: &[usize]) -> Self {
        Self {
            lr,
            wd,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }
    pub fn reset(&mut self) {
        self.t = 0;
        for x in self.m.iter_mut().chain(self.v.iter_mut()) {
            x.iter_mut().for_each(|v| *v = 0.0);
        }
    }
    /// One step on host arrays: `params[i] -= step`, with gradients `grads[i]`.
    pub fn step(&mut self, params: &mut [Vec<f32>], grads: &[Vec<f32>]) {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2 = 1.0 - b2.powi(self.t as i32);
        let step = (self.lr * bc2.sqrt() / bc1) as f32;
        let (b1f, b2f, wd, eps) = (b1 as f32, b2 as f32, self.wd as f32, self.eps as f32);
        params
            .par_iter_mut()
            .zip(grads.par_iter())
            .zip(self.m.par_iter_mut().zip(self.v.par_iter_mut()))
            .for_each(|((p, g), (m, v))| {
                for i in 0..p.len() {
                    let gi = g[i] + wd * p[i];
                    m[i] = b1f * m[i] + (1.0 - b1f) * gi;
                    v[i] = b2f * v[i] + (1.0 - b2f) * gi * gi;
                    p[i] -= step * m[i] / (v[i].sqrt() + eps);
                }
            });
    }
}

/// Gradients of the parameters as host arrays (zeros where none).
fn grads_of(p: &Params, grads: &burn::tensor::Gradients) -> Vec<Vec<f32>> {
    p.list()
        .iter()
        .map(|r| {
            let d = match r {
                ParamRef::R1(t) => t.grad(grads).map(|g| g.to_data()),
                ParamRef::R2(t) => t.grad(grads).map(|g| g.to_data()),
                ParamRef::R4(t) => t.grad(grads).map(|g| g.to_data()),
            };
            let n = r.to_vec().len();
            d.and_then(|d| d.try_into_vec_as::<f32>().ok())
                .unwrap_or_else(|| vec![0.0; n])
        })
        .collect()
}

/// Resumable training state (checkpoint.json).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CkptState {
    pub identity: String,
    pub epoch: usize,
    pub batch: usize,
    pub adam_t: u64,
    pub loss_curve: Vec<LossPoint>,
    pub epoch_loss_sum: f64,
    pub epoch_images: usize,
    pub epoch_seconds: f64,
}

const CKPT_JSON: &str = "checkpoint.json";
const CKPT_NPZ: &str = "checkpoint.npz";

fn save_ckpt(dir: &Path, w: &Weights, adam: &Adam, st: &CkptState) -> Result<(), ModelError> {
    let shapes = w.shapes();
    let mut arrays: Vec<(String, Vec<usize>, &[f32])> = Vec::new();
    for (i, (n, s)) in shapes.iter().enumerate() {
        arrays.push((n.to_string(), s.clone(), w.tensors[i].as_slice()));
        arrays.push((format!("adam_m.{n}"), s.clone(), adam.m[i].as_slice()));
        arrays.push((format!("adam_v.{n}"), s.clone(), adam.v[i].as_slice()));
    }
    let npz = dir.join(CKPT_NPZ);
    net::save_arrays_npz(&npz, &arrays).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let js = dir.join(CKPT_JSON);
    let bytes = serde_json::to_vec_pretty(st).map_err(|e| ModelError::Other(e.to_string()))?;
    crate::runner::store::write_atomic(&js, &bytes).map_err(|e| ModelError::Io {
        path: js,
        msg: e.to_string(),
    })
}

fn load_ckpt(
    dir: &Path,
    identity: &str,
    w0: &Weights,
    adam: &mut Adam,
) -> Result<Option<(Weights, CkptState)>, ModelError> {
    let js = dir.join(CKPT_JSON);
    if !js.exists() {
        return Ok(None);
    }
    let txt = std::fs::read(&js).map_err(|e| ModelError::Io {
        path: js.clone(),
        msg: e.to_string(),
    })?;
    let st: CkptState = serde_json::from_slice(&txt).map_err(|e| ModelError::Io {
        path: js.clone(),
        msg: e.to_string(),
    })?;
    if st.identity != identity {
        return Ok(None);
    }
    let npz = dir.join(CKPT_NPZ);
    let shapes = w0.shapes();
    let mut names = Vec::new();
    for (n, _) in &shapes {
        names.push(n.to_string());
        names.push(format!("adam_m.{n}"));
        names.push(format!("adam_v.{n}"));
    }
    let arrs = net::load_arrays_npz(&npz, &names).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let mut w = w0.clone();
    for (i, (_, s)) in shapes.iter().enumerate() {
        for k in 0..3 {
            if &arrs[3 * i + k].0 != s {
                return Err(ModelError::Io {
                    path: npz.clone(),
                    msg: format!("array {} has the wrong shape", names[3 * i + k]),
                });
            }
        }
        w.tensors[i] = arrs[3 * i].1.clone();
        adam.m[i] = arrs[3 * i + 1].1.clone();
        adam.v[i] = arrs[3 * i + 2].1.clone();
    }
    adam.t = st.adam_t;
    Ok(Some((w, st)))
}

/// Marker of a finished training in a work folder: its identity and loss curve.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Trained {
    pub identity: String,
    pub loss_curve: Vec<LossPoint>,
}
const TRAINED_JSON: &str = "trained.json";

/// The weights and loss curve of a training already finished in `dir` with this identity.
fn load_trained(
    dir: &Path,
    file: &str,
    identity: &str,
    in_ch: usize,
    out: usize,
    flat: usize,
) -> Option<(Weights, Vec<LossPoint>)> {
    let t: Trained = serde_json::from_slice(&std::fs::read(dir.join(TRAINED_JSON)).ok()?).ok()?;
    if t.identity != identity {
        return None;
    }
    let w = Weights::load_npz(&dir.join(file), in_ch, out, flat).ok()?;
    Some((w, t.loss_curve))
}

/// Save the trained weights and the marker, then drop the checkpoint (it is ~3× the weights).
fn save_trained(
    dir: &Path,
    file: &str,
    identity: &str,
    w: &Weights,
    curve: &[LossPoint],
) -> Result<(), ModelError> {
    let f = dir.join(file);
    w.save_npz(&f).map_err(|msg| ModelError::Io {
        path: f.clone(),
        msg,
    })?;
    let t = Trained {
        identity: identity.to_string(),
        loss_curve: curve.to_vec(),
    };
    let js = dir.join(TRAINED_JSON);
    let bytes = serde_json::to_vec_pretty(&t).map_err(|e| ModelError::Other(e.to_string()))?;
    crate::runner::store::write_atomic(&js, &bytes).map_err(|e| ModelError::Io {
        path: js,
        msg: e.to_string(),
    })?;
    for c in [CKPT_JSON, CKPT_NPZ] {
        let _ = std::fs::remove_file(dir.join(c));
    }
    Ok(())
}

/// Settings of one training run.
pub struct TrainRun<'a> {
    pub epochs: usize,
    pub lr: f64,
    pub wd: f64,
    pub batch: usize,
    pub adam_reset_epoch: Option<usize>,
    pub checkpoint_every: usize,
    pub const_lengths: Option<[f32; N_LINKS]>,
    /// Where checkpoints go.
    pub dir: &'a Path,
    /// Distinguishes this run's checkpoints from another's.
    pub identity: String,
}

/// Train `w` on `set`; returns the trained weights and the loss curve.
pub fn train(
    cfg: &NetConfig,
    set: &TrainSet,
    mut w: Weights,
    run: &TrainRun,
    ctx: &ModelContext,
) -> Result<(Weights, Vec<LossPoint>), ModelError> {
    if set.is_empty() {
        return Err(ModelError::Data("no training frames".into()));
    }
    let dev = device_for(ctx.train.backend)?.autodiff();
    let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
    let mut adam = Adam::new(run.lr, run.wd, &sizes);
    let mut st = CkptState {
        identity: run.identity.clone(),
        epoch: 0,
        batch: 0,
        adam_t: 0,
        loss_curve: Vec::new(),
        epoch_loss_sum: 0.0,
        epoch_images: 0,
        epoch_seconds: 0.0,
    };
    if let Some((w1, s1)) = load_ckpt(run.dir, &run.identity, &w, &mut adam)? {
        w = w1;
        st = s1;
    }
    let n = set.len();
    let nb = n.div_ceil(run.batch);
    while st.epoch < run.epochs {
        let e = st.epoch;
        if st.batch == 0 && run.adam_reset_epoch == Some(e + 1) {
            adam.reset();
        }
        ctx.progress
            .phase(&format!("epoch {}/{}", e + 1, run.epochs), nb as u64);
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(&mut crate::seed::rng(ctx.seed, &format!("shuffle/e{e}")));
        let t0 = Instant::now();
        while st.batch < nb {
            if ctx.progress.cancelled() {
                st.adam_t = adam.t;
                save_ckpt(run.dir, &w, &adam, &st)?;
                return Err(ModelError::Interrupted);
            }
            let b = st.batch;
            let idx = &perm[b * run.batch..((b + 1) * run.batch).min(n)];
            let (x, y, l) = make_batch(set, idx, e, b * run.batch, cfg, ctx);
            let p = w.to_params(&dev, true);
            let mut drng = crate::seed::rng(ctx.seed, &format!("dropout/e{e}/b{b}"));
            let out = net::forward(&p, t4(&x, &dev), Some((cfg.dropout, &mut drng)));
            let h = apply_head(cfg, out, run.const_lengths.as_ref());
            let lg = if cfg.is_kinematic() {
                Some(t2(&l, &dev))
            } else {
                None
            };
            let loss = batch_loss(cfg, h, t3(&y, &dev), lg);
            let grads = loss.backward();
            let lv = loss.inner().into_scalar::<f32>() as f64;
            if !lv.is_finite() {
                return Err(ModelError::Numerical(format!(
                    "training loss is {lv} at epoch {} batch {}",
                    e + 1,
                    b + 1
                )));
            }
            let g = grads_of(&p, &grads);
            drop(p);
            adam.step(&mut w.tensors, &g);
            st.epoch_loss_sum += lv * idx.len() as f64;
            st.epoch_images += idx.len();
            st.batch += 1;
            ctx.progress.inc(1);
        }
        st.epoch_seconds += t0.elapsed().as_secs_f64();
        st.loss_curve.push(LossPoint {
            epoch: e + 1,
            train_loss: st.epoch_loss_sum / st.epoch_images.max(1) as f64,
            seconds: st.epoch_seconds,
        });
        st.epoch += 1;
        st.batch = 0;
        st.epoch_loss_sum = 0.0;
        st.epoch_images = 0;
        st.epoch_seconds = 0.0;
        st.adam_t = adam.t;
        if st.epoch % run.checkpoint_every == 0 || st.epoch == run.epochs {
            save_ckpt(run.dir, &w, &adam, &st)?;
        }
    }
    Ok((w, st.loss_curve))
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T, ModelError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| ModelError::Other(e.to_string()))?;
    Ok(pool.install(f))
}

fn identity(
    cfg: &NetConfig,
    what: &str,
    run_epochs: usize,
    lr: f64,
    wd: f64,
    n: usize,
    ctx: &ModelContext,
) -> String {
    let v = serde_json::json!({ "what": what, "cfg": cfg, "epochs": run_epochs, "lr": lr, "wd": wd, "n": n, "seed": ctx.seed, "batch": ctx.train.batch, "augment": ctx.augment });
    crate::spec::canonical_json(&v)
}

/// The pretrain stage: train on the design frames, save `pretrained.npz` in `ctx.work_dir`.
pub fn run_pretrain(
    cfg: &NetConfig,
    pp: &PretrainParams,
    frames: &Frames,
    ctx: &ModelContext,
) -> Result<serde_json::Map<String, serde_json::Value>, ModelError> {
    in_pool(ctx.threads, || {
        let idx: Vec<usize> = (0..frames.len())
            .step_by(pp.stride)
            .filter(|&i| frames.subset[i] == 0)
            .collect();
        let sel = frames.select(&idx);
        let set = TrainSet::new(&sel, ctx.mat);
        let (h, w) = (2 * ctx.mat.rows, 2 * ctx.mat.cols);
        let w0 = Weights::init(
            cfg.in_ch(),
            cfg.n_out(),
            h,
            w,
            &mut crate::seed::rng(ctx.seed, "init/pretrain"),
        );
        let run = TrainRun {
            epochs: pp.epochs,
            lr: pp.lr,
            wd: pp.weight_decay,
            batch: ctx.train.batch,
            adam_reset_epoch: None,
            checkpoint_every: ctx.train.checkpoint_every,
            const_lengths: None,
            dir: ctx.work_dir,
            identity: identity(
                cfg,
                "pretrain",
                pp.epochs,
                pp.lr,
                pp.weight_decay,
                set.len(),
                ctx,
            ),
        };
        let t0 = Instant::now();
        let flat = net::flat_features(h, w);
        let (_wt, curve) = match load_trained(
            ctx.work_dir,
            PRETRAINED_FILE,
            &run.identity,
            cfg.in_ch(),
            cfg.n_out(),
            flat,
        ) {
            Some(done) => done,
            None => {
                let (wt, curve) = train(cfg, &set, w0, &run, ctx)?;
                save_trained(ctx.work_dir, PRETRAINED_FILE, &run.identity, &wt, &curve)?;
                (wt, curve)
            }
        };
        let mut info = serde_json::Map::new();
        info.insert("pretrain_frames".into(), set.len().into());
        info.insert("pretrain_seconds".into(), t0.elapsed().as_secs_f64().into());
        info.insert(
            "pretrain_loss_curve".into(),
            serde_json::to_value(&curve).unwrap_or_default(),
        );
        Ok(info)
    })?
}

/// Train on the fold's training frames, save the weights, MC-dropout estimate the test frames.
pub fn run_fold(
    cfg: &NetConfig,
    fold: &FoldInput,
    ctx: &ModelContext,
) -> Result<FoldOutput, ModelError> {
    in_pool(ctx.threads, || run_fold_inner(cfg, fold, ctx))?
}

fn run_fold_inner(
    cfg: &NetConfig,
    fold: &FoldInput,
    ctx: &ModelContext,
) -> Result<FoldOutput, ModelError> {
    let t0 = Instant::now();
    let set = TrainSet::new(fold.train, ctx.mat);
    let (h, w) = (2 * ctx.mat.rows, 2 * ctx.mat.cols);
    let flat = net::flat_features(h, w);
    let w0 = if cfg.from_pretrain {
        let dir = ctx.stage_dir.ok_or_else(|| ModelError::Other("the kinematic pretrain stage has not run (no stage folder); set `[model.pretrain] enabled = false` to train from scratch".into()))?;
        let f = dir.join(PRETRAINED_FILE);
        Weights::load_npz(&f, cfg.in_ch(), cfg.n_out(), flat).map_err(|msg| ModelError::Io {
            path: f.clone(),
            msg,
        })?
    } else {
        Weights::init(
            cfg.in_ch(),
            cfg.n_out(),
            h,
            w,
            &mut crate::seed::rng(ctx.seed, "init"),
        )
    };
    let const_lengths = match cfg.head {
        Head::Kinematic {
            lengths: Lengths::Constant,
            ..
        } => Some(set.mean_lengths()),
        _ => None,
    };
    let tr = ctx.train;
    let run = TrainRun {
        epochs: tr.epochs,
        lr: tr.lr,
        wd: tr.weight_decay,
        batch: tr.batch,
        adam_reset_epoch: tr.adam_reset_epoch,
        checkpoint_every: tr.checkpoint_every,
        const_lengths,
        dir: ctx.work_dir,
        identity: identity(
            cfg,
            "fold",
            tr.epochs,
            tr.lr,
            tr.weight_decay,
            set.len(),
            ctx,
        ),
    };
    let (wt, curve) = match load_trained(
        ctx.work_dir,
        WEIGHTS_FILE,
        &run.identity,
        cfg.in_ch(),
        cfg.n_out(),
        flat,
    ) {
        Some(done) => done,
        None => {
            let (wt, curve) = train(cfg, &set, w0, &run, ctx)?;
            save_trained(ctx.work_dir, WEIGHTS_FILE, &run.identity, &wt, &curve)?;
            (wt, curve)
        }
    };
    let train_s = t0.elapsed().as_secs_f64();
    if let Some(c) = &const_lengths {
        let lf = ctx.work_dir.join("const_lengths.json");
        let bytes =
            serde_json::to_vec(&c.to_vec()).map_err(|e| ModelError::Other(e.to_string()))?;
        crate::runner::store::write_atomic(&lf, &bytes).map_err(|e| ModelError::Io {
            path: lf,
            msg: e.to_string(),
        })?;
    }
    let t1 = Instant::now();
    ctx.progress.phase("predict", fold.test.len() as u64);
    let x = select_channels(&network_input(fold.test, ctx.mat), cfg.channels);
    let dev = device_for(ctx.train.backend)?;
    let r = super::mc::mc_estimate(
        cfg,
        &wt,
        &x,
        const_lengths.as_ref(),
        cfg.mc_passes,
        ctx.seed,
        ctx.showcase,
        &dev,
        ctx.progress,
    )?;
    let mut info = serde_json::Map::new();
    info.insert("n_params".into(), wt.n_params().into());
    info.insert("train_frames".into(), set.len().into());
    info.insert("train_seconds".into(), train_s.into());
    info.insert("predict_seconds".into(), t1.elapsed().as_secs_f64().into());
    info.insert("mc_passes".into(), cfg.mc_passes.into());
    if let Some(c) = &const_lengths {
        info.insert(
            "const_lengths_m".into(),
            serde_json::to_value(c.to_vec()).unwrap_or_default(),
        );
    }
    Ok(FoldOutput {
        pred_mm: r.mean_mm,
        std_mm: Some(r.std_mm),
        extra_joints: r.extra_mean_mm.map(|e| {
            (
                kinematics::EXTRA_JOINT_NAMES
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                e,
            )
        }),
        mc_samples: r.samples,
        loss_curve: curve,
        info,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Dataset, FrameFilter};
    use crate::features::augment::AugmentSpec;
    use crate::models::convnet::KinematicParams;
    use crate::models::{NoProgress, PoseModel, Progress};
    use crate::spec::TrainSpec;
    use std::sync::atomic::{AtomicU64, Ordering};

    fn tiny() -> Dataset {
        let p = crate::sim::SimParams::preset("tiny").unwrap();
        let (manifest, participants) = crate::sim::simulate(&p).unwrap();
        Dataset {
            root: PathBuf::new(),
            manifest,
            participants,
        }
    }

    /// Cancels after `n` progress steps.
    struct CancelAfter(AtomicU64, u64);
    impl Progress for CancelAfter {
        fn phase(&self, _: &str, _: u64) {}
        fn inc(&self, n: u64) {
            self.0.fetch_add(n, Ordering::SeqCst);
        }
        fn cancelled(&self) -> bool {
            self.0.load(Ordering::SeqCst) >= self.1
        }
    }

    use std::path::PathBuf;

    struct Env {
        ds: Dataset,
        train: Frames,
        test: Frames,
        tr: TrainSpec,
        aug: AugmentSpec,
    }
    fn env() -> Env {
        let ds = tiny();
        let train = Frames::gather(
            &ds,
            &[5, 6],
            FrameFilter {
                stride: 2,
                main: true,
                uncertainty_sets: false,
            },
        )
        .unwrap();
        let test = Frames::gather(
            &ds,
            &[4],
            FrameFilter {
                stride: 8,
                main: true,
                uncertainty_sets: false,
            },
        )
        .unwrap();
        let tr = TrainSpec {
            epochs: 2,
            batch: 16,
            lr: 1e-3,
            checkpoint_every: 1,
            ..TrainSpec::default()
        };
        Env {
            ds,
            train,
            test,
            tr,
            aug: AugmentSpec {
                noise: true,
                ..AugmentSpec::default()
            },
        }
    }
    fn ctx<'a>(
        e: &'a Env,
        dir: &'a Path,
        progress: &'a dyn Progress,
        stage: Option<&'a Path>,
    ) -> ModelContext<'a> {
        ModelContext {
            seed: 11,
            mat: &e.ds.manifest.mat,
            augment: &e.aug,
            train: &e.tr,
            work_dir: dir,
            threads: 2,
            progress,
            stage_dir: stage,
            showcase: &[0],
        }
    }

    #[test]
    fn direct_fold_is_deterministic_and_resumes_where_it_stopped() {
        let e = env();
        assert!(
            e.train.len() >= 20 && !e.test.is_empty(),
            "train {} test {}",
            e.train.len(),
            e.test.len()
        );
        let m = crate::models::convnet::DirectNet::new(crate::models::convnet::DirectParams {
            mc_passes: 3,
            ..Default::default()
        });
        let fold = FoldInput {
            train: &e.train,
            test: &e.test,
        };
        let d1 = tempfile::tempdir().unwrap();
        let a = m
            .run_fold(&fold, &ctx(&e, d1.path(), &NoProgress, None))
            .unwrap();
        assert_eq!(a.pred_mm.shape(), &[e.test.len(), 10, 3]);
        assert_eq!(a.loss_curve.len(), 2);
        assert!(a
            .std_mm
            .as_ref()
            .unwrap()
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0));
        assert_eq!(a.mc_samples.len(), 1);
        assert!(d1.path().join(WEIGHTS_FILE).exists());
        assert!(
            d1.path().join(TRAINED_JSON).exists() && !d1.path().join(CKPT_NPZ).exists(),
            "checkpoint dropped once trained"
        );
        // A finished training is not repeated: same output from the stored weights.
        let again = m
            .run_fold(&fold, &ctx(&e, d1.path(), &NoProgress, None))
            .unwrap();
        assert_eq!(again.pred_mm, a.pred_mm);
        // Interrupt after 1 batch, then resume in the same folder: the same numbers.
        let d2 = tempfile::tempdir().unwrap();
        let stop = CancelAfter(AtomicU64::new(0), 1);
        let r = m.run_fold(&fold, &ctx(&e, d2.path(), &stop, None));
        assert!(
            matches!(r, Err(ModelError::Interrupted)),
            "expected an interruption"
        );
        assert!(d2.path().join(CKPT_JSON).exists());
        let b = m
            .run_fold(&fold, &ctx(&e, d2.path(), &NoProgress, None))
            .unwrap();
        assert_eq!(
            a.loss_curve
                .iter()
                .map(|p| p.train_loss)
                .collect::<Vec<_>>(),
            b.loss_curve
                .iter()
                .map(|p| p.train_loss)
                .collect::<Vec<_>>()
        );
        assert_eq!(a.pred_mm, b.pred_mm, "bit-identical after resume");
    }

    /// The runner divides the cores between units, so the thread count may differ between two
    /// runs of one unit: it must not change the numbers (flex could split float sums differently).
    #[test]
    fn thread_count_changes_nothing() {
        let e = env();
        let m = crate::models::convnet::DirectNet::new(crate::models::convnet::DirectParams {
            mc_passes: 3,
            ..Default::default()
        });
        let fold = FoldInput {
            train: &e.train,
            test: &e.test,
        };
        let run = |threads: usize| {
            let d = tempfile::tempdir().unwrap();
            let c = ModelContext {
                threads,
                ..ctx(&e, d.path(), &NoProgress, None)
            };
            m.run_fold(&fold, &c).unwrap().pred_mm
        };
        let a = run(1);
        let b = run(2);
        let max = a
            .iter()
            .zip(b.iter())
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        println!("max |Δ| between 1 and 2 threads: {max} mm");
        assert_eq!(a, b);
    }

    #[test]
    fn kinematic_pretrain_stage_then_constant_length_fold() {
        let e = env();
        let mut p = KinematicParams {
            lengths: Lengths::Constant,
            mc_passes: 2,
            ..Default::default()
        };
        p.pretrain.epochs = 1;
        let m = crate::models::convnet::KinematicNet::new(p);
        let st = m.stage(&e.tr).expect("a pretrain stage");
        assert_eq!(st.name, "pretrain");
        let design = Frames::gather(
            &e.ds,
            &[2, 3],
            FrameFilter {
                stride: 4,
                main: true,
                uncertainty_sets: false,
            },
        )
        .unwrap();
        let sd = tempfile::tempdir().unwrap();
        let info = m
            .run_stage(&design, &ctx(&e, sd.path(), &NoProgress, None))
            .unwrap();
        assert!(info.contains_key("pretrain_frames"));
        assert!(sd.path().join(PRETRAINED_FILE).exists());
        let fold = FoldInput {
            train: &e.train,
            test: &e.test,
        };
        let wd = tempfile::tempdir().unwrap();
        // Without the stage folder the fold refuses to run.
        assert!(m
            .run_fold(&fold, &ctx(&e, wd.path(), &NoProgress, None))
            .is_err());
        let out = m
            .run_fold(&fold, &ctx(&e, wd.path(), &NoProgress, Some(sd.path())))
            .unwrap();
        let (names, extra) = out.extra_joints.expect("unlabelled joints");
        assert_eq!(names.len(), 8);
        assert_eq!(extra.shape(), &[e.test.len(), 8, 3]);
        assert!(out.pred_mm.iter().all(|v| v.is_finite()));
        // The constant lengths are the training frames' mean ground truth, not hard-coded.
        let set = TrainSet::new(&e.train, &e.ds.manifest.mat);
        let l = set.mean_lengths();
        let got: Vec<f64> = out.info["const_lengths_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!((got[4] - l[4] as f64).abs() < 1e-6 && (l[4] - 0.28).abs() > 1e-4);
    }

    /// Issue 6: a few epochs on the `tiny` simulated study lower the training loss, for the
    /// direct net (§4.2) and the kinematic one with regressed lengths (§4.3), with the usual
    /// augmentation on. Calls `train` directly (no MC prediction) to stay fast.
    #[test]
    fn training_on_tiny_lowers_the_loss() {
        let e = env();
        let set = TrainSet::new(&e.train, &e.ds.manifest.mat);
        let (h, w) = (2 * e.ds.manifest.mat.rows, 2 * e.ds.manifest.mat.cols);
        let kp = KinematicParams {
            lengths: Lengths::Regressed,
            ..Default::default()
        };
        for (name, cfg, epochs) in [
            ("direct", NetConfig::direct(&Default::default()), 3),
            ("kinematic", NetConfig::kinematic(&kp), 3),
        ] {
            let d = tempfile::tempdir().unwrap();
            let c = ctx(&e, d.path(), &NoProgress, None);
            let w0 = Weights::init(
                cfg.in_ch(),
                cfg.n_out(),
                h,
                w,
                &mut crate::seed::rng(3, "init"),
            );
            let run = TrainRun {
                epochs,
                lr: 1e-3,
                wd: 5e-4,
                batch: 16,
                adam_reset_epoch: None,
                checkpoint_every: epochs,
                const_lengths: None,
                dir: d.path(),
                identity: format!("lowers-{name}"),
            };
            let t0 = Instant::now();
            let (_, curve) = train(&cfg, &set, w0, &run, &c).unwrap();
            let l: Vec<f64> = curve.iter().map(|p| p.train_loss).collect();
            println!(
                "{name}: {} frames, loss per epoch {l:?} ({:.1} s)",
                set.len(),
                t0.elapsed().as_secs_f64()
            );
            assert_eq!(l.len(), epochs);
            assert!(l.iter().all(|v| v.is_finite()));
            assert!(
                l[epochs - 1] < l[epochs - 2],
                "{name}: still falling after the first epoch: {l:?}"
            );
            assert!(
                l[epochs - 1] < 0.5 * l[0],
                "{name}: last epoch {} not clearly below the first {}",
                l[epochs - 1],
                l[0]
            );
        }
    }
}
