//! The pinhole camera an organized cloud was taken with (OpenCV's frame: x right, y down, z
//! forward), and the projection of camera-frame points to pixels.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CloudError, Result};

/// A pinhole camera, pixels; pixel centres at integers + 0.5 from the image's corner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Focal length, x.
    pub fx: f64,
    /// Focal length, y.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl CameraIntrinsics {
    /// Refuses non-finite intrinsics, focal lengths that are not positive and an empty image.
    pub fn validate(&self) -> Result<()> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite());
        if !(finite && self.fx > 0.0 && self.fy > 0.0) {
            return Err(CloudError::param(
                "camera",
                format!(
                    "fx {} fy {} cx {} cy {}",
                    self.fx, self.fy, self.cx, self.cy
                ),
                "focal lengths must be positive and all intrinsics finite",
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CloudError::param(
                "camera",
                format!("{} x {}", self.width, self.height),
                "the image needs at least one pixel",
            ));
        }
        Ok(())
    }

    /// The (unnormalised, z = 1) camera-frame direction through the centre of pixel `(x, y)`.
    pub fn ray_dir(&self, x: usize, y: usize) -> Vector3<f64> {
        Vector3::new(
            (x as f64 + 0.5 - self.cx) / self.fx,
            (y as f64 + 0.5 - self.cy) / self.fy,
            1.0,
        )
    }

    /// The image coordinates of a camera-frame point (`None` behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-9).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The pixel `(column, row)` a camera-frame point falls on, or `None` behind the camera
    /// (`z <= 1e-6`) or outside a `width x height` image.
    pub fn pixel(&self, p: &Point3<f32>, width: usize, height: usize) -> Option<(usize, usize)> {
        if p.z <= 1e-6 {
            return None;
        }
        let u = (self.fx as f32 * p.x / p.z + self.cx as f32).floor();
        let v = (self.fy as f32 * p.y / p.z + self.cy as f32).floor();
        (u >= 0.0 && v >= 0.0 && u < width as f32 && v < height as f32)
            .then_some((u as usize, v as usize))
    }
}
