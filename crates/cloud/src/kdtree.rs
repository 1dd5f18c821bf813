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

impl From<kiddo::QueryResultItem<(), u32, f32>> for Neighbour {
    fn from(r: kiddo::QueryResultItem<(), u32, f32>) -> Self {
        Neighbour {
            index: r.item,
            dist2: r.distance,
        }
    }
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

    /// The nearest point to `q` (no allocation; for per-point loops such as ICP).
    pub fn nearest_one(&self, q: &Point) -> Neighbour {
        let r = self
            .tree
            .query(&[q.x, q.y, q.z])
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        Neighbour {
            index: r.item,
            dist2: r.distance,
        }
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
            .map(Neighbour::from)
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
            .map(Neighbour::from)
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
            .map(Neighbour::from)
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
        let qkeys = grid.sorted_keys(queries.len(), |i| {
            let q = queries[i];
            [q.x, q.y, q.z]
        });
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
                let c = grid.coords_of(qkeys[a] >> grid.qbits);
                let near = grid.block(c, 1);
                let mut far: Option<Block> = None; // 5x5x5, built when a query needs it
                let mut scratch = Scratch {
                    d2s: Vec::new(),
                    sel: Vec::new(),
                    t2: f32::INFINITY,
                };
                let mut found: Vec<Neighbour> = Vec::with_capacity(k);
                qkeys[a..b]
                    .iter()
                    .map(|&key| {
                        let qi = (key & qmask) as u32;
                        let q = &queries[qi as usize];
                        let mut ok = grid.select(&near, q, k, &mut scratch);
                        if !ok {
                            let far = far.get_or_insert_with(|| grid.block(c, 2));
                            let saved = scratch.t2;
                            ok = grid.select(far, q, k, &mut scratch);
                            scratch.t2 = saved;
                        }
                        if ok {
                            found.clear();
                            found.extend(scratch.sel[..k].iter().map(|&s| Neighbour {
                                index: grid.ids[(s & 0xffff_ffff) as usize],
                                dist2: f32::from_bits((s >> 32) as u32),
                            }));
                            (qi, f(qi as usize, &found))
                        } else {
                            (qi, direct(qi as usize))
                        }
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

/// The cells within `r` of a query's cell: runs of sorted positions and the block's faces.
struct Block {
    runs: Vec<(usize, usize)>,
    total: usize,
    lo: [f32; 3],
    hi: [f32; 3],
}

/// Per-thread buffers of the grid selection; `t2` is the adaptive distance² threshold.
struct Scratch {
    d2s: Vec<f32>,
    sel: Vec<u64>,
    t2: f32,
}

/// A uniform grid over the tree's points, sorted by cell, as structure of arrays.
struct Grid {
    cell: f32,
    lo: [i64; 3],
    span: [i64; 3],
    /// Bits of the query index packed below a query's cell key.
    qbits: u32,
    key_bits: u32,
    /// Distinct occupied cell keys, ascending, and where each cell's points start (one more
    /// entry than cells: the end).
    cells: Vec<u64>,
    starts: Vec<usize>,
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
            starts: Vec::new(),
            xs: Vec::new(),
            ys: Vec::new(),
            zs: Vec::new(),
            ids: Vec::new(),
        };
        let keys = g.sorted_keys(points.len(), |i| points[i]);
        let mask = (1u64 << pbits) - 1;
        for (i, k) in keys.iter().enumerate() {
            let c = k >> pbits;
            if g.cells.last() != Some(&c) {
                g.cells.push(c);
                g.starts.push(i);
            }
        }
        g.starts.push(keys.len());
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

    /// Keys `(cell << bits) | position` of points `point(0..n)`, sorted (`bits` is the current
    /// `qbits`).
    fn sorted_keys(&self, n: usize, point: impl Fn(usize) -> [f32; 3] + Sync) -> Vec<u64> {
        let bits = self.qbits;
        let key = |i: usize| {
            let p = point(i);
            let c = [0, 1, 2].map(|a| crate::radix::floor_i64(p[a] / self.cell) - self.lo[a]);
            (self.lin(c) << bits) | i as u64
        };
        crate::radix::sorted_keys(n, key, bits, bits + self.key_bits)
    }

    /// The `(2r+1)^3` cells around cell `c` (grid coordinates). For each `(dy, dz)` the cells
    /// `x-r..=x+r` are contiguous in sorted order, so the block is `(2r+1)^2` runs.
    fn block(&self, c: [i64; 3], r: i64) -> Block {
        let mut runs = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
        let mut from = 0usize; // runs come in ascending key order: search onward from the last
        for dz in -r..=r {
            for dy in -r..=r {
                let (y, z) = (c[1] + dy, c[2] + dz);
                if y < 0 || z < 0 || y >= self.span[1] || z >= self.span[2] {
                    continue;
                }
                let x0 = (c[0] - r).max(0);
                let x1 = (c[0] + r).min(self.span[0] - 1);
                let (run, next) = self.range_from(from, self.lin([x0, y, z]), self.lin([x1, y, z]));
                from = next;
                if run.0 < run.1 {
                    runs.push(run);
                }
            }
        }
        let total = runs.iter().map(|r| r.1 - r.0).sum();
        let lo = [0, 1, 2].map(|i| ((c[i] + self.lo[i] - r) as f32) * self.cell);
        let hi = [0, 1, 2].map(|i| ((c[i] + self.lo[i] + r + 1) as f32) * self.cell);
        Block {
            runs,
            total,
            lo,
            hi,
        }
    }

    /// Selects the `k` nearest block points of `q` into `s.sel[..k]` as keys
    /// `(dist² bits << 32) | position`; `false` when the block cannot certify them (the k-th
    /// ball would reach past its faces).
    fn select(&self, b: &Block, q: &Point, k: usize, s: &mut Scratch) -> bool {
        let margin = (0..3)
            .map(|i| (q[i] - b.lo[i]).min(b.hi[i] - q[i]))
            .fold(f32::INFINITY, f32::min);
        if b.total < k || margin <= 0.0 {
            return false;
        }
        s.d2s.clear();
        for &(r0, r1) in &b.runs {
            let (xs, ys, zs) = (&self.xs[r0..r1], &self.ys[r0..r1], &self.zs[r0..r1]);
            s.d2s.extend(xs.iter().zip(ys).zip(zs).map(|((x, y), z)| {
                let (dx, dy, dz) = (x - q.x, y - q.y, z - q.z);
                dx * dx + dy * dy + dz * dz
            }));
        }
        let m2 = margin * margin;
        if !s.t2.is_finite() || s.t2 > m2 {
            s.t2 = m2;
        }
        loop {
            // Branch-free compaction of keys under the threshold: dist² >= 0, so its bits
            // order like it.
            s.sel.resize(b.total, 0);
            let (mut m, mut j) = (0usize, 0usize);
            for &(r0, r1) in &b.runs {
                for pos in r0..r1 {
                    let d2 = s.d2s[j];
                    s.sel[m] = ((d2.to_bits() as u64) << 32) | pos as u64;
                    m += (d2 <= s.t2) as usize;
                    j += 1;
                }
            }
            s.sel.truncate(m);
            if m >= k || s.t2 >= m2 {
                break;
            }
            s.t2 = (s.t2 * 2.0).min(m2);
        }
        if s.sel.len() < k {
            s.t2 = f32::INFINITY;
            return false;
        }
        s.sel.select_nth_unstable(k - 1);
        let kth2 = f32::from_bits((s.sel[k - 1] >> 32) as u32);
        s.t2 = (kth2 * 1.44).max(f32::MIN_POSITIVE);
        // Exact when the k-th ball stays inside the block (with a margin for rounding).
        kth2.sqrt() * (1.0 + 1e-5) + 1e-7 < margin
    }

    /// Positions `[start, end)` of the points in cells `first..=last` (linear keys), searching
    /// the cell index from entry `from` on (galloping); also the entry to continue from.
    fn range_from(&self, from: usize, first: u64, last: u64) -> ((usize, usize), usize) {
        let gallop = |from: usize, pred: &dyn Fn(u64) -> bool| -> usize {
            // First index >= from where pred fails (cells are sorted, pred is monotone).
            let (mut lo, mut step) = (from, 1usize);
            while lo + step <= self.cells.len() && pred(self.cells[lo + step - 1]) {
                lo += step;
                step *= 2;
            }
            let hi = (lo + step).min(self.cells.len());
            lo + self.cells[lo..hi].partition_point(|&c| pred(c))
        };
        let a = gallop(from, &|c| c < first);
        let b = gallop(a, &|c| c <= last);
        ((self.starts[a], self.starts[b]), b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_do_not_break_construction() {
        let pts = vec![Point::new(0.5, 0.5, 0.5); 1000];
        let Ok(t) = KdTree::build(&pts) else {
            panic!("build failed")
        };
        assert_eq!(t.nearest_k(&Point::origin(), 10).len(), 10);
        assert_eq!(t.count_within(&Point::new(0.5, 0.5, 0.5), 0.0), 1000);
    }

    #[test]
    fn nearest_one_agrees_with_nearest_k() {
        let pts: Vec<Point> = (0..500)
            .map(|i| Point::new((i * 37 % 101) as f32, (i * 53 % 97) as f32, (i % 7) as f32))
            .collect();
        let Ok(t) = KdTree::build(&pts) else {
            panic!("build failed")
        };
        for i in 0..200 {
            let q = Point::new(i as f32 * 0.37, i as f32 * 0.41, (i % 5) as f32 + 0.2);
            assert_eq!(t.nearest_one(&q).dist2, t.nearest_k(&q, 1)[0].dist2);
        }
    }

    #[test]
    fn rejects_nan_and_empty() {
        assert!(KdTree::build(&[]).is_err());
        assert!(KdTree::build(&[Point::new(f32::NAN, 0.0, 0.0)]).is_err());
    }

    #[test]
    fn k_larger_than_tree_returns_all() {
        let pts: Vec<Point> = (0..5).map(|i| Point::new(i as f32, 0.0, 0.0)).collect();
        let Ok(t) = KdTree::build(&pts) else {
            panic!("build failed")
        };
        let r = t.nearest_k(&Point::origin(), 50);
        assert_eq!(
            r.iter().map(|n| n.index).collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 4]
        );
        assert!(t.nearest_k(&Point::origin(), 0).is_empty());
    }
}
