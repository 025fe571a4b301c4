//! The two heads on the trunk's linear outputs and their training losses: the direct head adds
//! the fixed per-joint offset (§4.2), the kinematic head decodes angles, lengths and root and runs
//! the forward kinematics (§4.3, docs/original-code.md §5). Units: metres.

use super::config::{Head, NetConfig};
use super::kinematics::{self, N_LINKS, ROOT_OFFSET_M};
use super::loss::{self, KinWeights};
use super::Lengths;
use burn_tensor::{Tensor, TensorData};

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
