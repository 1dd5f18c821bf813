//! Radius outlier removal (PCL `RadiusOutlierRemoval`): keep a point when at least
//! `min_neighbors` other points lie within `radius` of it.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::finite_or_err;
use crate::cloud::PointCloud;
use crate::error::{CloudError, Result};
use crate::kdtree::KdTree;

/// Radius outlier parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RadiusOutlier {
    /// Search radius, metres, positive.
    pub radius: f32,
    /// Other points needed within the radius (the point itself is not counted).
    pub min_neighbors: usize,
    /// Keep the outliers instead.
    pub negative: bool,
}

impl Default for RadiusOutlier {
    fn default() -> Self {
        RadiusOutlier {
            radius: 0.01,
            min_neighbors: 5,
            negative: false,
        }
    }
}

/// Indices (ascending) of the points kept.
pub fn radius_outlier_indices(cloud: &PointCloud, params: &RadiusOutlier) -> Result<Vec<usize>> {
    if !(params.radius.is_finite() && params.radius > 0.0) {
        return Err(CloudError::param(
            "radius",
            params.radius,
            "must be a positive finite number of metres",
        ));
    }
    let (pts, idx) = finite_or_err(cloud, "radius outlier removal")?;
    let tree = KdTree::build(&pts)?;
    let need = params.min_neighbors + 1; // the query point is found too
    let keep: Vec<bool> = pts
        .par_iter()
        .with_min_len(1024)
        .map(|p| {
            let found = tree.nearest_k_within(p, need, params.radius).len();
            (found >= need) != params.negative
        })
        .collect();
    Ok(keep
        .iter()
        .zip(&idx)
        .filter(|(k, _)| **k)
        .map(|(_, &i)| i)
        .collect())
}

/// The cloud of the points kept, in input order.
pub fn radius_outlier(cloud: &PointCloud, params: &RadiusOutlier) -> Result<PointCloud> {
    Ok(cloud.select(&radius_outlier_indices(cloud, params)?))
}
