//! Training losses (paper Eq. 1–2; docs/original-code.md §4.2–4.3). All in metres, averaged over
//! the batch.
//!
//! - Direct, paper: Σ_j ‖s_j − ŝ_j‖ per image (Eq. 1). Direct, code: the mean over the N×10
//!   joint errors (`nn.L1Loss` against zeros), i.e. the paper's value / 10.
//! - Kinematic, paper: ‖s_chest − ŝ_chest‖ + α Σ_{j ≠ chest} ‖s_j − ŝ_j‖ + β Σ_k |ℓ_k − ℓ̂_k| (Eq. 2).
//! - Kinematic, code: (w_T·e_chest + Σ_{9 joints} e_j + Σ_{17} |ℓ_k − ℓ̂_k|) / 27.
//!
//! Not reproduced from the code (§4.3): w_T = 4 for the first 300 calls, and the constant-length
//! net's loss over only the first 10 rows of a batch from epoch 4 (a slicing bug).

use super::LossKind;
use burn_tensor::Tensor;

/// Chest (root) index in marker order.
pub const CHEST: usize = 1;

/// Per-joint Euclidean errors [B, 10] of [B, 10, 3] tensors.
pub fn joint_errors(pred_m: Tensor<3>, target_m: Tensor<3>) -> Tensor<2> {
    let [b, j, _] = pred_m.dims();
    (pred_m - target_m)
        .powf_scalar(2.0)
        .sum_dim(2)
        .sqrt()
        .reshape([b, j])
}

/// The direct model's loss, a scalar tensor [1].
pub fn direct_loss(kind: LossKind, pred_m: Tensor<3>, target_m: Tensor<3>) -> Tensor<1> {
    let e = joint_errors(pred_m, target_m);
    let b = e.dims()[0] as f64;
    match kind {
        LossKind::Paper => e.sum().div_scalar(b),
        LossKind::Code => e.mean(),
    }
}

/// Weights of the kinematic loss terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KinWeights {
    pub kind: LossKind,
    pub alpha: f64,
    pub beta: f64,
    pub torso_weight: f64,
}

/// The kinematic loss, a scalar tensor [1]. `lengths_*` are [B, 17] metres.
pub fn kinematic_loss(
    w: KinWeights,
    pred_m: Tensor<3>,
    target_m: Tensor<3>,
    lengths_pred_m: Tensor<2>,
    lengths_gt_m: Tensor<2>,
) -> Tensor<1> {
    let e = joint_errors(pred_m, target_m);
    let [b, j] = e.dims();
    let chest = e.clone().narrow(1, CHEST, 1).sum();
    let others = e.sum() - chest.clone();
    let dl = (lengths_pred_m - lengths_gt_m).abs().sum();
    let bf = b as f64;
    match w.kind {
        LossKind::Paper => {
            (chest + others.mul_scalar(w.alpha) + dl.mul_scalar(w.beta)).div_scalar(bf)
        }
        LossKind::Code => {
            let n_terms = (j + super::kinematics::N_LINKS) as f64;
            (chest.mul_scalar(w.torso_weight) + others + dl).div_scalar(bf * n_terms)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn_tensor::{Device, TensorData};

    /// Two images; every joint off by (3, 4, 0) cm = 0.05 m except image 1's chest, off by 0.1 m.
    fn pair() -> (Tensor<3>, Tensor<3>) {
        let dev = Device::flex();
        let t = Tensor::<3>::zeros([2, 10, 3], &dev);
        let mut v = Vec::new();
        for i in 0..2 {
            for j in 0..10 {
                if i == 1 && j == CHEST {
                    v.extend_from_slice(&[0.06f32, 0.08, 0.0]);
                } else {
                    v.extend_from_slice(&[0.03f32, 0.04, 0.0]);
                }
            }
        }
        (Tensor::from_data(TensorData::new(v, [2, 10, 3]), &dev), t)
    }
    fn s(t: Tensor<1>) -> f64 {
        t.into_scalar::<f32>() as f64
    }

    #[test]
    fn direct_losses() {
        let (p, t) = pair();
        // Paper: per-image sums 0.5 and 0.55, mean 0.525. Code: mean over 20 errors = 0.0525.
        assert!((s(direct_loss(LossKind::Paper, p.clone(), t.clone())) - 0.525).abs() < 1e-6);
        assert!((s(direct_loss(LossKind::Code, p, t)) - 0.0525).abs() < 1e-6);
    }

    #[test]
    fn kinematic_losses() {
        let (p, t) = pair();
        let dev = Device::flex();
        let lp = Tensor::<2>::full([2, 17], 0.3, &dev);
        let lg = Tensor::<2>::full([2, 17], 0.28, &dev);
        // Paper: chest (0.05 + 0.1)/2 + α·9·0.05 + β·17·0.02.
        let w = KinWeights {
            kind: LossKind::Paper,
            alpha: 0.5,
            beta: 0.25,
            torso_weight: 2.0,
        };
        let want = 0.075 + 0.5 * 0.45 + 0.25 * 0.34;
        assert!(
            (s(kinematic_loss(
                w,
                p.clone(),
                t.clone(),
                lp.clone(),
                lg.clone()
            )) - want)
                .abs()
                < 1e-5
        );
        // β = 0: lengths do not count.
        let w0 = KinWeights { beta: 0.0, ..w };
        assert!(
            (s(kinematic_loss(
                w0,
                p.clone(),
                t.clone(),
                lp.clone(),
                lg.clone()
            )) - (0.075 + 0.225))
                .abs()
                < 1e-5
        );
        // Code: (2·chest + 9·0.05 + 17·0.02)/27 averaged over the images.
        let wc = KinWeights {
            kind: LossKind::Code,
            ..w
        };
        let want = ((2.0 * 0.075) + 0.45 + 0.34) / 27.0;
        assert!((s(kinematic_loss(wc, p, t, lp, lg)) - want).abs() < 1e-6);
    }
}
