//! The one named random number generator of the crate.
//!
//! Every sampler takes `&mut impl Rng`; the library never seeds from the OS. [`SeedRng`] is
//! Xoshiro256++ (fixed algorithm, unlike `StdRng`), seeded from the config or the command line.
//! Child streams for parallel work are split off with [`child`] before the work starts.

use rand::SeedableRng;
pub use rand_xoshiro::Xoshiro256PlusPlus as SeedRng;

/// The crate's RNG seeded from a `u64` (SplitMix64 expansion of the seed).
pub fn seeded(seed: u64) -> SeedRng {
    SeedRng::seed_from_u64(seed)
}

/// A child stream for independent work `index` (a stream, a restart, a thread), derived from
/// `seed` without touching any parent generator, so results do not depend on scheduling.
pub fn child(seed: u64, index: u64) -> SeedRng {
    // Mix the index through SplitMix64's finaliser so neighbouring indices give unrelated seeds.
    let mut z = seed ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    SeedRng::seed_from_u64(z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn same_seed_same_stream_and_children_differ() {
        let (mut a, mut b) = (seeded(7), seeded(7));
        assert_eq!(a.next_u64(), b.next_u64());
        let (mut c0, mut c1) = (child(7, 0), child(7, 1));
        assert_ne!(c0.next_u64(), c1.next_u64());
    }
}
