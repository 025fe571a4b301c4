//! Backend parity: the same networks, weights, batch and dropout masks on burn's flex CPU backend
//! and on another backend (a GPU, or a software Vulkan driver), compared number for number.
//!
//! For each of the two networks (the direct one and the kinematic one with regressed lengths) it
//! runs one training step's forward and backward pass on a small batch and one MC-dropout
//! estimate, both through burn's own ops ([`TrunkEngine::Burn`]) on each backend, and reports the
//! largest differences. The masks are the same on both sides because they are a hash of (key,
//! layer, element) computed on the host ([`super::net::mask`]), so what differs is only the order
//! in which each backend sums. `bedpose bench backends --backend wgpu|cuda` prints it.

use super::config::{device_for, NetConfig, TrunkEngine};
use super::kinematics::N_LINKS;
use super::mc::mc_estimate;
use super::net::{Dropout, Weights};
use super::train::{loss_and_grads, Step};
use super::{DirectParams, KinematicParams};
use crate::core::progress::NoProgress;
use crate::models::{Backend, ModelError};
use rand::Rng;

/// What one network's comparison found; "relative" is to the reference's own scale.
#[derive(Clone, Debug)]
pub struct NetParity {
    pub net: &'static str,
    /// The batch loss on flex and on the other backend.
    pub loss: [f64; 2],
    /// The largest |Δloss| / |loss|.
    pub loss_rel: f64,
    /// Over the parameter tensors, the largest max |Δg| / max |g| (the tensor's own scale).
    pub grad_rel: f64,
    /// The parameter tensor where that happened.
    pub grad_worst: &'static str,
    /// The largest |Δ| of the MC mean and of the MC spread over the batch's joints, mm.
    pub mc_mean_mm: f64,
    pub mc_std_mm: f64,
}

/// How far another backend may be from flex and still count as computing the same thing. Only
/// the order of f32 sums differs: over a 22,400-feature linear layer and four convolutions that
/// moves a loss by ~1e-7 relative and a gradient by ~1e-6 of its tensor's scale.
pub const LOSS_REL_TOL: f64 = 1e-5;
pub const GRAD_REL_TOL: f64 = 1e-4;
/// Of the MC mean and spread, mm (the report prints them to 0.01 mm).
pub const MC_MM_TOL: f64 = 1e-2;

impl NetParity {
    /// Within [`LOSS_REL_TOL`], [`GRAD_REL_TOL`] and [`MC_MM_TOL`] (NaN is not).
    pub fn within_tolerance(&self) -> bool {
        self.loss_rel <= LOSS_REL_TOL
            && self.grad_rel <= GRAD_REL_TOL
            && self.mc_mean_mm <= MC_MM_TOL
            && self.mc_std_mm <= MC_MM_TOL
    }
}

/// The settings of a comparison: a small batch at the mat's network-input size.
#[derive(Clone, Copy, Debug)]
pub struct ParityRun {
    pub batch: usize,
    pub height: usize,
    pub width: usize,
    pub mc_passes: usize,
    pub seed: u64,
}

impl Default for ParityRun {
    /// Two images of the paper's mat upsampled 2× (128 × 54), V = 25.
    fn default() -> Self {
        Self {
            batch: 2,
            height: 128,
            width: 54,
            mc_passes: 25,
            seed: 0,
        }
    }
}

/// Compare `backend` against flex for both networks.
pub fn compare(backend: Backend, run: &ParityRun) -> Result<Vec<NetParity>, ModelError> {
    let reference = device_for(Backend::Flex)?;
    let other = device_for(backend)?;
    let nets = [
        ("direct", NetConfig::direct(&DirectParams::default())),
        (
            "kinematic_regr",
            NetConfig::kinematic(&KinematicParams::default()),
        ),
    ];
    nets.iter()
        .map(|(name, cfg)| compare_net(name, cfg, run, &reference, &other))
        .collect()
}

fn compare_net(
    name: &'static str,
    cfg: &NetConfig,
    run: &ParityRun,
    reference: &burn_tensor::Device,
    other: &burn_tensor::Device,
) -> Result<NetParity, ModelError> {
    let (n, h, wd) = (run.batch, run.height, run.width);
    let mut rng = crate::core::seed::rng(run.seed, &format!("parity/{name}/data"));
    // Inputs on the scale of the preprocessed pressure images; targets on a bed's scale, metres.
    let x =
        ndarray::Array4::from_shape_fn((n, cfg.in_ch(), h, wd), |_| rng.gen_range(0.0f32..40.0));
    let y = ndarray::Array3::from_shape_fn((n, 10, 3), |_| rng.gen_range(0.0f32..1.5));
    let lengths = ndarray::Array2::from_shape_fn((n, N_LINKS), |_| rng.gen_range(0.1f32..0.5));
    let w = Weights::init(
        cfg.in_ch(),
        cfg.n_out(),
        h,
        wd,
        &mut crate::core::seed::rng(run.seed, &format!("parity/{name}/init")),
    );
    let step = Step {
        cfg,
        x: &x,
        y: &y,
        lengths: &lengths,
        const_lengths: None,
        engine: TrunkEngine::Burn,
        loss_rows: n,
    };
    let key = crate::core::seed::rng(run.seed, &format!("parity/{name}/dropout")).gen::<u64>();
    let grads = |dev: &burn_tensor::Device| {
        loss_and_grads(
            &step,
            &w,
            Dropout::new(cfg.dropout, key),
            &dev.clone().autodiff(),
        )
        .map_err(|l| ModelError::Numerical(format!("{name}: the loss is {l}")))
    };
    let (la, ga) = grads(reference)?;
    let (lb, gb) = grads(other)?;
    let names = w.shapes();
    let (mut grad_rel, mut grad_worst) = (0f64, names[0].0);
    for ((a, b), (pname, _)) in ga.iter().zip(&gb).zip(&names) {
        let scale = a.iter().fold(0f64, |m, v| m.max(v.abs() as f64));
        let diff = max_abs_diff(a, b);
        let rel = if scale > 0.0 { diff / scale } else { diff };
        if rel > grad_rel {
            grad_rel = rel;
            grad_worst = pname;
        }
    }
    let mc = |dev: &burn_tensor::Device| {
        mc_estimate(
            cfg,
            &w,
            &x,
            None,
            run.mc_passes,
            run.seed,
            &[],
            dev,
            TrunkEngine::Burn,
            &NoProgress,
        )
    };
    let (ma, mb) = (mc(reference)?, mc(other)?);
    let flat = |a: ndarray::ArrayViewD<f32>| a.iter().copied().collect::<Vec<f32>>();
    Ok(NetParity {
        net: name,
        loss: [la, lb],
        loss_rel: (la - lb).abs() / la.abs().max(f64::MIN_POSITIVE),
        grad_rel,
        grad_worst,
        mc_mean_mm: max_abs_diff(
            &flat(ma.mean_mm.view().into_dyn()),
            &flat(mb.mean_mm.view().into_dyn()),
        ),
        mc_std_mm: max_abs_diff(
            &flat(ma.std_mm.view().into_dyn()),
            &flat(mb.std_mm.view().into_dyn()),
        ),
    })
}

/// The largest |a − b|, infinite where either side is NaN or the lengths differ (so that a
/// broken backend cannot hide behind `max`).
fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter().zip(b).fold(0f64, |m, (u, v)| {
        let d = (*u as f64 - *v as f64).abs();
        if d.is_nan() {
            f64::INFINITY
        } else {
            m.max(d)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A difference, a NaN or a missing element on the other side counts against it.
    #[test]
    fn differences_are_not_hidden() {
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[1.0, 2.0]), 0.0);
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[1.0, 2.5]), 0.5);
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[f32::NAN, 2.0]), f64::INFINITY);
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[1.0]), f64::INFINITY);
        let mut p = NetParity {
            net: "direct",
            loss: [1.0, 1.0],
            loss_rel: 0.0,
            grad_rel: 0.0,
            grad_worst: "conv1.weight",
            mc_mean_mm: 0.0,
            mc_std_mm: 0.0,
        };
        assert!(p.within_tolerance());
        p.loss_rel = f64::NAN;
        assert!(!p.within_tolerance());
        p.loss_rel = 0.0;
        p.grad_rel = 2.0 * GRAD_REL_TOL;
        assert!(!p.within_tolerance());
    }

    /// Flex against itself agrees to the last bit (the comparison adds no noise of its own).
    #[test]
    fn flex_against_itself_is_exact() {
        let run = ParityRun {
            mc_passes: 3,
            ..Default::default()
        };
        for p in compare(Backend::Flex, &run).unwrap() {
            assert_eq!(p.loss[0], p.loss[1], "{p:?}");
            assert_eq!(p.grad_rel, 0.0, "{p:?}");
            assert_eq!((p.mc_mean_mm, p.mc_std_mm), (0.0, 0.0), "{p:?}");
            assert!(p.loss[0].is_finite() && p.loss[0] > 0.0, "{p:?}");
        }
    }

    /// The wgpu backend (on CI, Mesa's software Vulkan driver lavapipe) computes what flex does:
    /// a training step's loss and gradients and the MC estimate of both networks. Where no
    /// Vulkan adapter can be opened the test says so and skips (a failure on CI).
    #[cfg(feature = "wgpu")]
    #[test]
    fn wgpu_matches_flex() {
        let run = ParityRun::default();
        let found = std::panic::catch_unwind(|| compare(Backend::Wgpu, &run));
        let parity = match found {
            Ok(r) => r.unwrap(),
            Err(e) => {
                let why = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                crate::core::reference::skip(
                    "models::convnet::parity::tests::wgpu_matches_flex",
                    &format!(
                        "the wgpu backend could not start here (no Vulkan, GL or DX12 adapter; \
                         its device thread's panic is printed above): {why}"
                    ),
                );
                return;
            }
        };
        for p in &parity {
            eprintln!("{p:?}");
        }
        assert_eq!(parity.len(), 2);
        for p in &parity {
            assert!(p.within_tolerance(), "{p:?}");
        }
    }
}
