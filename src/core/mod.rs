//! What every layer shares, and nothing else: atomic file writes, the one recoverable folder
//! replacement (`replace`) and the one liveness check (`process`), canonical JSON and content
//! hashes, seeds, "did you mean" suggestions, TOML merging and dotted keys, the parameter error,
//! the progress trait, the one thread-pool policy and the vector-register reset of `simd`.
//! `core` depends on no other module of the crate (the layering is stated in `lib.rs` and
//! checked by `tests/architecture.rs`).

pub mod fs;
pub mod hash;
pub mod names;
pub mod params;
pub mod pool;
pub mod process;
pub mod progress;
pub mod reference;
pub mod replace;
pub mod seed;
pub mod simd;
pub mod test_hooks;
pub mod toml_ext;

pub use fs::write_atomic;
pub use hash::{canonical_json, sha256_hex};
pub use names::did_you_mean;
pub use params::ParamError;
pub use progress::{NoProgress, Progress};
