//! `Frames`: a contiguous selection of frames from one or more participants, the unit of data a
//! model sees. Models never read files; the runner builds `Frames` for each fold.

use super::{DataError, Dataset, N_MARKERS};
use ndarray::{s, Array1, Array3, Axis};

#[derive(Clone, Debug, Default)]
pub struct Frames {
    /// N×rows×cols taxel values, sensor units.
    pub pressure: Array3<f32>,
    /// N×10×3 markers in metres, mat frame.
    pub markers_m: Array3<f32>,
    pub bed_angle_deg: Array1<f32>,
    pub posture: Array1<u8>,
    pub motion: Array1<u8>,
    pub subset: Array1<u8>,
    /// Participant id of each frame.
    pub participant: Array1<u32>,
    /// Index of each frame in its participant's file.
    pub frame_index: Array1<u32>,
    /// Height of each frame's participant (m): the "pseudoheight" of the link-length ground truth (§5.5).
    pub height_m: Array1<f32>,
}

/// Which frames of a participant to take.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameFilter {
    /// Keep every `stride`-th frame of the selected subsets (1 = all).
    pub stride: usize,
    /// Keep the main set (subset 0).
    pub main: bool,
    /// Keep the leg-in-air / leg-on-mat uncertainty sets (subsets 1 and 2).
    pub uncertainty_sets: bool,
}

impl FrameFilter {
    pub const TRAIN: FrameFilter = FrameFilter {
        stride: 1,
        main: true,
        uncertainty_sets: false,
    };
    pub const TEST: FrameFilter = FrameFilter {
        stride: 1,
        main: true,
        uncertainty_sets: true,
    };
}

impl Frames {
    pub fn len(&self) -> usize {
        self.pressure.shape()[0]
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Gather the frames of `ids` (in that order) that pass `filter`. The stride applies within
    /// each participant and each subset kind separately, so that the small uncertainty sets keep
    /// every frame unless a stride is asked for them too.
    pub fn gather(ds: &Dataset, ids: &[u32], filter: FrameFilter) -> Result<Frames, DataError> {
        let mut picks: Vec<(usize, usize)> = Vec::new(); // (participant index, frame)
        for &id in ids {
            let pi = ds.participants.iter().position(|p| p.id == id).ok_or(
                DataError::NoParticipant {
                    id,
                    path: ds.root.clone(),
                },
            )?;
            let p = &ds.participants[pi];
            let mut main_count = 0usize;
            for f in 0..p.n_frames() {
                let sub = p.subset[f];
                if sub == 0 && filter.main {
                    if main_count.is_multiple_of(filter.stride.max(1)) {
                        picks.push((pi, f));
                    }
                    main_count += 1;
                } else if sub != 0 && filter.uncertainty_sets {
                    picks.push((pi, f));
                }
            }
        }
        let mat = &ds.manifest.mat;
        let n = picks.len();
        let mut out = Frames {
            pressure: Array3::zeros((n, mat.rows, mat.cols)),
            markers_m: Array3::zeros((n, N_MARKERS, 3)),
            bed_angle_deg: Array1::zeros(n),
            posture: Array1::zeros(n),
            motion: Array1::zeros(n),
            subset: Array1::zeros(n),
            participant: Array1::zeros(n),
            frame_index: Array1::zeros(n),
            height_m: Array1::zeros(n),
        };
        for (i, &(pi, f)) in picks.iter().enumerate() {
            let p = &ds.participants[pi];
            out.pressure
                .slice_mut(s![i, .., ..])
                .assign(&p.pressure.index_axis(Axis(0), f));
            out.markers_m
                .slice_mut(s![i, .., ..])
                .assign(&p.markers.index_axis(Axis(0), f));
            out.bed_angle_deg[i] = p.bed_angle_deg[f];
            out.posture[i] = p.posture[f];
            out.motion[i] = p.motion[f];
            out.subset[i] = p.subset[f];
            out.participant[i] = p.id;
            out.frame_index[i] = f as u32;
            out.height_m[i] = ds
                .manifest
                .participant(p.id)
                .map(|x| x.height_m as f32)
                .unwrap_or(0.0);
        }
        Ok(out)
    }

    /// The frames at `idx`, in that order.
    pub fn select(&self, idx: &[usize]) -> Frames {
        Frames {
            pressure: self.pressure.select(Axis(0), idx),
            markers_m: self.markers_m.select(Axis(0), idx),
            bed_angle_deg: self.bed_angle_deg.select(Axis(0), idx),
            posture: self.posture.select(Axis(0), idx),
            motion: self.motion.select(Axis(0), idx),
            subset: self.subset.select(Axis(0), idx),
            participant: self.participant.select(Axis(0), idx),
            frame_index: self.frame_index.select(Axis(0), idx),
            height_m: self.height_m.select(Axis(0), idx),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gather_filters_strides_and_keeps_order() {
        let p = crate::sim::SimParams::preset("tiny").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let ds = crate::sim::materialise(&p, &dir.path().join("tiny")).unwrap();
        let ids = [5u32, 2];
        let all = Frames::gather(&ds, &ids, FrameFilter::TEST).unwrap();
        let n5 = ds.participant(5).unwrap().n_frames();
        let n2 = ds.participant(2).unwrap().n_frames();
        assert_eq!(all.len(), n5 + n2);
        assert_eq!(all.participant[0], 5);
        assert_eq!(all.participant[n5], 2);
        assert_eq!(all.frame_index[n5 + 3], 3);
        let p5 = ds.participant(5).unwrap();
        assert_eq!(
            all.pressure.index_axis(Axis(0), 7),
            p5.pressure.index_axis(Axis(0), 7)
        );
        assert!(
            (all.height_m[0] as f64 - ds.manifest.participant(5).unwrap().height_m).abs() < 1e-6
        );
        let train = Frames::gather(&ds, &ids, FrameFilter::TRAIN).unwrap();
        assert!(train.subset.iter().all(|s| *s == 0));
        assert!(train.len() < all.len());
        let half = Frames::gather(
            &ds,
            &ids,
            FrameFilter {
                stride: 2,
                ..FrameFilter::TRAIN
            },
        )
        .unwrap();
        assert!(
            half.len() < train.len() && 2 * half.len() + 2 * 5 >= train.len(),
            "{} of {}",
            half.len(),
            train.len()
        );
        // The main set comes first in each file, so the kept main frames have even indices.
        assert!(half.frame_index.iter().all(|f| f % 2 == 0));
        let sel = all.select(&[3, 0]);
        assert_eq!(sel.frame_index.to_vec(), vec![3, 0]);
        assert!(Frames::gather(&ds, &[99], FrameFilter::TEST)
            .unwrap_err()
            .to_string()
            .contains("99"));
    }
}
