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
    // Bounds of the finite points, and whether there are others, in one pass.
    let n_all = cloud.len();
    let pts = &cloud.points;
    let (bmin, bmax, dense) = (0..n_all.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let (mut lo, mut hi, mut dense) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], true);
            for p in &pts[c * CHUNK..((c + 1) * CHUNK).min(n_all)] {
                if is_finite(p) {
                    for k in 0..3 {
                        lo[k] = lo[k].min(p[k]);
                        hi[k] = hi[k].max(p[k]);
                    }
                } else {
                    dense = false;
                }
            }
            (lo, hi, dense)
        })
        .reduce(
            || ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], true),
            |(la, ha, da), (lb, hb, db)| {
                (
                    [0, 1, 2].map(|k| la[k].min(lb[k])),
                    [0, 1, 2].map(|k| ha[k].max(hb[k])),
                    da && db,
                )
            },
        );
    // Positions of the finite points: all of them when the cloud is dense (no copy).
    let finite: Option<Vec<u32>> = (!dense).then(|| {
        pts.iter()
            .enumerate()
            .filter(|(_, p)| is_finite(p))
            .map(|(i, _)| i as u32)
            .collect()
    });
    let n = finite.as_ref().map_or(n_all, Vec::len);
    if n == 0 {
        return Err(CloudError::EmptyCloud {
            op: "voxel grid",
            total: n_all,
        });
    }
    if n > u32::MAX as usize {
        return Err(CloudError::param("points", n, "at most 2^32-1 points"));
    }
    let orig = |i: usize| -> usize { finite.as_ref().map_or(i, |f| f[i] as usize) };
    // Integer voxel coordinates exactly as PCL computes them: floor of the f32 product.
    // Rounding and floor are monotonic, so the index bounds are those of the float bounds.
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
    // input order within a voxel: as sorted keys `(voxel << idx_bits) | position`, or (when
    // the grid needs more than 64 bits) as positions beside a key function.
    let want_runs = cloud.normals.is_some()
        || cloud.colors.is_some()
        || cloud.curvature.is_some()
        || cloud.intensity.is_some();
    let centroid = |i: usize| pts[orig(i)].coords.cast::<f64>();
    let (order, out_points, runs): (Vec<u64>, Vec<Point>, Vec<(usize, usize)>) =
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
                let mask = (1u64 << idx_bits) - 1;
                let (pts_out, runs) = reduce_groups(
                    n,
                    |a, b| keys[a] >> idx_bits == keys[b] >> idx_bits,
                    |j| centroid((keys[j] & mask) as usize),
                    params.min_points,
                    want_runs,
                );
                if want_runs {
                    // The keys become the positions (no second array).
                    keys.par_iter_mut()
                        .with_min_len(CHUNK)
                        .for_each(|k| *k &= mask);
                }
                (keys, pts_out, runs)
            }
            _ => {
                let key = |i: u32| {
                    let c = cell(&pts[orig(i as usize)]);
                    (c[2], c[1], c[0])
                };
                let mut o: Vec<u32> = (0..n as u32).collect();
                o.par_sort_unstable_by_key(|&i| (key(i), i));
                let (pts_out, runs) = reduce_groups(
                    n,
                    |a, b| key(o[a]) == key(o[b]),
                    |j| centroid(o[j] as usize),
                    params.min_points,
                    want_runs,
                );
                (o.into_iter().map(u64::from).collect(), pts_out, runs)
            }
        };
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

/// The centroids of the groups of equal neighbours among sorted positions `0..n` (`same(a, b)`
/// compares two; `point(j)` is position j's point in f64) that have at least `min_points`
/// members, in order, each summed in input order; and, when `want_runs`, those groups as
/// `start..end` ranges (for the attributes).
///
/// One pass: fixed chunks of positions in parallel, each starting at the first group that
/// begins inside it and finishing the group it ends in, so the result does not depend on the
/// thread count. (It replaced a list of cuts, a list of ranges and a centroid pass: on sparse
/// clouds, about a point a voxel, those buffers cost as much as the sort.)
fn reduce_groups(
    n: usize,
    same: impl Fn(usize, usize) -> bool + Sync,
    point: impl Fn(usize) -> Vector3<f64> + Sync,
    min_points: usize,
    want_runs: bool,
) -> (Vec<Point>, Vec<(usize, usize)>) {
    type Part = (Vec<Point>, Vec<(usize, usize)>);
    let parts: Vec<Part> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let end = ((c + 1) * CHUNK).min(n);
            let mut a = c * CHUNK;
            while a > 0 && a < end && same(a - 1, a) {
                a += 1;
            }
            let mut pts = Vec::with_capacity((end - a) / 2 + 1);
            let mut runs = Vec::new();
            while a < end {
                // From +0, as PCL sums (a lone -0 coordinate stays +0).
                let mut s = Vector3::zeros() + point(a);
                let mut b = a + 1;
                while b < n && same(b - 1, b) {
                    s += point(b);
                    b += 1;
                }
                if b - a >= min_points {
                    pts.push(Point::from((s / (b - a) as f64).cast::<f32>()));
                    if want_runs {
                        runs.push((a, b));
                    }
                }
                a = b;
            }
            (pts, runs)
        })
        .collect();
    let total = parts.iter().map(|p| p.0.len()).sum();
    let mut pts = Vec::with_capacity(total);
    let mut runs = Vec::with_capacity(if want_runs { total } else { 0 });
    for (p, r) in parts {
        pts.extend_from_slice(&p);
        runs.extend_from_slice(&r);
    }
    (pts, runs)
}
