//! The network-input stack and its preprocessing (docs/original-code.md §2.4, §3.1–3.2).
//!
//! On the zero-padded grid ((rows + 2·pad) × (cols + 2·pad), 84×47 on the paper's mat):
//! - C0: raw pressure (sensor units, no normalisation);
//! - C1: Sobel gradient magnitude of C0, scipy's kernel (derivative [−1, 0, 1] along the axis,
//!   smoothing [1, 2, 1] across it) with a zero boundary (`mode='constant'`), computed once,
//!   before any augmentation;
//! - C2: bed height of the head rest in **cm**: h(r₀) = (1 − r₀/(H − 1)) · H · pitch_cm · sin β
//!   for unpadded rows r₀ = 0 … H − 1 (H = `head_rest_rows`, 25 on the paper's mat, giving the
//!   original's (1 − r₀/24) · 25 · 2.86 · sin β), written across every padded column; 0 elsewhere.
//!
//! Then the crop back to rows × cols and the 2× bilinear upsampling with aligned corners
//! (scipy `zoom(·, 2, order=1)`: output index i samples input coordinate i·(n − 1)/(2n − 1)).
//! Arithmetic is in f64 (the original works in float64) and stored as f32.

use crate::data::{Frames, MatGeometry};
use ndarray::{s, Array2, Array3, Array4, ArrayView2, Axis};

/// Pad a rows×cols map with `mat.pad` zeros on every side.
pub fn pad(pressure: ArrayView2<f32>, mat: &MatGeometry) -> Array2<f32> {
    let (r, c) = pressure.dim();
    let mut out = Array2::zeros((r + 2 * mat.pad, c + 2 * mat.pad));
    out.slice_mut(s![mat.pad..mat.pad + r, mat.pad..mat.pad + c])
        .assign(&pressure);
    out
}

/// scipy `ndimage.sobel` magnitude sqrt(sx² + sy²) with `mode='constant'` (cval 0).
pub fn sobel_magnitude(img: ArrayView2<f32>) -> Array2<f32> {
    let (h, w) = img.dim();
    let at = |r: isize, c: isize| -> f64 {
        if r < 0 || c < 0 || r >= h as isize || c >= w as isize {
            0.0
        } else {
            img[[r as usize, c as usize]] as f64
        }
    };
    let mut out = Array2::zeros((h, w));
    for r in 0..h as isize {
        for c in 0..w as isize {
            // Derivative along rows, smoothing along columns.
            let d_r = |cc: isize| at(r + 1, cc) - at(r - 1, cc);
            let sx = d_r(c - 1) + 2.0 * d_r(c) + d_r(c + 1);
            let d_c = |rr: isize| at(rr, c + 1) - at(rr, c - 1);
            let sy = d_c(r - 1) + 2.0 * d_c(r) + d_c(r + 1);
            out[[r as usize, c as usize]] = (sx * sx + sy * sy).sqrt() as f32;
        }
    }
    out
}

/// The bed-height channel (cm) on the padded grid, §2.4 generalised to `mat.head_rest_rows`.
pub fn height_channel(bed_angle_deg: f32, mat: &MatGeometry) -> Array2<f32> {
    let mut out = Array2::zeros((mat.padded_rows(), mat.padded_cols()));
    let hr = mat.head_rest_rows;
    if hr == 0 {
        return out;
    }
    let pitch_cm = mat.pitch_m * 100.0;
    let top_cm = hr as f64 * pitch_cm * (bed_angle_deg as f64).to_radians().sin();
    for r0 in 0..hr {
        let frac = if hr > 1 {
            1.0 - r0 as f64 / (hr - 1) as f64
        } else {
            1.0
        };
        out.row_mut(mat.pad + r0).fill((frac * top_cm) as f32);
    }
    out
}

/// The 3-channel stack on the padded grid, (3, rows+2·pad, cols+2·pad): C0 pressure, C1 Sobel
/// magnitude (computed once, before augmentation), C2 bed height in cm.
pub fn padded_stack(
    pressure: ArrayView2<f32>,
    bed_angle_deg: f32,
    mat: &MatGeometry,
) -> Array3<f32> {
    let p = pad(pressure, mat);
    let sob = sobel_magnitude(p.view());
    let h = height_channel(bed_angle_deg, mat);
    let mut out = Array3::zeros((3, p.nrows(), p.ncols()));
    out.index_axis_mut(Axis(0), 0).assign(&p);
    out.index_axis_mut(Axis(0), 1).assign(&sob);
    out.index_axis_mut(Axis(0), 2).assign(&h);
    out
}

/// scipy `zoom(img, 2, order=1)` of that era: align-corners bilinear to (2h, 2w), in f32.
pub fn upsample2x(img: ArrayView2<f32>) -> Array2<f32> {
    upsample2x_f64(img.mapv(|v| v as f64).view()).mapv(|v| v as f32)
}

/// `upsample2x` in f64 (what the baselines' HOG sees: the original works in float64), with
/// scipy's arithmetic to the last bit (`NI_ZoomShift`, order 1): zoom = (n − 1)/(n′ − 1),
/// coordinate i·zoom, weights w₀ = 1 − frac, w₁ = 1 − w₀, and the taps summed in C order as
/// ((v·w_row)·w_col). Bit-exactness matters: HOG's hard binning turns a last-bit difference at a
/// bin boundary (common on integer-valued, zero-rich pressure maps) into a different feature.
pub fn upsample2x_f64(img: ArrayView2<f64>) -> Array2<f64> {
    let (h, w) = img.dim();
    let (oh, ow) = (2 * h, 2 * w);
    let taps = |n: usize, on: usize| -> Vec<(usize, usize, f64, f64)> {
        let zoom = if on > 1 {
            (n as f64 - 1.0) / (on as f64 - 1.0)
        } else {
            1.0
        };
        (0..on)
            .map(|i| {
                if n == 1 {
                    return (0, 0, 1.0, 0.0);
                }
                let cc = (i as f64 * zoom).min((n - 1) as f64);
                let f = cc.floor();
                let w0 = 1.0 - (cc - f);
                let w1 = 1.0 - w0;
                let i0 = (f as usize).min(n - 1);
                (i0, (i0 + 1).min(n - 1), w0, w1)
            })
            .collect()
    };
    let tr = taps(h, oh);
    let tc = taps(w, ow);
    let mut out = Array2::zeros((oh, ow));
    for (i, &(r0, r1, wr0, wr1)) in tr.iter().enumerate() {
        for (j, &(c0, c1, wc0, wc1)) in tc.iter().enumerate() {
            let mut t = 0.0;
            t += img[[r0, c0]] * wr0 * wc0;
            t += img[[r0, c1]] * wr0 * wc1;
            t += img[[r1, c0]] * wr1 * wc0;
            t += img[[r1, c1]] * wr1 * wc1;
            out[[i, j]] = t;
        }
    }
    out
}

/// Crop a padded (C, rows+2·pad, cols+2·pad) stack back to rows×cols and upsample 2× (align
/// corners): (C, 2·rows, 2·cols).
pub fn crop_upsample(stack: &Array3<f32>, mat: &MatGeometry) -> Array3<f32> {
    let nc = stack.shape()[0];
    let mut out = Array3::zeros((nc, 2 * mat.rows, 2 * mat.cols));
    for ch in 0..nc {
        let crop = stack.slice(s![
            ch,
            mat.pad..mat.pad + mat.rows,
            mat.pad..mat.pad + mat.cols
        ]);
        out.index_axis_mut(Axis(0), ch).assign(&upsample2x(crop));
    }
    out
}

/// The upsampled pressure channel alone (what HOG sees), (2·rows, 2·cols).
pub fn upsampled_pressure(pressure: ArrayView2<f32>) -> Array2<f32> {
    upsample2x(pressure)
}

/// Test-time network input for every frame: (N, 3, 2·rows, 2·cols).
pub fn network_input(frames: &Frames, mat: &MatGeometry) -> Array4<f32> {
    let n = frames.len();
    let mut out = Array4::zeros((n, 3, 2 * mat.rows, 2 * mat.cols));
    for i in 0..n {
        let st = padded_stack(
            frames.pressure.index_axis(Axis(0), i),
            frames.bed_angle_deg[i],
            mat,
        );
        out.index_axis_mut(Axis(0), i)
            .assign(&crop_upsample(&st, mat));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn sobel_of_a_single_pixel_matches_the_kernel() {
        let mut img = Array2::<f32>::zeros((5, 5));
        img[[2, 2]] = 1.0;
        let m = sobel_magnitude(img.view());
        // Neighbour (1, 2): sx = -(2·1) (derivative along rows, weight 2 in the centre column), sy = 0.
        assert!((m[[1, 2]] - 2.0).abs() < 1e-6);
        // Corner neighbour (1, 1): sx = -1·1, sy = -1·1 → √2.
        assert!((m[[1, 1]] - 2f32.sqrt()).abs() < 1e-6);
        assert_eq!(m[[2, 2]], 0.0);
        assert_eq!(m[[0, 0]], 0.0);
    }

    #[test]
    fn height_channel_matches_the_original_formula() {
        let mat = MatGeometry::paper();
        let h = height_channel(30.0, &mat);
        let want0 = 25.0 * 2.86 * (30f64).to_radians().sin();
        assert!((h[[10, 0]] as f64 - want0).abs() < 1e-4);
        assert!((h[[10, 46]] as f64 - want0).abs() < 1e-4);
        let want12 = (1.0 - 12.0 / 24.0) * want0;
        assert!((h[[22, 20]] as f64 - want12).abs() < 1e-4);
        assert_eq!(h[[34, 5]], 0.0);
        assert_eq!(h[[9, 5]], 0.0);
        assert_eq!(h[[35, 5]], 0.0);
    }

    #[test]
    fn upsample_aligns_corners() {
        let img = Array2::from_shape_fn((3, 2), |(r, c)| (10 * r + c) as f32);
        let u = upsample2x(img.view());
        assert_eq!(u.dim(), (6, 4));
        assert_eq!(u[[0, 0]], 0.0);
        assert_eq!(u[[5, 3]], 21.0);
        // Row 1 samples input row 2/5, column 1 samples input column 1/3: 10·0.4 + 1/3.
        assert!((u[[1, 1]] - (4.0 + 1.0 / 3.0)).abs() < 1e-5);
    }

    #[test]
    fn stack_shape_and_crop() {
        let mat = MatGeometry::paper();
        let p = Array2::from_shape_fn((64, 27), |(r, c)| ((r * 7 + c * 3) % 11) as f32);
        let st = padded_stack(p.view(), 0.0, &mat);
        assert_eq!(st.dim(), (3, 84, 47));
        assert_eq!(st[[0, 10, 10]], p[[0, 0]]);
        let up = crop_upsample(&st, &mat);
        assert_eq!(up.dim(), (3, 128, 54));
        assert_eq!(up[[0, 0, 0]], p[[0, 0]]);
        assert_eq!(up[[0, 127, 53]], p[[63, 26]]);
    }
    /// Sobel magnitude and the 2× order-1 zoom against scipy (gated on scipy being importable).
    #[test]
    fn sobel_and_upsampling_match_scipy() {
        if !crate::core::reference::available(
            "sobel_and_upsampling_match_scipy",
            &["numpy", "scipy"],
        ) {
            return;
        }
        use rand::{Rng, SeedableRng};
        let dir = tempfile::tempdir().expect("tempdir");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let img = Array2::from_shape_fn((84, 47), |(r, c)| {
            if r < 10 || c < 10 || r >= 74 || c >= 37 {
                0.0
            } else {
                rng.gen_range(0.0..100.0f32)
            }
        });
        let crop = Array2::from_shape_fn((64, 27), |_| rng.gen_range(0.0..100.0f64));
        let (ip, cp) = (dir.path().join("img.npy"), dir.path().join("crop.npy"));
        ndarray_npy::write_npy(&ip, &img.mapv(|v| v as f64)).expect("npy");
        ndarray_npy::write_npy(&cp, &crop).expect("npy");
        let script = "import sys, numpy as np\nfrom scipy import ndimage\nx=np.load(sys.argv[1]); c=np.load(sys.argv[2])\nsx=ndimage.sobel(x, axis=0, mode='constant'); sy=ndimage.sobel(x, axis=1, mode='constant')\nnp.save(sys.argv[3]+'/sob.npy', np.sqrt(sx*sx+sy*sy))\nnp.save(sys.argv[3]+'/up.npy', ndimage.zoom(c, 2, order=1))\n";
        let _ = crate::core::reference::run(
            script,
            &[
                ip.to_str().expect("utf8"),
                cp.to_str().expect("utf8"),
                dir.path().to_str().expect("utf8"),
            ],
        );
        let sob: Array2<f64> = ndarray_npy::read_npy(dir.path().join("sob.npy")).expect("npy");
        let ours = sobel_magnitude(img.view());
        let ds = ours
            .iter()
            .zip(sob.iter())
            .map(|(a, b)| (*a as f64 - b).abs() / b.abs().max(1.0))
            .fold(0.0, f64::max);
        let up: Array2<f64> = ndarray_npy::read_npy(dir.path().join("up.npy")).expect("npy");
        let ours_up = upsample2x_f64(crop.view());
        assert_eq!(up.dim(), (128, 54));
        let du = ours_up
            .iter()
            .zip(up.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("sobel vs scipy: max rel diff {ds:e}; zoom(order=1) vs scipy: max |diff| {du:e}");
        assert!(ds < 1e-6, "sobel {ds}");
        assert!(
            du == 0.0,
            "upsample differs from scipy by {du} (must be bit-exact for HOG)"
        );
    }
}
