//! Point cloud types: [`PointCloud`] (unorganized) and [`OrganizedCloud`] (an image-shaped grid).
//!
//! Coordinates are metres in the sensor's frame unless a function says otherwise. Invalid
//! measurements are stored as NaN points (PCL's convention); every filter drops non-finite
//! points, so NaN never reaches a filter's output.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CloudError, Result};

/// A 3-D point in metres.
pub type Point = Point3<f32>;

/// An unorganized point cloud with optional per-point attributes.
///
/// Every present attribute has exactly one entry per point ([`PointCloud::validate`] checks it).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Positions, metres. May hold non-finite entries when read from a file that is not dense.
    pub points: Vec<Point>,
    /// Unit normals, if known.
    pub normals: Option<Vec<Vector3<f32>>>,
    /// Surface curvature `λ0 / (λ0 + λ1 + λ2)` from PCA, if known.
    pub curvature: Option<Vec<f32>>,
    /// Intensity (sensor units), if known.
    pub intensity: Option<Vec<f32>>,
    /// RGB colour, if known.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl PointCloud {
    /// A cloud of bare positions.
    pub fn from_points(points: Vec<Point>) -> Self {
        PointCloud {
            points,
            ..Default::default()
        }
    }

    /// Number of points (finite or not).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` when the cloud has no points at all.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// `true` when every point is finite (PCL's `is_dense`).
    pub fn is_dense(&self) -> bool {
        self.points.iter().all(is_finite)
    }

    /// Number of finite points.
    pub fn finite_len(&self) -> usize {
        self.points.iter().filter(|p| is_finite(p)).count()
    }

    /// Checks that every attribute has one entry per point.
    pub fn validate(&self) -> Result<()> {
        let n = self.points.len();
        let check = |what: &'static str, len: Option<usize>| match len {
            Some(got) if got != n => Err(CloudError::SizeMismatch {
                what,
                expected: n,
                got,
            }),
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("curvature", self.curvature.as_ref().map(Vec::len))?;
        check("intensity", self.intensity.as_ref().map(Vec::len))?;
        check("colors", self.colors.as_ref().map(Vec::len))
    }

    /// Indices of the finite points, in order.
    pub fn finite_indices(&self) -> Vec<usize> {
        self.points
            .iter()
            .enumerate()
            .filter(|(_, p)| is_finite(p))
            .map(|(i, _)| i)
            .collect()
    }

    /// A new cloud of the points at `indices` (in that order) with all their attributes.
    ///
    /// # Panics
    /// Never on valid indices; indices come from this crate's filters. An index out of range is
    /// a programming error and panics like slice indexing.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Copy>(v: &Option<Vec<T>>, idx: &[usize]) -> Option<Vec<T>> {
            v.as_ref().map(|v| idx.iter().map(|&i| v[i]).collect())
        }
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            normals: pick(&self.normals, indices),
            curvature: pick(&self.curvature, indices),
            intensity: pick(&self.intensity, indices),
            colors: pick(&self.colors, indices),
        }
    }

    /// The cloud without its non-finite points, and the original index of each kept point.
    pub fn without_non_finite(&self) -> (PointCloud, Vec<usize>) {
        let idx = self.finite_indices();
        (self.select(&idx), idx)
    }

    /// Axis-aligned bounds `(min, max)` of the finite points, or `None` if there are none.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let mut it = self.points.iter().filter(|p| is_finite(p));
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))))
    }

    /// Names of the fields present, in PCD spelling (`x y z normal_x ... curvature intensity rgb`).
    pub fn field_names(&self) -> Vec<&'static str> {
        let mut f = vec!["x", "y", "z"];
        if self.normals.is_some() {
            f.extend(["normal_x", "normal_y", "normal_z"]);
        }
        if self.curvature.is_some() {
            f.push("curvature");
        }
        if self.intensity.is_some() {
            f.push("intensity");
        }
        if self.colors.is_some() {
            f.push("rgb");
        }
        f
    }
}

/// A point cloud laid out as an image: `width` columns by `height` rows, row-major, with NaN
/// points where the sensor saw nothing. Pixel `(col, row)` is point `row * width + col`.
#[derive(Debug, Clone, PartialEq)]
pub struct OrganizedCloud {
    width: usize,
    height: usize,
    cloud: PointCloud,
}

impl OrganizedCloud {
    /// Wraps `cloud` as a `width` x `height` grid; its length must be `width * height`.
    pub fn new(width: usize, height: usize, cloud: PointCloud) -> Result<Self> {
        cloud.validate()?;
        let expected = width.checked_mul(height).ok_or_else(|| {
            CloudError::param(
                "width*height",
                format!("{width}x{height}"),
                "overflows usize",
            )
        })?;
        if cloud.len() != expected {
            return Err(CloudError::SizeMismatch {
                what: "organized grid (width*height)",
                expected: cloud.len(),
                got: expected,
            });
        }
        Ok(OrganizedCloud {
            width,
            height,
            cloud,
        })
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The underlying row-major cloud (NaN where invalid).
    pub fn cloud(&self) -> &PointCloud {
        &self.cloud
    }

    /// Consumes the grid and returns its row-major cloud (NaN points kept).
    pub fn into_cloud(self) -> PointCloud {
        self.cloud
    }

    /// The point at column `col`, row `row`, or `None` outside the grid.
    pub fn get(&self, col: usize, row: usize) -> Option<&Point> {
        if col < self.width && row < self.height {
            self.cloud.points.get(row * self.width + col)
        } else {
            None
        }
    }

    /// The finite points as an unorganized cloud, and each one's pixel index `row * width + col`.
    pub fn to_unorganized(&self) -> (PointCloud, Vec<usize>) {
        self.cloud.without_non_finite()
    }
}

/// `true` when all three coordinates are finite.
#[inline]
pub fn is_finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// A coordinate axis, for pass-through filters and similar.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z (the optical axis for a camera-frame cloud).
    #[default]
    Z,
}

impl Axis {
    /// The index 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

impl std::str::FromStr for Axis {
    type Err = CloudError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "x" | "X" => Ok(Axis::X),
            "y" | "Y" => Ok(Axis::Y),
            "z" | "Z" => Ok(Axis::Z),
            other => Err(CloudError::param("axis", other, "expected x, y or z")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn organized_rejects_wrong_size() {
        let c = PointCloud::from_points(vec![Point::origin(); 5]);
        assert!(matches!(
            OrganizedCloud::new(2, 3, c),
            Err(CloudError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn to_unorganized_drops_nan_and_keeps_pixel_index() {
        let nan = Point::new(f32::NAN, 0.0, 0.0);
        let c = PointCloud::from_points(vec![
            Point::new(1.0, 0.0, 0.0),
            nan,
            nan,
            Point::new(2.0, 0.0, 0.0),
        ]);
        let Ok(o) = OrganizedCloud::new(2, 2, c) else {
            panic!("2x2 grid of 4 points")
        };
        let (u, idx) = o.to_unorganized();
        assert_eq!(u.len(), 2);
        assert_eq!(idx, vec![0, 3]);
        assert_eq!(o.get(1, 1).map(|p| p.x), Some(2.0));
        assert!(o.get(2, 0).is_none());
    }

    #[test]
    fn validate_catches_attribute_mismatch() {
        let mut c = PointCloud::from_points(vec![Point::origin(); 3]);
        c.intensity = Some(vec![1.0; 2]);
        assert!(matches!(
            c.validate(),
            Err(CloudError::SizeMismatch {
                what: "intensity",
                ..
            })
        ));
    }
}
