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
    /// clustered (a cloud against its own tree, as SOR and normals do). The tree's points are
    /// bucketed into a grid of cells 1.5 typical k-th-neighbour distances wide (a radix sort);
    /// each query takes its candidates from the 3x3x3 cells around its own and selects the `k`
    /// nearest. The selection is accepted only when the k-th distance is smaller than the
    /// distance from the query to the block's faces, so no closer point can lie outside it;
    /// otherwise (sparse regions) the query goes to the kd-tree directly. Among points tied at
    /// the k-th distance the smaller indices are kept on the grid path.
    pub fn map_nearest_k<T: Send>(
        &self,
        queries: &[Point],
        k: usize,
        f: impl Fn(usize, &[Neighbour]) -> T + Sync,
    ) -> Vec<T> {
        let k = k.min(self.len);
        let direct = |i: usize| f(i, &self.nearest_k_unsorted(&queries[i], k));
        let all_direct = || {
            (0..queries.len())
                .into_par_iter()
                .with_min_len(256)
                .map(direct)
                .collect()
        };
        if k == 0 || queries.len() < BATCH_MIN_QUERIES || !queries.par_iter().all(is_finite) {
            return all_direct();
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
        let cell = 1.5 * dk[dk.len() / 2];
        let Some(grid) = Grid::new(&self.points, queries, cell) else {
            return all_direct();
        };
        // Queries grouped by cell.
        let qkeys = grid.sorted_keys(queries.par_iter().map(|q| [q.x, q.y, q.z]));
        let qmask = (1u64 << grid.qbits) - 1;
        let mut groups = Vec::new();
        let mut start = 0;
        for j in 1..=qkeys.len() {
            if j == qkeys.len() || qkeys[j - 1] >> grid.qbits != qkeys[j] >> grid.qbits {
                groups.push((start, j));
                start = j;
            }
        }
        let per_group: Vec<Vec<(u32, T)>> = groups
            .par_iter()
            .with_min_len(16)
            .map(|&(a, b)| {
                let lin = qkeys[a] >> grid.qbits;
                let c = grid.coords_of(lin);
                // Candidate runs: for each (dy, dz), cells x-1..=x+1 are contiguous.
                let mut runs: Vec<(usize, usize)> = Vec::with_capacity(9);
                for dz in -1i64..=1 {
                    for dy in -1i64..=1 {
                        let (y, z) = (c[1] + dy, c[2] + dz);
                        if y < 0 || z < 0 || y >= grid.span[1] || z >= grid.span[2] {
                            continue;
                        }
                        let x0 = (c[0] - 1).max(0);
                        let x1 = (c[0] + 1).min(grid.span[0] - 1);
                        let r = grid.range(grid.lin([x0, y, z]), grid.lin([x1, y, z]));
                        if r.0 < r.1 {
                            runs.push(r);
                        }
                    }
                }
                let total: usize = runs.iter().map(|r| r.1 - r.0).sum();
                // Faces of the 3x3x3 block, metres.
                let blo = [0, 1, 2].map(|i| ((c[i] + grid.lo[i] - 1) as f32) * cell);
                let bhi = [0, 1, 2].map(|i| ((c[i] + grid.lo[i] + 2) as f32) * cell);
                let mut d2s: Vec<f32> = Vec::with_capacity(total);
                let mut sel: Vec<u64> = Vec::with_capacity(total);
                let mut found: Vec<Neighbour> = Vec::with_capacity(k);
                let mut t2 = f32::INFINITY;
                qkeys[a..b]
                    .iter()
                    .map(|&key| {
                        let qi = (key & qmask) as u32;
                        let q = &queries[qi as usize];
                        let margin = (0..3)
                            .map(|i| (q[i] - blo[i]).min(bhi[i] - q[i]))
                            .fold(f32::INFINITY, f32::min);
                        if total >= k && margin > 0.0 {
                            d2s.clear();
                            for &(r0, r1) in &runs {
                                let (xs, ys, zs) =
                                    (&grid.xs[r0..r1], &grid.ys[r0..r1], &grid.zs[r0..r1]);
                                d2s.extend(xs.iter().zip(ys).zip(zs).map(|((x, y), z)| {
                                    let (dx, dy, dz) = (x - q.x, y - q.y, z - q.z);
                                    dx * dx + dy * dy + dz * dz
                                }));
                            }
                            if !t2.is_finite() {
                                t2 = margin * margin;
                            }
                            loop {
                                // Branch-free compaction of keys (dist² bits, position) under
                                // the threshold: dist² >= 0, so its bits order like it.
                                sel.resize(total, 0);
                                let (mut m, mut j) = (0usize, 0usize);
                                for &(r0, r1) in &runs {
                                    for pos in r0..r1 {
                                        let d2 = d2s[j];
                                        sel[m] = ((d2.to_bits() as u64) << 32) | pos as u64;
                                        m += (d2 <= t2) as usize;
                                        j += 1;
                                    }
                                }
                                sel.truncate(m);
                                if m >= k || t2 >= margin * margin {
                                    break;
                                }
                                t2 = (t2 * 2.0).min(margin * margin);
                            }
                            if sel.len() >= k {
                                sel.select_nth_unstable(k - 1);
                                let kth2 = f32::from_bits((sel[k - 1] >> 32) as u32);
                                t2 = (kth2 * 1.44).max(f32::MIN_POSITIVE);
                                // Exact when the k-th ball stays inside the block (with a margin
                                // for rounding).
                                if kth2.sqrt() * (1.0 + 1e-5) + 1e-7 < margin {
                                    found.clear();
                                    found.extend(sel[..k].iter().map(|&s| Neighbour {
                                        index: grid.ids[(s & 0xffff_ffff) as usize],
                                        dist2: f32::from_bits((s >> 32) as u32),
                                    }));
                                    return (qi, f(qi as usize, &found));
                                }
                            } else {
                                t2 = f32::INFINITY;
                            }
                        }
                        (qi, direct(qi as usize))
                    })
                    .collect()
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

/// A uniform grid over the tree's points, sorted by cell, as structure of arrays.
struct Grid {
    cell: f32,
    lo: [i64; 3],
    span: [i64; 3],
    /// Bits of the query index packed below a query's cell key.
    qbits: u32,
    key_bits: u32,
    /// Sorted cell keys of the tree points, one per point.
    cells: Vec<u64>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    ids: Vec<u32>,
}

impl Grid {
    /// `None` when the grid would not fit 64-bit keys (then the tree answers directly).
    fn new(points: &[[f32; 3]], queries: &[Point], cell: f32) -> Option<Grid> {
        if !(cell.is_finite() && cell > 0.0) {
            return None;
        }
        let fl = |v: f32| {
            let s = v / cell;
            (s.is_finite() && s.abs() < 1e15).then(|| crate::radix::floor_i64(s))
        };
        let mut lo = [i64::MAX; 3];
        let mut hi = [i64::MIN; 3];
        for p in points
            .iter()
            .copied()
            .chain(queries.iter().map(|q| [q.x, q.y, q.z]))
        {
            for i in 0..3 {
                let c = fl(p[i])?;
                lo[i] = lo[i].min(c);
                hi[i] = hi[i].max(c);
            }
        }
        let span = [0, 1, 2].map(|i| hi[i] - lo[i] + 1);
        let cells = (span[0] as u128)
            .checked_mul(span[1] as u128)?
            .checked_mul(span[2] as u128)?;
        let pbits = crate::radix::bits_for(points.len() as u128);
        let qbits = crate::radix::bits_for(queries.len() as u128);
        let key_bits = crate::radix::bits_for(cells);
        if key_bits + pbits.max(qbits) > 64 {
            return None;
        }
        let mut g = Grid {
            cell,
            lo,
            span,
            qbits: pbits,
            key_bits,
            cells: Vec::new(),
            xs: Vec::new(),
            ys: Vec::new(),
            zs: Vec::new(),
            ids: Vec::new(),
        };
        let keys = g.sorted_keys(points.par_iter().copied());
        let mask = (1u64 << pbits) - 1;
        g.cells = keys.par_iter().map(|k| k >> pbits).collect();
        g.ids = keys.par_iter().map(|k| (k & mask) as u32).collect();
        g.xs = g.ids.par_iter().map(|&i| points[i as usize][0]).collect();
        g.ys = g.ids.par_iter().map(|&i| points[i as usize][1]).collect();
        g.zs = g.ids.par_iter().map(|&i| points[i as usize][2]).collect();
        g.qbits = qbits;
        Some(g)
    }

    fn lin(&self, c: [i64; 3]) -> u64 {
        ((c[2] * self.span[1] + c[1]) * self.span[0] + c[0]) as u64
    }

    fn coords_of(&self, lin: u64) -> [i64; 3] {
        let l = lin as i64;
        [
            l % self.span[0],
            (l / self.span[0]) % self.span[1],
            l / (self.span[0] * self.span[1]),
        ]
    }

    /// Keys `(cell << bits) | position`, sorted, for points given in order (`bits` is the
    /// current `qbits`).
    fn sorted_keys(&self, pts: impl IndexedParallelIterator<Item = [f32; 3]>) -> Vec<u64> {
        let bits = self.qbits;
        let mut keys: Vec<u64> = pts
            .enumerate()
            .with_min_len(4096)
            .map(|(i, p)| {
                let c = [0, 1, 2].map(|a| crate::radix::floor_i64(p[a] / self.cell) - self.lo[a]);
                (self.lin(c) << bits) | i as u64
            })
            .collect();
        crate::radix::radix_sort_u64_range(&mut keys, bits, bits + self.key_bits);
        keys
    }

    /// Positions `[start, end)` of the points in cells `first..=last` (linear keys).
    fn range(&self, first: u64, last: u64) -> (usize, usize) {
        (
            self.cells.partition_point(|&c| c < first),
            self.cells.partition_point(|&c| c <= last),
        )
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
