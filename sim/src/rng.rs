//! Per-component random streams: one independent, reproducible `ChaCha8Rng`
//! per (trial seed, component name), so adding a random draw in one component
//! never shifts the draws another component sees.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// FNV-1a offset basis and prime (64-bit), the standard published constants.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a hash of the component name. Chosen because it is tiny, has no
/// dependency and — unlike `std`'s `DefaultHasher` — is fixed forever, so a
/// seed means the same trial across Rust releases.
fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(FNV_OFFSET, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(FNV_PRIME)
    })
}

/// SplitMix64 step: a bijective avalanche mixer, so nearby seeds (1, 2, 3…)
/// and nearby names still give unrelated ChaCha keys.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An independent deterministic RNG for component `name` in the trial `seed`.
///
/// The 256-bit ChaCha key is expanded from `seed` and the FNV-1a hash of
/// `name` with SplitMix64; the same inputs always give the same stream.
pub fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    // Mix the name hash through one SplitMix round before combining so that
    // `seed ^ hash` collisions between (seed, name) pairs are not trivial.
    let mut name_state = fnv1a(name);
    let mut state = seed ^ splitmix64(&mut name_state);
    let mut key = [0u8; 32];
    for chunk in key.chunks_exact_mut(8) {
        chunk.copy_from_slice(&splitmix64(&mut state).to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn same_inputs_same_stream() {
        let a: Vec<u64> = (0..8)
            .map({
                let mut r = stream(7, "crowd");
                move |_| r.random()
            })
            .collect();
        let b: Vec<u64> = (0..8)
            .map({
                let mut r = stream(7, "crowd");
                move |_| r.random()
            })
            .collect();
        assert_eq!(a, b);
    }

    #[test]
    fn names_and_seeds_separate_streams() {
        let first = |seed, name| stream(seed, name).random::<u64>();
        assert_ne!(first(7, "crowd"), first(7, "doors"));
        assert_ne!(first(7, "crowd"), first(8, "crowd"));
        assert_ne!(first(0, ""), first(1, ""));
    }
}
