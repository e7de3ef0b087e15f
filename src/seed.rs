//! Explicit, portable random streams.
//!
//! Every random stream in emrl comes from an explicit seed: a trial's agent and
//! environment streams derive from `(seed, experiment, method, trial, role)` with
//! [`derive_seed`], and generators are ChaCha8 ([`Rng`]), which gives the same
//! numbers on every platform. No global or thread-local generator is ever used,
//! so results do not depend on the number of threads.

use rand::SeedableRng;

/// The generator used everywhere in emrl.
pub type Rng = rand_chacha::ChaCha8Rng;

/// A generator seeded from a 64-bit seed.
pub fn rng_from_seed(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// One component of a derived seed.
#[derive(Debug, Clone, Copy)]
pub enum SeedPart<'a> {
    Str(&'a str),
    Int(u64),
}

impl<'a> From<&'a str> for SeedPart<'a> {
    fn from(s: &'a str) -> Self {
        SeedPart::Str(s)
    }
}
impl From<u64> for SeedPart<'_> {
    fn from(v: u64) -> Self {
        SeedPart::Int(v)
    }
}
impl From<usize> for SeedPart<'_> {
    fn from(v: usize) -> Self {
        SeedPart::Int(v as u64)
    }
}

/// Derives a seed from a base seed and a path of parts, e.g.
/// `derive_seed(7, &["fig4-puddle".into(), "online-em".into(), 3usize.into(), "env".into()])`.
///
/// Stable across platforms and releases (FNV-1a over a tagged encoding, finished
/// with SplitMix64), so results files stay reproducible.
pub fn derive_seed(base: u64, parts: &[SeedPart<'_>]) -> u64 {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h = FNV_OFFSET;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(FNV_PRIME);
        }
    };
    eat(&base.to_le_bytes());
    for part in parts {
        match part {
            SeedPart::Str(s) => {
                eat(&[1]);
                eat(&(s.len() as u64).to_le_bytes());
                eat(s.as_bytes());
            }
            SeedPart::Int(v) => {
                eat(&[2]);
                eat(&v.to_le_bytes());
            }
        }
    }
    splitmix64(h)
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn derived_seeds_differ_by_every_part_and_are_stable() {
        let a = derive_seed(1, &["x".into(), 0usize.into()]);
        assert_eq!(a, derive_seed(1, &["x".into(), 0usize.into()]));
        assert_ne!(a, derive_seed(2, &["x".into(), 0usize.into()]));
        assert_ne!(a, derive_seed(1, &["y".into(), 0usize.into()]));
        assert_ne!(a, derive_seed(1, &["x".into(), 1usize.into()]));
        // "ab" + "c" must differ from "a" + "bc" (length-prefixed encoding).
        assert_ne!(
            derive_seed(1, &["ab".into(), "c".into()]),
            derive_seed(1, &["a".into(), "bc".into()])
        );
    }

    #[test]
    fn generator_is_reproducible() {
        let mut r1 = rng_from_seed(42);
        let mut r2 = rng_from_seed(42);
        for _ in 0..10 {
            assert_eq!(r1.gen::<u64>(), r2.gen::<u64>());
        }
    }
}
