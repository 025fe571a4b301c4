//! The baselines' feature matrices (docs/original-code.md §6): HOG of the 2×-upsampled pressure
//! channel (C0 only), with the training images augmented **once each** (one random flip/shift per
//! image, replacing it rather than adding a copy; the original sets scale = False) and the test
//! images un-augmented. Targets are the 30 marker coordinates in **millimetres**, flipped/shifted
//! with the image.
//!
//! Each frame's augmentation draws from its own ChaCha8 stream (the spec's "augment" stream,
//! stream number = frame position), so the features do not depend on the thread count.

use crate::core::Progress;
use crate::data::{Frames, MatGeometry, N_MARKERS};
use crate::features::augment::{augment_padded, AugmentSpec};
use crate::features::hog::{hog_slice, HogParams};
use crate::features::preprocess::{padded_stack, upsample2x_f64};
use ndarray::{s, Array2, Axis};
use rayon::prelude::*;

/// A feature matrix and its targets.
#[derive(Clone, Debug)]
pub struct HogSet {
    /// N × n_features, f64 (the original's dtype).
    pub x: Array2<f64>,
    /// N × 30 marker coordinates in mm (joint-major: x, y, z of marker 0, then marker 1, …).
    pub y_mm: Array2<f64>,
}

/// The augmentation the baselines use: the spec's flip/shift/noise switches and options, never
/// scale (§6: `baseline_createHOGset` passes scale = False). Noise is taxel by taxel before the
/// upsampling, as the paper describes it (§IV-A/B); the released code adds none to the
/// baselines, which `augment.noise = false` reproduces.
pub fn baseline_augment(spec: &AugmentSpec) -> AugmentSpec {
    AugmentSpec {
        scale: false,
        ..spec.clone()
    }
}

/// HOG of frame `i` of `frames`, augmented with `aug` (None: as recorded), and its targets (mm).
fn one(
    frames: &Frames,
    i: usize,
    mat: &MatGeometry,
    hog: &HogParams,
    aug: Option<(&AugmentSpec, u64)>,
) -> (Vec<f64>, Vec<f64>) {
    let pressure = frames.pressure.index_axis(Axis(0), i);
    let markers = frames.markers_m.index_axis(Axis(0), i);
    let (c0, mk) = match aug {
        Some((spec, seed)) => {
            let padded = padded_stack(pressure, frames.bed_angle_deg[i], mat);
            let mut rng = crate::core::seed::rng(seed, "augment");
            rng.set_stream(i as u64);
            let (st, mk, ..) =
                augment_padded(&padded, markers, frames.posture[i], spec, mat, &mut rng);
            let crop = st
                .slice(s![
                    0,
                    mat.pad..mat.pad + mat.rows,
                    mat.pad..mat.pad + mat.cols
                ])
                .mapv(|v| v as f64);
            let mut crop = crop;
            if spec.noise {
                crate::features::augment::add_taxel_noise(&mut crop, spec, mat, &mut rng);
            }
            (crop, mk)
        }
        None => (pressure.mapv(|v| v as f64), markers.to_owned()),
    };
    let up = upsample2x_f64(c0.view());
    let (h, w) = up.dim();
    let feats = match up.as_slice() {
        Some(sl) => hog_slice(sl, h, w, hog),
        None => hog_slice(&up.iter().copied().collect::<Vec<_>>(), h, w, hog),
    };
    let y = mk.iter().map(|v| *v as f64 * 1000.0).collect();
    (feats, y)
}

/// HOG features of every frame. `aug`: the augmentation spec and the spec's seed for training
/// sets; None for test sets. Runs on the current rayon pool; results are in frame order.
pub fn hog_set(
    frames: &Frames,
    mat: &MatGeometry,
    hog: &HogParams,
    aug: Option<(&AugmentSpec, u64)>,
    progress: &dyn Progress,
) -> HogSet {
    let n = frames.len();
    let nf = hog.n_features(2 * mat.rows, 2 * mat.cols);
    progress.phase(
        if aug.is_some() {
            "hog (train)"
        } else {
            "hog (test)"
        },
        n as u64,
    );
    let rows: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let r = one(frames, i, mat, hog, aug);
            progress.inc(1);
            r
        })
        .collect();
    let mut x = Array2::zeros((n, nf));
    let mut y_mm = Array2::zeros((n, N_MARKERS * 3));
    for (i, (f, y)) in rows.into_iter().enumerate() {
        x.row_mut(i).assign(&ndarray::ArrayView1::from(&f));
        y_mm.row_mut(i).assign(&ndarray::ArrayView1::from(&y));
    }
    HogSet { x, y_mm }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::NoProgress;
    use ndarray::{Array1, Array3};

    fn frames(n: usize, mat: &MatGeometry) -> Frames {
        let mut f = Frames {
            pressure: Array3::from_shape_fn((n, mat.rows, mat.cols), |(i, r, c)| {
                ((i * 7 + r * 3 + c * 5) % 13) as f32
            }),
            markers_m: Array3::from_shape_fn((n, N_MARKERS, 3), |(i, j, k)| {
                0.3 + 0.01 * (i + j + k) as f32
            }),
            bed_angle_deg: Array1::zeros(n),
            posture: Array1::zeros(n),
            ..Frames::default()
        };
        f.motion = Array1::zeros(n);
        f.subset = Array1::zeros(n);
        f
    }

    #[test]
    fn test_set_is_plain_hog_and_training_set_is_deterministic() {
        let mat = MatGeometry::paper();
        let fr = frames(5, &mat);
        let hp = HogParams::default();
        let t = hog_set(&fr, &mat, &hp, None, &NoProgress);
        assert_eq!(t.x.dim(), (5, 3328));
        assert_eq!(t.y_mm.dim(), (5, 30));
        assert!((t.y_mm[[1, 4]] - 1000.0 * (0.3 + 0.01 * 3.0f32) as f64).abs() < 1e-9);
        let spec = baseline_augment(&AugmentSpec::default());
        let a = hog_set(&fr, &mat, &hp, Some((&spec, 3)), &NoProgress);
        let b = hog_set(&fr, &mat, &hp, Some((&spec, 3)), &NoProgress);
        assert_eq!(a.x, b.x);
        assert_eq!(a.y_mm, b.y_mm);
        // With augmentation switched off the training set equals the test set.
        let none = AugmentSpec::none();
        let c = hog_set(&fr, &mat, &hp, Some((&none, 3)), &NoProgress);
        assert_eq!(c.x, t.x);
        assert_eq!(c.y_mm, t.y_mm);
        // And with it on, some frames changed.
        assert_ne!(a.y_mm, t.y_mm);
        // Noise (the paper's, for the baselines too) changes the features, not the labels, and
        // draws the same values every time.
        let noisy = AugmentSpec {
            noise: true,
            ..AugmentSpec::none()
        };
        let n1 = hog_set(&fr, &mat, &hp, Some((&noisy, 3)), &NoProgress);
        let n2 = hog_set(&fr, &mat, &hp, Some((&noisy, 3)), &NoProgress);
        assert_eq!(n1.x, n2.x);
        assert_ne!(n1.x, t.x);
        assert_eq!(n1.y_mm, t.y_mm);
    }

    #[test]
    fn taxel_noise_is_integer_and_clipped_to_the_mat() {
        let mat = MatGeometry::paper();
        let spec = AugmentSpec {
            noise: true,
            noise_sigma: 5.0,
            noise_max: 20,
            ..AugmentSpec::none()
        };
        let mut p =
            ndarray::Array2::from_shape_fn((64, 27), |(r, _)| if r < 32 { 0.0 } else { 99.0 });
        let before = p.clone();
        let mut rng = crate::core::seed::rng(1, "augment");
        crate::features::augment::add_taxel_noise(&mut p, &spec, &mat, &mut rng);
        let sat = mat.saturation as f64;
        assert!(p
            .iter()
            .all(|&v| (0.0..=sat).contains(&v) && v.fract() == 0.0));
        assert!(p.iter().zip(before.iter()).any(|(a, b)| a != b));
        assert!(p.iter().any(|&v| v == sat) && p.iter().any(|&v| v == 0.0));
    }
}
