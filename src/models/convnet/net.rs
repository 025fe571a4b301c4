//! The ConvNet trunk of docs/original-code.md §4.1 ("#7"), written functionally on burn 0.22
//! tensor ops with the parameters held as plain tensors, so that initialisation, dropout masks
//! and the optimiser are seeded from `crate::core::seed` streams (deterministic under parallel
//! units) and the weights save as a plain `.npz` of named arrays.
//!
//! Layers: Conv c→64 7×7/2 pad 3, ReLU, Dropout → MaxPool 3×3/2 → Conv 64→64 3×3, ReLU, Dropout →
//! Conv 64→128 3×3, ReLU, Dropout → Conv 128→128 3×3, ReLU, Dropout → flatten (22,400) → Linear.
//! Dropout is inverted dropout on every element with counter-based masks ([`Dropout`]): a pure
//! function of the step's key, the layer and the element, so the CPU trunk ([`super::trunk`],
//! what flex runs) and these burn ops (what the GPU backends run) draw the same masks.
//! Initialisation: U(−1/√fan_in, 1/√fan_in) for weights and biases (PyTorch 0.3 defaults).
//! Units: the input in sensor units / cm (§3.1), the outputs in metres.

pub use super::kernels::Dropout;
use burn_tensor::activation::relu;
use burn_tensor::module::{conv2d, linear, max_pool2d};
use burn_tensor::ops::{ConvOptions, MaxPoolOptions};
use burn_tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Names and shapes of the parameters, in a fixed order.
pub fn param_shapes(in_ch: usize, out: usize, flat: usize) -> Vec<(&'static str, Vec<usize>)> {
    vec![
        ("conv1.weight", vec![64, in_ch, 7, 7]),
        ("conv1.bias", vec![64]),
        ("conv2.weight", vec![64, 64, 3, 3]),
        ("conv2.bias", vec![64]),
        ("conv3.weight", vec![128, 64, 3, 3]),
        ("conv3.bias", vec![128]),
        ("conv4.weight", vec![128, 128, 3, 3]),
        ("conv4.bias", vec![128]),
        ("fc.weight", vec![flat, out]),
        ("fc.bias", vec![out]),
    ]
}

/// Flattened feature size for an input of h×w (22,400 for 128×54).
pub fn flat_features(h: usize, w: usize) -> usize {
    let c1 = |n: usize| (n + 6 - 7) / 2 + 1;
    let p = |n: usize| (n - 3) / 2 + 1;
    let (h, w) = (p(c1(h)) - 6, p(c1(w)) - 6);
    128 * h * w
}

/// The network's parameters as host arrays (f32, row-major) plus their shapes.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    pub in_ch: usize,
    pub out: usize,
    pub flat: usize,
    /// In `param_shapes` order.
    pub tensors: Vec<Vec<f32>>,
}

impl Weights {
    /// PyTorch-0.3 default init from `rng`.
    pub fn init(in_ch: usize, out: usize, h: usize, w: usize, rng: &mut ChaCha8Rng) -> Self {
        let flat = flat_features(h, w);
        let shapes = param_shapes(in_ch, out, flat);
        let mut tensors = Vec::new();
        let mut fan_in = 0usize;
        for (name, sh) in &shapes {
            if name.ends_with("weight") {
                fan_in = if sh.len() == 4 {
                    sh[1] * sh[2] * sh[3]
                } else {
                    sh[0]
                };
            }
            let k = 1.0 / (fan_in as f64).sqrt();
            let n: usize = sh.iter().product();
            tensors.push((0..n).map(|_| rng.gen_range(-k..k) as f32).collect());
        }
        Self {
            in_ch,
            out,
            flat,
            tensors,
        }
    }
    pub fn n_params(&self) -> usize {
        self.tensors.iter().map(|t| t.len()).sum()
    }
    pub fn shapes(&self) -> Vec<(&'static str, Vec<usize>)> {
        param_shapes(self.in_ch, self.out, self.flat)
    }
    /// Upload as tensors on `dev` (leaves requiring grad when `dev` is autodiff and `grad`).
    pub fn to_params(&self, dev: &Device, grad: bool) -> Params {
        let sh = self.shapes();
        let t4 = |i: usize| {
            let s = &sh[i].1;
            let t = Tensor::<4>::from_data(
                TensorData::new(self.tensors[i].clone(), [s[0], s[1], s[2], s[3]]),
                dev,
            );
            if grad {
                t.require_grad()
            } else {
                t
            }
        };
        let t1 = |i: usize| {
            let t =
                Tensor::<1>::from_data(TensorData::new(self.tensors[i].clone(), [sh[i].1[0]]), dev);
            if grad {
                t.require_grad()
            } else {
                t
            }
        };
        let fcw = Tensor::<2>::from_data(
            TensorData::new(self.tensors[8].clone(), [self.flat, self.out]),
            dev,
        );
        let fcw = if grad { fcw.require_grad() } else { fcw };
        Params {
            convs: [
                (t4(0), t1(1)),
                (t4(2), t1(3)),
                (t4(4), t1(5)),
                (t4(6), t1(7)),
            ],
            fc: (fcw, t1(9)),
        }
    }
    /// Write as `.npz` of named arrays (readable by numpy), atomically.
    pub fn save_npz(&self, path: &Path) -> Result<(), String> {
        let arrays: Vec<(String, Vec<usize>, &[f32])> = self
            .shapes()
            .into_iter()
            .zip(&self.tensors)
            .map(|((n, s), t)| (n.to_string(), s, t.as_slice()))
            .collect();
        save_arrays_npz(path, &arrays)
    }
    /// Read what `save_npz` wrote, checking names and shapes against (in_ch, out, flat).
    pub fn load_npz(path: &Path, in_ch: usize, out: usize, flat: usize) -> Result<Self, String> {
        let expected: Vec<(String, Vec<usize>)> = param_shapes(in_ch, out, flat)
            .into_iter()
            .map(|(n, s)| (n.to_string(), s))
            .collect();
        let tensors = load_arrays_npz(path, &expected)?;
        Ok(Self {
            in_ch,
            out,
            flat,
            tensors,
        })
    }
}

/// Write named f32 arrays as an uncompressed `.npz`, atomically.
pub fn save_arrays_npz(path: &Path, arrays: &[(String, Vec<usize>, &[f32])]) -> Result<(), String> {
    use ndarray_npy::NpzWriter;
    let mut buf = std::io::Cursor::new(Vec::<u8>::new());
    {
        let mut w = NpzWriter::new(&mut buf);
        for (name, shape, data) in arrays {
            let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(shape), data.to_vec())
                .map_err(|e| format!("{name}: {e}"))?;
            w.add_array(name.as_str(), &a)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        w.finish().map_err(|e| format!("{}: {e}", path.display()))?;
    }
    crate::core::write_atomic(path, buf.get_ref()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Read the named f32 arrays of an `.npz`, each of exactly its expected shape (name, shape), in
/// that order: the data of each, in C order. The bounded reader of `data::npz`
/// ([`crate::data::npz::read_f32_arrays`]): a file that is not a regular file, a shape other than
/// the expected one or another dtype than float32 little-endian (both refused from the array's
/// header, before anything its size is allocated), a member that inflates to other than its
/// declared size, and a value that is not finite are refused. The error names the file and the
/// array.
pub fn load_arrays_npz(
    path: &Path,
    expected: &[(String, Vec<usize>)],
) -> Result<Vec<Vec<f32>>, String> {
    crate::data::npz::read_f32_arrays(path, expected).map_err(|e| e.to_string())
}

/// The parameters as tensors on one device.
#[derive(Clone)]
pub struct Params {
    /// (weight, bias) of conv1…conv4.
    pub convs: [(Tensor<4>, Tensor<1>); 4],
    /// (weight [flat, out], bias [out]).
    pub fc: (Tensor<2>, Tensor<1>),
}

impl Params {
    /// All parameters in `param_shapes` order, flattened to rank 1 views for the optimiser.
    pub fn list(&self) -> Vec<ParamRef> {
        let mut v = Vec::new();
        for (w, b) in &self.convs {
            v.push(ParamRef::R4(w.clone()));
            v.push(ParamRef::R1(b.clone()));
        }
        v.push(ParamRef::R2(self.fc.0.clone()));
        v.push(ParamRef::R1(self.fc.1.clone()));
        v
    }
    /// Rebuild from `list()` order.
    pub fn from_list(list: Vec<ParamRef>) -> Option<Self> {
        let mut it = list.into_iter();
        let r4 = |it: &mut std::vec::IntoIter<ParamRef>| match it.next() {
            Some(ParamRef::R4(t)) => Some(t),
            _ => None,
        };
        let r1 = |it: &mut std::vec::IntoIter<ParamRef>| match it.next() {
            Some(ParamRef::R1(t)) => Some(t),
            _ => None,
        };
        let c1 = (r4(&mut it)?, r1(&mut it)?);
        let c2 = (r4(&mut it)?, r1(&mut it)?);
        let c3 = (r4(&mut it)?, r1(&mut it)?);
        let c4 = (r4(&mut it)?, r1(&mut it)?);
        let w = match it.next() {
            Some(ParamRef::R2(t)) => t,
            _ => return None,
        };
        let b = r1(&mut it)?;
        Some(Self {
            convs: [c1, c2, c3, c4],
            fc: (w, b),
        })
    }
    /// Download to host arrays.
    pub fn to_weights(&self, in_ch: usize, out: usize, flat: usize) -> Weights {
        let tensors = self.list().iter().map(|p| p.to_vec()).collect();
        Weights {
            in_ch,
            out,
            flat,
            tensors,
        }
    }
}

/// One parameter tensor of any rank used by the net.
#[derive(Clone)]
pub enum ParamRef {
    R1(Tensor<1>),
    R2(Tensor<2>),
    R4(Tensor<4>),
}
impl ParamRef {
    pub fn to_vec(&self) -> Vec<f32> {
        let d = match self {
            ParamRef::R1(t) => t.to_data(),
            ParamRef::R2(t) => t.to_data(),
            ParamRef::R4(t) => t.to_data(),
        };
        d.try_into_vec_as::<f32>().unwrap_or_default()
    }
    pub fn num_elements(&self) -> usize {
        match self {
            ParamRef::R1(t) => t.shape().num_elements(),
            ParamRef::R2(t) => t.shape().num_elements(),
            ParamRef::R4(t) => t.shape().num_elements(),
        }
    }
}

/// The inverted-dropout mask of a `[B, C, H, W]` activation after conv `layer` (1 … 4), as a
/// tensor: element `i` (row-major over the batch) is [`Dropout::factor`]`(layer, i)`, the same
/// mask the CPU trunk ([`super::trunk`]) applies.
pub fn mask(shape: [usize; 4], drop: &Dropout, layer: u64, dev: &Device) -> Tensor<4> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n as u64).map(|i| drop.factor(layer, i)).collect();
    Tensor::from_data(TensorData::new(v, shape), dev)
}

fn conv_opts(stride: usize, pad: usize) -> ConvOptions<2> {
    ConvOptions::new([stride, stride], [pad, pad], [1, 1], 1)
}

/// The deterministic prefix, before the first dropout: conv1 + ReLU. [B, C, H, W] → [B, 64, H/2, W/2].
pub fn prefix(p: &Params, x: Tensor<4>) -> Tensor<4> {
    relu(conv2d(
        x,
        p.convs[0].0.clone(),
        Some(p.convs[0].1.clone()),
        conv_opts(2, 3),
    ))
}

/// The trunk after the prefix, in burn ops, up to the flattened features [B, flat]; `drop`
/// masks the output of every conv (none: no dropout).
pub fn suffix_features(p: &Params, h1: Tensor<4>, drop: Option<&Dropout>) -> Tensor<2> {
    let dev = h1.device();
    let drop = drop.filter(|d| !d.is_none());
    let apply = |x: Tensor<4>, layer: u64| -> Tensor<4> {
        match drop {
            Some(d) => {
                let m = mask(x.dims(), d, layer, &dev);
                x * m
            }
            None => x,
        }
    };
    let x = apply(h1, 1);
    let x = max_pool2d(x, MaxPoolOptions::new([3, 3]).with_stride([2, 2]));
    let mut x = x;
    for l in 1..4 {
        let conv = relu(conv2d(
            x,
            p.convs[l].0.clone(),
            Some(p.convs[l].1.clone()),
            conv_opts(1, 0),
        ));
        x = apply(conv, l as u64 + 1);
    }
    x.flatten(1, 3)
}

/// The whole trunk in burn ops: input [B, C, H, W] → features [B, flat].
pub fn trunk(p: &Params, x: Tensor<4>, drop: Option<&Dropout>) -> Tensor<2> {
    suffix_features(p, prefix(p, x), drop)
}

/// The linear layer on the features.
pub fn fc(p: &Params, features: Tensor<2>) -> Tensor<2> {
    linear(features, p.fc.0.clone(), Some(p.fc.1.clone()))
}

/// The rest of the net after the prefix, in burn ops.
pub fn suffix(p: &Params, h1: Tensor<4>, drop: Option<&Dropout>) -> Tensor<2> {
    fc(p, suffix_features(p, h1, drop))
}

/// The whole net in burn ops.
pub fn forward(p: &Params, x: Tensor<4>, drop: Option<&Dropout>) -> Tensor<2> {
    suffix(p, prefix(p, x), drop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn parameter_counts_match_the_original() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(flat_features(128, 54), 22_400);
        let d = Weights::init(3, 30, 128, 54, &mut rng);
        assert_eq!(d.n_params(), 939_870);
        let k = Weights::init(3, 40, 128, 54, &mut rng);
        assert_eq!(k.n_params(), 1_163_880);
    }

    #[test]
    fn forward_shapes_and_npz_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let w = Weights::init(3, 30, 128, 54, &mut rng);
        let dev = Device::flex();
        let p = w.to_params(&dev, false);
        let x = Tensor::<4>::ones([2, 3, 128, 54], &dev);
        let h1 = prefix(&p, x.clone());
        assert_eq!(h1.dims(), [2, 64, 64, 27]);
        let y = forward(&p, x, None);
        assert_eq!(y.dims(), [2, 30]);
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("w.npz");
        w.save_npz(&f).unwrap();
        let r = Weights::load_npz(&f, 3, 30, 22_400).unwrap();
        assert_eq!(r, w);
        assert!(Weights::load_npz(&f, 3, 40, 22_400).is_err());
        assert_eq!(p.to_weights(3, 30, 22_400), w);
    }

    #[test]
    fn mask_rate_and_scale() {
        let dev = Device::flex();
        let m = mask([1, 1, 100, 100], &Dropout::new(0.1, 3), 1, &dev)
            .to_data()
            .try_to_vec::<f32>()
            .unwrap();
        let zeros = m.iter().filter(|&&v| v == 0.0).count();
        assert!((800..1200).contains(&zeros), "{zeros}");
        assert!(m.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
    }
}
