//! Histogram of oriented gradients, as `skimage.feature.hog` computes it (docs/original-code.md §6):
//! central-difference gradients (zero on the border rows/columns), unsigned orientation
//! (degrees mod 180), hard binning into `orientations` bins per cell of `cell × cell` pixels
//! (each cell's sum of magnitudes divided by the cell's pixel count, accumulated in f32 as
//! skimage's Cython `cell_hog` does), blocks of `block × block` cells normalised by L1
//! (`block / (Σ|block| + 1e-5)`). Feature order: block row, block column, cell row, cell column,
//! orientation (skimage's `ravel`). The paper's setting, 8 orientations, 4×4 cells and 1×1 blocks
//! on the 128×54 upsampled pressure, gives 32·13·8 = 3328 features. Units: the input's (sensor
//! units); the output is dimensionless.

use serde::{Deserialize, Serialize};

/// HOG parameters (skimage names); the defaults are the original's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HogParams {
    pub orientations: usize,
    /// Pixels per cell along each axis.
    pub cell: usize,
    /// Cells per block along each axis.
    pub block: usize,
}

impl Default for HogParams {
    fn default() -> Self {
        Self {
            orientations: 8,
            cell: 4,
            block: 1,
        }
    }
}

/// L1 normalisation constant of skimage's `_hog_normalize_block`.
pub const HOG_EPS: f64 = 1e-5;

/// Upper bound on `hog.orientations` (bins over the unsigned 0–180°; the paper's 8): 180 is one
/// bin per degree, finer than any gradient on a pressure image resolves, and keeps a typo such as
/// 10¹¹ from reaching an allocation.
pub const MAX_HOG_ORIENTATIONS: usize = 180;
/// Upper bound on `hog.cell` (pixels per cell side; the paper's 4). The paper's upsampled image is
/// 128×54 pixels: a cell of 256 pixels a side is twice its height, past any useful setting.
pub const MAX_HOG_CELL: usize = 256;
/// Upper bound on `hog.block` (cells per block side; the paper's 1). skimage's usual is 3.
pub const MAX_HOG_BLOCK: usize = 16;
/// Upper bound on the features of one block, `block² × orientations` (the paper's 8): every
/// block position repeats them, so this bounds the feature vector to this many per cell.
pub const MAX_HOG_BLOCK_FEATURES: usize = 4096;

impl HogParams {
    pub fn validate(&self) -> Result<(), crate::core::ParamError> {
        use crate::core::ParamError;
        let bounded = |key: &str, v: usize, max: usize, name: &str| {
            if v == 0 {
                Err(ParamError::new(key, "must be ≥ 1"))
            } else if v > max {
                Err(ParamError::new(
                    key,
                    format!("{v} is more than allowed (at most {max}, `{name}`)"),
                ))
            } else {
                Ok(())
            }
        };
        bounded(
            "hog.orientations",
            self.orientations,
            MAX_HOG_ORIENTATIONS,
            "MAX_HOG_ORIENTATIONS",
        )?;
        bounded("hog.cell", self.cell, MAX_HOG_CELL, "MAX_HOG_CELL")?;
        bounded("hog.block", self.block, MAX_HOG_BLOCK, "MAX_HOG_BLOCK")?;
        // Each factor is bounded: no overflow.
        let per_block = self.block * self.block * self.orientations;
        if per_block > MAX_HOG_BLOCK_FEATURES {
            return Err(ParamError::new(
                "hog.block",
                format!(
                    "block² × orientations = {}² × {} = {per_block} features per block is more \
                     than allowed (at most {MAX_HOG_BLOCK_FEATURES}, `MAX_HOG_BLOCK_FEATURES`)",
                    self.block, self.orientations
                ),
            ));
        }
        Ok(())
    }
    /// (cells along rows, cells along columns) of an `h × w` image.
    pub fn cells(&self, h: usize, w: usize) -> (usize, usize) {
        (h / self.cell, w / self.cell)
    }
    /// Length of the feature vector of an `h × w` image (0 if the image holds no whole block).
    pub fn n_features(&self, h: usize, w: usize) -> usize {
        let (cr, cc) = self.cells(h, w);
        if cr < self.block || cc < self.block {
            return 0;
        }
        (cr - self.block + 1) * (cc - self.block + 1) * self.block * self.block * self.orientations
    }
}

/// numpy's `%` (floor modulo) for a positive divisor, as `np.remainder` computes it.
fn np_mod(a: f64, b: f64) -> f64 {
    let m = a % b;
    if m != 0.0 && (m < 0.0) != (b < 0.0) {
        m + b
    } else {
        m
    }
}

/// HOG of a row-major `h × w` image given as a slice (values in f64, as the original).
pub fn hog_slice(img: &[f64], h: usize, w: usize, p: &HogParams) -> Vec<f64> {
    assert_eq!(
        img.len(),
        h * w,
        "hog: image of {} values is not {h}×{w}",
        img.len()
    );
    let nf = p.n_features(h, w);
    if nf == 0 {
        return Vec::new();
    }
    // Gradients, magnitude and orientation.
    let mut mag = vec![0.0f64; h * w];
    let mut ori = vec![0.0f64; h * w];
    for r in 0..h {
        for c in 0..w {
            let g_row = if r == 0 || r + 1 == h {
                0.0
            } else {
                img[(r + 1) * w + c] - img[(r - 1) * w + c]
            };
            let g_col = if c == 0 || c + 1 == w {
                0.0
            } else {
                img[r * w + c + 1] - img[r * w + c - 1]
            };
            mag[r * w + c] = g_col.hypot(g_row);
            ori[r * w + c] = np_mod(g_row.atan2(g_col).to_degrees(), 180.0);
        }
    }
    let (ncr, ncc) = p.cells(h, w);
    let no = p.orientations;
    let per = 180.0 / no as f64;
    // The bin of each pixel, by skimage's exact test: bin i holds per·i ≤ o < per·(i + 1)
    // (none if o reaches 180, which numpy's `% 180` can round to).
    let bin_of = |o: f64| -> Option<usize> {
        let mut b = ((o / per).floor().max(0.0) as usize).min(no - 1);
        while b > 0 && o < per * b as f64 {
            b -= 1;
        }
        while b < no && o >= per * (b + 1) as f64 {
            b += 1;
        }
        (b < no && o >= per * b as f64).then_some(b)
    };
    let bins: Vec<Option<usize>> = ori.iter().map(|&o| bin_of(o)).collect();
    let mut hist = vec![0.0f64; ncr * ncc * no];
    let cell = p.cell;
    // skimage's cell window: rows [centre − cell/2, centre + (cell+1)/2) with centre = cell/2 + k·cell.
    let (lo, hi) = (-((cell / 2) as i64), cell.div_ceil(2) as i64);
    let mut total = vec![0.0f32; no];
    for ci in 0..ncr {
        for cj in 0..ncc {
            let r0 = (cell / 2 + ci * cell) as i64;
            let c0 = (cell / 2 + cj * cell) as i64;
            total.iter_mut().for_each(|t| *t = 0.0);
            // Row-major over the cell, as skimage; each bin's sum keeps skimage's order of
            // additions, in f32 as its `cdef float total`.
            for dr in lo..hi {
                let rr = r0 + dr;
                if rr < 0 || rr >= h as i64 {
                    continue;
                }
                for dc in lo..hi {
                    let cc = c0 + dc;
                    if cc < 0 || cc >= w as i64 {
                        continue;
                    }
                    let k = rr as usize * w + cc as usize;
                    if let Some(b) = bins[k] {
                        total[b] = (total[b] as f64 + mag[k]) as f32;
                    }
                }
            }
            for b in 0..no {
                hist[(ci * ncc + cj) * no + b] = (total[b] / (cell * cell) as f32) as f64;
            }
        }
    }
    let bl = p.block;
    let (nbr, nbc) = (ncr - bl + 1, ncc - bl + 1);
    let mut out = Vec::with_capacity(nf);
    for br in 0..nbr {
        for bc in 0..nbc {
            let mut s = 0.0f64;
            for i in 0..bl {
                for j in 0..bl {
                    for o in 0..no {
                        s += hist[((br + i) * ncc + bc + j) * no + o].abs();
                    }
                }
            }
            let d = s + HOG_EPS;
            for i in 0..bl {
                for j in 0..bl {
                    for o in 0..no {
                        out.push(hist[((br + i) * ncc + bc + j) * no + o] / d);
                    }
                }
            }
        }
    }
    out
}

/// HOG of an image.
pub fn hog(img: ndarray::ArrayView2<f64>, p: &HogParams) -> Vec<f64> {
    let (h, w) = img.dim();
    match img.as_slice() {
        Some(s) => hog_slice(s, h, w, p),
        None => hog_slice(&img.iter().copied().collect::<Vec<_>>(), h, w, p),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};

    #[test]
    fn paper_setting_has_3328_features() {
        let p = HogParams::default();
        assert_eq!(p.n_features(128, 54), 3328);
        let img = Array2::<f64>::zeros((128, 54));
        let f = hog(img.view(), &p);
        assert_eq!(f.len(), 3328);
        assert!(f.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn a_vertical_edge_fills_the_zero_degree_bin() {
        // Columns 0..8 zero, 8.. at 10: the gradient along columns is positive, orientation 0°.
        let img = Array2::from_shape_fn((8, 16), |(_, c)| if c >= 8 { 10.0 } else { 0.0 });
        let p = HogParams {
            orientations: 8,
            cell: 4,
            block: 1,
        };
        let f = hog(img.view(), &p);
        assert_eq!(f.len(), 2 * 4 * 8);
        // Cell (0, 1) holds columns 4..8 (col 7 has g = 10) and cell (0, 2) columns 8..12 (col 8).
        for cell in [1usize, 2] {
            let v = &f[cell * 8..cell * 8 + 8];
            assert!(v[0] > 0.99 && v[1..].iter().all(|x| *x == 0.0), "{v:?}");
        }
        // Blocks sum to ~1 (L1) where there is any gradient.
        let s: f64 = f[8..16].iter().sum();
        assert!((s - 1.0).abs() < 1e-5);
        assert!(f[0..8].iter().all(|x| *x == 0.0));
    }

    #[test]
    fn blocks_of_two_cells_have_the_skimage_length() {
        let p = HogParams {
            orientations: 9,
            cell: 8,
            block: 2,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let img = Array2::from_shape_fn((40, 33), |_| rng.gen_range(0.0..1.0));
        // skimage: cells 5×4, blocks 4×3, each 2·2·9.
        assert_eq!(hog(img.view(), &p).len(), 4 * 3 * 2 * 2 * 9);
    }

    /// skimage parity on random images (≤ 1e-5): gated on scikit-image being importable.
    #[test]
    fn matches_skimage_hog() {
        if !crate::core::reference::available("matches_skimage_hog", &["numpy", "scipy", "skimage"])
        {
            return;
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 6;
        let mut imgs = ndarray::Array3::<f64>::zeros((n, 128, 54));
        for (i, mut im) in imgs.outer_iter_mut().enumerate() {
            // Mixed content: dense noise, sparse blobs, integers (ties in the gradient).
            for v in im.iter_mut() {
                *v = match i % 3 {
                    0 => rng.gen_range(0.0..100.0),
                    1 => {
                        if rng.gen_bool(0.3) {
                            rng.gen_range(0.0..100.0)
                        } else {
                            0.0
                        }
                    }
                    _ => rng.gen_range(0..5) as f64,
                };
            }
        }
        let inp = dir.path().join("imgs.npy");
        ndarray_npy::write_npy(&inp, &imgs).expect("write npy");
        let outp = dir.path().join("hog.npy");
        // And the whole baseline path on integer-valued, zero-rich 64×27 maps (like real
        // pressure): scipy zoom(·, 2, order=1), then HOG; ties at bin boundaries are common here.
        let raw = ndarray::Array3::from_shape_fn((n, 64, 27), |(i, r, c)| {
            let d2 = (r as f64 - 20.0 - 4.0 * i as f64).powi(2) + (c as f64 - 13.0).powi(2);
            (60.0 * (-d2 / 40.0).exp()).floor()
        });
        let rawp = dir.path().join("raw.npy");
        ndarray_npy::write_npy(&rawp, &raw).expect("write npy");
        let outr = dir.path().join("hog_raw.npy");
        let script = "import sys, numpy as np\nfrom skimage.feature import hog\nfrom scipy.ndimage import zoom\nx=np.load(sys.argv[1])\nf=lambda im: hog(im, orientations=8, pixels_per_cell=(4, 4), cells_per_block=(1, 1), block_norm='L1')\nnp.save(sys.argv[2], np.stack([f(im) for im in x]))\nnp.save(sys.argv[4], np.stack([f(zoom(im, 2, order=1)) for im in np.load(sys.argv[3])]))\n";
        let _ = crate::core::reference::run(
            script,
            &[
                inp.to_str().expect("utf8"),
                outp.to_str().expect("utf8"),
                rawp.to_str().expect("utf8"),
                outr.to_str().expect("utf8"),
            ],
        );
        let want: Array2<f64> = ndarray_npy::read_npy(&outp).expect("read npy");
        assert_eq!(want.dim(), (n, 3328));
        let p = HogParams::default();
        let mut worst = 0.0f64;
        for i in 0..n {
            let got = hog(imgs.index_axis(ndarray::Axis(0), i), &p);
            for (a, b) in got.iter().zip(want.row(i).iter()) {
                worst = worst.max((a - b).abs());
            }
        }
        let want_raw: Array2<f64> = ndarray_npy::read_npy(&outr).expect("read npy");
        let mut worst_raw = 0.0f64;
        for i in 0..n {
            let up =
                crate::features::preprocess::upsample2x_f64(raw.index_axis(ndarray::Axis(0), i));
            let got = hog(up.view(), &p);
            for (a, b) in got.iter().zip(want_raw.row(i).iter()) {
                worst_raw = worst_raw.max((a - b).abs());
            }
        }
        eprintln!("hog vs skimage: max |diff| = {worst:e} over {n} images × 3328 features; upsample+hog on integer maps: {worst_raw:e}");
        assert!(worst <= 1e-5, "max |diff| {worst}");
        assert!(worst_raw <= 1e-5, "upsample + hog: max |diff| {worst_raw}");
    }
}
