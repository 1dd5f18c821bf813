//! The one kd-tree every neighbour query in binpick goes through (kiddo 6's `ImmutableKdTree`).
//!
//! Results are deterministic: neighbours are returned sorted by `(squared distance, index)`, so
//! ties never depend on traversal order or thread count. Radii are given in metres (not squared).

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::cloud::{Point, is_finite};
use crate::error::{CloudError, Result};

/// One neighbour of a query: the index into the points the tree was built from, and the squared
/// distance in m².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index into the slice given to [`KdTree::build`].
    pub index: u32,
    /// Squared Euclidean distance, m².
    pub dist2: f32,
}

/// A static 3-D kd-tree over a slice of finite points.
pub struct KdTree {
    tree: ImmutableKdTree<f32, 3>,
    points: Vec<[f32; 3]>,
    len: usize,
}

impl std::fmt::Debug for KdTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTree").field("len", &self.len).finish()
    }
}

fn sort_neighbours(v: &mut [Neighbour]) {
    v.sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
}

impl KdTree {
    /// Builds the tree. Every point must be finite (drop NaN first, e.g. with
    /// [`PointCloud::without_non_finite`](crate::PointCloud::without_non_finite)); at most
    /// `u32::MAX` points.
    pub fn build(points: &[Point]) -> Result<Self> {
        if points.is_empty() {
            return Err(CloudError::EmptyCloud {
                op: "kd-tree",
                total: 0,
            });
        }
        if let Some(i) = points.iter().position(|p| !is_finite(p)) {
            return Err(CloudError::param(
                "points",
                format!("point {i} = {:?}", points[i].coords.as_slice()),
                "kd-tree input must be finite",
            ));
        }
        if points.len() > u32::MAX as usize {
            return Err(CloudError::param(
                "points",
                points.len(),
                "at most 2^32-1 points",
            ));
        }
        let raw: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::new_from_slice(&raw).map_err(|e| {
            CloudError::param(
                "points",
                points.len(),
                format!("kd-tree construction failed: {e}"),
            )
        })?;
        Ok(KdTree {
            tree,
            points: raw,
            len: points.len(),
        })
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` for a tree of no points (never: [`KdTree::build`] refuses empty input).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The `k` nearest points to `q` (fewer if the tree is smaller), nearest first, ties by index.
    /// A point of the tree queried at itself is its own first neighbour (distance 0).
    pub fn nearest_k(&self, q: &Point, k: usize) -> Vec<Neighbour> {
        let mut v = self.nearest_k_unsorted(q, k);
        sort_neighbours(&mut v);
        v
    }

    /// As [`KdTree::nearest_k`] but in no particular order (faster when order does not matter).
    /// The *set* returned is the same. With ties at the k-th distance, which of the tied points
    /// are included depends on the tree only, never on threads.
    pub fn nearest_k_unsorted(&self, q: &Point, k: usize) -> Vec<Neighbour> {
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .query(&[q.x, q.y, q.z])
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .unsorted()
            .execute()
            .into_iter()
            .map(|r| Neighbour {
                index: r.item,
                dist2: r.distance,
            })
            .collect()
    }

    /// All points within `radius` metres of `q` (inclusive), nearest first, ties by index.
    pub fn within_radius(&self, q: &Point, radius: f32) -> Vec<Neighbour> {
        let mut v = self.within_radius_unsorted(q, radius);
        sort_neighbours(&mut v);
        v
    }

    /// As [`KdTree::within_radius`], in no particular order.
    pub fn within_radius_unsorted(&self, q: &Point, radius: f32) -> Vec<Neighbour> {
        self.tree
            .query(&[q.x, q.y, q.z])
            .within::<SquaredEuclidean<f32>>(radius * radius)
            .unsorted()
            .execute()
            .into_iter()
            .map(|r| Neighbour {
                index: r.item,
                dist2: r.distance,
            })
            .collect()
    }

    /// At most `k` nearest points within `radius` metres, nearest first (PCL's radius search
    /// with `max_nn`).
    pub fn nearest_k_within(&self, q: &Point, k: usize, radius: f32) -> Vec<Neighbour> {
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else {
            return Vec::new();
        };
        let mut v: Vec<Neighbour> = self
            .tree
            .query(&[q.x, q.y, q.z])
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .within(radius * radius)
            .unsorted()
            .execute()
            .into_iter()
            .map(|r| Neighbour {
                index: r.item,
                dist2: r.distance,
            })
            .collect();
        sort_neighbours(&mut v);
        v
    }

    /// Number of points within `radius` metres of `q` (inclusive).
    pub fn count_within(&self, q: &Point, radius: f32) -> usize {
        self.within_radius_unsorted(q, radius).len()
    }
}

/// Below this many queries [`KdTree::map_nearest_k`] queries one by one.
const BATCH_MIN_QUERIES: usize = 4096;

impl KdTree {
    /// Calls `f(query_index, neighbours)` with the exact `k` nearest tree points of every query
    /// (in no particular order) and collects the results in query order. Parallel, and identical
    /// for any thread count.
    ///
    /// Faster than one [`KdTree::nearest_k_unsorted`] per query when the queries are many and
    /// clustered (a cloud against its own tree): queries are grouped into grid cells about one
    /// k-th-neighbour distance wide, one radius query per cell fetches a candidate set shared by
    /// the cell's queries, and each query selects its `k` nearest candidates. A selection is
    /// accepted only when its k-th distance ball lies inside the fetched ball (so no closer point
    /// can be missing); otherwise that query falls back to a direct k-NN query. Among points tied
    /// at the k-th distance the smaller indices are kept.
    pub fn map_nearest_k<T: Send>(
        &self,
        queries: &[Point],
        k: usize,
        f: impl Fn(usize, &[Neighbour]) -> T + Sync,
    ) -> Vec<T> {
        let k = k.min(self.len);
        let direct = |i: usize| f(i, &self.nearest_k_unsorted(&queries[i], k));
        if k == 0 || queries.len() < BATCH_MIN_QUERIES || queries.iter().any(|q| !is_finite(q)) {
            return (0..queries.len())
                .into_par_iter()
                .with_min_len(256)
                .map(direct)
                .collect();
        }
        // Typical k-th neighbour distance, from an evenly spaced sample of queries.
        let step = (queries.len() / 256).max(1);
        let mut dk: Vec<f32> = (0..queries.len())
            .step_by(step)
            .map(|i| {
                self.nearest_k_unsorted(&queries[i], k)
                    .iter()
                    .map(|n| n.dist2)
                    .fold(0.0f32, f32::max)
                    .sqrt()
            })
            .collect();
        dk.sort_by(f32::total_cmp);
        let d = dk[dk.len() / 2];
        let lo_hi = queries.iter().fold((f32::INFINITY, 0.0f32), |(lo, hi), q| {
            (
                lo.min(q.x.min(q.y).min(q.z)),
                hi.max(q.x.abs().max(q.y.abs()).max(q.z.abs())),
            )
        });
        if !(d.is_finite() && d > 0.0) || lo_hi.1 / d > 1e9 {
            return (0..queries.len())
                .into_par_iter()
                .with_min_len(256)
                .map(direct)
                .collect();
        }
        let cell = d;
        // Queries grouped by grid cell: packed (cell, query index) keys, radix-sorted.
        let coords: Vec<[i64; 3]> = queries
            .par_iter()
            .with_min_len(4096)
            .map(|q| [q.x, q.y, q.z].map(|v| crate::radix::floor_i64(v / cell)))
            .collect();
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
        let idx_bits = crate::radix::bits_for(queries.len() as u128);
        let key_bits = span[0]
            .checked_mul(span[1])
            .and_then(|v| v.checked_mul(span[2]))
            .map(|c| crate::radix::bits_for(c) + idx_bits);
        let Some(key_bits) = key_bits.filter(|&b| b <= 64) else {
            return (0..queries.len())
                .into_par_iter()
                .with_min_len(256)
                .map(direct)
                .collect();
        };
        let (sx, sy) = (span[0] as u64, span[1] as u64);
        let mut keys: Vec<u64> = coords
            .par_iter()
            .enumerate()
            .with_min_len(4096)
            .map(|(i, c)| {
                let lin = (c[2] - lo[2]) as u64 * sy * sx
                    + (c[1] - lo[1]) as u64 * sx
                    + (c[0] - lo[0]) as u64;
                (lin << idx_bits) | i as u64
            })
            .collect();
        crate::radix::radix_sort_u64_range(&mut keys, idx_bits, key_bits);
        let mask = (1u64 << idx_bits) - 1;
        let mut groups = Vec::new();
        let mut start = 0;
        for j in 1..=keys.len() {
            if j == keys.len() || keys[j - 1] >> idx_bits != keys[j] >> idx_bits {
                groups.push((start, j));
                start = j;
            }
        }
        let half_diag = 0.5 * cell * 3f32.sqrt();
        let per_group: Vec<Vec<(u32, T)>> = groups
            .par_iter()
            .with_min_len(16)
            .map(|&(a, b)| {
                let c0 = coords[(keys[a] & mask) as usize];
                let centre = Point::new(
                    (c0[0] as f32 + 0.5) * cell,
                    (c0[1] as f32 + 0.5) * cell,
                    (c0[2] as f32 + 0.5) * cell,
                );
                // The cell's first query is answered directly; its k-th distance sizes the
                // candidate ball for the others (local density).
                let q1 = (keys[a] & mask) as u32;
                let first = self.nearest_k_unsorted(&queries[q1 as usize], k);
                let r1 = first.iter().map(|n| n.dist2).fold(0.0f32, f32::max).sqrt();
                let mut out = Vec::with_capacity(b - a);
                out.push((q1, f(q1 as usize, &first)));
                if b - a == 1 {
                    return out;
                }
                let reach = half_diag + 1.4 * r1 + 1e-6;
                let cand = self.within_radius_unsorted(&centre, reach);
                let (mut xs, mut ys, mut zs) = (
                    Vec::with_capacity(cand.len()),
                    Vec::with_capacity(cand.len()),
                    Vec::with_capacity(cand.len()),
                );
                for n in &cand {
                    let p = self.points[n.index as usize];
                    xs.push(p[0]);
                    ys.push(p[1]);
                    zs.push(p[2]);
                }
                let mut d2s = vec![0.0f32; cand.len()];
                let mut sel: Vec<u64> = Vec::with_capacity(cand.len());
                let mut found: Vec<Neighbour> = Vec::with_capacity(k);
                let mut t2 = (1.2 * r1) * (1.2 * r1);
                out.extend(keys[a + 1..b].iter().map(|&key| {
                    let qi = (key & mask) as u32;
                    let q = &queries[qi as usize];
                    let slack = reach - (q - centre).norm();
                    if cand.len() >= k && slack > 0.0 {
                        for j in 0..d2s.len() {
                            let (dx, dy, dz) = (xs[j] - q.x, ys[j] - q.y, zs[j] - q.z);
                            d2s[j] = dx * dx + dy * dy + dz * dz;
                        }
                        // Keep the candidates under a threshold that adapts from query to
                        // query; widen it until k survive.
                        loop {
                            sel.clear();
                            // Keys (dist² bits, index): dist² >= 0, so its bits order like it.
                            sel.extend(
                                d2s.iter()
                                    .zip(&cand)
                                    .filter(|(d2, _)| **d2 <= t2)
                                    .map(|(d2, n)| ((d2.to_bits() as u64) << 32) | n.index as u64),
                            );
                            if sel.len() >= k || t2 > reach * reach {
                                break;
                            }
                            t2 *= 2.0;
                        }
                        if sel.len() >= k {
                            sel.select_nth_unstable(k - 1);
                            let kth2 = f32::from_bits((sel[k - 1] >> 32) as u32);
                            t2 = (kth2 * 1.44).max(f32::MIN_POSITIVE);
                            // Exact when the k-th ball lies inside the fetched ball (with a
                            // margin for rounding).
                            if kth2.sqrt() * (1.0 + 1e-5) + 1e-7 < slack {
                                found.clear();
                                found.extend(sel[..k].iter().map(|&s| Neighbour {
                                    index: s as u32,
                                    dist2: f32::from_bits((s >> 32) as u32),
                                }));
                                return (qi, f(qi as usize, &found));
                            }
                        }
                    }
                    (qi, direct(qi as usize))
                }));
                out
            })
            .collect();
        let mut out: Vec<Option<T>> = (0..queries.len()).map(|_| None).collect();
        for (qi, v) in per_group.into_iter().flatten() {
            out[qi as usize] = Some(v);
        }
        // ok: every query index appears in exactly one group.
        out.into_iter()
            .map(|v| v.unwrap_or_else(|| unreachable!()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_do_not_break_construction() {
        let pts = vec![Point::new(0.5, 0.5, 0.5); 1000];
        let t = KdTree::build(&pts).unwrap();
        assert_eq!(t.nearest_k(&Point::origin(), 10).len(), 10);
        assert_eq!(t.count_within(&Point::new(0.5, 0.5, 0.5), 0.0), 1000);
    }

    #[test]
    fn rejects_nan_and_empty() {
        assert!(KdTree::build(&[]).is_err());
        assert!(KdTree::build(&[Point::new(f32::NAN, 0.0, 0.0)]).is_err());
    }

    #[test]
    fn k_larger_than_tree_returns_all() {
        let pts: Vec<Point> = (0..5).map(|i| Point::new(i as f32, 0.0, 0.0)).collect();
        let t = KdTree::build(&pts).unwrap();
        let r = t.nearest_k(&Point::origin(), 50);
        assert_eq!(
            r.iter().map(|n| n.index).collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 4]
        );
        assert!(t.nearest_k(&Point::origin(), 0).is_empty());
    }
}
