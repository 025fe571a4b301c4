//! `bedpose bench`: timings of the hot paths against the tool a user would pick instead
//! (scikit-learn, PyTorch), measured on the same machine in the same run and printed as ratios.
//! Speed claims live here and in `benches/` (criterion), never in tests.

pub mod backend;
pub mod baselines;
pub mod convnet;
pub mod simulate;
