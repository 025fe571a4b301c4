//! The pressure sensor (docs/simulator.md "Sensor"): each taxel reports the mean pressure over its
//! area (the mean of its `subsamples`² sub-grid points), converted to sensor units
//! (`units_per_mmhg` per mmHg, 1 mmHg = 133.322 Pa), then a crosstalk blur (a share of each
//! taxel's value leaks to each of its four neighbours; what leaks past the mat's edge is lost),
//! additive Gaussian noise, a dead band (values below it read 0), integer rounding and
//! saturation at the mat's ceiling.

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
        }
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
    let (rows, cols, ns) = (bed.mat.rows, bed.mat.cols, bed.ns);
    let to_units = model.units_per_mmhg / PA_PER_MMHG / (ns * ns) as f64;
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

/// Total normal force (N) that an image in sensor units represents.
pub fn image_force_n(image: &[f32], pitch_m: f64, units_per_mmhg: f64) -> f64 {
    image.iter().map(|v| *v as f64).sum::<f64>() / units_per_mmhg * PA_PER_MMHG * pitch_m * pitch_m
}
