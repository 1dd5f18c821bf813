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
        .map(|c| chunk_bounds(&pts[c * CHUNK..((c + 1) * CHUNK).min(n_all)]))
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
    let want_runs = cloud.normals.is_some()
        || cloud.colors.is_some()
        || cloud.curvature.is_some()
        || cloud.intensity.is_some();
    // A cloud with non-finite points (an organized scan) is compacted once, in parallel, so
    // that every later pass reads a dense slice; `finite` maps the compact positions back to
    // the input's, for the attributes. A dense cloud is used as it is (no copy).
    let (compact, finite): (Option<Vec<Point>>, Option<Vec<u32>>) = if dense {
        (None, None)
    } else {
        let parts: Vec<(Vec<Point>, Vec<u32>)> = (0..n_all.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let s = c * CHUNK;
                let (mut p, mut f) = (Vec::new(), Vec::new());
                for (j, q) in pts[s..(s + CHUNK).min(n_all)].iter().enumerate() {
                    if is_finite(q) {
                        p.push(*q);
                        if want_runs {
                            f.push((s + j) as u32);
                        }
                    }
                }
                (p, f)
            })
            .collect();
        let (p, f): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
        (Some(p.concat()), want_runs.then(|| f.concat()))
    };
    let pts: &[Point] = compact.as_deref().unwrap_or(pts);
    let n = pts.len();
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
    let centroid = |i: usize| pts[i].coords.cast::<f64>();
    let (order, out_points, runs): (Vec<u64>, Vec<Point>, Vec<(usize, usize)>) = match cells
        .map(|c| crate::radix::bits_for(c) + idx_bits)
    {
        Some(b) if b <= 64 => {
            let (sx, sy) = (span[0] as u64, span[1] as u64);
            // Within 2^22 - 1 voxels of the origin (8 km at 2 mm), a grid of at most 2^32 voxels
            // takes its floors in float arithmetic (`lin32_small`), which vectorises; `lin`,
            // the integer floor, does the rest.
            let small = (0..3).all(|k| {
                (bmin[k] * inv).abs() < crate::radix::SMALL
                    && (bmax[k] * inv).abs() < crate::radix::SMALL
            });
            let lin = |p: &Point| -> u64 {
                let c = cell(p);
                (c[2] - lo[2]) as u64 * sy * sx + (c[1] - lo[1]) as u64 * sx + (c[0] - lo[0]) as u64
            };
            // For the grids of at most 2^32 voxels (u32 indices).
            let (sx32, syx32) = (sx as u32, (sx * sy) as u32);
            let mut keys = if b - idx_bits <= 32 {
                // Each point's voxel once, in 4 bytes (the sort's two passes read it).
                let mut v = vec![0u32; n];
                v.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
                    let src = &pts[c * CHUNK..c * CHUNK + out.len()];
                    if small {
                        lin32_small(src, inv, lo, sx32, syx32, out);
                    } else {
                        for (o, p) in out.iter_mut().zip(src) {
                            *o = lin(p) as u32;
                        }
                    }
                });
                crate::radix::sorted_keys(
                    n,
                    |i| ((v[i] as u64) << idx_bits) | i as u64,
                    idx_bits,
                    b,
                )
            } else {
                crate::radix::sorted_keys(n, |i| (lin(&pts[i]) << idx_bits) | i as u64, idx_bits, b)
            };
            let mask = (1u64 << idx_bits) - 1;
            let (pts_out, runs) = reduce_groups(
                n,
                |j| keys[j] >> idx_bits,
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
                let c = cell(&pts[i as usize]);
                (c[2], c[1], c[0])
            };
            let mut o: Vec<u32> = (0..n as u32).collect();
            o.par_sort_unstable_by_key(|&i| (key(i), i));
            let (pts_out, runs) = reduce_groups(
                n,
                |j| key(o[j]),
                |j| centroid(o[j] as usize),
                params.min_points,
                want_runs,
            );
            (o.into_iter().map(u64::from).collect(), pts_out, runs)
        }
    };
    let orig = |i: u64| orig(i as usize);
    let avg_f32 = |v: &Vec<f32>| -> Vec<f32> {
        runs.par_iter()
            .with_min_len(4096)
            .map(|&(a, b)| {
                (order[a..b].iter().map(|&i| v[orig(i)] as f64).sum::<f64>() / (b - a) as f64)
                    as f32
            })
            .collect()
    };
    let normals = cloud.normals.as_ref().map(|nr| {
        runs.par_iter()
            .with_min_len(4096)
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
        runs.par_iter()
            .with_min_len(4096)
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

/// `out[i]` = the linear voxel index of `pts[i]` (x fastest), for a grid of at most 2^32
/// voxels whose scaled coordinates are below [`crate::radix::SMALL`], with `lo` the grid's
/// first voxel. Float and bit arithmetic only ([`crate::radix::floor_biased`]), four points at
/// a time, so that it vectorises on baseline x86-64; the floors equal
/// [`crate::radix::floor_i64`]'s.
fn lin32_small(pts: &[Point], inv: f32, lo: [i64; 3], sx: u32, syx: u32, out: &mut [u32]) {
    // The floor's bias 2^22 and the grid's origin, taken off in one subtraction.
    let base = lo.map(|l| ((1i64 << 22) + l) as u32);
    let cell = |t: f32, k: usize| -> u32 { crate::radix::floor_biased(t).wrapping_sub(base[k]) };
    let lin = |c: [u32; 3]| {
        c[2].wrapping_mul(syx)
            .wrapping_add(c[1].wrapping_mul(sx))
            .wrapping_add(c[0])
    };
    let mut quads = pts.chunks_exact(4);
    let mut outs = out.chunks_exact_mut(4);
    for (q, o) in (&mut quads).zip(&mut outs) {
        let mut c = [[0u32; 4]; 3];
        for (k, ck) in c.iter_mut().enumerate() {
            let v = [q[0][k], q[1][k], q[2][k], q[3][k]];
            for l in 0..4 {
                ck[l] = cell(v[l] * inv, k);
            }
        }
        for l in 0..4 {
            o[l] = lin([c[0][l], c[1][l], c[2][l]]);
        }
    }
    for (o, p) in outs.into_remainder().iter_mut().zip(quads.remainder()) {
        *o = lin([0, 1, 2].map(|k| cell(p[k] * inv, k)));
    }
}

/// The bounds of the finite points of `pts`, and whether all are finite. Four points at a time
/// in twelve lanes with branch-free comparisons, so that it vectorises; a slice with a
/// non-finite coordinate is done again one point at a time.
fn chunk_bounds(pts: &[Point]) -> ([f32; 3], [f32; 3], bool) {
    // `v * 0` is 0 for a finite v and NaN otherwise, so `bad` ends NaN when any point is not
    // finite; `if v < lo` is `minps`'s own rule.
    let (mut lo, mut hi, mut bad) = ([f32::INFINITY; 12], [f32::NEG_INFINITY; 12], [0f32; 12]);
    let quads = pts.chunks_exact(4);
    let rest = quads.remainder();
    for q in quads {
        let v = [
            q[0].x, q[0].y, q[0].z, q[1].x, q[1].y, q[1].z, q[2].x, q[2].y, q[2].z, q[3].x, q[3].y,
            q[3].z,
        ];
        for j in 0..12 {
            bad[j] += v[j] * 0.0;
            lo[j] = if v[j] < lo[j] { v[j] } else { lo[j] };
            hi[j] = if v[j] > hi[j] { v[j] } else { hi[j] };
        }
    }
    for p in rest {
        for j in 0..3 {
            bad[j] += p[j] * 0.0;
            lo[j] = if p[j] < lo[j] { p[j] } else { lo[j] };
            hi[j] = if p[j] > hi[j] { p[j] } else { hi[j] };
        }
    }
    if bad.iter().sum::<f32>() == 0.0 {
        let fold = |v: &[f32; 12], f: fn(f32, f32) -> f32| {
            [0, 1, 2].map(|k| f(f(v[k], v[k + 3]), f(v[k + 6], v[k + 9])))
        };
        return (fold(&lo, f32::min), fold(&hi, f32::max), true);
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in pts.iter().filter(|p| is_finite(p)) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi, false)
}

/// The centroids of the groups of equal neighbours among sorted positions `0..n` (`group(j)`
/// is position j's voxel; `point(j)` its point in f64) that have at least `min_points`
/// members, in order, each summed in input order; and, when `want_runs`, those groups as
/// `start..end` ranges (for the attributes).
///
/// One pass: fixed chunks of positions in parallel, each starting at the first group that
/// begins inside it and finishing the group it ends in, so the result does not depend on the
/// thread count. (It replaced a list of cuts, a list of ranges and a centroid pass: on sparse
/// clouds, about a point a voxel, those buffers cost as much as the sort.)
fn reduce_groups<G: PartialEq>(
    n: usize,
    group: impl Fn(usize) -> G + Sync,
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
            if a > 0 && a < end {
                let before = group(a - 1);
                while a < end && group(a) == before {
                    a += 1;
                }
            }
            let mut pts = Vec::with_capacity((end - a) / 2 + 1);
            let mut runs = Vec::new();
            while a < end {
                // From +0, as PCL sums (a lone -0 coordinate stays +0).
                let mut s = Vector3::zeros() + point(a);
                let g = group(a);
                let mut b = a + 1;
                while b < n && group(b) == g {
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
