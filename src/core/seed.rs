//! One seed per spec, split deterministically into named streams (data, init, augment, mc, …)
//! so that changing how one stream is used never shifts another.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// The 64-bit seed of stream `name` under the spec seed `seed`.
pub fn stream_seed(seed: u64, name: &str) -> u64 {
    let mut h = Sha256::new();
    h.update(seed.to_le_bytes());
    h.update(name.as_bytes());
    let d = h.finalize();
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

/// A reproducible generator for stream `name`.
pub fn rng(seed: u64, name: &str) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(stream_seed(seed, name))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn streams_differ_and_repeat() {
        assert_eq!(stream_seed(1, "init"), stream_seed(1, "init"));
        assert_ne!(stream_seed(1, "init"), stream_seed(1, "mc"));
        assert_ne!(stream_seed(1, "init"), stream_seed(2, "init"));
    }
}
