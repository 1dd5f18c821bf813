//! The scene's points in bounding-volume hierarchies, for the grasp checks' point queries:
//! points inside the swept gripper (other than the target's), the target's points between the
//! fingers, and the clearance to the nearest other point.
//!
//! The target's points and the others go to two separate trees, so a query about one never
//! visits the other. In each, points are sorted along a Morton curve, grouped in leaves of 16,
//! and leaves merged pairwise into levels of boxes. Queries prune nodes by a separating-axis test
//! between the node's box and the shape (world axes and the shape's own), then test points
//! exactly.

use binpick_cloud::{Point, is_finite};
use nalgebra::Point3;
use rayon::prelude::*;

use crate::error::{GraspError, Result};
use crate::geometry::{Aabb, Prepared, Solid};

const LEAF: usize = 16;

/// Bits a coordinate gets in the Morton key: cells of a thousandth of the scene's extent (under
/// half a millimetre in a bin), so that points share a cell only where the scan is denser than
/// that, and the key (30 bits) sorts in three radix passes.
const BITS: u32 = 10;

/// `v`'s bits spread to every third bit, for `v < 2^BITS`.
const SPREAD: [u32; 1 << BITS] = {
    let mut t = [0u32; 1 << BITS];
    let mut v = 0;
    while v < t.len() {
        let mut b = 0;
        while b < BITS {
            t[v] |= ((v as u32 >> b) & 1) << (3 * b);
            b += 1;
        }
        v += 1;
    }
    t
};

/// The indices `0..keys.len()` ordered by key, ties by index: a least-significant-digit radix
/// sort of the `3 * BITS`-bit keys, `BITS` bits a pass, skipping the digits every key shares.
/// The same order as sorting `(key, index)` pairs, at a fraction of the cost.
fn morton_order(keys: &[u32]) -> Vec<u32> {
    const NB: usize = 1 << BITS;
    let mut counts = [[0u32; NB]; 3];
    for &k in keys {
        for (d, c) in counts.iter_mut().enumerate() {
            c[(k >> (BITS as usize * d)) as usize & (NB - 1)] += 1;
        }
    }
    // Keys travel with their indices: each pass reads in order and writes to NB streams.
    let mut cur: Vec<(u32, u32)> = keys.iter().copied().zip(0..).collect();
    let mut next = vec![(0u32, 0u32); keys.len()];
    let mut start = [0u32; NB];
    for (d, c) in counts.iter().enumerate() {
        if c.iter().any(|&n| n as usize == keys.len()) {
            continue; // every key has the same digit here
        }
        let mut sum = 0;
        for (s, &n) in start.iter_mut().zip(c) {
            *s = sum;
            sum += n;
        }
        for &(k, i) in &cur {
            let b = (k >> (BITS as usize * d)) as usize & (NB - 1);
            next[start[b] as usize] = (k, i);
            start[b] += 1;
        }
        std::mem::swap(&mut cur, &mut next);
    }
    cur.into_iter().map(|(_, i)| i).collect()
}

/// One hierarchy over a set of points.
#[derive(Debug, Clone)]
struct Tree {
    points: Vec<Point3<f64>>,
    levels: Vec<Vec<Aabb>>,
}

impl Tree {
    fn new(points: Vec<Point3<f64>>, bb: &Aabb) -> Option<Tree> {
        if points.is_empty() {
            return None;
        }
        let ext = (bb.max - bb.min).max().max(1e-9);
        let scale = f64::from(1u32 << BITS) / ext;
        let cell = |v: f64| SPREAD[(v.max(0.0) as usize).min((1 << BITS) - 1)];
        let keys: Vec<u32> = points
            .par_iter()
            .with_min_len(4096)
            .map(|p| {
                let d = (p - bb.min) * scale;
                cell(d.x) | cell(d.y) << 1 | cell(d.z) << 2
            })
            .collect();
        let pts: Vec<Point3<f64>> = morton_order(&keys)
            .par_iter()
            .with_min_len(4096)
            .map(|&i| points[i as usize])
            .collect();
        let leaves: Vec<Aabb> = pts
            .par_chunks(LEAF)
            .map(|c| {
                let mut b = Aabb::empty();
                c.iter().for_each(|q| b.grow(q));
                b
            })
            .collect();
        let mut levels = vec![leaves];
        while levels[levels.len() - 1].len() > 1 {
            let below = &levels[levels.len() - 1];
            let up: Vec<Aabb> = below
                .chunks(2)
                .map(|c| c.iter().skip(1).fold(c[0], |a, b| a.merged(b)))
                .collect();
            levels.push(up);
        }
        Some(Tree {
            points: pts,
            levels,
        })
    }

    /// Depth-first over nodes that `enter` accepts; `leaf` gets each accepted leaf's points and
    /// returns `false` to stop the whole walk.
    fn walk(
        &self,
        enter: &mut impl FnMut(&Aabb) -> bool,
        leaf: &mut impl FnMut(&[Point3<f64>]) -> bool,
    ) {
        let top = self.levels.len() - 1;
        let mut stack: Vec<(usize, usize)> = vec![(top, 0)];
        while let Some((l, i)) = stack.pop() {
            if !enter(&self.levels[l][i]) {
                continue;
            }
            if l == 0 {
                let r = i * LEAF..((i + 1) * LEAF).min(self.points.len());
                if !leaf(&self.points[r]) {
                    return;
                }
            } else {
                for c in [2 * i + 1, 2 * i] {
                    if c < self.levels[l - 1].len() {
                        stack.push((l - 1, c));
                    }
                }
            }
        }
    }
}

/// The scene index; see the module doc.
#[derive(Debug, Clone)]
pub struct SceneIndex {
    others: Option<Tree>,
    targets: Option<Tree>,
    len: usize,
}

impl SceneIndex {
    /// Indexes the finite points of `points`; `target[i]` marks the target's own (same length).
    pub fn new(points: &[Point], target: &[bool]) -> Result<SceneIndex> {
        if target.len() != points.len() {
            return Err(GraspError::BadInput {
                op: "scene index",
                msg: format!("{} target flags for {} points", target.len(), points.len()),
            });
        }
        if u32::try_from(points.len()).is_err() {
            return Err(GraspError::BadInput {
                op: "scene index",
                msg: format!(
                    "{} points, more than 2^32 - 1 (crop the scene)",
                    points.len()
                ),
            });
        }
        let mut bb = Aabb::empty();
        let (mut own, mut rest) = (Vec::new(), Vec::new());
        for (p, &t) in points.iter().zip(target) {
            if !is_finite(p) {
                continue;
            }
            let q = p.cast::<f64>();
            bb.grow(&q);
            if t { own.push(q) } else { rest.push(q) }
        }
        let len = own.len() + rest.len();
        if len == 0 {
            return Err(GraspError::BadInput {
                op: "scene index",
                msg: format!("the scene has no finite points (of {})", points.len()),
            });
        }
        let (others, targets) = rayon::join(|| Tree::new(rest, &bb), || Tree::new(own, &bb));
        Ok(SceneIndex {
            others,
            targets,
            len,
        })
    }

    /// Finite points indexed.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true ([`SceneIndex::new`] refuses an empty scene).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// How many non-target points lie inside any of `shapes`, counting up to `limit + 1` (so a
    /// result above `limit` means "too many").
    pub fn count_others_inside(&self, shapes: &[Solid], limit: usize) -> usize {
        let Some(tree) = &self.others else { return 0 };
        let prep: Vec<Prepared> = shapes.iter().map(Prepared::new).collect();
        let Some(_) = prep.first() else { return 0 };
        let hull = Prepared::hull(&prep);
        let mut n = 0usize;
        tree.walk(
            &mut |b| {
                hull.gap_above(b, 0.0) == 0.0 && prep.iter().any(|s| s.gap_above(b, 0.0) == 0.0)
            },
            &mut |pts| {
                n += pts
                    .iter()
                    .filter(|p| prep.iter().any(|s| s.contains(p)))
                    .count();
                n <= limit
            },
        );
        n.min(limit + 1)
    }

    /// The target's points inside `shape`.
    pub fn target_points_inside(&self, shape: &Solid) -> Vec<Point3<f64>> {
        let Some(tree) = &self.targets else {
            return Vec::new();
        };
        let s = Prepared::new(shape);
        let mut out = Vec::new();
        tree.walk(&mut |b| s.gap_above(b, 0.0) == 0.0, &mut |pts| {
            out.extend(pts.iter().filter(|p| s.contains(p)));
            true
        });
        out
    }

    /// The smallest and largest `axis · (q - origin)` over the target's points `q` inside
    /// `shape`, or `None` when none is inside. Branch and bound: a node that cannot widen the
    /// interval found so far is not visited.
    pub fn target_extent_inside(
        &self,
        shape: &Solid,
        origin: &Point3<f64>,
        axis: &nalgebra::Vector3<f64>,
    ) -> Option<(f64, f64)> {
        let tree = self.targets.as_ref()?;
        let s = Prepared::new(shape);
        let (lo, hi) = (
            std::cell::Cell::new(f64::INFINITY),
            std::cell::Cell::new(f64::NEG_INFINITY),
        );
        tree.walk(
            &mut |b| {
                if s.gap_above(b, 0.0) > 0.0 {
                    return false;
                }
                let c = (b.min.coords + b.max.coords) / 2.0 - origin.coords;
                let h = (b.max - b.min) / 2.0;
                let mid = axis.dot(&c);
                let r = axis.x.abs() * h.x + axis.y.abs() * h.y + axis.z.abs() * h.z;
                mid - r < lo.get() || mid + r > hi.get()
            },
            &mut |pts| {
                for p in pts {
                    if s.contains(p) {
                        let v = axis.dot(&(p - origin));
                        lo.set(lo.get().min(v));
                        hi.set(hi.get().max(v));
                    }
                }
                true
            },
        );
        (lo.get() <= hi.get()).then(|| (lo.get(), hi.get()))
    }

    /// Distance from `shapes` to the nearest non-target point, if one is within `max`, exact to
    /// within `tolerance` (nodes that could improve on the best so far by less are skipped; 0
    /// gives the exact distance).
    pub fn nearest_other_within(&self, shapes: &[Solid], max: f64, tolerance: f64) -> Option<f64> {
        let tree = self.others.as_ref()?;
        let prep: Vec<Prepared> = shapes.iter().map(Prepared::new).collect();
        prep.first()?;
        let hull = Prepared::hull(&prep);
        // The hull's gap is a lower bound of every part's: when it already exceeds what could
        // help, the parts are not tested.
        let bound = |a: &Aabb, limit: f64| {
            let g = hull.gap_above(a, limit);
            if g > limit {
                return g;
            }
            prep.iter()
                .map(|s| s.gap_above(a, limit))
                .fold(f64::INFINITY, f64::min)
        };
        // Best-first over a stack: each node's bound is computed once, when it is pushed, and
        // the nearer child is explored first so the best distance falls early.
        let top = tree.levels.len() - 1;
        let mut best = max;
        let mut found = false;
        let mut stack: Vec<(f64, usize, usize)> =
            vec![(bound(&tree.levels[top][0], best - tolerance), top, 0)];
        while let Some((g, l, i)) = stack.pop() {
            if g > best - tolerance {
                continue;
            }
            if l == 0 {
                let r = i * LEAF..((i + 1) * LEAF).min(tree.points.len());
                for p in &tree.points[r] {
                    let d = prep
                        .iter()
                        .map(|s| s.distance(p))
                        .fold(f64::INFINITY, f64::min);
                    if d <= best {
                        best = d;
                        found = true;
                    }
                }
                continue;
            }
            let kids = &tree.levels[l - 1];
            let a = (bound(&kids[2 * i], best - tolerance), 2 * i);
            let b = if 2 * i + 1 < kids.len() {
                (bound(&kids[2 * i + 1], best - tolerance), 2 * i + 1)
            } else {
                (f64::INFINITY, 0)
            };
            // Farther first on the stack, so the nearer is popped next.
            let (near, far) = if b.0 < a.0 { (b, a) } else { (a, b) };
            for (g, k) in [far, near] {
                if g <= best - tolerance {
                    stack.push((g, l - 1, k));
                }
            }
        }
        found.then_some(best)
    }

    /// [`SceneIndex::nearest_other_within`] with no tolerance: the exact distance.
    pub fn nearest_other(&self, shapes: &[Solid], max: f64) -> Option<f64> {
        self.nearest_other_within(shapes, max, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::morton_order;
    use proptest::prelude::*;

    proptest! {
        /// The radix sort gives the order that sorting `(key, index)` pairs gives: ties (few
        /// distinct low keys), keys sharing their top bits and keys using all 30 bits.
        #[test]
        fn morton_order_is_the_pair_sort(
            keys in prop::collection::vec(
                prop_oneof![0u32..8, (1u32 << 20)..(1u32 << 20) + 5000, 0u32..(1 << 30)],
                0..400,
            )
        ) {
            let mut pairs: Vec<(u32, u32)> = keys.iter().copied().zip(0..).collect();
            pairs.sort_unstable();
            let want: Vec<u32> = pairs.into_iter().map(|(_, i)| i).collect();
            prop_assert_eq!(morton_order(&keys), want);
        }
    }
}
