//! The pinhole camera an organized cloud was taken with (OpenCV's frame: x right, y down, z
//! forward), and the projection of camera-frame points to pixels.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// A pinhole camera, pixels.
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
