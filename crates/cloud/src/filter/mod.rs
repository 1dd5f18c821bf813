//! Filters with PCL's semantics. Each filter has a parameter struct (serde, `Default`, units in
//! the docs), an `*_indices` function that returns the kept input indices in input order where
//! the filter keeps points, and a function that returns the filtered cloud with its attributes.
//!
//! Every filter drops non-finite points (also with `negative`), refuses an input with no finite
//! point ([`crate::CloudError::EmptyCloud`]) and validates its
//! parameters ([`crate::CloudError::InvalidParameter`]).
//! File names follow the filter: `passthrough.rs`, `voxel.rs`, `sor.rs`, `radius.rs`.

pub mod passthrough;
pub mod radius;
pub mod sor;
pub mod voxel;

pub use passthrough::{PassThrough, passthrough, passthrough_indices};
pub use radius::{RadiusOutlier, radius_outlier, radius_outlier_indices};
pub use sor::{
    StatisticalOutlier, mean_neighbour_distances, statistical_outlier, statistical_outlier_indices,
};
pub use voxel::{VoxelGrid, voxel_grid};

use crate::cloud::PointCloud;
use crate::error::{CloudError, Result};

/// The finite points of `cloud` and their indices; an error if there are none.
pub(crate) fn finite_or_err(
    cloud: &PointCloud,
    op: &'static str,
) -> Result<(Vec<crate::Point>, Vec<usize>)> {
    cloud.validate()?;
    let idx = cloud.finite_indices();
    if idx.is_empty() {
        return Err(CloudError::EmptyCloud {
            op,
            total: cloud.len(),
        });
    }
    Ok((idx.iter().map(|&i| cloud.points[i]).collect(), idx))
}
