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

    /// The pinhole an organized cloud was taken with, recovered from its points: the least
    /// squares fit of `u + 0.5 = fx x/z + cx` over columns and `v + 0.5 = fy y/z + cy` over rows
    /// (every finite point, up to 20 000 evenly spread). `None` when fewer than 100 points are
    /// finite, the fit is degenerate or its RMS residual exceeds `max_rms_px` pixels: the cloud
    /// is not one camera's projection (a merged scan, a cloud from elsewhere).
    pub fn fit_organized(
        cloud: &crate::OrganizedCloud,
        max_rms_px: f64,
    ) -> Option<CameraIntrinsics> {
        let (w, h) = (cloud.width(), cloud.height());
        let pts = &cloud.cloud().points;
        let finite: Vec<usize> = (0..pts.len())
            .filter(|&i| crate::is_finite(&pts[i]) && pts[i].z > 1e-6)
            .collect();
        if finite.len() < 100 {
            return None;
        }
        let stride = finite.len().div_ceil(20_000);
        let fit = |coord: &dyn Fn(usize) -> (f64, f64)| -> Option<(f64, f64, f64)> {
            // Simple linear regression of pixel on ratio.
            let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for &i in finite.iter().step_by(stride) {
                let (r, px) = coord(i);
                n += 1.0;
                sx += r;
                sy += px;
                sxx += r * r;
                sxy += r * px;
            }
            let den = n * sxx - sx * sx;
            if den.abs() < 1e-12 {
                return None;
            }
            let f = (n * sxy - sx * sy) / den;
            let c = (sy - f * sx) / n;
            let mut ss = 0.0;
            for &i in finite.iter().step_by(stride) {
                let (r, px) = coord(i);
                ss += (f * r + c - px).powi(2);
            }
            Some((f, c, (ss / n).sqrt()))
        };
        let (fx, cx, ex) = fit(&|i| {
            let p = pts[i];
            ((p.x / p.z) as f64, (i % w) as f64 + 0.5)
        })?;
        let (fy, cy, ey) = fit(&|i| {
            let p = pts[i];
            ((p.y / p.z) as f64, (i / w) as f64 + 0.5)
        })?;
        let cam = CameraIntrinsics {
            fx,
            fy,
            cx,
            cy,
            width: w,
            height: h,
        };
        (ex <= max_rms_px && ey <= max_rms_px && cam.validate().is_ok()).then_some(cam)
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

/// A 16-bit depth image back-projected to the organized cloud a scanner would give (camera
/// frame, metres): pixel `(x, y)` with reading `d > 0` becomes the point at depth
/// `z = d * metres_per_unit` on the ray through the pixel's centre ([`CameraIntrinsics::ray_dir`]);
/// a reading of 0 (no return) becomes NaN. `depth` is row-major, `cam.width x cam.height`.
///
/// Errors: a depth buffer of another size than the intrinsics say, invalid intrinsics, or a
/// scale that is not a positive finite number.
pub fn cloud_from_depth(
    depth: &[u16],
    metres_per_unit: f64,
    cam: &CameraIntrinsics,
) -> Result<crate::OrganizedCloud> {
    cam.validate()?;
    if !(metres_per_unit.is_finite() && metres_per_unit > 0.0) {
        return Err(CloudError::param(
            "depth_scale",
            metres_per_unit,
            "must be a positive finite number of metres per depth unit",
        ));
    }
    let (w, h) = (cam.width, cam.height);
    if depth.len() != w * h {
        return Err(CloudError::param(
            "depth",
            format!("{} values", depth.len()),
            format!("the camera is {w} x {h} = {} pixels", w * h),
        ));
    }
    use rayon::prelude::*;
    let points: Vec<crate::Point> = depth
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(i, &d)| {
            if d == 0 {
                return crate::Point::new(f32::NAN, f32::NAN, f32::NAN);
            }
            let z = d as f64 * metres_per_unit;
            let r = cam.ray_dir(i % w, i / w) * z;
            crate::Point::new(r.x as f32, r.y as f32, r.z as f32)
        })
        .collect();
    crate::OrganizedCloud::new(w, h, crate::PointCloud::from_points(points))
}

/// Camera intrinsics in BOP's `camera.json` form (the BOP benchmark's and OpenCV's convention:
/// pixel centres at integer coordinates; `depth_scale` in millimetres per depth unit), as a
/// frame folder may hold beside `depth.png`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BopCamera {
    /// Focal length, x, pixels.
    pub fx: f64,
    /// Focal length, y, pixels.
    pub fy: f64,
    /// Principal point, x, pixels (OpenCV: the first pixel's centre is 0).
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Millimetres per depth unit (BOP's convention): metres = value * depth_scale / 1000.
    pub depth_scale: f64,
    /// Columns, when given (else the depth image's).
    #[serde(default)]
    pub width: Option<usize>,
    /// Rows, when given.
    #[serde(default)]
    pub height: Option<usize>,
}

impl BopCamera {
    /// This crate's intrinsics for a `width x height` image (pixel centres at integers + 0.5:
    /// `cx` and `cy` move by half a pixel), and the depth scale in metres per unit. Errors when
    /// the file's own width or height disagrees with the image's.
    pub fn intrinsics(&self, width: usize, height: usize) -> Result<(CameraIntrinsics, f64)> {
        for (name, own, img) in [
            ("width", self.width, width),
            ("height", self.height, height),
        ] {
            if let Some(v) = own
                && v != img
            {
                return Err(CloudError::param(
                    name,
                    v,
                    format!("camera.json says {v} but the depth image has {img}"),
                ));
            }
        }
        let cam = CameraIntrinsics {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx + 0.5,
            cy: self.cy + 0.5,
            width,
            height,
        };
        cam.validate()?;
        Ok((cam, self.depth_scale / 1000.0))
    }

    /// The BOP form of this crate's intrinsics (`metres_per_unit` as millimetres).
    pub fn from_intrinsics(cam: &CameraIntrinsics, metres_per_unit: f64) -> BopCamera {
        BopCamera {
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx - 0.5,
            cy: cam.cy - 0.5,
            depth_scale: metres_per_unit * 1000.0,
            width: Some(cam.width),
            height: Some(cam.height),
        }
    }
}
