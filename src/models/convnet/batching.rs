//! The training set prepared once per fold (padded stacks, markers, ground-truth link lengths of
//! docs/original-code.md §5.5) and its augmented batches in the per-batch order of §3.2 (scale →
//! flip → shift, crop, upsample, then noise if `[augment] noise` is on), with the link-length
//! labels scaled by the scale factor and swapped on a flip (§3.3–3.4); and the host-array to
//! tensor conversions.
//!
//! Determinism: a frame's augmentation draws from the `crate::core::seed` stream
//! `augment/e<epoch>/i<position in the epoch>`, whatever the batch and thread split.
//! Units: markers and lengths in metres.

use super::config::NetConfig;
use super::kinematics::{self, LINK_FLIP_PAIRS, N_LINKS};
use crate::data::Frames;
use crate::features::augment::augment_frame;
use crate::features::preprocess::padded_stack;
use crate::models::ModelContext;
use burn_tensor::{Device, Tensor, TensorData};
use ndarray::{Array2, Array3, Array4, Axis};
use rayon::prelude::*;

/// Training set prepared once: padded stacks, markers, ground-truth lengths.
pub struct TrainSet {
    /// Participant id of each frame (for the per-participant subsets of `epoch_frames`).
    pub participant: Vec<u32>,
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
            participant: f.participant.to_vec(),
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
/// The training frames of epoch `e` (0-based) when each epoch sees 1/`k` of them
/// (`train.epoch_subsets`): each participant's frames are shuffled once (stream
/// `epoch-subsets/p<id>` of `seed`) and dealt into k parts; epoch e takes part e mod k of every
/// participant. So any k consecutive epochs see every frame exactly once, and every epoch holds
/// each participant's share of its frames (within one). In participant, then dealt order; the
/// caller shuffles it into batches.
pub fn epoch_frames(participant: &[u32], k: usize, e: usize, seed: u64) -> Vec<usize> {
    use rand::seq::SliceRandom;
    let mut by: std::collections::BTreeMap<u32, Vec<usize>> = std::collections::BTreeMap::new();
    for (i, &p) in participant.iter().enumerate() {
        by.entry(p).or_default().push(i);
    }
    let k = k.max(1);
    let mut out = Vec::with_capacity(participant.len() / k + by.len());
    for (p, mut idx) in by {
        idx.shuffle(&mut crate::core::seed::rng(
            seed,
            &format!("epoch-subsets/p{p}"),
        ));
        out.extend(idx.into_iter().skip(e % k).step_by(k));
    }
    out
}

pub fn make_batch(
    set: &TrainSet,
    idx: &[usize],
    epoch: usize,
    first_pos: usize,
    cfg: &NetConfig,
    ctx: &ModelContext,
) -> (Array4<f32>, Array3<f32>, Array2<f32>) {
    let noise = ctx.augment.noise;
    let items: Vec<_> = idx
        .par_iter()
        .enumerate()
        .map(|(k, &i)| {
            let mut rng =
                crate::core::seed::rng(ctx.seed, &format!("augment/e{epoch}/i{}", first_pos + k));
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

#[cfg(test)]
mod tests {
    use super::epoch_frames;

    #[test]
    fn k_consecutive_epochs_see_every_frame_once_each_participant_in_share() {
        let participant: Vec<u32> = (0..103)
            .map(|i| {
                if i < 40 {
                    9
                } else if i < 90 {
                    10
                } else {
                    11
                }
            })
            .collect();
        let k = 4;
        for start in [0, 5] {
            let mut seen = vec![0usize; participant.len()];
            for e in start..start + k {
                let f = epoch_frames(&participant, k, e, 7);
                for p in [9u32, 10, 11] {
                    let n_p = participant.iter().filter(|&&x| x == p).count();
                    let got = f.iter().filter(|&&i| participant[i] == p).count();
                    assert!(
                        got.abs_diff(n_p / k) <= 1,
                        "participant {p}: {got} of {n_p}"
                    );
                }
                for i in f {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
        }
        assert_eq!(
            epoch_frames(&participant, 4, 2, 7),
            epoch_frames(&participant, 4, 6, 7)
        );
        assert_ne!(
            epoch_frames(&participant, 4, 2, 7),
            epoch_frames(&participant, 4, 2, 8)
        );
        assert_eq!(epoch_frames(&participant, 1, 3, 7).len(), participant.len());
    }
}
