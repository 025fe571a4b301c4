//! The optimiser of docs/original-code.md §4.4 (paper §IV-C): Adam with L2 weight decay added to
//! the gradient, as PyTorch 0.3's `Adam(weight_decay=…)`, stepping host arrays in parameter
//! order; and the download of a backward pass's gradients to such arrays.

use super::net::{ParamRef, Params};
use rayon::prelude::*;

/// Adam with L2 weight decay added to the gradient (PyTorch 0.3 `Adam(weight_decay=…)`).
pub struct Adam {
    pub lr: f64,
    pub wd: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub t: u64,
    /// First and second moments, host arrays in parameter order.
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    pub fn new(lr: f64, wd: f64, sizes: &[usize]) -> Self {
        Self {
            lr,
            wd,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }
    pub fn reset(&mut self) {
        self.t = 0;
        for x in self.m.iter_mut().chain(self.v.iter_mut()) {
            x.iter_mut().for_each(|v| *v = 0.0);
        }
    }
    /// One step on host arrays: `params[i] -= step`, with gradients `grads[i]`.
    pub fn step(&mut self, params: &mut [Vec<f32>], grads: &[Vec<f32>]) {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2 = 1.0 - b2.powi(self.t as i32);
        let step = (self.lr * bc2.sqrt() / bc1) as f32;
        let (b1f, b2f, wd, eps) = (b1 as f32, b2 as f32, self.wd as f32, self.eps as f32);
        params
            .par_iter_mut()
            .zip(grads.par_iter())
            .zip(self.m.par_iter_mut().zip(self.v.par_iter_mut()))
            .for_each(|((p, g), (m, v))| {
                for i in 0..p.len() {
                    let gi = g[i] + wd * p[i];
                    m[i] = b1f * m[i] + (1.0 - b1f) * gi;
                    v[i] = b2f * v[i] + (1.0 - b2f) * gi * gi;
                    p[i] -= step * m[i] / (v[i].sqrt() + eps);
                }
            });
    }
}

/// Gradients of the parameters as host arrays (zeros where none).
pub(super) fn grads_of(p: &Params, grads: &burn_tensor::Gradients) -> Vec<Vec<f32>> {
    grads_from(p, grads, 0)
}

/// [`grads_of`] for the parameters from number `first` on (in `Params::list` order).
pub(super) fn grads_from(
    p: &Params,
    grads: &burn_tensor::Gradients,
    first: usize,
) -> Vec<Vec<f32>> {
    p.list()
        .iter()
        .skip(first)
        .map(|r| {
            let d = match r {
                ParamRef::R1(t) => t.grad(grads).map(|g| g.to_data()),
                ParamRef::R2(t) => t.grad(grads).map(|g| g.to_data()),
                ParamRef::R4(t) => t.grad(grads).map(|g| g.to_data()),
            };
            d.and_then(|d| d.try_into_vec_as::<f32>().ok())
                .unwrap_or_else(|| vec![0.0; r.num_elements()])
        })
        .collect()
}
