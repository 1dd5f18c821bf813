//! Reference clouds from CAD meshes: area-weighted uniform sampling, and Poisson-disk
//! (blue-noise) sampling by weighted sample elimination (Yuksel 2015, as Open3D's
//! `sample_points_poisson_disk`). Both are seeded and give the same points for a seed on any
//! number of threads; each sample carries its face's normal.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{Point, PointCloud};
use crate::error::{CloudError, Result};
use crate::io::TriMesh;
use crate::kdtree::KdTree;

/// A reference cloud from a file, as `binpick register` and `binpick model` read their
/// `--model`: a mesh (OBJ, STL, or PLY with faces) scaled by `scale` and sampled uniformly to
/// `points` points with face normals (seed 1); a cloud file (PCD, PLY without faces) read as
/// is, unscaled.
pub fn read_or_sample(path: &std::path::Path, scale: f32, points: usize) -> Result<PointCloud> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let opts = crate::io::MeshOptions { scale };
    let mesh = match ext.as_str() {
        "obj" | "stl" => Some(crate::io::read_mesh(path, &opts)?),
        // A PLY may hold a mesh or a bare cloud.
        "ply" => crate::io::read_mesh(path, &opts).ok(),
        _ => None,
    };
    match &mesh {
        Some(m) => sample_mesh(
            m,
            &MeshSampling {
                points,
                seed: 1,
                ..Default::default()
            },
        ),
        None => Ok(crate::io::read_cloud(path)?.cloud),
    }
}

/// The most points one call samples.
pub const MAX_SAMPLES: usize = 100_000_000;

/// Sampling method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SampleMethod {
    /// Independent area-weighted samples.
    #[default]
    Uniform,
    /// Blue-noise samples: `oversample` × more uniform candidates, thinned to the count.
    PoissonDisk,
}

/// Mesh sampling parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeshSampling {
    /// Number of points to produce.
    pub points: usize,
    /// Method.
    pub method: SampleMethod,
    /// Seed of every random choice.
    pub seed: u64,
    /// Candidates per output point for Poisson-disk sampling (Open3D uses 5).
    pub oversample: usize,
}

impl Default for MeshSampling {
    fn default() -> Self {
        MeshSampling {
            points: 20_000,
            method: SampleMethod::Uniform,
            seed: 1,
            oversample: 5,
        }
    }
}

/// Samples `params.points` points from `mesh`'s surface.
pub fn sample_mesh(mesh: &TriMesh, params: &MeshSampling) -> Result<PointCloud> {
    match params.method {
        SampleMethod::Uniform => sample_uniform(mesh, params.points, params.seed),
        SampleMethod::PoissonDisk => {
            sample_poisson_disk(mesh, params.points, params.seed, params.oversample)
        }
    }
}

struct AreaTable {
    cumulative: Vec<f64>,
    faces: Vec<u32>,
    normals: Vec<Vector3<f32>>,
    total: f64,
}

fn area_table(mesh: &TriMesh) -> Result<AreaTable> {
    let mut t = AreaTable {
        cumulative: Vec::new(),
        faces: Vec::new(),
        normals: Vec::new(),
        total: 0.0,
    };
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.tri(f);
        let cr = (b - a).cast::<f64>().cross(&(c - a).cast::<f64>());
        let area = 0.5 * cr.norm();
        if area > 0.0 && area.is_finite() {
            t.total += area;
            t.cumulative.push(t.total);
            t.faces.push(f as u32);
            t.normals.push((cr / (2.0 * area)).cast::<f32>());
        }
    }
    if t.faces.is_empty() {
        return Err(CloudError::Mesh {
            path: "<mesh>".into(),
            msg: format!(
                "all {} faces are degenerate (zero area): nothing to sample",
                mesh.faces.len()
            ),
        });
    }
    Ok(t)
}

const CHUNK: usize = 8192;

fn chunk_seed(seed: u64, chunk: u64) -> u64 {
    // SplitMix64 of (seed, chunk): independent streams per chunk.
    crate::rng::fmix64(seed ^ chunk.wrapping_mul(crate::rng::GOLDEN_GAMMA))
}

fn check_count(n: usize) -> Result<()> {
    if n == 0 || n > MAX_SAMPLES {
        return Err(CloudError::param(
            "points",
            n,
            format!("must be between 1 and {MAX_SAMPLES}"),
        ));
    }
    Ok(())
}

/// `n` independent area-weighted samples with face normals. Degenerate faces are skipped.
pub fn sample_uniform(mesh: &TriMesh, n: usize, seed: u64) -> Result<PointCloud> {
    check_count(n)?;
    let t = area_table(mesh)?;
    let samples: Vec<(Point, Vector3<f32>)> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .flat_map_iter(|c| {
            let mut rng = Pcg64Mcg::seed_from_u64(chunk_seed(seed, c as u64));
            let len = CHUNK.min(n - c * CHUNK);
            let t = &t;
            (0..len).map(move |_| {
                let u: f64 = rng.random::<f64>() * t.total;
                let k = t
                    .cumulative
                    .partition_point(|&c| c <= u)
                    .min(t.faces.len() - 1);
                let [a, b, cc] = mesh.tri(t.faces[k] as usize);
                let r1 = rng.random::<f32>().sqrt();
                let r2 = rng.random::<f32>();
                let p =
                    a.coords * (1.0 - r1) + b.coords * (r1 * (1.0 - r2)) + cc.coords * (r1 * r2);
                (Point::from(p), t.normals[k])
            })
        })
        .collect();
    let (points, normals) = samples.into_iter().unzip();
    Ok(PointCloud {
        points,
        normals: Some(normals),
        ..Default::default()
    })
}

/// `n` blue-noise samples: `oversample · n` uniform candidates thinned by weighted sample
/// elimination until `n` remain.
pub fn sample_poisson_disk(
    mesh: &TriMesh,
    n: usize,
    seed: u64,
    oversample: usize,
) -> Result<PointCloud> {
    check_count(n)?;
    if !(2..=50).contains(&oversample) {
        return Err(CloudError::param(
            "oversample",
            oversample,
            "must be between 2 and 50",
        ));
    }
    let m = n
        .checked_mul(oversample)
        .filter(|&m| m <= MAX_SAMPLES)
        .ok_or_else(|| CloudError::param("points", n, "points x oversample is too many"))?;
    let cand = sample_uniform(mesh, m, seed)?;
    let area = area_table(mesh)?.total;
    // Yuksel's parameters (alpha 8, beta 0.65, gamma 1.5), as in Open3D.
    let r_max = 2.0 * ((area / n as f64) / (2.0 * 3f64.sqrt())).sqrt();
    let r_min = r_max * 0.65 * (1.0 - (n as f64 / m as f64).powf(1.5));
    let weight = |d2: f32| {
        let d = (d2 as f64).sqrt().max(r_min);
        (1.0 - d / r_max).powi(8)
    };
    let tree = KdTree::build(&cand.points)?;
    let nbrs: Vec<Vec<(u32, f64)>> = cand
        .points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            tree.within_radius(p, r_max as f32)
                .into_iter()
                .filter(|nb| nb.index as usize != i)
                .map(|nb| (nb.index, weight(nb.dist2)))
                .collect()
        })
        .collect();
    let mut w: Vec<f64> = nbrs.iter().map(|v| v.iter().map(|x| x.1).sum()).collect();
    let mut alive = vec![true; m];
    let mut version = vec![0u32; m];
    // Max-heap of (weight bits, index) with lazy invalidation; ties go to the larger index.
    let key = |w: f64| w.max(0.0).to_bits();
    let mut heap: std::collections::BinaryHeap<(u64, u32, u32)> =
        (0..m).map(|i| (key(w[i]), i as u32, 0u32)).collect();
    let mut remaining = m;
    while remaining > n {
        let Some((_, i, ver)) = heap.pop() else { break };
        let i = i as usize;
        if !alive[i] || ver != version[i] {
            continue;
        }
        alive[i] = false;
        remaining -= 1;
        for &(j, wij) in &nbrs[i] {
            let j = j as usize;
            if alive[j] {
                w[j] -= wij;
                version[j] += 1;
                heap.push((key(w[j]), j as u32, version[j]));
            }
        }
    }
    let keep: Vec<usize> = (0..m).filter(|&i| alive[i]).collect();
    Ok(cand.select(&keep))
}
