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

use super::finite_or_err;
use crate::cloud::{Point, PointCloud};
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

/// Down-samples `cloud`; see the module doc.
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
    let (pts, idx) = finite_or_err(cloud, "voxel grid")?;
    let n = pts.len();
    // Per-axis integer voxel coordinates, exactly as PCL computes them (f32 product, floor).
    let coords: Vec<[i64; 3]> = pts
        .par_iter()
        .with_min_len(8192)
        .map(|p| {
            let f = |v: f32| {
                let s = (v * inv).floor();
                if s.is_finite() && s.abs() < INDEX_LIMIT {
                    Some(s as i64)
                } else {
                    None
                }
            };
            match (f(p.x), f(p.y), f(p.z)) {
                (Some(a), Some(b), Some(c)) => Ok([a, b, c]),
                _ => Err(()),
            }
        })
        .collect::<std::result::Result<_, ()>>()
        .map_err(|_| {
            let max_abs = pts
                .iter()
                .flat_map(|p| [p.x.abs(), p.y.abs(), p.z.abs()])
                .fold(0.0f32, f32::max);
            CloudError::VoxelIndexOverflow { leaf, max_abs }
        })?;
    let (lo, hi) = coords
        .iter()
        .fold(([i64::MAX; 3], [i64::MIN; 3]), |(mut lo, mut hi), c| {
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
            (lo, hi)
        });
    let span: [u128; 3] = [0, 1, 2].map(|a| (hi[a] - lo[a]) as u128 + 1);
    let idx_bits = bits_for(n as u128);
    let cells = span[0]
        .checked_mul(span[1])
        .and_then(|v| v.checked_mul(span[2]));
    // Groups of input positions (indices into `pts`), one group per voxel, in PCL's order.
    let order: Vec<u32> = match cells.map(|c| bits_for(c) + idx_bits) {
        Some(b) if b <= 64 => {
            let (sx, sy) = (span[0] as u64, span[1] as u64);
            let mut keys: Vec<u64> = coords
                .par_iter()
                .enumerate()
                .with_min_len(8192)
                .map(|(i, c)| {
                    let lin = (c[2] - lo[2]) as u64 * sy * sx
                        + (c[1] - lo[1]) as u64 * sx
                        + (c[0] - lo[0]) as u64;
                    (lin << idx_bits) | i as u64
                })
                .collect();
            radix_sort_u64(&mut keys, b);
            let mask = (1u64 << idx_bits) - 1;
            keys.iter().map(|k| (k & mask) as u32).collect()
        }
        _ => {
            let mut o: Vec<u32> = (0..n as u32).collect();
            o.par_sort_unstable_by_key(|&i| {
                let c = coords[i as usize];
                (c[2], c[1], c[0], i)
            });
            o
        }
    };
    // Run boundaries.
    let mut starts = Vec::new();
    for (j, w) in order.windows(2).enumerate() {
        if coords[w[0] as usize] != coords[w[1] as usize] {
            starts.push(j + 1);
        }
    }
    starts.insert(0, 0);
    starts.push(n);
    let runs: Vec<(usize, usize)> = starts
        .windows(2)
        .map(|w| (w[0], w[1]))
        .filter(|(a, b)| b - a >= params.min_points)
        .collect();
    let out_points: Vec<Point> = runs
        .par_iter()
        .with_min_len(256)
        .map(|&(a, b)| {
            let s = order[a..b].iter().fold(Vector3::<f64>::zeros(), |s, &i| {
                s + pts[i as usize].coords.cast::<f64>()
            });
            Point::from((s / (b - a) as f64).cast::<f32>())
        })
        .collect();
    let orig = |i: u32| idx[i as usize];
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

/// Bits needed to represent values `0..count`.
fn bits_for(count: u128) -> u32 {
    if count <= 1 {
        0
    } else {
        128 - (count - 1).leading_zeros()
    }
}

/// LSD radix sort of `v`, whose values use at most `bits` low bits; 11-bit digits, passes over
/// constant digits skipped.
fn radix_sort_u64(v: &mut Vec<u64>, bits: u32) {
    const D: u32 = 11;
    const B: usize = 1 << D;
    let passes = bits.div_ceil(D);
    let mut hist = vec![[0usize; B]; passes as usize];
    for &x in v.iter() {
        for p in 0..passes as usize {
            hist[p][((x >> (p as u32 * D)) as usize) & (B - 1)] += 1;
        }
    }
    let mut buf = vec![0u64; v.len()];
    for (p, h) in hist.iter().enumerate() {
        if h.iter().any(|&c| c == v.len()) {
            continue; // every value has the same digit here
        }
        let mut off = [0usize; B];
        let mut acc = 0;
        for d in 0..B {
            off[d] = acc;
            acc += h[d];
        }
        let shift = p as u32 * D;
        for &x in v.iter() {
            let d = ((x >> shift) as usize) & (B - 1);
            buf[off[d]] = x;
            off[d] += 1;
        }
        std::mem::swap(v, &mut buf);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radix_sort_matches_std() {
        let mut s = 12345u64;
        let mut v: Vec<u64> = (0..50_000)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                s & ((1 << 40) - 1)
            })
            .collect();
        let mut w = v.clone();
        w.sort_unstable();
        radix_sort_u64(&mut v, 40);
        assert_eq!(v, w);
    }

    #[test]
    fn bits() {
        assert_eq!(bits_for(1), 0);
        assert_eq!(bits_for(2), 1);
        assert_eq!(bits_for(1024), 10);
        assert_eq!(bits_for(1025), 11);
    }
}
