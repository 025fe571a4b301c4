//! The training loop of the ConvNets (docs/original-code.md §4.4; paper §IV-C): Adam with L2
//! weight decay ([`super::optimiser`]), batches shuffled per epoch, augmented per batch
//! ([`super::batching`]), checkpointed and resumed ([`super::checkpoint`]); and the two things a
//! model runs with it: the kinematic pretrain stage and a fold (train, save, MC-dropout estimate).
//!
//! Determinism: every random draw comes from a `crate::core::seed` stream named by what it is and
//! where it is (`shuffle/e3`, `augment/e3/i17`, `dropout/e3/b2`), so a run resumed from a
//! checkpoint draws exactly what an uninterrupted run would. Checkpoints (`checkpoint.npz` +
//! `checkpoint.json` in `ctx.work_dir`) hold the weights, Adam's moments and step, the position
//! (epoch, batch) and the loss curve so far.
//!
//! Units: labels and losses in metres.

use super::batching::{make_batch, t2, t3, t4, TrainSet};
use super::checkpoint::{load_ckpt, load_trained, save_ckpt, save_trained, CkptState};
use super::config::{device_for, select_channels, Head, NetConfig, TrunkEngine};
use super::head::{apply_head, batch_loss};
use super::kinematics::{self, N_LINKS};
use super::net::{self, Dropout, Weights};
use super::optimiser::{grads_from, grads_of, Adam};
use super::trunk;
use super::{Lengths, PretrainParams, CONST_LENGTHS_FILE, PRETRAINED_FILE, WEIGHTS_FILE};
use crate::data::Frames;
use crate::features::preprocess::network_input;
use crate::models::{FoldInput, FoldOutput, LossPoint, ModelContext, ModelError};
use burn_tensor::{Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::Rng;
use std::path::Path;
use std::time::Instant;

/// Settings of one training run.
pub struct TrainRun<'a> {
    pub epochs: usize,
    pub lr: f64,
    pub wd: f64,
    pub batch: usize,
    pub adam_reset_epoch: Option<usize>,
    /// The code's 200 + 100 restart: a fresh Adam before this epoch, whose own reset
    /// (`adam_reset_epoch`) then repeats at the same distance from it.
    pub restart_epoch: Option<usize>,
    pub checkpoint_every: usize,
    /// The factor on `lr` per epoch (`train.lr_schedule`; constant for the pre-training).
    pub lr_schedule: crate::models::LrSchedule,
    /// Each epoch sees 1/k of the frames (`train.epoch_subsets`; 1: all of them).
    pub epoch_subsets: usize,
    pub const_lengths: Option<[f32; N_LINKS]>,
    /// Where checkpoints go.
    pub dir: &'a Path,
    /// Distinguishes this run's checkpoints from another's.
    pub identity: String,
    /// Where the trunk runs (from the backend).
    pub engine: TrunkEngine,
    /// Frames whose MPJPE is recorded after every epoch (the learning curve), if any.
    pub held_out: Option<&'a HeldOut>,
}

/// Held-out frames for the learning curve: the network input and the ground truth.
pub struct HeldOut {
    /// N × C × H × W.
    pub x: ndarray::Array4<f32>,
    /// N × 10 × 3, metres.
    pub markers_m: ndarray::Array3<f32>,
}

/// MPJPE (mm) of `w` on `h` with dropout off (each unit's output at its expectation, the usual
/// stand-in for the MC mean, 1/V of its cost).
pub fn held_out_mpjpe(
    cfg: &NetConfig,
    w: &Weights,
    h: &HeldOut,
    const_lengths: Option<&[f32; N_LINKS]>,
    engine: TrunkEngine,
    dev: &burn_tensor::Device,
) -> Result<f64, ModelError> {
    let n = h.x.shape()[0];
    if n == 0 {
        return Err(ModelError::Data("no held-out frames".into()));
    }
    let p = w.to_params(dev, false);
    let s = trunk::Shapes::new(h.x.shape()[1], h.x.shape()[2], h.x.shape()[3]);
    let mut sum = 0f64;
    for start in (0..n).step_by(32) {
        let end = (start + 32).min(n);
        let xc = h.x.slice(ndarray::s![start..end, .., .., ..]).to_owned();
        let out = match engine {
            TrunkEngine::Burn => net::forward(&p, t4(&xc, dev), None),
            TrunkEngine::Cpu => {
                let f = trunk::forward(&s, w, xc.as_slice().unwrap_or_default(), Dropout::none());
                net::fc(
                    &p,
                    Tensor::<2>::from_data(
                        TensorData::new(f.features(), [end - start, s.flat()]),
                        dev,
                    ),
                )
            }
        };
        let j: Vec<f32> = apply_head(cfg, out, const_lengths)
            .joints_m
            .into_data()
            .try_into_vec_as::<f32>()
            .map_err(|e| ModelError::Numerical(format!("{e:?}")))?;
        for (k, i) in (start..end).enumerate() {
            for jt in 0..10 {
                let d2: f64 = (0..3)
                    .map(|a| {
                        (j[(k * 10 + jt) * 3 + a] as f64 - h.markers_m[[i, jt, a]] as f64).powi(2)
                    })
                    .sum();
                sum += d2.sqrt();
            }
        }
    }
    Ok(sum / (n * 10) as f64 * 1000.0)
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
    let eval_dev = device_for(ctx.train.backend)?;
    let dev = eval_dev.clone().autodiff();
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
    while st.epoch < run.epochs {
        let e = st.epoch;
        if st.batch == 0 && adam_resets_before(run, e + 1) {
            adam.reset();
        }
        // Set every epoch (also after a resume mid-epoch); exactly `run.lr` when constant.
        adam.lr = run.lr * run.lr_schedule.factor(e + 1, run.epochs);
        let mut perm: Vec<usize> = if run.epoch_subsets > 1 {
            super::batching::epoch_frames(&set.participant, run.epoch_subsets, e, ctx.seed)
        } else {
            (0..set.len()).collect()
        };
        perm.shuffle(&mut crate::core::seed::rng(
            ctx.seed,
            &format!("shuffle/e{e}"),
        ));
        let n = perm.len();
        let nb = n.div_ceil(run.batch);
        ctx.progress
            .phase(&format!("epoch {}/{}", e + 1, run.epochs), nb as u64);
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
            let mut drng = crate::core::seed::rng(ctx.seed, &format!("dropout/e{e}/b{b}"));
            let step = Step {
                cfg,
                x: &x,
                y: &y,
                lengths: &l,
                const_lengths: run.const_lengths.as_ref(),
                engine: run.engine,
                loss_rows: cfg
                    .truncated_loss
                    .map_or(idx.len(), |t| t.rows_at(e + 1, idx.len())),
            };
            let lv = train_step(&step, &mut w, &mut adam, &mut drng, &dev).map_err(|lv| {
                ModelError::Numerical(format!(
                    "training loss is {lv} at epoch {} batch {}",
                    e + 1,
                    b + 1
                ))
            })?;
            st.epoch_loss_sum += lv * idx.len() as f64;
            st.epoch_images += idx.len();
            st.batch += 1;
            ctx.progress.inc(1);
        }
        st.epoch_seconds += t0.elapsed().as_secs_f64();
        let test_mpjpe_mm = match run.held_out {
            Some(h) => Some(held_out_mpjpe(
                cfg,
                &w,
                h,
                run.const_lengths.as_ref(),
                run.engine,
                &eval_dev,
            )?),
            None => None,
        };
        st.loss_curve.push(LossPoint {
            epoch: e + 1,
            train_loss: st.epoch_loss_sum / st.epoch_images.max(1) as f64,
            seconds: st.epoch_seconds,
            test_mpjpe_mm,
        });
        st.epoch += 1;
        st.batch = 0;
        st.epoch_loss_sum = 0.0;
        st.epoch_images = 0;
        st.epoch_seconds = 0.0;
        st.adam_t = adam.t;
        if st.epoch.is_multiple_of(run.checkpoint_every) || st.epoch == run.epochs {
            save_ckpt(run.dir, &w, &adam, &st)?;
        }
        crate::core::test_hooks::after_epoch(st.epoch, ctx.progress);
    }
    Ok((w, st.loss_curve))
}

/// The factor on `train.weight_decay` for `train.weight_decay_for`: with `"code_loss"` and the
/// paper's loss, the paper loss's ratio to the code's (Eq. (1) is 10 × the code's mean over 10
/// joints; Eq. (2) weighs each non-chest joint α against the code's 1/27, hence 27·α, exactly
/// 13.5 × the code's loss at α = β = 0.5 and torso weight 2). Adam with L2 decay added to the
/// gradient takes the same steps on c·L with decay c·λ as on L with λ.
pub fn decay_factor(cfg: &NetConfig, decay_for: Option<crate::models::DecayFor>) -> f64 {
    use super::LossKind;
    if decay_for != Some(crate::models::DecayFor::CodeLoss) {
        return 1.0;
    }
    match &cfg.head {
        Head::Direct {
            loss: LossKind::Paper,
        } => 10.0,
        Head::Kinematic { weights, .. } if weights.kind == LossKind::Paper => 27.0 * weights.alpha,
        _ => 1.0,
    }
}

/// The progress phase (a log line without a progress bar) of a unit that uses the weights of an
/// identical training instead of training ([`ModelContext::trained_dir`]).
pub const SHARED_WEIGHTS_PHASE: &str =
    "weights of an identical training (evaluation-only keys differ): not trained again";

/// Where a fold's trained weights came from.
#[derive(Clone, Copy, PartialEq, Eq)]
enum WeightsFrom {
    /// Another unit of the same training (`ctx.trained_dir`).
    Shared,
    /// This unit's own folder, after an interruption.
    Resumed,
    /// Trained here.
    Trained,
}

/// Does Adam start afresh before epoch `epoch` (1-based)?
fn adam_resets_before(run: &TrainRun, epoch: usize) -> bool {
    let after_restart = match (run.restart_epoch, run.adam_reset_epoch) {
        (Some(r), Some(a)) => Some(r + a - 1),
        _ => None,
    };
    [run.adam_reset_epoch, run.restart_epoch, after_restart].contains(&Some(epoch))
}

/// One batch of a training step.
pub struct Step<'a> {
    pub cfg: &'a NetConfig,
    /// N × C × H × W network input.
    pub x: &'a ndarray::Array4<f32>,
    /// N × 10 × 3 target markers, metres.
    pub y: &'a ndarray::Array3<f32>,
    /// N × 17 ground-truth link lengths, metres (used by the kinematic head only).
    pub lengths: &'a ndarray::Array2<f32>,
    pub const_lengths: Option<&'a [f32; N_LINKS]>,
    /// Where the trunk runs.
    pub engine: TrunkEngine,
    /// The loss is over the first `loss_rows` samples (all of them but for the code's
    /// truncated loss, `model.truncated_loss`).
    pub loss_rows: usize,
}

/// One training step: forward with dropout keyed by a draw of `dropout_rng`, the loss, backward,
/// and an Adam update of `w`. Returns the batch's loss, or `Err(loss)` (and no update) when it is
/// not finite.
pub fn train_step(
    step: &Step,
    w: &mut Weights,
    adam: &mut Adam,
    dropout_rng: &mut rand_chacha::ChaCha8Rng,
    dev: &burn_tensor::Device,
) -> Result<f64, f64> {
    let dropout = Dropout::new(step.cfg.dropout, dropout_rng.gen::<u64>());
    let (lv, g) = loss_and_grads(step, w, dropout, dev)?;
    adam.step(&mut w.tensors, &g);
    Ok(lv)
}

/// The forward pass with `dropout`, the loss and the backward pass of one batch: the loss and
/// the gradient of every parameter (host arrays in parameter order), or `Err(loss)` when the
/// loss is not finite.
pub fn loss_and_grads(
    step: &Step,
    w: &Weights,
    dropout: Dropout,
    dev: &burn_tensor::Device,
) -> Result<(f64, Vec<Vec<f32>>), f64> {
    let cfg = step.cfg;
    let p = w.to_params(dev, true);
    let n = step.x.shape()[0];
    let r = step.loss_rows.clamp(1, n);
    let head_loss = |out: Tensor<2>| {
        let mut h = apply_head(cfg, out, step.const_lengths);
        let mut lg = cfg.is_kinematic().then(|| t2(step.lengths, dev));
        let mut y = t3(step.y, dev);
        if r < n {
            h.joints_m = h.joints_m.slice(0..r);
            h.lengths_m = h.lengths_m.map(|t| t.slice(0..r));
            lg = lg.map(|t| t.slice(0..r));
            y = y.slice(0..r);
        }
        batch_loss(cfg, h, y, lg)
    };
    let (lv, g) = match step.engine {
        TrunkEngine::Burn => {
            let loss = head_loss(net::forward(&p, t4(step.x, dev), Some(&dropout)));
            let grads = loss.backward();
            (scalar(loss)?, grads_of(&p, &grads))
        }
        TrunkEngine::Cpu => {
            let s = trunk::Shapes::new(step.x.shape()[1], step.x.shape()[2], step.x.shape()[3]);
            let x = step.x.as_standard_layout();
            let x = x.as_slice().unwrap_or_default();
            let fwd = trunk::forward_train(&s, w, x, dropout);
            let feats = Tensor::<2>::from_data(TensorData::new(fwd.features(), [n, s.flat()]), dev)
                .require_grad();
            let loss = head_loss(net::fc(&p, feats.clone()));
            let grads = loss.backward();
            let lv = scalar(loss)?;
            let dfeat = feats
                .grad(&grads)
                .and_then(|g| g.into_data().try_into_vec_as::<f32>().ok())
                .unwrap_or_else(|| vec![0.0; n * s.flat()]);
            let mut g = trunk::backward(&fwd, w, x, &dfeat);
            // The trunk's parameters, which come first, got their gradients above; burn has the
            // rest.
            let trunk_params = g.len();
            g.extend(grads_from(&p, &grads, trunk_params));
            (lv, g)
        }
    };
    Ok((lv, g))
}

/// The loss as f64, or `Err(loss)` when it is not finite.
fn scalar(loss: Tensor<1>) -> Result<f64, f64> {
    let lv = loss.inner().into_scalar::<f32>() as f64;
    if lv.is_finite() {
        Ok(lv)
    } else {
        Err(lv)
    }
}

fn identity(
    cfg: &NetConfig,
    what: &str,
    run_epochs: usize,
    lr: f64,
    wd: f64,
    n: usize,
    ctx: &ModelContext,
    schedule_of: Option<&crate::models::TrainSpec>,
) -> String {
    // Without the evaluation-only keys (`mc_passes`), so that weights shared through
    // `ctx.trained_dir` match whatever V the unit that trained them had.
    let mut cfg = serde_json::to_value(cfg).unwrap_or_default();
    if let Some(o) = cfg.as_object_mut() {
        for k in super::EVALUATION_ONLY_KEYS {
            o.remove(*k);
        }
    }
    let mut v = serde_json::json!({ "what": what, "cfg": cfg, "epochs": run_epochs, "lr": lr, "wd": wd, "n": n, "seed": ctx.seed, "batch": ctx.train.batch, "augment": ctx.augment });
    // Only where set, so that the identities (and checkpoints) of existing runs stay valid.
    if let (Some(t), Some(o)) = (schedule_of, v.as_object_mut()) {
        if !t.lr_schedule.is_constant() {
            o.insert(
                "lr_schedule".into(),
                serde_json::to_value(t.lr_schedule).unwrap_or_default(),
            );
        }
        if t.epoch_subsets != 1 {
            o.insert("epoch_subsets".into(), t.epoch_subsets.into());
        }
    }
    crate::core::canonical_json(&v)
}

/// The pretrain stage: train on the design frames, save `pretrained.npz` in `ctx.work_dir`.
pub fn run_pretrain(
    cfg: &NetConfig,
    pp: &PretrainParams,
    frames: &Frames,
    ctx: &ModelContext,
) -> Result<serde_json::Map<String, serde_json::Value>, ModelError> {
    {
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
            &mut crate::core::seed::rng(ctx.seed, "init/pretrain"),
        );
        let run = TrainRun {
            epochs: pp.epochs,
            lr: pp.lr,
            wd: pp.weight_decay,
            batch: ctx.train.batch,
            adam_reset_epoch: None,
            restart_epoch: None,
            checkpoint_every: ctx.train.checkpoint_every,
            lr_schedule: crate::models::LrSchedule::Constant,
            epoch_subsets: 1,
            const_lengths: None,
            dir: ctx.work_dir,
            engine: TrunkEngine::for_backend(ctx.train.backend),
            held_out: None,
            identity: identity(
                cfg,
                "pretrain",
                pp.epochs,
                pp.lr,
                pp.weight_decay,
                set.len(),
                ctx,
                None,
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
    }
}

/// Train on the fold's training frames, save the weights, MC-dropout estimate the test frames.
pub fn run_fold(
    cfg: &NetConfig,
    fold: &FoldInput,
    ctx: &ModelContext,
) -> Result<FoldOutput, ModelError> {
    run_fold_inner(cfg, fold, ctx)
}

/// The weights a fold's training starts from: the kinematic pre-training's (from the stage
/// folder) when `from_pretrain`, else a fresh initialisation for an `h`×`w` input from the
/// unit's seed. `flat` is the trunk's flattened feature count.
fn initial_weights(
    cfg: &NetConfig,
    ctx: &ModelContext,
    h: usize,
    w: usize,
    flat: usize,
) -> Result<Weights, ModelError> {
    Ok(if cfg.from_pretrain {
        let dir = ctx.stage_dir.ok_or(ModelError::NoStage("the kinematic pretrain stage has not run (no stage folder); set `[model.pretrain] enabled = false` to train from scratch"))?;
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
            &mut crate::core::seed::rng(ctx.seed, "init"),
        )
    })
}

/// Write the constant link lengths `c` (metres, JSON) into the unit folder `dir`.
fn save_const_lengths(dir: &Path, c: &[f32; kinematics::N_LINKS]) -> Result<(), ModelError> {
    let lf = dir.join(CONST_LENGTHS_FILE);
    let bytes = serde_json::to_vec(&c.to_vec()).map_err(|source| ModelError::Encode {
        what: "constant link lengths",
        source,
    })?;
    crate::core::write_atomic(&lf, &bytes).map_err(|e| ModelError::Io {
        path: lf,
        msg: e.to_string(),
    })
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
    let w0 = initial_weights(cfg, ctx, h, w, flat)?;
    let const_lengths = match cfg.head {
        Head::Kinematic {
            lengths: Lengths::Constant,
            ..
        } => Some(set.mean_lengths()),
        _ => None,
    };
    let main: Vec<usize> = (0..fold.test.len())
        .filter(|&i| fold.test.subset[i] == 0)
        .collect();
    let main_test = fold.test.select(&main);
    let held_out = HeldOut {
        x: select_channels(&network_input(&main_test, ctx.mat), cfg.channels),
        markers_m: main_test.markers_m.clone(),
    };
    let tr = ctx.train;
    let wd = tr.weight_decay * decay_factor(cfg, tr.weight_decay_for);
    let run = TrainRun {
        epochs: tr.epochs,
        lr: tr.lr,
        wd,
        batch: tr.batch,
        adam_reset_epoch: tr.adam_reset_epoch,
        restart_epoch: tr.restart_epoch,
        checkpoint_every: tr.checkpoint_every,
        lr_schedule: tr.lr_schedule,
        epoch_subsets: tr.epoch_subsets,
        const_lengths,
        dir: ctx.work_dir,
        engine: TrunkEngine::for_backend(ctx.train.backend),
        held_out: (!main.is_empty()).then_some(&held_out),
        identity: identity(cfg, "fold", tr.epochs, tr.lr, wd, set.len(), ctx, Some(tr)),
    };
    let load = |dir: &Path| {
        load_trained(
            dir,
            WEIGHTS_FILE,
            &run.identity,
            cfg.in_ch(),
            cfg.n_out(),
            flat,
        )
    };
    // Shared weights first (another unit of the same training), then this unit's own (a
    // resumed run), else train.
    // Where the weights came from is said in the log only: the unit's record is the same bytes
    // whichever unit of a shared training trained and whether it was interrupted.
    let (wt, curve, source) = match ctx.trained_dir.and_then(load) {
        Some((w, c)) => {
            ctx.progress.phase(SHARED_WEIGHTS_PHASE, 0);
            (w, c, WeightsFrom::Shared)
        }
        None => match load(ctx.work_dir) {
            Some((w, c)) => (w, c, WeightsFrom::Resumed),
            None => {
                let (w, c) = train(cfg, &set, w0, &run, ctx)?;
                (w, c, WeightsFrom::Trained)
            }
        },
    };
    if source != WeightsFrom::Resumed {
        // The unit folder keeps its own copy: `bedpose predict` reads it there.
        save_trained(ctx.work_dir, WEIGHTS_FILE, &run.identity, &wt, &curve)?;
    }
    if let (Some(dir), WeightsFrom::Trained) = (ctx.trained_dir, source) {
        std::fs::create_dir_all(dir).map_err(|e| ModelError::Io {
            path: dir.to_path_buf(),
            msg: e.to_string(),
        })?;
        save_trained(dir, WEIGHTS_FILE, &run.identity, &wt, &curve)?;
    }
    let train_s = t0.elapsed().as_secs_f64();
    if let Some(c) = &const_lengths {
        save_const_lengths(ctx.work_dir, c)?;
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
        TrunkEngine::for_backend(ctx.train.backend),
        ctx.progress,
    )?;
    let mut info = serde_json::Map::new();
    info.insert("n_params".into(), wt.n_params().into());
    info.insert("train_frames".into(), set.len().into());
    let timings = crate::results::Timings {
        fit_s: Some(train_s),
        predict_s: Some(t1.elapsed().as_secs_f64()),
    };
    info.insert("mc_passes".into(), cfg.mc_passes.into());
    if let Some(c) = &const_lengths {
        info.insert(
            "const_lengths_m".into(),
            serde_json::to_value(c.to_vec()).unwrap_or_default(),
        );
    }
    Ok(FoldOutput {
        pred_mm: r.mean_mm,
        exact_pred_mm: None,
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
        timings,
        loss_curve: curve,
        info,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Dataset, FrameFilter};
    use crate::features::augment::AugmentSpec;
    use crate::models::convnet::checkpoint::{CKPT_JSON, CKPT_NPZ, TRAINED_JSON};
    use crate::models::convnet::KinematicParams;
    use crate::models::TrainSpec;
    use crate::models::{NoProgress, PoseModel, Progress};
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
            trained_dir: None,
        }
    }

    /// The CPU kernels train as burn's ops do: two epochs of the kinematic net on the tiny study
    /// give the same loss curve within 0.1 % (the same masks; only rounding differs, and 50 Adam
    /// steps at lr 1e-3 from a loss of ~100 amplify it: measured 5e-6 after epoch 1, 4e-4 after 2).
    /// With the code's truncated loss only the kept rows reach the loss: changing the targets of
    /// the others changes nothing, changing a kept row's does.
    #[test]
    fn truncated_loss_sees_only_its_rows() {
        let cfg = NetConfig::direct(&crate::models::convnet::DirectParams::default());
        let mut rng = crate::core::seed::rng(3, "t");
        let (n, h, w) = (4, 128, 54);
        let x = ndarray::Array4::from_shape_fn((n, 3, h, w), |_| rng.gen_range(0.0f32..50.0));
        let y = ndarray::Array3::from_shape_fn((n, 10, 3), |_| rng.gen_range(0.0f32..1.5));
        let l = ndarray::Array2::zeros((n, N_LINKS));
        let dev = device_for(crate::models::Backend::Flex).unwrap().autodiff();
        let loss = |y: &ndarray::Array3<f32>, rows: usize| {
            let mut wt = Weights::init(3, 30, h, w, &mut crate::core::seed::rng(1, "init"));
            let sizes: Vec<usize> = wt.tensors.iter().map(|t| t.len()).collect();
            let mut adam = Adam::new(1e-3, 0.0, &sizes);
            let step = Step {
                cfg: &cfg,
                x: &x,
                y,
                lengths: &l,
                const_lengths: None,
                engine: TrunkEngine::Cpu,
                loss_rows: rows,
            };
            let mut d = crate::core::seed::rng(2, "dropout");
            train_step(&step, &mut wt, &mut adam, &mut d, &dev).unwrap()
        };
        let mut y_late = y.clone();
        y_late
            .slice_mut(ndarray::s![2.., .., ..])
            .mapv_inplace(|v| v + 0.5);
        let mut y_early = y.clone();
        y_early
            .slice_mut(ndarray::s![0, .., ..])
            .mapv_inplace(|v| v + 0.5);
        assert_eq!(loss(&y, 2), loss(&y_late, 2));
        assert_ne!(loss(&y, 2), loss(&y_early, 2));
        assert_ne!(loss(&y, 4), loss(&y_late, 4));
    }

    #[test]
    fn code_schedule_options() {
        let t = crate::models::convnet::TruncatedLoss {
            from_epoch: 4,
            rows: 10,
        };
        assert_eq!(
            [1, 3, 4, 9].map(|e| t.rows_at(e, 32)),
            [32, 32, 10, 10],
            "the whole batch in epochs 1-3, 10 rows from epoch 4"
        );
        assert_eq!(t.rows_at(5, 6), 6, "a short last batch keeps what it has");
        let d = tempfile::tempdir().unwrap();
        let run = |reset: Option<usize>, restart: Option<usize>| TrainRun {
            epochs: 300,
            lr: 1e-3,
            wd: 0.0,
            batch: 1,
            adam_reset_epoch: reset,
            restart_epoch: restart,
            checkpoint_every: 1,
            lr_schedule: crate::models::LrSchedule::Constant,
            epoch_subsets: 1,
            const_lengths: None,
            dir: d.path(),
            identity: String::new(),
            engine: TrunkEngine::Cpu,
            held_out: None,
        };
        let resets = |r: &TrainRun| -> Vec<usize> {
            (1..=300).filter(|&e| adam_resets_before(r, e)).collect()
        };
        assert_eq!(resets(&run(None, None)), Vec::<usize>::new());
        assert_eq!(resets(&run(Some(7), None)), [7]);
        assert_eq!(
            resets(&run(Some(7), Some(201))),
            [7, 201, 207],
            "the code: a second Adam at epoch 7, a restart at 201 with its own switch at 207"
        );
        assert_eq!(resets(&run(None, Some(201))), [201]);
        let direct = NetConfig::direct(&crate::models::convnet::DirectParams::default());
        let kin = NetConfig::kinematic(&crate::models::convnet::KinematicParams::default());
        let code = Some(crate::models::DecayFor::CodeLoss);
        assert_eq!(decay_factor(&direct, None), 1.0);
        assert_eq!(decay_factor(&direct, code), 10.0);
        assert_eq!(decay_factor(&kin, code), 13.5);
        let kin_code = NetConfig::kinematic(&crate::models::convnet::KinematicParams {
            loss: crate::models::convnet::LossKind::Code,
            ..Default::default()
        });
        assert_eq!(
            decay_factor(&kin_code, code),
            1.0,
            "already the code's loss"
        );
    }

    /// `train.lr_schedule` and `train.epoch_subsets` reach the loop: the same settings give the
    /// same curve, each changes it, and k = 2 halves the batches of an epoch.
    #[test]
    fn lr_schedule_and_epoch_subsets_reach_the_training_loop() {
        let e = env();
        let cfg = NetConfig::direct(&crate::models::convnet::DirectParams::default());
        let set = TrainSet::new(&e.train, &e.ds.manifest.mat);
        let (h, w) = (2 * e.ds.manifest.mat.rows, 2 * e.ds.manifest.mat.cols);
        let go = |schedule: crate::models::LrSchedule, k: usize| {
            let d = tempfile::tempdir().unwrap();
            let run = TrainRun {
                epochs: 2,
                lr: 1e-3,
                wd: 5e-4,
                batch: 8,
                adam_reset_epoch: None,
                restart_epoch: None,
                checkpoint_every: 10,
                lr_schedule: schedule,
                epoch_subsets: k,
                const_lengths: None,
                dir: d.path(),
                identity: "s".into(),
                engine: TrunkEngine::Cpu,
                held_out: None,
            };
            let steps = CancelAfter(AtomicU64::new(0), u64::MAX);
            let c = ctx(&e, d.path(), &steps, None);
            let w0 = Weights::init(
                cfg.in_ch(),
                cfg.n_out(),
                h,
                w,
                &mut crate::core::seed::rng(3, "init"),
            );
            let (_, curve) = train(&cfg, &set, w0, &run, &c).unwrap();
            let losses: Vec<f64> = curve.iter().map(|p| p.train_loss).collect();
            (losses, steps.0.load(Ordering::SeqCst))
        };
        let constant = crate::models::LrSchedule::Constant;
        let step = crate::models::LrSchedule::Step {
            every: 1,
            factor: 0.1,
        };
        let (base, base_steps) = go(constant, 1);
        assert_eq!(go(constant, 1).0, base, "deterministic");
        assert_eq!(base_steps as usize, 2 * set.len().div_ceil(8));
        let (stepped, _) = go(step, 1);
        assert_eq!(stepped[0], base[0], "epoch 1 trains at lr in both");
        assert_ne!(stepped[1], base[1], "epoch 2 at lr/10 differs");
        let (half, half_steps) = go(constant, 2);
        assert_eq!(go(constant, 2).0, half, "deterministic");
        assert_ne!(half, base);
        let expected: usize = (0..2)
            .map(|ep| {
                super::super::batching::epoch_frames(&set.participant, 2, ep, 11)
                    .len()
                    .div_ceil(8)
            })
            .sum();
        assert_eq!(half_steps as usize, expected);
        assert!((half_steps as usize) < base_steps as usize);
    }

    #[test]
    fn cpu_kernels_train_like_burns_ops() {
        let e = env();
        let cfg = NetConfig::kinematic(&KinematicParams::default());
        let set = TrainSet::new(&e.train, &e.ds.manifest.mat);
        let (h, w) = (2 * e.ds.manifest.mat.rows, 2 * e.ds.manifest.mat.cols);
        let w0 = Weights::init(
            cfg.in_ch(),
            cfg.n_out(),
            h,
            w,
            &mut crate::core::seed::rng(3, "init"),
        );
        let curve = |engine| {
            let d = tempfile::tempdir().unwrap();
            let run = TrainRun {
                epochs: 2,
                lr: 1e-3,
                wd: 5e-4,
                batch: 16,
                adam_reset_epoch: None,
                restart_epoch: None,
                checkpoint_every: 10,
                lr_schedule: crate::models::LrSchedule::Constant,
                epoch_subsets: 1,
                const_lengths: None,
                dir: d.path(),
                identity: "t".into(),
                engine,
                held_out: None,
            };
            let (_, c) = train(
                &cfg,
                &set,
                w0.clone(),
                &run,
                &ctx(&e, d.path(), &NoProgress, None),
            )
            .unwrap();
            c.iter().map(|p| p.train_loss).collect::<Vec<f64>>()
        };
        let (a, b) = (curve(TrunkEngine::Cpu), curve(TrunkEngine::Burn));
        assert_eq!(a.len(), 2);
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() <= 1e-3 * v.abs(), "{a:?} vs {b:?}");
        }
        assert!(a[1] < a[0], "the loss falls: {a:?}");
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
        for p in &a.loss_curve {
            let m = p.test_mpjpe_mm.expect("a held-out MPJPE after every epoch");
            assert!(m.is_finite() && m > 1.0 && m < 2000.0, "{m} mm");
        }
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
            // As the runner does: the unit runs on a pool of the threads it was granted.
            crate::core::pool::install(threads, || m.run_fold(&fold, &c))
                .unwrap()
                .unwrap()
                .pred_mm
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

    /// A few epochs on the `tiny` simulated study lower the training loss, for the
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
                &mut crate::core::seed::rng(3, "init"),
            );
            let run = TrainRun {
                epochs,
                lr: 1e-3,
                wd: 5e-4,
                batch: 16,
                adam_reset_epoch: None,
                restart_epoch: None,
                checkpoint_every: epochs,
                lr_schedule: crate::models::LrSchedule::Constant,
                epoch_subsets: 1,
                const_lengths: None,
                dir: d.path(),
                identity: format!("lowers-{name}"),
                engine: TrunkEngine::Cpu,
                held_out: None,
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
