//! Test-time Monte Carlo dropout (docs/original-code.md §4.5; paper §IV-D): V passes per image with
//! dropout on, the mean as the estimate, the norm of the per-axis population std (ddof = 0) as the
//! per-joint uncertainty. The layers before the first dropout (conv1 + ReLU) are deterministic:
//! they run once per image, and the V passes start from that one result.
//!
//! Masks come from the stream `mc/<test index>` of the spec seed: an image's samples do not depend
//! on how the images are chunked. Units: millimetres out.

use super::batching::t4;
use super::config::NetConfig;
use super::config::TrunkEngine;
use super::head::apply_head;
use super::kinematics::{EXTRA_JOINT_NAMES, N_LINKS};
use super::net::{self, Dropout, Weights};
use super::trunk;
use crate::data::MARKER_NAMES;
use crate::models::{McSamples, ModelError, Progress};
use burn_tensor::{Device, Tensor, TensorData};
use ndarray::{s, Array2, Array3, Array4};
use rand::Rng;
use rayon::prelude::*;

/// What MC dropout returns for N images.
pub struct McResult {
    /// N×10×3 mean, mm.
    pub mean_mm: Array3<f32>,
    /// N×10 ‖(σx, σy, σz)‖, mm.
    pub std_mm: Array2<f32>,
    /// N×8×3 mean of the unlabelled joints (kinematic), mm.
    pub extra_mean_mm: Option<Array3<f32>>,
    pub samples: Vec<McSamples>,
    /// Image rows that went through the deterministic prefix (N, not N·V).
    pub prefix_rows: usize,
}

/// conv1 + ReLU of a chunk of images, on the engine that runs the rest (one per chunk: the
/// size of the tensor variant does not matter).
#[allow(clippy::large_enum_variant)]
enum Prefix {
    Burn(Tensor<4>),
    Cpu(Vec<Vec<f32>>),
}

/// Images per prefix chunk.
const CHUNK: usize = 16;

/// MC-dropout estimate of every image of `x` (N, C, H, W).
#[allow(clippy::too_many_arguments)]
pub fn mc_estimate(
    cfg: &NetConfig,
    w: &Weights,
    x: &Array4<f32>,
    const_lengths: Option<&[f32; N_LINKS]>,
    passes: usize,
    seed: u64,
    showcase: &[usize],
    dev: &Device,
    engine: TrunkEngine,
    progress: &dyn Progress,
) -> Result<McResult, ModelError> {
    let n = x.shape()[0];
    let p = w.to_params(dev, false);
    let shapes = trunk::Shapes::new(x.shape()[1], x.shape()[2], x.shape()[3]);
    let x = x.as_standard_layout();
    let kin = cfg.is_kinematic();
    let mut mean_mm = Array3::<f32>::zeros((n, 10, 3));
    let mut std_mm = Array2::<f32>::zeros((n, 10));
    let mut extra = if kin {
        Some(Array3::<f32>::zeros((n, EXTRA_JOINT_NAMES.len(), 3)))
    } else {
        None
    };
    let mut samples = Vec::new();
    let mut prefix_rows = 0;
    let mut start = 0;
    while start < n {
        let end = (start + CHUNK).min(n);
        let xc = x.slice(s![start..end, .., .., ..]).to_owned();
        // conv1 + ReLU of the chunk's images, once each.
        let h1 = match engine {
            TrunkEngine::Burn => Prefix::Burn(net::prefix(&p, t4(&xc, dev))),
            TrunkEngine::Cpu => {
                let xs = xc.as_slice().unwrap_or_default();
                let l = shapes.in_len();
                let per: Vec<Vec<Vec<f32>>> = xs
                    .par_chunks(l * trunk::GROUP)
                    .map(|c| trunk::prefix_group(&shapes, w, &c.chunks(l).collect::<Vec<_>>()))
                    .collect();
                Prefix::Cpu(per.into_iter().flatten().collect())
            }
        };
        prefix_rows += end - start;
        for i in start..end {
            if progress.cancelled() {
                return Err(ModelError::Interrupted);
            }
            let mut rng = crate::core::seed::rng(seed, &format!("mc/{i}"));
            let drop = Dropout::new(cfg.dropout, rng.gen::<u64>());
            let out = match &h1 {
                Prefix::Burn(h1) => {
                    let hi = h1.clone().narrow(0, i - start, 1).repeat_dim(0, passes);
                    net::suffix(&p, hi, Some(&drop))
                }
                Prefix::Cpu(h1) => {
                    let f = trunk::mc_features(&shapes, w, &h1[i - start], passes, drop);
                    let f =
                        Tensor::<2>::from_data(TensorData::new(f, [passes, shapes.flat()]), dev);
                    net::fc(&p, f)
                }
            };
            let h = apply_head(cfg, out, const_lengths);
            let j: Vec<f32> = h
                .joints_m
                .into_data()
                .try_into_vec_as::<f32>()
                .map_err(|e| ModelError::Numerical(format!("{e:?}")))?;
            let ex: Option<Vec<f32>> = match h.extra_m {
                Some(e) => Some(
                    e.into_data()
                        .try_into_vec_as::<f32>()
                        .map_err(|e| ModelError::Numerical(format!("{e:?}")))?,
                ),
                None => None,
            };
            if j.iter().any(|v| !v.is_finite()) {
                return Err(ModelError::Numerical(format!(
                    "non-finite estimate for test image {i}"
                )));
            }
            // Mean and population std per coordinate, in mm.
            for jt in 0..10 {
                let mut var = 0f64;
                for ax in 0..3 {
                    let vals = (0..passes).map(|v| j[(v * 10 + jt) * 3 + ax] as f64 * 1000.0);
                    let m = vals.clone().sum::<f64>() / passes as f64;
                    let vv = vals.map(|x| (x - m) * (x - m)).sum::<f64>() / passes as f64;
                    mean_mm[[i, jt, ax]] = m as f32;
                    var += vv;
                }
                std_mm[[i, jt]] = var.sqrt() as f32;
            }
            let ne = EXTRA_JOINT_NAMES.len();
            if let (Some(ex), Some(e_out)) = (&ex, extra.as_mut()) {
                for jt in 0..ne {
                    for ax in 0..3 {
                        let m = (0..passes)
                            .map(|v| ex[(v * ne + jt) * 3 + ax] as f64 * 1000.0)
                            .sum::<f64>()
                            / passes as f64;
                        e_out[[i, jt, ax]] = m as f32;
                    }
                }
            }
            if showcase.contains(&i) {
                let mut names: Vec<String> = MARKER_NAMES.iter().map(|s| s.to_string()).collect();
                if ex.is_some() {
                    names.extend(EXTRA_JOINT_NAMES.iter().map(|s| s.to_string()));
                }
                let per = names.len();
                let mut sm = Vec::with_capacity(passes);
                for v in 0..passes {
                    let mut row = Vec::with_capacity(per);
                    for jt in 0..10 {
                        let b = (v * 10 + jt) * 3;
                        row.push([j[b] * 1000.0, j[b + 1] * 1000.0, j[b + 2] * 1000.0]);
                    }
                    if let Some(ex) = &ex {
                        for jt in 0..ne {
                            let b = (v * ne + jt) * 3;
                            row.push([ex[b] * 1000.0, ex[b + 1] * 1000.0, ex[b + 2] * 1000.0]);
                        }
                    }
                    sm.push(row);
                }
                samples.push(McSamples {
                    test_index: i,
                    joint_names: names,
                    samples_mm: sm,
                });
            }
            progress.inc(1);
        }
        start = end;
    }
    Ok(McResult {
        mean_mm,
        std_mm,
        extra_mean_mm: extra,
        samples,
        prefix_rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::NoProgress;
    use crate::models::convnet::{DirectParams, KinematicParams};
    use rand::SeedableRng;

    fn input(n: usize) -> Array4<f32> {
        Array4::from_shape_fn((n, 3, 128, 54), |(i, c, r, q)| {
            ((i + 1) as f32 * 0.3 + c as f32 + (r as f32 * 0.1).sin() * (q as f32 * 0.2).cos())
                .abs()
                * 5.0
        })
    }

    #[test]
    fn one_pass_without_dropout_is_the_deterministic_forward() {
        let cfg = NetConfig {
            dropout: 0.0,
            mc_passes: 1,
            ..NetConfig::kinematic(&KinematicParams::default())
        };
        let w = Weights::init(
            3,
            40,
            128,
            54,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(5),
        );
        let x = input(3);
        let dev = Device::flex();
        let p = w.to_params(&dev, false);
        let out = net::forward(&p, t4(&x, &dev), None);
        let h = apply_head(&cfg, out, None);
        let j = h.joints_m.into_data().try_to_vec::<f32>().unwrap();
        for engine in [TrunkEngine::Cpu, TrunkEngine::Burn] {
            let r = mc_estimate(&cfg, &w, &x, None, 1, 1, &[1], &dev, engine, &NoProgress).unwrap();
            for i in 0..3 {
                for jt in 0..10 {
                    for a in 0..3 {
                        let want = j[(i * 10 + jt) * 3 + a] * 1000.0;
                        assert!(
                            (r.mean_mm[[i, jt, a]] - want).abs() < 1e-2,
                            "{} vs {want}",
                            r.mean_mm[[i, jt, a]]
                        );
                    }
                    assert_eq!(r.std_mm[[i, jt]], 0.0);
                }
            }
            assert_eq!(r.samples.len(), 1);
            assert_eq!(r.samples[0].samples_mm[0].len(), 18);
            assert!(r.extra_mean_mm.is_some());
        }
    }

    /// The CPU kernels and burn's ops draw the same masks: the same MC estimate up to rounding.
    #[test]
    fn cpu_and_burn_engines_give_the_same_estimate() {
        let cfg = NetConfig::kinematic(&KinematicParams::default());
        let w = Weights::init(
            3,
            40,
            128,
            54,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(8),
        );
        let x = input(2);
        let dev = Device::flex();
        let run = |e| mc_estimate(&cfg, &w, &x, None, 5, 4, &[], &dev, e, &NoProgress).unwrap();
        let (a, b) = (run(TrunkEngine::Cpu), run(TrunkEngine::Burn));
        for (u, v) in a.mean_mm.iter().zip(b.mean_mm.iter()) {
            assert!((u - v).abs() < 0.05, "{u} vs {v} mm");
        }
        for (u, v) in a.std_mm.iter().zip(b.std_mm.iter()) {
            assert!((u - v).abs() < 0.05, "{u} vs {v} mm");
        }
        assert!(a.std_mm.iter().any(|&s| s > 0.1), "dropout is on");
    }

    #[test]
    fn prefix_runs_once_per_image_and_passes_differ() {
        let cfg = NetConfig::direct(&DirectParams::default());
        let w = Weights::init(
            3,
            30,
            128,
            54,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(6),
        );
        let x = input(2);
        let dev = Device::flex();
        let r = mc_estimate(
            &cfg,
            &w,
            &x,
            None,
            7,
            3,
            &[0],
            &dev,
            TrunkEngine::Cpu,
            &NoProgress,
        )
        .unwrap();
        assert_eq!(
            r.prefix_rows, 2,
            "the prefix saw each image once, not V times"
        );
        assert!(
            r.std_mm.iter().all(|&s| s > 0.0),
            "dropout on: the passes differ"
        );
        assert_eq!(r.samples[0].samples_mm.len(), 7);
        // Same seed, same numbers.
        let r2 = mc_estimate(
            &cfg,
            &w,
            &x,
            None,
            7,
            3,
            &[0],
            &dev,
            TrunkEngine::Cpu,
            &NoProgress,
        )
        .unwrap();
        assert_eq!(r.mean_mm, r2.mean_mm);
    }
}
