//! Voxel grid down-sampling (PCL `VoxelGrid`): the grid is anchored at the origin (voxel
//! `(i, j, k)` spans `[i·leaf, (i+1)·leaf)` on each axis), each occupied voxel with at least
//! `min_points` points becomes the centroid of its points (attributes averaged, normals
//! re-normalised), and voxels come out in PCL's order (by z index, then y, then x).
//!
//! Unlike PCL, which gives up when `dx·dy·dz` exceeds `i32::MAX` ("leaf size is too small"),
//! any leaf works whose per-axis indices fit in 62 bits: voxel keys are packed into `u64` with
//! the point index and radix-sorted, or sorted as tuples when they do not fit. The result is
//! identical for any thread count (each voxel is summed in input order).

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{Point, PointCloud, is_finite};
use crate::error::{CloudError, Result};

/// Voxel grid parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VoxelGrid {
    /// Edge of a cubic voxel, metres, positive.
    pub leaf: f32,
    /// Voxels with fewer points are dropped (PCL's `setMinimumPointsNumberPerVoxel`), >= 1.
    pub min_points: usize,
}

impl Default for VoxelGrid {
    fn default() -> Self {
        VoxelGrid {
            leaf: 0.005,
            min_points: 1,
        }
    }
}

const INDEX_LIMIT: f32 = 4.611_686e18; // 2^62
const CHUNK: usize = 1 << 15;

/// Down-samples `cloud`; see the module doc.
// Long on purpose: the hot path (bounds, keys, radix sort, centroids in PCL's order) kept in
// one place so that its chunked parallel passes share their buffers without indirection.
pub fn voxel_grid(cloud: &PointCloud, params: &VoxelGrid) -> Result<PointCloud> {
    let leaf = params.leaf;
    if !(leaf.is_finite() && leaf > 0.0) {
        return Err(CloudError::param(
            "leaf",
            leaf,
            "must be a positive finite number of metres",
        ));
    }
    if params.min_points == 0 {
        return Err(CloudError::param("min_points", 0, "must be at least 1"));
    }
    let inv = 1.0f32 / leaf;
    if !inv.is_finite() {
        return Err(CloudError::param(
            "leaf",
            leaf,
            "is so small that 1/leaf is infinite",
        ));
    }
    cloud.validate()?;
    // Positions of the finite points: all of them when the cloud is dense (no copy).
    let finite: Option<Vec<u32>> = if cloud.points.par_iter().with_min_len(CHUNK).all(is_finite) {
        None
    } else {
        Some(
            cloud
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| is_finite(p))
                .map(|(i, _)| i as u32)
                .collect(),
        )
    };
    let n = finite.as_ref().map_or(cloud.len(), Vec::len);
    if n == 0 {
        return Err(CloudError::EmptyCloud {
            op: "voxel grid",
            total: cloud.len(),
        });
    }
    if n > u32::MAX as usize {
        return Err(CloudError::param("points", n, "at most 2^32-1 points"));
    }
    let orig = |i: usize| -> usize { finite.as_ref().map_or(i, |f| f[i] as usize) };
    let pts = &cloud.points;
    // Integer voxel coordinates exactly as PCL computes them: floor of the f32 product.
    // Rounding and floor are monotonic, so the index bounds are those of the float bounds.
    let (bmin, bmax) = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let p = &pts[orig(i)];
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            (lo, hi)
        })
        .reduce(
            || ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
            |(la, ha), (lb, hb)| {
                (
                    [0, 1, 2].map(|k| la[k].min(lb[k])),
                    [0, 1, 2].map(|k| ha[k].max(hb[k])),
                )
            },
        );
    let scaled_ok = |v: f32| {
        let s = v * inv;
        s.is_finite() && s.abs() < INDEX_LIMIT
    };
    if !(0..3).all(|k| scaled_ok(bmin[k]) && scaled_ok(bmax[k])) {
        let max_abs = (0..3)
            .map(|k| bmin[k].abs().max(bmax[k].abs()))
            .fold(0.0f32, f32::max);
        return Err(CloudError::VoxelIndexOverflow { leaf, max_abs });
    }
    let fl = crate::radix::floor_i64;
    let cell = |p: &Point| -> [i64; 3] { [fl(p.x * inv), fl(p.y * inv), fl(p.z * inv)] };
    let lo = [0, 1, 2].map(|k| fl(bmin[k] * inv));
    let hi = [0, 1, 2].map(|k| fl(bmax[k] * inv));
    let span: [u128; 3] = [0, 1, 2].map(|a| (hi[a] - lo[a]) as u128 + 1);
    let idx_bits = crate::radix::bits_for(n as u128);
    let cells = span[0]
        .checked_mul(span[1])
        .and_then(|v| v.checked_mul(span[2]));
    // `order` lists input positions grouped by voxel in PCL's order (z, then y, then x index),
    // input order within a voxel; group g is `order[cuts[g]..cuts[g + 1]]`.
    let (order, cuts): (Vec<u64>, Vec<u32>) =
        match cells.map(|c| crate::radix::bits_for(c) + idx_bits) {
            Some(b) if b <= 64 => {
                let (sx, sy) = (span[0] as u64, span[1] as u64);
                let mut keys = crate::radix::sorted_keys(
                    n,
                    |i| {
                        let c = cell(&pts[orig(i)]);
                        let lin = (c[2] - lo[2]) as u64 * sy * sx
                            + (c[1] - lo[1]) as u64 * sx
                            + (c[0] - lo[0]) as u64;
                        (lin << idx_bits) | i as u64
                    },
                    idx_bits,
                    b,
                );
                let cuts = runs_of_par(keys.len(), |a, b| {
                    keys[a] >> idx_bits == keys[b] >> idx_bits
                });
                let mask = (1u64 << idx_bits) - 1;
                // The keys become the positions (no second array).
                keys.par_iter_mut()
                    .with_min_len(CHUNK)
                    .for_each(|k| *k &= mask);
                (keys, cuts)
            }
            _ => {
                let key = |i: u32| {
                    let c = cell(&pts[orig(i as usize)]);
                    (c[2], c[1], c[0])
                };
                let mut o: Vec<u32> = (0..n as u32).collect();
                o.par_sort_unstable_by_key(|&i| (key(i), i));
                let cuts = runs_of(o.len(), |a, b| key(o[a]) == key(o[b]));
                (o.into_iter().map(u64::from).collect(), cuts)
            }
        };
    // The groups come from a u32 cut list (not a second array of usize pairs), which keeps this
    // pass's fresh buffers small: on sparse clouds (about a point a voxel) their page faults
    // cost as much as the sort.
    let runs: Vec<(usize, usize)> = cuts
        .par_windows(2)
        .with_min_len(CHUNK)
        .filter(|w| (w[1] - w[0]) as usize >= params.min_points)
        .map(|w| (w[0] as usize, w[1] as usize))
        .collect();
    drop(cuts);
    let out_points: Vec<Point> = runs
        .par_iter()
        .with_min_len(256)
        .map(|&(a, b)| {
            let s = order[a..b].iter().fold(Vector3::<f64>::zeros(), |s, &i| {
                s + pts[orig(i as usize)].coords.cast::<f64>()
            });
            Point::from((s / (b - a) as f64).cast::<f32>())
        })
        .collect();
    let orig = |i: u64| orig(i as usize);
    let avg_f32 = |v: &Vec<f32>| -> Vec<f32> {
        runs.iter()
            .map(|&(a, b)| {
                (order[a..b].iter().map(|&i| v[orig(i)] as f64).sum::<f64>() / (b - a) as f64)
                    as f32
            })
            .collect()
    };
    let normals = cloud.normals.as_ref().map(|nr| {
        runs.iter()
            .map(|&(a, b)| {
                let s = order[a..b].iter().fold(Vector3::<f64>::zeros(), |s, &i| {
                    s + nr[orig(i)].cast::<f64>()
                });
                let l = s.norm();
                if l > 0.0 {
                    (s / l).cast::<f32>()
                } else {
                    Vector3::repeat(f32::NAN)
                }
            })
            .collect()
    });
    let colors = cloud.colors.as_ref().map(|c| {
        runs.iter()
            .map(|&(a, b)| {
                let mut s = [0u64; 3];
                for &i in &order[a..b] {
                    for k in 0..3 {
                        s[k] += c[orig(i)][k] as u64;
                    }
                }
                let m = (b - a) as u64;
                s.map(|v| ((v + m / 2) / m) as u8)
            })
            .collect()
    });
    Ok(PointCloud {
        points: out_points,
        normals,
        curvature: cloud.curvature.as_ref().map(avg_f32),
        intensity: cloud.intensity.as_ref().map(avg_f32),
        colors,
    })
}

/// [`runs_of`] with the boundaries found in parallel (same result).
fn runs_of_par(n: usize, same: impl Fn(usize, usize) -> bool + Sync) -> Vec<u32> {
    let mut cuts = vec![0u32];
    cuts.par_extend(
        (1..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .filter(|&j| !same(j - 1, j))
            .map(|j| j as u32),
    );
    cuts.push(n as u32);
    cuts
}

/// The cuts between runs of equal neighbours in `0..n` (`n < 2^32`), 0 and `n` included:
/// run r is `cuts[r]..cuts[r + 1]`; `same(a, b)` compares positions `a` and `b`.
fn runs_of(n: usize, same: impl Fn(usize, usize) -> bool) -> Vec<u32> {
    let mut cuts = vec![0u32];
    cuts.extend((1..n).filter(|&j| !same(j - 1, j)).map(|j| j as u32));
    cuts.push(n as u32);
    cuts
}
