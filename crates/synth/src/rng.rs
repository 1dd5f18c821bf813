//! Seeded randomness that does not depend on thread count: a sequential SplitMix64 stream for
//! scene choices, and a stateless hash for per-pixel noise (keyed by seed, pixel and purpose).

use binpick_cloud::rng::{SplitMix64, splitmix64 as mix, unit_f64};

/// A uniform number in `[0, 1)` from a key.
#[inline]
pub fn hash_unit(key: u64) -> f64 {
    unit_f64(mix(key))
}

/// A standard normal number from a key (Box-Muller on two hashes).
#[inline]
pub fn hash_normal(key: u64) -> f64 {
    let u1 = hash_unit(key).max(1e-300);
    let u2 = hash_unit(key ^ 0x5851_F42D_4C95_7F2D);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Combines a seed and parts into one key.
#[inline]
pub fn key(parts: &[u64]) -> u64 {
    parts.iter().fold(0x243F_6A88_85A3_08D3, |h, &p| mix(h ^ p))
}

/// A sequential stream: SplitMix64 from `splitmix64(seed)`.
#[derive(Debug, Clone)]
pub struct Rng(SplitMix64);

impl Rng {
    /// A stream from a seed.
    pub fn new(seed: u64) -> Rng {
        // Offset by one increment: the stream this crate has always drawn (its bytes are
        // fixtures).
        Rng(SplitMix64::new(
            mix(seed).wrapping_add(binpick_cloud::rng::GOLDEN_GAMMA),
        ))
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        self.0.unit()
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }

    /// A uniformly random rotation (Shoemake), as a unit quaternion `(w, x, y, z)`.
    pub fn quaternion(&mut self) -> [f64; 4] {
        let (u1, u2, u3) = (self.unit(), self.unit(), self.unit());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let t = std::f64::consts::TAU;
        [
            b * (t * u3).cos(),
            a * (t * u2).sin(),
            a * (t * u2).cos(),
            b * (t * u3).sin(),
        ]
    }
}

/// Smooth 3-D value noise in `[0, 1]`: trilinear (smoothstep) interpolation of hashed lattice
/// values.
pub fn value_noise(p: [f32; 3], seed: u64) -> f32 {
    let f = [p[0].floor(), p[1].floor(), p[2].floor()];
    let sm = |x: f32| x * x * (3.0 - 2.0 * x);
    let t = [sm(p[0] - f[0]), sm(p[1] - f[1]), sm(p[2] - f[2])];
    let (ix, iy, iz) = (f[0] as i64, f[1] as i64, f[2] as i64);
    let lat = |dx: i64, dy: i64, dz: i64| -> f32 {
        hash_unit(key(&[
            seed,
            (ix + dx) as u64,
            (iy + dy) as u64,
            (iz + dz) as u64,
        ])) as f32
    };
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(lat(0, 0, 0), lat(1, 0, 0), t[0]);
    let x10 = lerp(lat(0, 1, 0), lat(1, 1, 0), t[0]);
    let x01 = lerp(lat(0, 0, 1), lat(1, 0, 1), t[0]);
    let x11 = lerp(lat(0, 1, 1), lat(1, 1, 1), t[0]);
    lerp(lerp(x00, x10, t[1]), lerp(x01, x11, t[1]), t[2])
}

/// Three octaves of value noise, in `[0, 1]`.
pub fn fbm(p: [f32; 3], seed: u64) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut q = p;
    let mut norm = 0.0;
    for o in 0..3u64 {
        sum += amp * value_noise(q, seed.wrapping_add(o));
        norm += amp;
        amp *= 0.5;
        q = [q[0] * 2.03, q[1] * 2.03, q[2] * 2.03];
    }
    sum / norm
}
