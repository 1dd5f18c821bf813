//! Helpers shared by the pose tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion};

pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

/// PCL's ground truth bun0 -> bun4 (about 34 degrees about +Y).
pub fn gt_bun0_to_bun4() -> Isometry3<f64> {
    let v: Vec<f64> = std::fs::read_to_string(fixture("pcl/gt_bun0_to_bun4_pcl.txt"))
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    let m = Matrix4::from_row_slice(&v[..16]);
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned()),
    )
}

/// Rotation (degrees) and translation (metres) between two poses.
pub fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.rotation.inverse() * b.rotation).angle().to_degrees(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

use binpick_cloud::io::{MeshOptions, TriMesh, read_mesh};
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_cloud::{Point, PointCloud};
use nalgebra::{Quaternion, Vector3};

/// A small seeded generator (xorshift64*), uniform in [0, 1).
pub struct Rng(pub u64);
impl Rng {
    pub fn f(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.f().max(1e-300), self.f());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    /// A uniformly random rotation and a translation in front of the camera (z in 0.4..0.6 m).
    pub fn pose(&mut self) -> Isometry3<f64> {
        let q = Quaternion::new(self.gauss(), self.gauss(), self.gauss(), self.gauss());
        Isometry3::from_parts(
            Translation3::new(
                0.2 * (self.f() - 0.5),
                0.2 * (self.f() - 0.5),
                0.4 + 0.2 * self.f(),
            ),
            UnitQuaternion::from_quaternion(q),
        )
    }
}

/// The fandisk CAD part scaled to about 10 x 10 x 5 cm.
pub fn fandisk() -> TriMesh {
    read_mesh(fixture("meshes/fandisk.obj"), &MeshOptions { scale: 0.02 }).unwrap()
}

/// `c` moved by `t` (points and normals).
pub fn moved(c: &PointCloud, t: &Isometry3<f64>) -> PointCloud {
    let mut o = PointCloud::from_points(
        c.points
            .iter()
            .map(|p| (t * p.cast::<f64>()).cast::<f32>())
            .collect(),
    );
    o.normals = c.normals.as_ref().map(|n| {
        n.iter()
            .map(|v| (t.rotation * v.cast::<f64>()).cast::<f32>())
            .collect()
    });
    o
}

/// What a sensor at the origin sees of `mesh` placed at `pose`: `points` sampled with seed
/// `seed`, back faces culled, then Gaussian noise of `sigma` metres per axis.
pub fn view(
    mesh: &TriMesh,
    pose: &Isometry3<f64>,
    points: usize,
    seed: u64,
    sigma: f64,
) -> PointCloud {
    let s = sample_mesh(
        mesh,
        &MeshSampling {
            points,
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    let s = moved(&s, pose);
    let n = s.normals.as_ref().unwrap();
    let mut r = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let pts = s
        .points
        .iter()
        .zip(n)
        .filter(|(p, n)| n.dot(&(-p.coords)) > 0.0)
        .map(|(p, _)| {
            p + Vector3::new(r.gauss(), r.gauss(), r.gauss()).cast::<f32>() * sigma as f32
        })
        .collect();
    PointCloud::from_points(pts)
}

/// `c` plus `fraction x len` uniform outliers in its bounding box grown by `margin` metres.
pub fn with_outliers(c: &PointCloud, fraction: f64, margin: f32, seed: u64) -> PointCloud {
    let (lo, hi) = c.bounds().unwrap();
    let mut r = Rng(seed | 1);
    let mut pts = c.points.clone();
    for _ in 0..(c.len() as f64 * fraction) as usize {
        let u = |r: &mut Rng, a: f32, b: f32| a - margin + (b - a + 2.0 * margin) * r.f() as f32;
        pts.push(Point::new(
            u(&mut r, lo.x, hi.x),
            u(&mut r, lo.y, hi.y),
            u(&mut r, lo.z, hi.z),
        ));
    }
    PointCloud::from_points(pts)
}
