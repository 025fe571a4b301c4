//! The pressure sensor (docs/simulator.md "Sensor"): a cover sheet first spreads the load (a
//! Gaussian blur of the bed's pressure field, which keeps its integral); each taxel reports the mean pressure over its
//! area (the mean of its `subsamples`² sub-grid points), converted to sensor units
//! (`units_per_mmhg` per mmHg, 1 mmHg = 133.322 Pa, times the session's gain), then a crosstalk blur (a share of each
//! taxel's value leaks to each of its four neighbours; what leaks past the mat's edge is lost),
//! hysteresis (the third version: a taxel whose load fell reads a share of the drop too high,
//! fading), additive Gaussian noise, a dead band (the display floor: values below it read 0),
//! integer rounding and saturation at the mat's ceiling.

use super::bed::Bed;
use super::params::SensorParams;
use rand::Rng;
use rand_distr::StandardNormal;

/// Pascal per mmHg.
pub const PA_PER_MMHG: f64 = 133.322;

/// Which sensor effects to apply (the ideal sensor of the physics tests turns them all off).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    pub units_per_mmhg: f64,
    pub crosstalk: f64,
    pub noise_sd: f64,
    pub dead_band: f64,
    pub quantise: bool,
    /// Saturation (sensor units); `f32::INFINITY` for none.
    pub saturation: f32,
    /// Gain of this session at this frame (1 = calibrated).
    pub gain: f64,
    /// Standard deviation of the cover sheet's spread (m); 0 for none.
    pub cover_spread_m: f64,
}

impl SensorModel {
    pub fn new(p: &SensorParams, saturation: f32) -> Self {
        Self {
            units_per_mmhg: p.units_per_mmhg,
            crosstalk: p.crosstalk,
            noise_sd: p.noise_sd,
            dead_band: p.dead_band,
            quantise: p.quantise,
            saturation,
            gain: 1.0,
            cover_spread_m: p.cover_spread_m,
        }
    }
    /// No blur, noise, dead band, rounding or ceiling: the taxel-mean pressure itself.
    pub fn ideal(units_per_mmhg: f64) -> Self {
        Self {
            units_per_mmhg,
            crosstalk: 0.0,
            noise_sd: 0.0,
            dead_band: 0.0,
            quantise: false,
            saturation: f32::INFINITY,
            gain: 1.0,
            cover_spread_m: 0.0,
        }
    }
}

/// A session's hysteresis: each taxel remembers its recent peak (before noise), which fades by
/// `decay` per frame; while the load is below it the taxel reads `share` of the difference too
/// high (a first-order memory of the loading, as resistive sensors show on unloading).
#[derive(Clone, Debug, PartialEq)]
pub struct Hysteresis {
    pub share: f64,
    /// Factor per frame, exp(−frame period / time constant).
    pub decay: f64,
    /// Recent peak per taxel (sensor units), rows×cols.
    pub peak: Vec<f64>,
}

impl Hysteresis {
    /// The hysteresis of `p` at `rate_hz` frames per second, for `cells` taxels; `None` when off.
    pub fn new(p: &SensorParams, rate_hz: f64, cells: usize) -> Option<Hysteresis> {
        (p.hysteresis > 0.0).then(|| Hysteresis {
            share: p.hysteresis,
            decay: (-1.0 / (rate_hz * p.hysteresis_tau_s)).exp(),
            peak: vec![0.0; cells],
        })
    }
    /// Forget the loading (a new recording starts after the participant has moved off).
    pub fn reset(&mut self) {
        self.peak.iter_mut().for_each(|v| *v = 0.0);
    }
    /// The reading of taxel `i` whose load now gives `v`, and remember it.
    #[inline]
    fn apply(&mut self, i: usize, v: f64) -> f64 {
        let faded = self.decay * self.peak[i];
        self.peak[i] = faded.max(v);
        v + self.share * (faded - v).max(0.0)
    }
}

/// Read the mat from the bed's pressure field (Pa) into `out` (rows×cols, row-major).
/// `scratch` must have the same length as `out`.
pub fn read_mat(
    bed: &Bed,
    pressure_pa: &[f64],
    model: &SensorModel,
    rng: &mut impl Rng,
    out: &mut [f32],
    scratch: &mut [f64],
) {
    read_mat_with(bed, pressure_pa, model, None, rng, out, scratch)
}

/// [`read_mat`] with the session's hysteresis memory (updated), if any.
pub fn read_mat_with(
    bed: &Bed,
    pressure_pa: &[f64],
    model: &SensorModel,
    mut memory: Option<&mut Hysteresis>,
    rng: &mut impl Rng,
    out: &mut [f32],
    scratch: &mut [f64],
) {
    let (rows, cols, ns) = (bed.mat.rows, bed.mat.cols, bed.ns);
    let blurred;
    let pressure_pa = if model.cover_spread_m > 0.0 {
        blurred = cover_blur(bed, pressure_pa, model.cover_spread_m);
        &blurred[..]
    } else {
        pressure_pa
    };
    let to_units = model.units_per_mmhg / PA_PER_MMHG / (ns * ns) as f64 * model.gain;
    for r in 0..rows {
        for c in 0..cols {
            let mut sum = 0.0;
            for a in 0..ns {
                let base = bed.mat_sub_index(r, c, a, 0);
                for b in 0..ns {
                    sum += pressure_pa[base + b];
                }
            }
            scratch[r * cols + c] = sum * to_units;
        }
    }
    let x = model.crosstalk;
    for r in 0..rows {
        for c in 0..cols {
            let v = if x > 0.0 {
                let mut nb = 0.0;
                if r > 0 {
                    nb += scratch[(r - 1) * cols + c];
                }
                if r + 1 < rows {
                    nb += scratch[(r + 1) * cols + c];
                }
                if c > 0 {
                    nb += scratch[r * cols + c - 1];
                }
                if c + 1 < cols {
                    nb += scratch[r * cols + c + 1];
                }
                (1.0 - 4.0 * x) * scratch[r * cols + c] + x * nb
            } else {
                scratch[r * cols + c]
            };
            let mut v = v;
            if let Some(h) = memory.as_deref_mut() {
                v = h.apply(r * cols + c, v);
            }
            if model.noise_sd > 0.0 {
                let z: f64 = rng.sample(StandardNormal);
                v += model.noise_sd * z;
            }
            if v < model.dead_band || v < 0.0 {
                v = 0.0;
            }
            if model.quantise {
                v = v.round();
            }
            out[r * cols + c] = (v as f32).min(model.saturation);
        }
    }
}

/// The bed's pressure field spread by a cover sheet: a separable Gaussian of standard deviation
/// `sigma_m` over the sub-grid (kernel to 3σ, normalised; what would spread past the grid's
/// edge stays at the edge, so the field's integral is kept).
fn cover_blur(bed: &Bed, field: &[f64], sigma_m: f64) -> Vec<f64> {
    let (nr, nc) = (bed.grid_rows, bed.grid_cols);
    let step = bed.mat.pitch_m / bed.ns as f64;
    let sigma = sigma_m / step;
    let reach = (3.0 * sigma).ceil() as isize;
    let mut kernel: Vec<f64> = (-reach..=reach)
        .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let clampi = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let mut across = vec![0.0; nr * nc];
    for r in 0..nr {
        let row = &field[r * nc..(r + 1) * nc];
        if row.iter().all(|v| *v == 0.0) {
            continue;
        }
        for (c, &v) in row.iter().enumerate() {
            if v == 0.0 {
                continue;
            }
            for (k, w) in kernel.iter().enumerate() {
                let cc = clampi(c as isize + k as isize - reach, nc);
                across[r * nc + cc] += w * v;
            }
        }
    }
    let mut out = vec![0.0; nr * nc];
    for r in 0..nr {
        for c in 0..nc {
            let v = across[r * nc + c];
            if v == 0.0 {
                continue;
            }
            for (k, w) in kernel.iter().enumerate() {
                let rr = clampi(r as isize + k as isize - reach, nr);
                out[rr * nc + c] += w * v;
            }
        }
    }
    out
}

/// Total normal force (N) that an image in sensor units represents.
pub fn image_force_n(image: &[f32], pitch_m: f64, units_per_mmhg: f64) -> f64 {
    image.iter().map(|v| *v as f64).sum::<f64>() / units_per_mmhg * PA_PER_MMHG * pitch_m * pitch_m
}
