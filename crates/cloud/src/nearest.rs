//! Gated nearest-neighbour queries on a dense grid: [`NearestGrid`].
//!
//! ICP asks, for every source point and every iteration, for the nearest target point *if it
//! lies within the correspondence gate*. A kd-tree answers the unbounded question and throws
//! the answer away when it is too far; for a query a few millimetres off a sheet-metal part it
//! backtracks through many leaves to do so. The grid buckets the target's points once into
//! cubic cells (a counting sort, cells in x-fastest order, so that a row of cells is one
//! contiguous run of points) and searches shells of cells outward from the query's cell until
//! no unvisited cell can hold a closer point, or none can lie within the gate. Within a shell,
//! a plane, row or cell whose gap to the query already exceeds the best distance so far (or
//! the gate) is skipped; a row's remaining cells are one run, scanned at once.

use crate::cloud::{Point, is_finite};
use crate::error::{CloudError, Result};
use crate::kdtree::Neighbour;

/// At most this many cells: a grid whose cell would give more is built with larger cells.
const MAX_CELLS: u64 = 1 << 22;

/// A static grid over finite points for exact nearest-within-radius queries.
///
/// ```
/// use binpick_cloud::{Point, nearest::NearestGrid};
///
/// let pts: Vec<Point> = (0..100).map(|i| Point::new(i as f32 * 0.001, 0.0, 0.0)).collect();
/// let grid = NearestGrid::build(&pts, 0.002)?;
/// let hit = grid.nearest_within(&Point::new(0.0101, 0.0005, 0.0), 0.001);
/// assert_eq!(hit.map(|n| n.index), Some(10));
/// assert!(grid.nearest_within(&Point::new(0.05, 0.01, 0.0), 0.005).is_none());
/// # Ok::<(), binpick_cloud::CloudError>(())
/// ```
#[derive(Debug, Clone)]
pub struct NearestGrid {
    origin: [f32; 3],
    cell: f32,
    /// A margin for rounding in the cell arithmetic (metres).
    slack: f32,
    n: [i64; 3],
    /// `starts[c]..starts[c + 1]` are cell `c`'s points in `xs`, `ys`, `zs` and `ids`.
    starts: Vec<u32>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    ids: Vec<u32>,
}

impl NearestGrid {
    /// Buckets `points` (all finite, at least one, at most `u32::MAX`) into cubic cells of
    /// `cell` metres, or larger ones when the points' box would need more than 4 M cells.
    /// A cell of two or three point spacings suits queries near the points.
    pub fn build(points: &[Point], cell: f32) -> Result<NearestGrid> {
        if points.is_empty() {
            return Err(CloudError::EmptyCloud {
                op: "nearest grid",
                total: 0,
            });
        }
        if !(cell.is_finite() && cell > 0.0) {
            return Err(CloudError::param(
                "cell",
                cell,
                "a grid's cell must be a positive finite number of metres",
            ));
        }
        if let Some(i) = points.iter().position(|p| !is_finite(p)) {
            return Err(CloudError::param(
                "points",
                format!("point {i} = {:?}", points[i].coords.as_slice()),
                "grid input must be finite",
            ));
        }
        if points.len() >= u32::MAX as usize {
            return Err(CloudError::param(
                "points",
                points.len(),
                "at most 2^32-2 points",
            ));
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        // In f64: the span of two finite f32 coordinates can overflow f32.
        let extent = [0, 1, 2].map(|a| hi[a] as f64 - lo[a] as f64);
        let count = |c: f64| -> [f64; 3] { extent.map(|e| (e / c).floor() + 1.0) };
        let mut c = cell as f64;
        while count(c).iter().product::<f64>() > MAX_CELLS as f64 {
            c *= 1.25;
        }
        let n = count(c).map(|v| v as i64);
        let cell = c as f32;
        let cells = (n[0] * n[1] * n[2]) as usize;
        let index_of = |p: &Point| -> usize {
            let k = [0, 1, 2].map(|a| (((p[a] - lo[a]) / cell) as i64).clamp(0, n[a] - 1));
            ((k[2] * n[1] + k[1]) * n[0] + k[0]) as usize
        };
        let mut starts = vec![0u32; cells + 1];
        let keys: Vec<usize> = points.iter().map(index_of).collect();
        for &k in &keys {
            starts[k + 1] += 1;
        }
        for i in 0..cells {
            starts[i + 1] += starts[i];
        }
        let mut fill: Vec<u32> = starts[..cells].to_vec();
        let mut xs = vec![0.0f32; points.len()];
        let mut ys = vec![0.0f32; points.len()];
        let mut zs = vec![0.0f32; points.len()];
        let mut ids = vec![0u32; points.len()];
        for (i, (&k, p)) in keys.iter().zip(points).enumerate() {
            let at = fill[k] as usize;
            fill[k] += 1;
            (xs[at], ys[at], zs[at]) = (p.x, p.y, p.z);
            ids[at] = i as u32;
        }
        Ok(NearestGrid {
            origin: lo,
            cell,
            slack: 1e-5 * cell
                + 4.0 * f32::EPSILON * extent.iter().fold(1.0f64, |m, &e| m.max(e)) as f32
                + 4.0 * f32::EPSILON * lo.iter().chain(&hi).fold(0.0f32, |m, v| m.max(v.abs())),
            n,
            starts,
            xs,
            ys,
            zs,
            ids,
        })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Never: [`NearestGrid::build`] refuses empty input.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The cell edge in metres (larger than asked when the box needed too many cells).
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// The nearest point to `q` within `radius` metres (inclusive), `None` when there is none
    /// (or `q` or `radius` is not finite). Among points at the same distance the smallest
    /// index wins, so the answer depends on the points only.
    pub fn nearest_within(&self, q: &Point, radius: f32) -> Option<Neighbour> {
        if !(radius.is_finite() && radius >= 0.0 && is_finite(q)) {
            return None;
        }
        let r2 = radius * radius;
        let q = [q.x, q.y, q.z];
        // The query's distance to the points' box: beyond the radius, nothing can be near.
        let out2: f32 = [0, 1, 2]
            .map(|a| {
                let hi = self.origin[a] + self.n[a] as f32 * self.cell;
                (self.origin[a] - q[a]).max(q[a] - hi).max(0.0).powi(2)
            })
            .iter()
            .sum();
        if out2.sqrt() > radius + self.slack {
            return None;
        }
        let cq = [0, 1, 2].map(|a| {
            let s = ((q[a] - self.origin[a]) / self.cell).floor();
            (s.clamp(-1.0, self.n[a] as f32)) as i64
        });
        let mut best = (f32::INFINITY, u32::MAX);
        let scan = |best: &mut (f32, u32), from: usize, to: usize| {
            let (xs, ys, zs) = (&self.xs[from..to], &self.ys[from..to], &self.zs[from..to]);
            for (i, ((x, y), z)) in xs.iter().zip(ys).zip(zs).enumerate() {
                let d = [x - q[0], y - q[1], z - q[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if d2 <= best.0 {
                    let id = self.ids[from + i];
                    if d2 < best.0 || id < best.1 {
                        *best = (d2, id);
                    }
                }
            }
        };
        // The squared gap from the query to cell `k`'s slab along axis `a` (0 inside it), less
        // the rounding margin: no point of the cell is nearer than the three gaps together.
        let gap2 = |a: usize, k: i64| -> f32 {
            let lo = self.origin[a] + k as f32 * self.cell;
            let g = (lo - q[a]).max(q[a] - (lo + self.cell)) - self.slack;
            if g > 0.0 { g * g } else { 0.0 }
        };
        // Each axis's squared gaps over the current block, filled per ring.
        let mut gaps: [Vec<f32>; 3] = Default::default();
        let mut r: i64 = 0;
        loop {
            let lo = [0, 1, 2].map(|a| (cq[a] - r).max(0));
            let hi = [0, 1, 2].map(|a| (cq[a] + r).min(self.n[a] - 1));
            if lo.iter().zip(&hi).all(|(l, h)| l <= h) {
                for (a, g) in gaps.iter_mut().enumerate() {
                    g.clear();
                    g.extend((lo[a]..=hi[a]).map(|k| gap2(a, k)));
                }
                let [gx, gy, gz] = &gaps;
                for z in lo[2]..=hi[2] {
                    let gz = gz[(z - lo[2]) as usize];
                    if gz > best.0.min(r2) {
                        continue;
                    }
                    let full_z = (z - cq[2]).abs() == r;
                    for y in lo[1]..=hi[1] {
                        let gzy = gz + gy[(y - lo[1]) as usize];
                        if gzy > best.0.min(r2) {
                            continue;
                        }
                        let row = (z * self.n[1] + y) * self.n[0];
                        let visit = |best: &mut (f32, u32), x: i64| {
                            if gzy + gx[(x - lo[0]) as usize] <= best.0.min(r2) {
                                let c = (row + x) as usize;
                                scan(best, self.starts[c] as usize, self.starts[c + 1] as usize);
                            }
                        };
                        if full_z || (y - cq[1]).abs() == r {
                            // The row's cells within reach are one contiguous run (the gaps
                            // fall towards the query's column and rise after it): one scan.
                            let lim = best.0.min(r2) - gzy;
                            let Some(a) = gx.iter().position(|&g| g <= lim) else {
                                continue;
                            };
                            let b = gx.iter().rposition(|&g| g <= lim).unwrap_or(a);
                            let (a, b) = ((row + lo[0]) as usize + a, (row + lo[0]) as usize + b);
                            scan(
                                &mut best,
                                self.starts[a] as usize,
                                self.starts[b + 1] as usize,
                            );
                        } else {
                            for x in [cq[0] - r, cq[0] + r] {
                                if (lo[0]..=hi[0]).contains(&x) {
                                    visit(&mut best, x);
                                }
                            }
                        }
                    }
                }
            }
            // The nearest any unvisited point can be: the distance to the block's nearest
            // face that has cells beyond it.
            let mut bound = f32::INFINITY;
            for a in 0..3 {
                if cq[a] - r > 0 {
                    bound = bound.min(q[a] - (self.origin[a] + (cq[a] - r) as f32 * self.cell));
                }
                if cq[a] + r < self.n[a] - 1 {
                    bound = bound.min(self.origin[a] + (cq[a] + r + 1) as f32 * self.cell - q[a]);
                }
            }
            // Less a margin for the rounding of the cell arithmetic, so that a point bucketed
            // at a cell's edge is never skipped.
            let bound = (bound - self.slack).max(0.0);
            if best.0 < bound * bound || bound > radius || bound == f32::INFINITY {
                break;
            }
            r += 1;
            // A shell that would cost more than every point: scan them all (exact, and a
            // bound on the work where rounding leaves the shells' bound no use, as with
            // coordinates near f32's range).
            if ((2 * r + 1) as u64).pow(2) > self.ids.len() as u64 {
                best = (f32::INFINITY, u32::MAX);
                scan(&mut best, 0, self.ids.len());
                break;
            }
        }
        (best.0 <= r2).then_some(Neighbour {
            index: best.1,
            dist2: best.0,
        })
    }
}

/// A surface's typical point spacing (metres), estimated in one pass without a tree: the
/// points' box is cut into cubes `c` wide and a surface of area `A` occupies about `A / c²`
/// of them, so the spacing is about `c * sqrt(occupied / n)`; `c` is doubled until the cubes
/// hold several points each. A floor of a micrometre; `None` for no finite points. For sizing
/// a [`NearestGrid`]'s cell (any cell gives the same answers, only faster or slower).
pub fn typical_spacing(points: &[Point]) -> Option<f32> {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    let mut n = 0usize;
    for p in points.iter().filter(|p| is_finite(p)) {
        n += 1;
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if n == 0 {
        return None;
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    if !(extent.is_finite() && extent > 0.0) {
        return Some(1e-6);
    }
    let mut c = extent / 32.0;
    let mut seen: Vec<u64> = Vec::new();
    loop {
        let dims = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / c) as usize + 1);
        let cells = dims[0] * dims[1] * dims[2];
        seen.clear();
        seen.resize(cells.div_ceil(64), 0);
        let mut occupied = 0usize;
        for p in points.iter().filter(|p| is_finite(p)) {
            let k = [0, 1, 2].map(|a| (((p[a] - lo[a]) / c) as usize).min(dims[a] - 1));
            let i = (k[2] * dims[1] + k[1]) * dims[0] + k[0];
            let (w, b) = (i / 64, 1u64 << (i % 64));
            if seen[w] & b == 0 {
                seen[w] |= b;
                occupied += 1;
            }
        }
        // Four or more points a cube, or a single cube: the estimate holds.
        if occupied * 4 <= n || cells == 1 {
            return Some((c * (occupied as f32 / n as f32).sqrt()).max(1e-6));
        }
        c *= 2.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(pts: &[Point], q: &Point, radius: f32) -> Option<(u32, f32)> {
        let mut best: Option<(u32, f32)> = None;
        for (i, p) in pts.iter().enumerate() {
            let d = [p.x - q.x, p.y - q.y, p.z - q.z];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 <= radius * radius && best.is_none_or(|(_, b)| d2 < b) {
                best = Some((i as u32, d2));
            }
        }
        best
    }

    #[test]
    fn agrees_with_brute_force_on_a_sheet_and_off_it() {
        let mut s = 7u64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 1_000_000) as f32 / 1e6
        };
        let pts: Vec<Point> = (0..3000)
            .map(|i| {
                if i % 2 == 0 {
                    Point::new(r() * 0.08, r() * 0.04, 0.0)
                } else {
                    Point::new(r() * 0.08, 0.0, r() * 0.025)
                }
            })
            .collect();
        for cell in [0.0005f32, 0.002, 0.01, 1.0] {
            let Ok(g) = NearestGrid::build(&pts, cell) else {
                panic!("build failed")
            };
            for i in 0..2000 {
                let q = Point::new(r() * 0.12 - 0.02, r() * 0.07 - 0.015, r() * 0.06 - 0.02);
                let radius = [0.001f32, 0.004, 0.02, 0.2][i % 4];
                let want = brute(&pts, &q, radius);
                let got = g.nearest_within(&q, radius).map(|n| (n.index, n.dist2));
                assert_eq!(got, want, "cell {cell} query {q:?} radius {radius}");
            }
        }
    }

    #[test]
    fn typical_spacing_of_a_lattice_sheet_is_its_pitch() {
        for pitch in [0.0005f32, 0.002, 0.05] {
            let pts: Vec<Point> = (0..40_000)
                .map(|i| Point::new((i % 200) as f32 * pitch, (i / 200) as f32 * pitch, 0.0))
                .collect();
            let Some(s) = typical_spacing(&pts) else {
                panic!("no estimate")
            };
            assert!(
                (s / pitch - 1.0).abs() < 0.25,
                "pitch {pitch}: estimated {s}"
            );
        }
        assert_eq!(typical_spacing(&[]), None);
        assert_eq!(typical_spacing(&[Point::new(f32::NAN, 0.0, 0.0)]), None);
        assert_eq!(typical_spacing(&[Point::origin(); 5]), Some(1e-6));
    }

    #[test]
    fn refuses_empty_nan_and_bad_cells() {
        assert!(NearestGrid::build(&[], 0.01).is_err());
        assert!(NearestGrid::build(&[Point::new(f32::NAN, 0.0, 0.0)], 0.01).is_err());
        for cell in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(NearestGrid::build(&[Point::origin()], cell).is_err());
        }
    }

    #[test]
    fn a_tiny_cell_over_a_wide_box_is_coarsened_not_allocated() {
        let pts = [Point::origin(), Point::new(1000.0, 1000.0, 1000.0)];
        let Ok(g) = NearestGrid::build(&pts, 1e-6) else {
            panic!("build failed")
        };
        assert!(g.cell() > 1.0);
        assert_eq!(
            g.nearest_within(&Point::new(999.0, 1000.0, 1000.0), 2.0)
                .map(|n| n.index),
            Some(1)
        );
    }

    #[test]
    fn a_span_beyond_f32_range_builds_and_answers() {
        let pts = [
            Point::new(-3e38, 0.0, 0.0),
            Point::new(3e38, 0.0, 0.0),
            Point::new(3e38, 1.0, 0.0),
        ];
        let Ok(g) = NearestGrid::build(&pts, 0.001) else {
            panic!("build failed")
        };
        assert!(g.cell().is_finite());
        assert_eq!(
            g.nearest_within(&Point::new(-3e38, 0.0, 0.0), 1.0)
                .map(|n| n.index),
            Some(0)
        );
        assert_eq!(typical_spacing(&pts), Some(1e-6));
    }

    #[test]
    fn non_finite_queries_and_radii_find_nothing() {
        let Ok(g) = NearestGrid::build(&[Point::origin()], 0.01) else {
            panic!("build failed")
        };
        assert!(
            g.nearest_within(&Point::new(f32::NAN, 0.0, 0.0), 1.0)
                .is_none()
        );
        assert!(g.nearest_within(&Point::origin(), f32::NAN).is_none());
        assert!(g.nearest_within(&Point::origin(), -1.0).is_none());
        assert_eq!(
            g.nearest_within(&Point::origin(), 0.0).map(|n| n.index),
            Some(0)
        );
    }
}
