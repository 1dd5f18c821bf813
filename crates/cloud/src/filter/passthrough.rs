//! Pass-through: keep the points whose coordinate on one axis lies in `[min, max]`.

use serde::{Deserialize, Serialize};

use crate::cloud::{Axis, PointCloud, is_finite};
use crate::error::{CloudError, Result};

/// Pass-through parameters (PCL `PassThrough`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PassThrough {
    /// The axis whose coordinate is tested.
    pub axis: Axis,
    /// Lower limit, metres, inclusive.
    pub min: f32,
    /// Upper limit, metres, inclusive.
    pub max: f32,
    /// Keep the points outside the limits instead (non-finite points are still dropped).
    pub negative: bool,
}

impl Default for PassThrough {
    fn default() -> Self {
        PassThrough {
            axis: Axis::Z,
            min: f32::MIN,
            max: f32::MAX,
            negative: false,
        }
    }
}

impl PassThrough {
    fn check(&self) -> Result<()> {
        if self.min.is_nan() || self.max.is_nan() {
            return Err(CloudError::param(
                "min/max",
                format!("[{}, {}]", self.min, self.max),
                "limits must not be NaN",
            ));
        }
        if self.min > self.max {
            return Err(CloudError::param(
                "min",
                self.min,
                format!("must not exceed max = {}", self.max),
            ));
        }
        Ok(())
    }
}

/// Indices (ascending) of the points kept by `params`.
pub fn passthrough_indices(cloud: &PointCloud, params: &PassThrough) -> Result<Vec<usize>> {
    params.check()?;
    cloud.validate()?;
    if cloud.finite_len() == 0 {
        return Err(CloudError::EmptyCloud {
            op: "passthrough",
            total: cloud.len(),
        });
    }
    let a = params.axis.index();
    Ok(cloud
        .points
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            if !is_finite(p) {
                return false;
            }
            let v = p[a];
            let inside = v >= params.min && v <= params.max;
            inside != params.negative
        })
        .map(|(i, _)| i)
        .collect())
}

/// The cloud of the points kept by `params`, in input order, attributes kept.
pub fn passthrough(cloud: &PointCloud, params: &PassThrough) -> Result<PointCloud> {
    Ok(cloud.select(&passthrough_indices(cloud, params)?))
}
