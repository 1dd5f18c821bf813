//! Statistical outlier removal (PCL `StatisticalOutlierRemoval`).
//!
//! For every finite point, the mean distance to its `k` nearest neighbours (itself excluded);
//! then the mean `μ` and sample standard deviation `σ` of those means over the cloud; a point
//! is an inlier when its mean distance is at most `μ + std_mul · σ`.

use serde::{Deserialize, Serialize};

use super::finite_or_err;
use crate::cloud::PointCloud;
use crate::error::{CloudError, Result};
use crate::kdtree::KdTree;

/// SOR parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StatisticalOutlier {
    /// Neighbours per point (PCL's `meanK`), at least 1.
    pub k: usize,
    /// Multiplier of the standard deviation (PCL's `stddevMulThresh`), finite.
    pub std_mul: f32,
    /// Keep the outliers instead.
    pub negative: bool,
}

impl Default for StatisticalOutlier {
    fn default() -> Self {
        StatisticalOutlier {
            k: 50,
            std_mul: 1.0,
            negative: false,
        }
    }
}

/// Mean distance (metres) from each point to its `k` nearest other points, computed in
/// parallel, identical for any thread count. All points must be finite.
pub fn mean_neighbour_distances(points: &[crate::Point], tree: &KdTree, k: usize) -> Vec<f64> {
    let kk = (k + 1).min(points.len());
    let denom = (kk.saturating_sub(1)).max(1) as f64;
    // The query point is among its own neighbours at distance 0 (or a duplicate of it is):
    // summing all k+1 distances equals summing the k others.
    tree.map_nearest_k(points, kk, |_, nb| {
        nb.iter().map(|n| n.dist2.sqrt() as f64).sum::<f64>() / denom
    })
}

/// Indices (ascending) of the points SOR keeps.
pub fn statistical_outlier_indices(
    cloud: &PointCloud,
    params: &StatisticalOutlier,
) -> Result<Vec<usize>> {
    if params.k == 0 {
        return Err(CloudError::param("k", 0, "needs at least 1 neighbour"));
    }
    if !params.std_mul.is_finite() {
        return Err(CloudError::param("std", params.std_mul, "must be finite"));
    }
    let (pts, idx) = finite_or_err(cloud, "statistical outlier removal")?;
    if pts.len() < 2 {
        return Err(CloudError::TooFewPoints {
            op: "statistical outlier removal",
            needed: 2,
            got: pts.len(),
        });
    }
    let tree = KdTree::build(&pts)?;
    let d = mean_neighbour_distances(&pts, &tree, params.k);
    let n = d.len() as f64;
    let (sum, sq) = d.iter().fold((0.0f64, 0.0f64), |(s, q), &v| {
        let v = v as f32 as f64; // PCL stores the per-point means as f32
        (s + v, q + v * v)
    });
    let mean = sum / n;
    let var = ((sq - sum * sum / n) / (n - 1.0)).max(0.0);
    let thresh = mean + params.std_mul as f64 * var.sqrt();
    Ok(d.iter()
        .zip(&idx)
        .filter(|(v, _)| ((**v as f32 as f64) <= thresh) != params.negative)
        .map(|(_, &i)| i)
        .collect())
}

/// The cloud of the points SOR keeps, in input order.
pub fn statistical_outlier(cloud: &PointCloud, params: &StatisticalOutlier) -> Result<PointCloud> {
    Ok(cloud.select(&statistical_outlier_indices(cloud, params)?))
}
