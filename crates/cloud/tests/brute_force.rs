//! Differential tests against brute force on seeded random clouds (kiddo's kd_tree_fuzz style):
//! set BINPICK_TEST_SEED to replay a failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use std::collections::HashMap;

use binpick_cloud::filter::*;
use binpick_cloud::{KdTree, Point, PointCloud};
use common::*;

fn brute_knn(pts: &[Point], q: &Point, k: usize) -> Vec<(f32, u32)> {
    let mut d: Vec<(f32, u32)> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| ((p - q).norm_squared(), i as u32))
        .collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    d.truncate(k);
    d
}

#[test]
fn kdtree_knn_and_radius_match_brute_force() {
    let s = seed();
    let mut rng = Rng(s | 1);
    for round in 0..4 {
        let n = [50, 500, 3000, 8000][round];
        let pts = random_cloud(&mut rng, n);
        let tree = KdTree::build(&pts).unwrap();
        for qi in 0..200 {
            let q = if qi % 2 == 0 {
                pts[qi * 7 % n]
            } else {
                Point::new(
                    rng.f32() * 2.0 - 1.0,
                    rng.f32() * 2.0 - 1.0,
                    rng.f32() * 2.0 - 1.0,
                )
            };
            for k in [1, 7, 31, 51] {
                let got = tree.nearest_k(&q, k);
                let want = brute_knn(&pts, &q, k);
                assert_eq!(got.len(), want.len(), "seed {s} n {n} k {k}");
                for (g, w) in got.iter().zip(&want) {
                    // Distances agree exactly; indices may differ only between equidistant points.
                    assert_eq!(g.dist2, w.0, "seed {s} n {n} k {k} q {q:?}");
                }
            }
            let r = 0.05 + rng.f32() * 0.1;
            let mut got: Vec<u32> = tree.within_radius(&q, r).iter().map(|n| n.index).collect();
            let mut want: Vec<u32> = pts
                .iter()
                .enumerate()
                .filter(|(_, p)| (*p - q).norm_squared() <= r * r)
                .map(|(i, _)| i as u32)
                .collect();
            got.sort_unstable();
            want.sort_unstable();
            assert_eq!(got, want, "seed {s} n {n} r {r}");
            assert_eq!(tree.count_within(&q, r), want.len());
        }
    }
}

#[test]
fn nearest_grid_matches_brute_force_and_the_kdtree() {
    let s = seed();
    let mut rng = Rng(s | 1);
    for round in 0..4 {
        let n = [50, 500, 3000, 8000][round];
        let mut pts = random_cloud(&mut rng, n);
        // Exact duplicates: the smallest index must win among them.
        for i in 0..n / 20 {
            pts[n - 1 - i] = pts[i * 3];
        }
        let tree = KdTree::build(&pts).unwrap();
        for cell in [0.003f32, 0.02, 0.1, 5.0] {
            let grid = binpick_cloud::nearest::NearestGrid::build(&pts, cell).unwrap();
            for qi in 0..150 {
                let q = if qi % 3 == 0 {
                    pts[qi * 7 % n]
                } else {
                    Point::new(
                        rng.f32() * 2.6 - 1.3,
                        rng.f32() * 2.6 - 1.3,
                        rng.f32() * 2.6 - 1.3,
                    )
                };
                let r = [0.0, 0.01, 0.05, 0.3, 4.0][qi % 5];
                let want = brute_knn(&pts, &q, 1)
                    .into_iter()
                    .find(|(d2, _)| *d2 <= r * r);
                let got = grid.nearest_within(&q, r).map(|nb| (nb.dist2, nb.index));
                assert_eq!(got, want, "seed {s} n {n} cell {cell} r {r} q {q:?}");
                if let Some((d2, _)) = got {
                    assert_eq!(tree.nearest_one(&q).dist2, d2, "seed {s} n {n}");
                }
            }
        }
    }
}

fn brute_voxel(pts: &[Point], leaf: f32, min_points: usize) -> Vec<[f64; 3]> {
    let inv = 1.0f32 / leaf;
    let mut m: HashMap<(i64, i64, i64), (usize, [f64; 3])> = HashMap::new();
    for p in pts {
        let key = (
            (p.x * inv).floor() as i64,
            (p.y * inv).floor() as i64,
            (p.z * inv).floor() as i64,
        );
        let e = m.entry(key).or_insert((0, [0.0; 3]));
        e.0 += 1;
        for k in 0..3 {
            e.1[k] += p[k] as f64;
        }
    }
    let mut v: Vec<((i64, i64, i64), [f64; 3])> = m
        .into_iter()
        .filter(|(_, (c, _))| *c >= min_points)
        .map(|(k, (c, s))| ((k.2, k.1, k.0), s.map(|x| x / c as f64)))
        .collect();
    v.sort_by_key(|e| e.0);
    v.into_iter().map(|e| e.1).collect()
}

#[test]
fn voxel_grid_matches_brute_force_hash_map() {
    let s = seed();
    let mut rng = Rng(s ^ 0xabcdef);
    for (n, leaf, minp) in [
        (2000, 0.1f32, 1),
        (20000, 0.013, 1),
        (20000, 0.05, 3),
        (5000, 0.0007, 1),
    ] {
        let pts = random_cloud(&mut rng, n);
        let got = voxel_grid(
            &PointCloud::from_points(pts.clone()),
            &VoxelGrid {
                leaf,
                min_points: minp,
            },
        )
        .unwrap();
        let want = brute_voxel(&pts, leaf, minp);
        assert_eq!(got.len(), want.len(), "seed {s} leaf {leaf}");
        for (g, w) in got.points.iter().zip(&want) {
            for k in 0..3 {
                assert!(
                    (g[k] as f64 - w[k]).abs() < 1e-6,
                    "seed {s} leaf {leaf}: {g:?} vs {w:?}"
                );
            }
        }
    }
}

/// Every way the voxel grid computes and sorts its keys, against the hash map: clouds large
/// enough for the bucketed sort, dense and with NaN points (the gathered path), near the origin
/// (float floors) and 50 km from it (integer floors), grids of under 2^32 voxels (u32
/// indices), of more (u64 keys) and of more than 64 bits with the point index (tuples).
#[test]
fn voxel_grid_matches_brute_force_on_every_key_path() {
    let s = seed();
    let mut rng = Rng(s ^ 0x70c5e1);
    // (points, leaf, offset of the cloud, half-extent, NaN fraction)
    let cases = [
        (150_000, 0.01f32, [0.0f32; 3], 1.0f32, 0.0f32),
        (150_000, 0.01, [0.3, -0.2, 0.1], 1.0, 0.1),
        (120_000, 0.01, [50_000.0, -50_000.0, 50_000.0], 1.0, 0.0),
        (120_000, 0.01, [50_000.0, -50_000.0, 50_000.0], 1.0, 0.05),
        (120_000, 0.01, [0.0; 3], 40.0, 0.0),
        (100_000, 0.01, [0.0; 3], 40.0, 0.1),
        (100_000, 0.0005, [0.0; 3], 1000.0, 0.0),
    ];
    for (n, leaf, off, half, nan) in cases {
        let pts: Vec<Point> = random_cloud(&mut rng, n)
            .into_iter()
            .map(|p| {
                if rng.f32() < nan {
                    Point::new(f32::NAN, 0.0, f32::NAN)
                } else {
                    Point::new(
                        off[0] + p.x * half,
                        off[1] + p.y * half,
                        off[2] + p.z * half,
                    )
                }
            })
            .collect();
        let finite: Vec<Point> = pts
            .iter()
            .copied()
            .filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            .collect();
        let got = voxel_grid(
            &PointCloud::from_points(pts),
            &VoxelGrid {
                leaf,
                min_points: 1,
            },
        )
        .unwrap();
        let want = brute_voxel(&finite, leaf, 1);
        let case = format!("seed {s} n {n} leaf {leaf} offset {off:?} half {half} nan {nan}");
        assert_eq!(got.len(), want.len(), "{case}");
        for (g, w) in got.points.iter().zip(&want) {
            for k in 0..3 {
                let tol = 1e-6 * w[k].abs().max(1.0);
                assert!((g[k] as f64 - w[k]).abs() < tol, "{case}: {g:?} vs {w:?}");
            }
        }
    }
}

#[test]
fn sor_matches_brute_force() {
    let s = seed();
    let mut rng = Rng(s ^ 0x5eed);
    for (n, k, std) in [
        (1500, 10, 1.0f32),
        (3000, 50, 1.0),
        (3000, 8, 0.3),
        (800, 30, -0.5),
    ] {
        let pts = random_cloud(&mut rng, n);
        let mean: Vec<f64> = pts
            .iter()
            .map(|q| {
                let nb = brute_knn(&pts, q, k + 1);
                nb.iter().map(|(d, _)| (*d as f64).sqrt()).sum::<f64>() / k as f64
            })
            .collect();
        let m = mean.iter().map(|&v| v as f32 as f64).sum::<f64>() / n as f64;
        let var = mean
            .iter()
            .map(|&v| (v as f32 as f64 - m).powi(2))
            .sum::<f64>()
            / (n as f64 - 1.0);
        let thr = m + std as f64 * var.sqrt();
        let want: Vec<usize> = (0..n).filter(|&i| mean[i] as f32 as f64 <= thr).collect();
        let got = statistical_outlier_indices(
            &PointCloud::from_points(pts.clone()),
            &StatisticalOutlier {
                k,
                std_mul: std,
                negative: false,
            },
        )
        .unwrap();
        // Points within float rounding of the threshold may fall either way; none else may differ.
        let diff: Vec<usize> = got
            .iter()
            .filter(|i| !want.contains(i))
            .chain(want.iter().filter(|i| !got.contains(i)))
            .copied()
            .collect();
        for i in &diff {
            assert!(
                (mean[*i] - thr).abs() < 1e-6,
                "seed {s} k {k}: point {i} mean {} thr {thr}",
                mean[*i]
            );
        }
    }
}

#[test]
fn radius_outlier_matches_brute_force() {
    let s = seed();
    let mut rng = Rng(s ^ 0x7777);
    let pts = random_cloud(&mut rng, 4000);
    for (r, m) in [(0.02f32, 3usize), (0.05, 10), (0.1, 40)] {
        let want: Vec<usize> = (0..pts.len())
            .filter(|&i| {
                pts.iter()
                    .filter(|p| (*p - pts[i]).norm_squared() <= r * r)
                    .count()
                    > m
            })
            .collect();
        let got = radius_outlier_indices(
            &PointCloud::from_points(pts.clone()),
            &RadiusOutlier {
                radius: r,
                min_neighbors: m,
                negative: false,
            },
        )
        .unwrap();
        assert_eq!(got, want, "seed {s} r {r} m {m}");
    }
}

#[test]
fn batched_knn_matches_brute_force_on_and_off_the_tree_points() {
    let s = seed();
    let mut rng = Rng(s ^ 0xbadc0de);
    // Clustered points plus 10 % uniform noise: dense cells take the grid path, sparse ones the
    // kd-tree fallback.
    let pts = random_cloud(&mut rng, 12_000);
    let tree = KdTree::build(&pts).unwrap();
    let off: Vec<Point> = pts
        .iter()
        .map(|p| Point::new(p.x + 0.003, p.y - 0.002, p.z + 0.001))
        .collect();
    for queries in [&pts, &off] {
        for k in [5usize, 30, 51] {
            let got = tree.map_nearest_k(queries, k, |i, nb| {
                let mut d: Vec<f32> = nb.iter().map(|n| n.dist2).collect();
                d.sort_by(f32::total_cmp);
                // Every reported neighbour's distance is its true distance.
                for n in nb {
                    assert_eq!(
                        n.dist2,
                        (pts[n.index as usize] - queries[i]).norm_squared(),
                        "seed {s}"
                    );
                }
                d
            });
            for (i, q) in queries.iter().enumerate().step_by(7) {
                let want: Vec<f32> = brute_knn(&pts, q, k).iter().map(|w| w.0).collect();
                assert_eq!(got[i], want, "seed {s} k {k} query {i}");
            }
        }
    }
}

/// The float floor holds `round(t) + 2^22` in a mantissa, which overflows into the exponent
/// where `t` rounds to `2^22`: scaled coordinates in `[2^22 - 0.5, 2^22)` were given a wrapped
/// voxel index (found by the floor's unit test before it landed in a release). The float path
/// now stops at `2^22 - 1`; a cloud straddling that bound matches the hash map.
#[test]
fn regression_voxel_float_floor_near_two_to_the_22() {
    let edge = 4_194_304.0f32; // 2^22
    let mut pts = Vec::new();
    for k in 0..400 {
        let off = 0.25 * (k % 16) as f32; // f32 steps here are 0.25 or 0.5
        let y = (k / 16) as f32 * 0.3;
        pts.push(Point::new(edge - 4.0 + off, y, 1.0));
        pts.push(Point::new(-(edge - 4.0 + off), -y, 2.0));
    }
    for leaf in [1.0f32, 0.5] {
        let got = voxel_grid(
            &PointCloud::from_points(pts.clone()),
            &VoxelGrid {
                leaf,
                min_points: 1,
            },
        )
        .unwrap();
        let want = brute_voxel(&pts, leaf, 1);
        assert_eq!(got.len(), want.len(), "leaf {leaf}");
        for (g, w) in got.points.iter().zip(&want) {
            for k in 0..3 {
                let tol = 1e-6 * w[k].abs().max(1.0);
                assert!(
                    (g[k] as f64 - w[k]).abs() < tol,
                    "leaf {leaf}: {g:?} vs {w:?}"
                );
            }
        }
    }
}
