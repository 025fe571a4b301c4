//! Augmentations (docs/original-code.md §3.3–3.6). Where the paper and the released code differ,
//! `AugmentSpec` has an option; the paper's version is the default.
//!
//! Order, as the original (`synthetic_master`): scale → flip → shift on the padded C0/C1 (C2, the
//! bed geometry, is never transformed), then crop and 2× upsampling, then (direct model only)
//! per-pixel integer noise. Markers are in metres in the padded mat frame: x = col·d,
//! y = (padded_rows − 1 − row)·d.
//!
//! Scaling resamples with scipy's `zoom(·, m)` default, a cubic B-spline (`order=3`, mirror-
//! boundary prefilter, `mode='constant'` evaluation, align-corners coordinates), implemented
//! here in [`zoom_cubic`]; the result is clipped to [0, saturation] (both channels, as the code).

use crate::core::ParamError;
use crate::data::{MatGeometry, FLIP_PAIRS};
use crate::features::preprocess::crop_upsample;
use ndarray::{s, Array2, Array3, ArrayView2, Axis};
use rand::distributions::{Distribution, WeightedIndex};
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

/// The paper's rule for seated images versus the released code's never-firing guard (§3.3, §3.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SeatedRule {
    /// Paper: seated images are not shifted along the bed nor scaled.
    #[default]
    Paper,
    /// Released code: the guard tests padded pixel (0, 0) of the height channel, never fires.
    Code,
}

/// The scale-bin probabilities: the intended Φ((k+0.5)/3) − Φ((k−0.5)/3), or the code's typo −0.05.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ScaleBins {
    #[default]
    Intended,
    CodeTypo,
}

/// How scaling updates the marker labels (§3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ScaleLabels {
    /// Consistent with the resampled image: the per-axis zoom factors (n′ − 1)/(n − 1) that
    /// `zoom` really uses, and the crop/paste offsets; z · m.
    #[default]
    Exact,
    /// The released code's formulas: x′ = (x + d)·m − d·lc − d (off by (m − 1)·d),
    /// y′ = (y + d)·m + H·(1 − m)·d + d·uc − d, z′ = z·m.
    Code,
}

/// `[augment]` of a spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentSpec {
    /// Left–right flip with probability 0.5 and the label swap.
    pub flip: bool,
    /// Integer shifts in taxels, σ = `shift_sigma_taxels`, |shift| ≤ `shift_max_taxels`.
    pub shift: bool,
    pub shift_sigma_taxels: f64,
    pub shift_max_taxels: i32,
    /// Scaling m = 1 + `scale_step`·k, k ∈ {−`scale_max_steps`…}, σ = `scale_sigma_steps` steps.
    pub scale: bool,
    pub scale_step: f64,
    pub scale_max_steps: i32,
    pub scale_sigma_steps: f64,
    pub scale_bins: ScaleBins,
    /// Per-pixel integer noise, σ = `noise_sigma`, k ∈ {−`noise_max`, …, `noise_max` − 1}, then clipping.
    pub noise: bool,
    pub noise_sigma: f64,
    pub noise_max: i32,
    pub seated_rule: SeatedRule,
    pub scale_labels: ScaleLabels,
}

impl Default for AugmentSpec {
    fn default() -> Self {
        Self {
            flip: true,
            shift: true,
            shift_sigma_taxels: 2.0,
            shift_max_taxels: 5,
            scale: true,
            scale_step: 0.02,
            scale_max_steps: 10,
            scale_sigma_steps: 3.0,
            scale_bins: ScaleBins::Intended,
            noise: false,
            noise_sigma: 1.0,
            noise_max: 10,
            seated_rule: SeatedRule::Paper,
            scale_labels: ScaleLabels::Exact,
        }
    }
}

/// Upper bound on `augment.shift_max_taxels` (the paper's 5). The shift sampler holds one
/// weight per integer in ±max and is built per frame; 256 taxels is several mats wide.
pub const MAX_SHIFT_TAXELS: i32 = 256;
/// Upper bound on `augment.scale_max_steps` (the paper's 10): the scale sampler holds one weight
/// per step in ±max; `scale_step × scale_max_steps < 0.9` bounds the scale itself.
pub const MAX_SCALE_STEPS: i32 = 1000;
/// Upper bound on `augment.noise_max` (the paper's 10 sensor units): the noise sampler holds
/// 2·max weights and is built per frame; the paper's mat saturates at 100 units.
pub const MAX_NOISE: i32 = 1000;

impl AugmentSpec {
    /// No augmentation at all.
    pub fn none() -> Self {
        Self {
            flip: false,
            shift: false,
            scale: false,
            noise: false,
            ..Self::default()
        }
    }
    pub fn validate(&self) -> Result<(), ParamError> {
        for (key, v, max, name) in [
            (
                "shift_max_taxels",
                self.shift_max_taxels,
                MAX_SHIFT_TAXELS,
                "MAX_SHIFT_TAXELS",
            ),
            (
                "scale_max_steps",
                self.scale_max_steps,
                MAX_SCALE_STEPS,
                "MAX_SCALE_STEPS",
            ),
            ("noise_max", self.noise_max, MAX_NOISE, "MAX_NOISE"),
        ] {
            if v > max {
                return Err(ParamError::new(
                    key,
                    format!("{v} is more than allowed (at most {max}, `{name}`)"),
                ));
            }
        }
        if !(self.shift_sigma_taxels.is_finite() && self.shift_sigma_taxels > 0.0) {
            return Err(ParamError::new("shift_sigma_taxels", "must be positive"));
        }
        if self.shift_max_taxels < 0 {
            return Err(ParamError::new("shift_max_taxels", "must be ≥ 0"));
        }
        let max_change = self.scale_step * self.scale_max_steps as f64;
        if !(self.scale_step.is_finite() && self.scale_step > 0.0 && max_change < 0.9) {
            return Err(ParamError::new(
                "scale_step",
                "scale_step × scale_max_steps must be in (0, 0.9)",
            ));
        }
        if self.scale_max_steps < 0 {
            return Err(ParamError::new("scale_max_steps", "must be ≥ 0"));
        }
        if !(self.scale_sigma_steps.is_finite() && self.scale_sigma_steps > 0.0) {
            return Err(ParamError::new("scale_sigma_steps", "must be positive"));
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma > 0.0) {
            return Err(ParamError::new("noise_sigma", "must be positive"));
        }
        if self.noise_max < 1 {
            return Err(ParamError::new("noise_max", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// One augmented frame.
#[derive(Clone, Debug)]
pub struct Augmented {
    /// Upsampled (3, 2·rows, 2·cols) stack.
    pub stack: Array3<f32>,
    /// 10×3 markers, metres, with the labels updated and (if flipped) the L/R pairs swapped.
    pub markers_m: Array2<f32>,
    /// The scale multiplier m applied (1.0 if none): the ConvNet multiplies its link-length
    /// labels by it.
    pub scale: f64,
    /// Whether the frame was flipped: the ConvNet swaps its L/R link-length labels.
    pub flipped: bool,
    /// The integer shift applied, (columns right, rows down).
    pub shift: (i32, i32),
}

/// Probabilities of the integers `lo..=hi` under a unit-bin discretised normal:
/// P(k) ∝ Φ((k + 0.5)/σ) − Φ((k − `lower_half`)/σ) (`lower_half` = 0.5, or the code's 0.05).
pub fn binned_normal_weights(lo: i32, hi: i32, sigma: f64, lower_half: f64) -> Vec<(i32, f64)> {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    (lo..=hi)
        .map(|k| {
            let w = n.cdf((k as f64 + 0.5) / sigma) - n.cdf((k as f64 - lower_half) / sigma);
            (k, w.max(0.0))
        })
        .collect()
}

/// A sampler over the integers of `binned_normal_weights`.
pub struct IntSampler {
    values: Vec<i32>,
    index: Option<WeightedIndex<f64>>,
}
impl IntSampler {
    pub fn new(lo: i32, hi: i32, sigma: f64, lower_half: f64) -> Self {
        let w = binned_normal_weights(lo, hi, sigma, lower_half);
        let values: Vec<i32> = w.iter().map(|x| x.0).collect();
        let index = WeightedIndex::new(w.iter().map(|x| x.1)).ok();
        Self { values, index }
    }
    /// A draw; 0 if the weights are degenerate (empty range).
    pub fn sample(&self, rng: &mut impl rand::Rng) -> i32 {
        match &self.index {
            Some(ix) => self.values[ix.sample(rng)],
            None => 0,
        }
    }
}

/// Mirror every channel of a padded stack left–right (padded column c → W − 1 − c).
pub fn flip_channels(stack: &mut Array3<f32>, channels: &[usize]) {
    for &ch in channels {
        let mut v = stack.index_axis_mut(Axis(0), ch);
        v.invert_axis(Axis(1));
        let flipped = v.to_owned();
        v.invert_axis(Axis(1));
        v.assign(&flipped);
    }
}

/// Flip the labels: x′ = mirror − x (mirror = (padded_cols − 1)·d) and swap the L/R pairs.
pub fn flip_markers(markers_m: &mut Array2<f32>, mat: &MatGeometry) {
    let mirror = mat.flip_mirror_x_m();
    for j in 0..markers_m.nrows() {
        markers_m[[j, 0]] = (mirror - markers_m[[j, 0]] as f64) as f32;
    }
    for &(a, b) in FLIP_PAIRS.iter() {
        for k in 0..3 {
            markers_m.swap([a, k], [b, k]);
        }
    }
}

/// Move the given channels `dc` columns right and `dr` rows down. As the original, the vacated
/// border keeps its old values (normally the zero padding).
pub fn shift_channels(stack: &mut Array3<f32>, channels: &[usize], dc: i32, dr: i32) {
    let (_, h, w) = stack.dim();
    for &ch in channels {
        let old = stack.index_axis(Axis(0), ch).to_owned();
        let mut v = stack.index_axis_mut(Axis(0), ch);
        for r in 0..h as i32 {
            let sr = r - dr;
            if sr < 0 || sr >= h as i32 {
                continue;
            }
            for c in 0..w as i32 {
                let sc = c - dc;
                if sc < 0 || sc >= w as i32 {
                    continue;
                }
                v[[r as usize, c as usize]] = old[[sr as usize, sc as usize]];
            }
        }
    }
}

/// Shift labels: x += dc·d, y −= dr·d.
pub fn shift_markers(markers_m: &mut Array2<f32>, dc: i32, dr: i32, mat: &MatGeometry) {
    for j in 0..markers_m.nrows() {
        markers_m[[j, 0]] = (markers_m[[j, 0]] as f64 + dc as f64 * mat.pitch_m) as f32;
        markers_m[[j, 1]] = (markers_m[[j, 1]] as f64 - dr as f64 * mat.pitch_m) as f32;
    }
}

/// scipy's cubic B-spline prefilter along one line, mirror boundary (`spline_filter1d`).
fn spline_prefilter_1d(c: &mut [f64]) {
    let n = c.len();
    if n < 2 {
        return;
    }
    let z = 3f64.sqrt() - 2.0;
    let gain = (1.0 - z) * (1.0 - 1.0 / z);
    for v in c.iter_mut() {
        *v *= gain;
    }
    // Causal initialisation for the mirror-symmetric extension (exact sum).
    let z_n1 = z.powi(n as i32 - 1);
    let mut c0 = c[0] + z_n1 * c[n - 1];
    let mut zi = z;
    for i in 1..n - 1 {
        c0 += zi * (c[i] + z_n1 * c[n - 1 - i]);
        zi *= z;
    }
    c[0] = c0 / (1.0 - z_n1 * z_n1);
    for k in 1..n {
        c[k] += z * c[k - 1];
    }
    c[n - 1] = (z / (z * z - 1.0)) * (z * c[n - 2] + c[n - 1]);
    for k in (0..n - 1).rev() {
        c[k] = z * (c[k + 1] - c[k]);
    }
}

/// The 4 taps of the cubic B-spline at coordinate `x` on an axis of `n` samples, with scipy's
/// mirror extension of the coefficients; None when `x` lies outside [0, n − 1] (mode
/// 'constant': the output is cval = 0).
fn cubic_taps(x: f64, n: usize) -> Option<[(usize, f64); 4]> {
    let tol = 1e-9 * n as f64;
    if x < -tol || x > (n - 1) as f64 + tol {
        return None;
    }
    let f = x.floor();
    let t = x - f;
    let w = [
        (1.0 - t).powi(3) / 6.0,
        (3.0 * t * t * t - 6.0 * t * t + 4.0) / 6.0,
        (-3.0 * t * t * t + 3.0 * t * t + 3.0 * t + 1.0) / 6.0,
        t * t * t / 6.0,
    ];
    let start = f as i64 - 1;
    let mirror = |j: i64| -> usize {
        if n == 1 {
            return 0;
        }
        let p = 2 * (n as i64 - 1);
        let mut j = j.rem_euclid(p);
        if j > n as i64 - 1 {
            j = p - j;
        }
        j as usize
    };
    let mut out = [(0usize, 0.0f64); 4];
    for k in 0..4 {
        out[k] = (mirror(start + k as i64), w[k]);
    }
    Some(out)
}

/// scipy `ndimage.zoom(img, ·, order=3, mode='constant')` to an output of `out_rows × out_cols`
/// (align corners: output index i samples input coordinate i·(n − 1)/(n′ − 1)).
pub fn zoom_cubic(img: ArrayView2<f64>, out_rows: usize, out_cols: usize) -> Array2<f64> {
    let (h, w) = img.dim();
    let mut coef = img.to_owned();
    for mut row in coef.rows_mut() {
        let mut v = row.to_vec();
        spline_prefilter_1d(&mut v);
        row.assign(&ndarray::ArrayView1::from(&v));
    }
    for mut col in coef.columns_mut() {
        let mut v = col.to_vec();
        spline_prefilter_1d(&mut v);
        col.assign(&ndarray::ArrayView1::from(&v));
    }
    let factor = |n: usize, on: usize| {
        if on > 1 {
            (n as f64 - 1.0) / (on as f64 - 1.0)
        } else {
            0.0
        }
    };
    let (fr, fc) = (factor(h, out_rows), factor(w, out_cols));
    let tr: Vec<_> = (0..out_rows)
        .map(|i| cubic_taps(i as f64 * fr, h))
        .collect();
    let tc: Vec<_> = (0..out_cols)
        .map(|j| cubic_taps(j as f64 * fc, w))
        .collect();
    let mut out = Array2::zeros((out_rows, out_cols));
    for (i, r) in tr.iter().enumerate() {
        let Some(r) = r else { continue };
        for (j, c) in tc.iter().enumerate() {
            let Some(c) = c else { continue };
            let mut acc = 0.0;
            for &(ri, rw) in r {
                let mut line = 0.0;
                for &(ci, cw) in c {
                    line += cw * coef[[ri, ci]];
                }
                acc += rw * line;
            }
            out[[i, j]] = acc;
        }
    }
    out
}

/// What a scaling did to the grid, for the label update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaleGeometry {
    pub m: f64,
    /// Size of the zoomed grid.
    pub new_rows: usize,
    pub new_cols: usize,
    /// Offsets of the crop (or, negated, of the paste): ⌊Δ/2⌋ per axis.
    pub uc: i64,
    pub lc: i64,
}

/// Scale the given channels of the padded stack by `m` (§3.3): cubic zoom, clip to
/// [0, saturation], crop or zero-paste back to the padded size, centred with ⌊Δ/2⌋ offsets.
/// m = 1 leaves the stack unchanged (and unclipped), as the original.
pub fn scale_channels(
    stack: &mut Array3<f32>,
    channels: &[usize],
    m: f64,
    mat: &MatGeometry,
) -> ScaleGeometry {
    let (_, h, w) = stack.dim();
    let nr = ((h as f64) * m).round().max(1.0) as usize;
    let nc = ((w as f64) * m).round().max(1.0) as usize;
    let uc = (nr as i64 - h as i64).div_euclid(2);
    let lc = (nc as i64 - w as i64).div_euclid(2);
    let geom = ScaleGeometry {
        m,
        new_rows: nr,
        new_cols: nc,
        uc,
        lc,
    };
    if nr == h && nc == w {
        return geom;
    }
    let sat = mat.saturation as f64;
    for &ch in channels {
        let img = stack.index_axis(Axis(0), ch).mapv(|v| v as f64);
        let z = zoom_cubic(img.view(), nr, nc).mapv(|v| v.clamp(0.0, sat));
        let mut dst = stack.index_axis_mut(Axis(0), ch);
        dst.fill(0.0);
        // Output (r, c) takes zoomed (r + uc, c + lc) where that exists.
        for r in 0..h as i64 {
            let zr = r + uc;
            if zr < 0 || zr >= nr as i64 {
                continue;
            }
            for c in 0..w as i64 {
                let zc = c + lc;
                if zc < 0 || zc >= nc as i64 {
                    continue;
                }
                dst[[r as usize, c as usize]] = z[[zr as usize, zc as usize]] as f32;
            }
        }
    }
    geom
}

/// Update the labels after `scale_channels`.
pub fn scale_markers(
    markers_m: &mut Array2<f32>,
    g: &ScaleGeometry,
    rule: ScaleLabels,
    mat: &MatGeometry,
) {
    let d = mat.pitch_m;
    let (h, w) = (mat.padded_rows() as f64, mat.padded_cols() as f64);
    if g.new_rows == mat.padded_rows() && g.new_cols == mat.padded_cols() {
        return;
    }
    for j in 0..markers_m.nrows() {
        let (x, y, z) = (
            markers_m[[j, 0]] as f64,
            markers_m[[j, 1]] as f64,
            markers_m[[j, 2]] as f64,
        );
        let (nx, ny) = match rule {
            ScaleLabels::Code => (
                (x + d) * g.m - d * g.lc as f64 - d,
                (y + d) * g.m + h * (1.0 - g.m) * d + d * g.uc as f64 - d,
            ),
            ScaleLabels::Exact => {
                let zc = if g.new_cols > 1 {
                    (g.new_cols as f64 - 1.0) / (w - 1.0)
                } else {
                    1.0
                };
                let zr = if g.new_rows > 1 {
                    (g.new_rows as f64 - 1.0) / (h - 1.0)
                } else {
                    1.0
                };
                let col = x / d * zc - g.lc as f64;
                let row = ((h - 1.0) - y / d) * zr - g.uc as f64;
                (col * d, ((h - 1.0) - row) * d)
            }
        };
        markers_m[[j, 0]] = nx as f32;
        markers_m[[j, 1]] = ny as f32;
        markers_m[[j, 2]] = (z * g.m) as f32;
    }
}

/// Add per-pixel integer noise to C0 and C1 of an upsampled stack (§3.6), then clip C0 to
/// [0, saturation] and C1 to [0, 100·saturation] (the code's 100 and 10000).
pub fn add_noise(
    stack: &mut Array3<f32>,
    spec: &AugmentSpec,
    mat: &MatGeometry,
    rng: &mut impl rand::Rng,
) {
    let sampler = IntSampler::new(-spec.noise_max, spec.noise_max - 1, spec.noise_sigma, 0.5);
    let caps = [mat.saturation, 100.0 * mat.saturation];
    for (ch, cap) in caps.iter().enumerate() {
        let mut v = stack.index_axis_mut(Axis(0), ch);
        for x in v.iter_mut() {
            *x = (*x + sampler.sample(rng) as f32).clamp(0.0, *cap);
        }
    }
}

/// Add taxel-by-taxel integer noise to a cropped pressure map (the paper's noise for the
/// baselines, §IV-A/B: the released code adds none to them), then clip to [0, saturation].
pub fn add_taxel_noise(
    pressure: &mut ndarray::Array2<f64>,
    spec: &AugmentSpec,
    mat: &MatGeometry,
    rng: &mut impl rand::Rng,
) {
    let sampler = IntSampler::new(-spec.noise_max, spec.noise_max - 1, spec.noise_sigma, 0.5);
    for x in pressure.iter_mut() {
        *x = (*x + sampler.sample(rng) as f64).clamp(0.0, mat.saturation as f64);
    }
}

/// The padded stack and labels after scale → flip → shift (before the crop).
pub fn augment_padded(
    padded: &Array3<f32>,
    markers_m: ArrayView2<f32>,
    posture: u8,
    spec: &AugmentSpec,
    mat: &MatGeometry,
    rng: &mut impl rand::Rng,
) -> (Array3<f32>, Array2<f32>, f64, bool, (i32, i32)) {
    let mut st = padded.clone();
    let mut mk = markers_m.to_owned();
    let seated_guard = spec.seated_rule == SeatedRule::Paper && posture == 1;
    let mut m = 1.0;
    if spec.scale && !seated_guard {
        let lower = match spec.scale_bins {
            ScaleBins::Intended => 0.5,
            ScaleBins::CodeTypo => 0.05,
        };
        let k = IntSampler::new(
            -spec.scale_max_steps,
            spec.scale_max_steps,
            spec.scale_sigma_steps,
            lower,
        )
        .sample(rng);
        m = 1.0 + spec.scale_step * k as f64;
        if k != 0 {
            let g = scale_channels(&mut st, &[0, 1], m, mat);
            scale_markers(&mut mk, &g, spec.scale_labels, mat);
        }
    }
    let mut flipped = false;
    if spec.flip && rng.gen_range(0..2) == 1 {
        flip_channels(&mut st, &[0, 1]);
        flip_markers(&mut mk, mat);
        flipped = true;
    }
    let mut shift = (0, 0);
    if spec.shift {
        let smp = IntSampler::new(
            -spec.shift_max_taxels,
            spec.shift_max_taxels,
            spec.shift_sigma_taxels,
            0.5,
        );
        let dc = smp.sample(rng);
        let dr = smp.sample(rng);
        let dr = if seated_guard { 0 } else { dr };
        if dc != 0 || dr != 0 {
            shift_channels(&mut st, &[0, 1], dc, dr);
            shift_markers(&mut mk, dc, dr, mat);
        }
        shift = (dc, dr);
    }
    (st, mk, m, flipped, shift)
}

/// One random augmentation of one frame in the original's order (scale → flip → shift on the
/// padded C0/C1; crop; upsample; then per-pixel noise if `noise`: the caller decides, the
/// original adds it for the direct model only), obeying `spec` (`seated_rule`, `scale_bins`,
/// `scale_labels`, and the on/off switches `scale`, `flip`, `shift`; `spec.noise` is not read
/// here). `padded` is `preprocess::padded_stack`'s output. `bed_angle_deg` is accepted for
/// rules that depend on it; the paper's and the code's rules do not.
#[allow(clippy::too_many_arguments)]
pub fn augment_frame(
    padded: &Array3<f32>,
    markers_m: ArrayView2<f32>,
    _bed_angle_deg: f32,
    posture: u8,
    spec: &AugmentSpec,
    mat: &MatGeometry,
    rng: &mut impl rand::Rng,
    noise: bool,
) -> Augmented {
    let (st, mk, scale, flipped, shift) =
        augment_padded(padded, markers_m, posture, spec, mat, rng);
    let mut up = crop_upsample(&st, mat);
    if noise {
        add_noise(&mut up, spec, mat, rng);
    }
    Augmented {
        stack: up,
        markers_m: mk,
        scale,
        flipped,
        shift,
    }
}

/// The padded pressure only (C0), cropped and upsampled: for the baselines' HOG.
pub fn crop_upsample_c0(padded: &Array3<f32>, mat: &MatGeometry) -> Array2<f32> {
    let c0 = padded.slice(s![0..1, .., ..]).to_owned();
    crop_upsample(&c0, mat).index_axis(Axis(0), 0).to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::N_MARKERS;
    use crate::features::preprocess::padded_stack;
    use rand::SeedableRng;

    /// A pressure map with one Gaussian blob per marker (blobs of different sizes, so that a
    /// swap would be visible), and the markers at the blob centres.
    fn blobs(mat: &MatGeometry) -> (Array2<f32>, Array2<f32>) {
        let centres: [(f64, f64); N_MARKERS] = [
            (4.0, 13.0),
            (16.0, 13.0),
            (14.0, 5.0),
            (14.0, 21.0),
            (22.0, 3.0),
            (24.0, 23.0),
            (40.0, 8.0),
            (41.0, 18.0),
            (56.0, 9.0),
            (57.0, 17.0),
        ];
        let mut p = Array2::<f32>::zeros((mat.rows, mat.cols));
        let mut mk = Array2::<f32>::zeros((N_MARKERS, 3));
        for (j, &(r, c)) in centres.iter().enumerate() {
            let amp = 20.0 + 5.0 * j as f64;
            for rr in 0..mat.rows {
                for cc in 0..mat.cols {
                    let d2 = (rr as f64 - r).powi(2) + (cc as f64 - c).powi(2);
                    p[[rr, cc]] += (amp * (-d2 / 2.0).exp()) as f32;
                }
            }
            mk[[j, 0]] = mat.col_to_x(c) as f32;
            mk[[j, 1]] = mat.row_to_y(r) as f32;
            mk[[j, 2]] = 0.05;
        }
        (p, mk)
    }

    /// Weighted centroid (padded row, col) of channel 0 in a 7×7 window around the marker, and the
    /// peak value there (distinguishes the blobs).
    fn blob_at(st: &Array3<f32>, x: f32, y: f32, mat: &MatGeometry) -> (f64, f64, f32) {
        let h = mat.padded_rows() as f64;
        let c = x as f64 / mat.pitch_m;
        let r = h - 1.0 - y as f64 / mat.pitch_m;
        let (mut sw, mut sr, mut sc, mut peak) = (0.0, 0.0, 0.0, 0.0f32);
        for rr in (r.round() as i64 - 3)..=(r.round() as i64 + 3) {
            for cc in (c.round() as i64 - 3)..=(c.round() as i64 + 3) {
                if rr < 0 || cc < 0 || rr >= h as i64 || cc >= mat.padded_cols() as i64 {
                    continue;
                }
                let v = st[[0, rr as usize, cc as usize]] as f64;
                sw += v;
                sr += v * rr as f64;
                sc += v * cc as f64;
                peak = peak.max(v as f32);
            }
        }
        (sr / sw - r, sc / sw - c, peak)
    }

    fn check_markers_over_blobs(
        st: &Array3<f32>,
        mk: &Array2<f32>,
        mat: &MatGeometry,
        tol_taxels: f64,
        peaks: Option<&[f32]>,
    ) {
        for j in 0..N_MARKERS {
            let (dr, dc, peak) = blob_at(st, mk[[j, 0]], mk[[j, 1]], mat);
            assert!(
                dr.abs() < tol_taxels && dc.abs() < tol_taxels,
                "marker {j} is off its blob by ({dr:.3}, {dc:.3}) taxels"
            );
            if let Some(p) = peaks {
                assert!(
                    (peak - p[j]).abs() < 0.5,
                    "marker {j} sits on the wrong blob (peak {peak} vs {})",
                    p[j]
                );
            }
        }
    }

    fn peaks_of(st: &Array3<f32>, mk: &Array2<f32>, mat: &MatGeometry) -> Vec<f32> {
        (0..N_MARKERS)
            .map(|j| blob_at(st, mk[[j, 0]], mk[[j, 1]], mat).2)
            .collect()
    }

    #[test]
    fn markers_start_over_their_blobs() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 0.0, &mat);
        check_markers_over_blobs(&st, &mk, &mat, 0.15, None);
    }

    #[test]
    fn flip_keeps_each_marker_over_its_own_blob() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 0.0, &mat);
        let peaks = peaks_of(&st, &mk, &mat);
        let mut f = st.clone();
        let mut fm = mk.clone();
        flip_channels(&mut f, &[0, 1]);
        flip_markers(&mut fm, &mat);
        // After the swap, right-elbow label j=2 must sit on the blob that was the left elbow's.
        let mut swapped = peaks.clone();
        for &(a, b) in FLIP_PAIRS.iter() {
            swapped.swap(a, b);
        }
        check_markers_over_blobs(&f, &fm, &mat, 0.15, Some(&swapped));
        // And x is mirrored about 23·d on the paper's mat.
        assert!((fm[[0, 0]] as f64 - (1.3156 - mk[[0, 0]] as f64)).abs() < 1e-6);
        assert_eq!(fm[[2, 1]], mk[[3, 1]]);
    }

    #[test]
    fn flip_twice_is_the_identity() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 20.0, &mat);
        let mut f = st.clone();
        let mut fm = mk.clone();
        flip_channels(&mut f, &[0, 1]);
        flip_markers(&mut fm, &mat);
        assert_ne!(f, st);
        flip_channels(&mut f, &[0, 1]);
        flip_markers(&mut fm, &mat);
        assert_eq!(f, st);
        for (a, b) in fm.iter().zip(mk.iter()) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn shift_moves_image_and_labels_by_exactly_the_shift() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 0.0, &mat);
        for &(dc, dr) in &[(3, -2), (-5, 4), (0, 1), (2, 0)] {
            let mut s2 = st.clone();
            let mut m2 = mk.clone();
            shift_channels(&mut s2, &[0, 1], dc, dr);
            shift_markers(&mut m2, dc, dr, &mat);
            for j in 0..N_MARKERS {
                assert!(((m2[[j, 0]] - mk[[j, 0]]) as f64 - dc as f64 * mat.pitch_m).abs() < 1e-6);
                assert!(((m2[[j, 1]] - mk[[j, 1]]) as f64 + dr as f64 * mat.pitch_m).abs() < 1e-6);
                assert_eq!(m2[[j, 2]], mk[[j, 2]]);
            }
            // Pixel (r, c) of the original is at (r + dr, c + dc) now.
            assert_eq!(
                s2[[0, (26 + dr) as usize, (23 + dc) as usize]],
                st[[0, 26, 23]]
            );
            check_markers_over_blobs(&s2, &m2, &mat, 0.15, Some(&peaks_of(&st, &mk, &mat)));
        }
    }

    #[test]
    fn scaling_keeps_markers_over_their_blobs() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 0.0, &mat);
        for &m in &[0.8, 0.9, 1.1, 1.2] {
            let mut s2 = st.clone();
            let mut m2 = mk.clone();
            let g = scale_channels(&mut s2, &[0, 1], m, &mat);
            scale_markers(&mut m2, &g, ScaleLabels::Exact, &mat);
            check_markers_over_blobs(&s2, &m2, &mat, 0.2, None);
            // The code's x formula is off by (m − 1)·d plus what comes of using m for the real
            // zoom factor zc = (n′ − 1)/(n − 1): |m − zc|·x; y agrees up to the same effect.
            let mut m3 = mk.clone();
            scale_markers(&mut m3, &g, ScaleLabels::Code, &mat);
            let zc = (g.new_cols as f64 - 1.0) / (mat.padded_cols() as f64 - 1.0);
            for j in 0..N_MARKERS {
                let bound =
                    (m - 1.0).abs() * mat.pitch_m + (m - zc).abs() * mk[[j, 0]] as f64 + 1e-5;
                assert!(((m3[[j, 0]] - m2[[j, 0]]) as f64).abs() <= bound);
                assert!(((m3[[j, 1]] - m2[[j, 1]]) as f64).abs() < 0.5 * mat.pitch_m);
            }
            // Values stay in [0, saturation].
            assert!(s2.iter().all(|v| (0.0..=mat.saturation).contains(v)));
        }
        // A shrink moves blobs toward the centre: the head blob (top) moves down.
        let mut s2 = st.clone();
        let mut m2 = mk.clone();
        let g = scale_channels(&mut s2, &[0, 1], 0.8, &mat);
        scale_markers(&mut m2, &g, ScaleLabels::Exact, &mat);
        assert!(m2[[0, 1]] < mk[[0, 1]]);
    }

    #[test]
    fn zoom_cubic_interpolates_and_keeps_constants() {
        let img = Array2::from_shape_fn((9, 7), |(r, c)| ((r * 13 + c * 7) % 5) as f64);
        let same = zoom_cubic(img.view(), 9, 7);
        for (a, b) in same.iter().zip(img.iter()) {
            assert!((a - b).abs() < 1e-9);
        }
        let k = Array2::from_elem((9, 7), 3.0);
        let z = zoom_cubic(k.view(), 11, 8);
        assert!(z.iter().all(|v| (v - 3.0).abs() < 1e-9));
    }

    #[test]
    fn seated_rule_paper_blocks_scale_and_vertical_shift() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 40.0, &mat);
        let spec = AugmentSpec::default();
        let mut rng = crate::core::seed::rng(1, "test");
        let mut any_dc = false;
        for _ in 0..50 {
            let a = augment_frame(&st, mk.view(), 40.0, 1, &spec, &mat, &mut rng, false);
            assert_eq!(a.scale, 1.0);
            assert_eq!(a.shift.1, 0);
            any_dc |= a.shift.0 != 0;
        }
        assert!(any_dc);
        let code = AugmentSpec {
            seated_rule: SeatedRule::Code,
            ..AugmentSpec::default()
        };
        let mut scaled = 0;
        let mut vshift = 0;
        for _ in 0..50 {
            let a = augment_frame(&st, mk.view(), 40.0, 1, &code, &mat, &mut rng, false);
            scaled += (a.scale != 1.0) as usize;
            vshift += (a.shift.1 != 0) as usize;
            assert_eq!(a.stack.dim(), (3, 128, 54));
        }
        assert!(
            scaled > 10 && vshift > 10,
            "scaled {scaled}, vertical shifts {vshift}"
        );
    }

    #[test]
    fn augment_frame_is_deterministic_and_c2_untouched() {
        let mat = MatGeometry::paper();
        let (p, mk) = blobs(&mat);
        let st = padded_stack(p.view(), 30.0, &mat);
        let spec = AugmentSpec {
            noise: true,
            ..AugmentSpec::default()
        };
        let a = augment_frame(
            &st,
            mk.view(),
            30.0,
            0,
            &spec,
            &mat,
            &mut crate::core::seed::rng(5, "augment"),
            true,
        );
        let b = augment_frame(
            &st,
            mk.view(),
            30.0,
            0,
            &spec,
            &mat,
            &mut crate::core::seed::rng(5, "augment"),
            true,
        );
        assert_eq!(a.stack, b.stack);
        assert_eq!(a.markers_m, b.markers_m);
        let plain = crop_upsample(&st, &mat);
        assert_eq!(a.stack.index_axis(Axis(0), 2), plain.index_axis(Axis(0), 2));
        assert!(a
            .stack
            .index_axis(Axis(0), 0)
            .iter()
            .all(|v| (0.0..=100.0).contains(v)));
    }

    #[test]
    fn bin_weights_have_the_documented_shape() {
        let w = binned_normal_weights(-5, 5, 2.0, 0.5);
        let tot: f64 = w.iter().map(|x| x.1).sum();
        assert!((w[5].1 / tot - 0.197).abs() < 0.01);
        let typo = binned_normal_weights(-10, 10, 3.0, 0.05);
        let intended = binned_normal_weights(-10, 10, 3.0, 0.5);
        let mean = |w: &[(i32, f64)]| {
            let t: f64 = w.iter().map(|x| x.1).sum();
            w.iter().map(|x| x.0 as f64 * x.1).sum::<f64>() / t
        };
        assert!(mean(&typo) < -0.1);
        assert!(mean(&intended).abs() < 1e-9);
    }

    /// scipy's `zoom(order=3)` on random images: gated on scipy being importable.
    #[test]
    fn zoom_cubic_matches_scipy() {
        if !crate::core::reference::available("zoom_cubic_matches_scipy", &["numpy", "scipy"]) {
            return;
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let img =
            Array2::from_shape_fn((84, 47), |_| rand::Rng::gen_range(&mut rng, 0.0..100.0f64));
        let inp = dir.path().join("img.npy");
        ndarray_npy::write_npy(&inp, &img).expect("write npy");
        let script = "import sys, numpy as np\nfrom scipy.ndimage import zoom\nx=np.load(sys.argv[1])\nfor m in [0.8,0.86,1.1,1.2]:\n    np.save(sys.argv[2]+'/z%.2f.npy'%m, zoom(x, m, order=3, mode='constant'))\n";
        let _ = crate::core::reference::run(
            script,
            &[
                inp.to_str().expect("utf8"),
                dir.path().to_str().expect("utf8"),
            ],
        );
        let mut worst = 0.0f64;
        for m in [0.8, 0.86, 1.1, 1.2] {
            let want: Array2<f64> =
                ndarray_npy::read_npy(dir.path().join(format!("z{m:.2}.npy"))).expect("read npy");
            let got = zoom_cubic(img.view(), want.nrows(), want.ncols());
            assert_eq!(
                got.dim(),
                (
                    (84.0f64 * m).round() as usize,
                    (47.0f64 * m).round() as usize
                )
            );
            for (a, b) in got.iter().zip(want.iter()) {
                worst = worst.max((a - b).abs());
            }
        }
        eprintln!("zoom_cubic vs scipy: max |diff| = {worst:e}");
        assert!(worst < 1e-9, "max |diff| {worst}");
    }
}
