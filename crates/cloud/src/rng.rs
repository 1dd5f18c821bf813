//! Seeded randomness that does not depend on thread count: SplitMix64 (Steele, Lea and Flood
//! 2014) as a stream and as a stateless mixer, so a parallel step can key each chunk, sample or
//! pixel by `(seed, index)` and give the same result on 1 or N threads.
//!
//! Every random step of the geometric crates (cloud, pose, grasp, synth) draws from here.
//! `binpick-seg2d`, which depends on no sibling, has the same functions in its own `rng`.

/// SplitMix64's increment (2^64 / φ).
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output finaliser (a bijection of `u64` with good avalanche).
#[inline]
pub fn fmix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One SplitMix64 step from `z`: `fmix64(z + GOLDEN_GAMMA)`.
#[inline]
pub fn splitmix64(z: u64) -> u64 {
    fmix64(z.wrapping_add(GOLDEN_GAMMA))
}

/// A uniform number in `[0, 1)` from 64 random bits (their top 53).
#[inline]
pub fn unit_f64(bits: u64) -> f64 {
    (bits >> 11) as f64 / (1u64 << 53) as f64
}

/// The SplitMix64 stream: `state += GOLDEN_GAMMA; fmix64(state)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64(
    /// The state; seed it directly or through [`splitmix64`].
    pub u64,
);

impl SplitMix64 {
    /// A stream starting at `state`.
    pub fn new(state: u64) -> SplitMix64 {
        SplitMix64(state)
    }

    /// The next 64 bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        fmix64(self.0)
    }

    /// Uniform in `[0, 1)`.
    #[inline]
    pub fn unit(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_is_splitmix64() {
        // Reference values of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        let u = SplitMix64::new(7).unit();
        assert!((0.0..1.0).contains(&u));
    }
}
