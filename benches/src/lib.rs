//! Inputs shared by the criterion benchmarks and the peer-comparison tool: synthetic
//! structured-light scenes of a bin of spheres, built in code so that no file is needed.

use binpick_cloud::{OrganizedCloud, Point, PointCloud};

/// A small deterministic generator (xorshift64*).
pub struct Rng(pub u64);

impl Rng {
    /// Next value in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// An organized `width` x `height` scan, camera frame (z forward, metres): a floor at 1 m with
/// 40 spheres (3-8 cm) resting on it, seen by a pinhole camera with a 60 degree horizontal field
/// of view; 0.3 mm range noise and 2 % dropouts (NaN).
pub fn bin_scene(width: usize, height: usize, seed: u64) -> OrganizedCloud {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let f = width as f64 / (2.0 * (30f64).to_radians().tan());
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let spheres: Vec<([f64; 3], f64)> = (0..40)
        .map(|_| {
            let r = 0.03 + 0.05 * rng.next_f64();
            let x = (rng.next_f64() - 0.5) * 0.9;
            let y = (rng.next_f64() - 0.5) * 0.5;
            ([x, y, 1.0 - r], r)
        })
        .collect();
    let mut pts = Vec::with_capacity(width * height);
    for v in 0..height {
        for u in 0..width {
            let d = [(u as f64 - cx) / f, (v as f64 - cy) / f, 1.0];
            let mut t = 1.0; // floor z = 1
            for (c, r) in &spheres {
                let b = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
                let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - r * r;
                let disc = b * b - dd * cc;
                if disc >= 0.0 {
                    let s = (b - disc.sqrt()) / dd;
                    if s > 0.0 && s < t {
                        t = s;
                    }
                }
            }
            if rng.next_f64() < 0.02 {
                pts.push(Point::new(f32::NAN, f32::NAN, f32::NAN));
                continue;
            }
            let noise = (rng.next_f64() + rng.next_f64() + rng.next_f64() - 1.5) * 0.0006;
            let t = t * (1.0 + noise);
            pts.push(Point::new(
                (d[0] * t) as f32,
                (d[1] * t) as f32,
                (d[2] * t) as f32,
            ));
        }
    }
    // ok: the grid has exactly width * height points by construction.
    OrganizedCloud::new(width, height, PointCloud::from_points(pts))
        .unwrap_or_else(|_| unreachable!())
}

/// Median of a sample of durations in milliseconds.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// A uniformly random rotation (from a normalised Gaussian quaternion) and a translation with z in
/// 0.4..0.6 m, x and y within ±0.1 m.
pub fn random_pose(rng: &mut Rng) -> nalgebra::Isometry3<f64> {
    let mut g = || {
        let (u, v) = (rng.next_f64().max(1e-300), rng.next_f64());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let q = nalgebra::Quaternion::new(g(), g(), g(), g());
    let (x, y, z) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(0.2 * (x - 0.5), 0.2 * (y - 0.5), 0.4 + 0.2 * z),
        nalgebra::UnitQuaternion::from_quaternion(q),
    )
}

/// What a sensor at the origin sees of `mesh` at `pose`: `n` points sampled (seed), back faces
/// culled, Gaussian noise of `sigma` metres per axis.
pub fn mesh_view(
    mesh: &binpick_cloud::io::TriMesh,
    pose: &nalgebra::Isometry3<f64>,
    n: usize,
    seed: u64,
    sigma: f64,
) -> PointCloud {
    let s = binpick_cloud::sample::sample_mesh(
        mesh,
        &binpick_cloud::sample::MeshSampling {
            points: n,
            seed,
            ..Default::default()
        },
    )
    .unwrap_or_else(|_| PointCloud::from_points(vec![]));
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut gauss = || {
        let (u, v) = (rng.next_f64().max(1e-300), rng.next_f64());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let normals = s.normals.clone().unwrap_or_default();
    let pts: Vec<Point> = s
        .points
        .iter()
        .zip(&normals)
        .filter_map(|(p, nrm)| {
            let q = pose * p.cast::<f64>();
            let nn = pose.rotation * nrm.cast::<f64>();
            (nn.dot(&(-q.coords)) > 0.0).then_some(q)
        })
        .map(|q| {
            let e = nalgebra::Vector3::new(gauss(), gauss(), gauss()) * sigma;
            (q + e).cast::<f32>()
        })
        .collect();
    PointCloud::from_points(pts)
}

/// The fandisk fixture mesh scaled to a ~10 cm part (`--mesh-scale 0.02`), as a synth model.
pub fn fandisk_model()
-> Result<std::sync::Arc<binpick_synth::model::Model>, Box<dyn std::error::Error>> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/meshes/fandisk.obj"
    );
    let m =
        binpick_cloud::io::read_mesh(path, &binpick_cloud::io::mesh::MeshOptions { scale: 0.02 })?;
    Ok(std::sync::Arc::new(binpick_synth::model::Model::from_mesh(
        "fandisk", m,
    )?))
}

/// A sparse LiDAR-like scan (`peer_ops gen-lidar`): a spinning LiDAR 1.8 m above flat ground
/// among 60 boxes, 64 rings from -25 to +3 degrees, 1800 azimuths, returns from 2 to 60 m (rays
/// that hit nothing dropped), 1 cm range noise; 106,751 points for seed 7.
pub fn lidar_scene(seed: u64) -> PointCloud {
    // A spinning LiDAR 1.8 m above flat ground among boxes: 64 rings from -25 to +3
    // degrees, 1800 azimuths, returns from 2 to 60 m (rays that hit nothing dropped).
    let mut st = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut rnd = move || {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        (st >> 11) as f64 / (1u64 << 53) as f64
    };
    // Axis-aligned boxes: (centre x, y, half sizes x, y, height).
    let boxes: Vec<[f64; 5]> = (0..60)
        .map(|_| {
            let (r, t) = (5.0 + 50.0 * rnd(), std::f64::consts::TAU * rnd());
            [
                r * t.cos(),
                r * t.sin(),
                0.5 + 2.0 * rnd(),
                0.5 + 2.0 * rnd(),
                0.5 + 3.0 * rnd(),
            ]
        })
        .collect();
    let mut pts = Vec::new();
    for ring in 0..64 {
        let el = (-25.0 + 28.0 * ring as f64 / 63.0f64).to_radians();
        for az in 0..1800 {
            let th = std::f64::consts::TAU * az as f64 / 1800.0;
            let d = [el.cos() * th.cos(), el.cos() * th.sin(), el.sin()];
            let o = [0.0, 0.0, 1.8];
            let mut best = if d[2] < 0.0 {
                -o[2] / d[2]
            } else {
                f64::INFINITY
            };
            for b in &boxes {
                // Slab test against the box [cx +- hx] x [cy +- hy] x [0, h].
                let lo = [b[0] - b[2], b[1] - b[3], 0.0];
                let hi = [b[0] + b[2], b[1] + b[3], b[4]];
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                for k in 0..3 {
                    let (ta, tb) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
                    t0 = t0.max(ta.min(tb));
                    t1 = t1.min(ta.max(tb));
                }
                if t0 <= t1 && t0 > 0.0 {
                    best = best.min(t0);
                }
            }
            if (2.0..60.0).contains(&best) {
                let r = best + 0.01 * (rnd() - 0.5);
                pts.push(Point::new(
                    (o[0] + r * d[0]) as f32,
                    (o[1] + r * d[1]) as f32,
                    (o[2] + r * d[2]) as f32,
                ));
            }
        }
    }
    PointCloud::from_points(pts)
}
