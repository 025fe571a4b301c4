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
    use rand::RngCore;

    /// The stream seeds are the first 8 bytes (little-endian) of SHA-256(seed as 8 LE bytes ‖
    /// name). The pinned values were computed independently, once, with Python's hashlib:
    /// `struct.unpack('<Q', hashlib.sha256(struct.pack('<Q', seed) + name.encode()).digest()[:8])`.
    #[test]
    fn stream_seeds_are_the_pinned_sha256_prefixes() {
        for (seed, name, want) in [
            (1u64, "init", 0xcbf1bf25f3bc0aebu64),
            (1, "mc", 0x2b8ecb3bf22c4085),
            (2, "init", 0xd376f26cf4c66285),
            (0, "shuffle/e0", 0x6297989fec0052f7),
            (7, "mc/0", 0x01cc5a1e5f5f453d),
            (u64::MAX, "", 0x5dce615644aea312),
        ] {
            assert_eq!(
                stream_seed(seed, name),
                want,
                "stream_seed({seed}, {name:?}) moved: every stored result drawn from it would change"
            );
        }
    }

    /// The generator of a stream is ChaCha8 seeded with the stream seed: its first outputs,
    /// computed once with this code (rand_chacha 0.3) and pinned, so that a change of generator
    /// or of its seeding shows here.
    #[test]
    fn stream_generators_give_the_pinned_first_draws() {
        let mut r = rng(1, "init");
        let got = [r.next_u64(), r.next_u64()];
        assert_eq!(got, PINNED_FIRST_DRAWS, "rng(1, \"init\") draws {got:#x?}");
        // The stream is ChaCha8 seeded from the stream seed, nothing else.
        let mut c = ChaCha8Rng::seed_from_u64(0xcbf1bf25f3bc0aeb);
        assert_eq!([c.next_u64(), c.next_u64()], PINNED_FIRST_DRAWS);
    }

    const PINNED_FIRST_DRAWS: [u64; 2] = [0x8ee6_db05_096b_2037, 0xef41_ffed_d5f3_4784];
}
