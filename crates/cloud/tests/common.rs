//! Helpers shared by the integration tests.
#![allow(clippy::unwrap_used, clippy::expect_used)]
#![allow(dead_code, missing_docs)]

use std::path::PathBuf;

use binpick_cloud::{Point, PointCloud, io, io::TriMesh};

pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

pub fn load(rel: &str) -> PointCloud {
    io::read_cloud(fixture(rel)).expect("fixture reads").cloud
}

/// Seed for randomized tests: `BINPICK_TEST_SEED` or a fixed default; printed so a failure can be replayed.
pub fn seed() -> u64 {
    let s = std::env::var("BINPICK_TEST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20261213);
    eprintln!("BINPICK_TEST_SEED={s}");
    s
}

/// A small xorshift generator, so tests do not depend on the library's RNG.
pub struct Rng(pub u64);
impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A clustered random cloud: points around a few centres, plus uniform noise. Coordinates in [-1, 1].
pub fn random_cloud(rng: &mut Rng, n: usize) -> Vec<Point> {
    let centres: Vec<Point> = (0..5)
        .map(|_| {
            Point::new(
                rng.f32() * 2.0 - 1.0,
                rng.f32() * 2.0 - 1.0,
                rng.f32() * 2.0 - 1.0,
            )
        })
        .collect();
    (0..n)
        .map(|i| {
            if i % 10 == 0 {
                Point::new(
                    rng.f32() * 2.0 - 1.0,
                    rng.f32() * 2.0 - 1.0,
                    rng.f32() * 2.0 - 1.0,
                )
            } else {
                let c = centres[i % 5];
                Point::new(
                    c.x + (rng.f32() - 0.5) * 0.2,
                    c.y + (rng.f32() - 0.5) * 0.2,
                    c.z + (rng.f32() - 0.5) * 0.2,
                )
            }
        })
        .collect()
}

pub fn assert_close(p: &Point, q: [f32; 3], tol: f32) {
    for k in 0..3 {
        assert!(
            (p[k] - q[k]).abs() <= tol,
            "{:?} vs {:?} (tol {tol})",
            p.coords.as_slice(),
            q
        );
    }
}

/// The unit cube `[0, 1]³` as 12 outward-wound triangles.
pub fn unit_cube() -> TriMesh {
    let mut m = TriMesh::cuboid(0.5, 0.5, 0.5);
    for v in &mut m.vertices {
        v.coords.add_scalar_mut(0.5);
    }
    m
}
