//! The one kd-tree every neighbour query in binpick goes through (kiddo 6's `ImmutableKdTree`).
//!
//! Results are deterministic: neighbours are returned sorted by `(squared distance, index)`, so
//! ties never depend on traversal order or thread count. Radii are given in metres (not squared).

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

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
