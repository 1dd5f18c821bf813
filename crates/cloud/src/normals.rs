//! Surface normals and curvature by PCA of a neighbourhood (PCL `NormalEstimation`), and an
//! integral-image fast path for organized clouds (PCL `IntegralImageNormalEstimation`,
//! covariance mode).
//!
//! The normal is the eigenvector of the neighbourhood's covariance with the smallest
//! eigenvalue, flipped so that it points toward the viewpoint; curvature is
//! `λ0 / (λ0 + λ1 + λ2)`. A point with fewer than 3 neighbours gets a NaN normal and curvature
//! (as in PCL).

use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{OrganizedCloud, Point, PointCloud, is_finite};
use crate::error::{CloudError, Result};
use crate::filter::finite_or_err;
use crate::kdtree::KdTree;

/// Which neighbours a normal is fitted to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Neighbourhood {
    /// The `k` nearest points (the point itself included, as in PCL).
    Knn(usize),
    /// Every point within this many metres (the point itself included).
    Radius(f32),
    /// At most `k` nearest points within `radius` metres (Open3D's hybrid search).
    Hybrid {
        /// Maximum number of neighbours.
        k: usize,
        /// Radius, metres.
        radius: f32,
    },
}

/// Normal estimation parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NormalEstimation {
    /// The neighbourhood.
    pub neighbourhood: Neighbourhood,
    /// Normals are flipped to point toward this point (sensor origin by default), metres.
    pub viewpoint: Point3<f32>,
}

impl Default for NormalEstimation {
    fn default() -> Self {
        NormalEstimation {
            neighbourhood: Neighbourhood::Knn(30),
            viewpoint: Point3::origin(),
        }
    }
}

impl NormalEstimation {
    fn check(&self) -> Result<()> {
        let bad_r = |r: f32| !(r.is_finite() && r > 0.0);
        match self.neighbourhood {
            Neighbourhood::Knn(k) | Neighbourhood::Hybrid { k, .. } if k < 3 => {
                return Err(CloudError::param(
                    "k",
                    k,
                    "a normal needs at least 3 neighbours",
                ));
            }
            Neighbourhood::Radius(r) | Neighbourhood::Hybrid { radius: r, .. } if bad_r(r) => {
                return Err(CloudError::param(
                    "radius",
                    r,
                    "must be a positive finite number of metres",
                ));
            }
            _ => {}
        }
        if !is_finite(&self.viewpoint) {
            return Err(CloudError::param(
                "viewpoint",
                format!("{:?}", self.viewpoint.coords.as_slice()),
                "must be finite",
            ));
        }
        Ok(())
    }
}

/// A fitted plane's normal (unit, toward the viewpoint) and curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalFit {
    /// Unit normal.
    pub normal: Vector3<f32>,
    /// `λ0 / (λ0 + λ1 + λ2)`, in `[0, 1/3]`.
    pub curvature: f32,
}

impl NormalFit {
    const NAN: NormalFit = NormalFit {
        normal: Vector3::new(f32::NAN, f32::NAN, f32::NAN),
        curvature: f32::NAN,
    };
}

/// Fits a plane to a covariance matrix (any scale): smallest eigenvector and curvature.
pub fn fit_covariance(cov: &Matrix3<f64>) -> Option<(Vector3<f64>, f64)> {
    if !cov.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eig = cov.symmetric_eigen();
    let (mut imin, mut sum) = (0usize, 0.0f64);
    for i in 0..3 {
        sum += eig.eigenvalues[i];
        if eig.eigenvalues[i] < eig.eigenvalues[imin] {
            imin = i;
        }
    }
    let n = eig.eigenvectors.column(imin).into_owned();
    let lmin = eig.eigenvalues[imin].max(0.0);
    let curvature = if sum > 0.0 { lmin / sum } else { 0.0 };
    let len = n.norm();
    (len > 0.0).then(|| (n / len, curvature))
}

/// Mean-centred covariance of the given points (divided by their count).
pub fn covariance(
    points: impl Iterator<Item = Point> + Clone,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let (mut s, mut n) = (Vector3::<f64>::zeros(), 0usize);
    for p in points.clone() {
        s += p.coords.cast::<f64>();
        n += 1;
    }
    if n == 0 {
        return None;
    }
    let mean = s / n as f64;
    let mut c = Matrix3::<f64>::zeros();
    for p in points {
        let d = p.coords.cast::<f64>() - mean;
        c += d * d.transpose();
    }
    Some((mean, c / n as f64))
}

fn orient(n: Vector3<f64>, p: &Point, vp: &Point3<f32>) -> Vector3<f32> {
    let to_vp = (vp - p).cast::<f64>();
    let n = if to_vp.dot(&n) < 0.0 { -n } else { n };
    n.cast::<f32>()
}

/// Normal and curvature of every point of `points` (all finite) using `tree` built over them.
pub fn normals_for_points(
    points: &[Point],
    tree: &KdTree,
    params: &NormalEstimation,
) -> Result<Vec<NormalFit>> {
    params.check()?;
    Ok(points
        .par_iter()
        .with_min_len(512)
        .map(|p| {
            let nb = match params.neighbourhood {
                Neighbourhood::Knn(k) => tree.nearest_k_unsorted(p, k),
                Neighbourhood::Radius(r) => tree.within_radius_unsorted(p, r),
                Neighbourhood::Hybrid { k, radius } => tree.nearest_k_within(p, k, radius),
            };
            if nb.len() < 3 {
                return NormalFit::NAN;
            }
            match covariance(nb.iter().map(|n| points[n.index as usize]))
                .and_then(|(_, c)| fit_covariance(&c))
            {
                Some((n, curvature)) => NormalFit {
                    normal: orient(n, p, &params.viewpoint),
                    curvature: curvature as f32,
                },
                None => NormalFit::NAN,
            }
        })
        .collect())
}

/// Estimates normals and curvature. Non-finite input points are dropped, so the output has one
/// point per finite input point, in input order, with `normals` and `curvature` set.
pub fn estimate_normals(cloud: &PointCloud, params: &NormalEstimation) -> Result<PointCloud> {
    params.check()?;
    let (pts, idx) = finite_or_err(cloud, "normal estimation")?;
    if pts.len() < 3 {
        return Err(CloudError::TooFewPoints {
            op: "normal estimation",
            needed: 3,
            got: pts.len(),
        });
    }
    let tree = KdTree::build(&pts)?;
    let fits = normals_for_points(&pts, &tree, params)?;
    let mut out = cloud.select(&idx);
    out.normals = Some(fits.iter().map(|f| f.normal).collect());
    out.curvature = Some(fits.iter().map(|f| f.curvature).collect());
    Ok(out)
}

/// Parameters of the organized (integral-image) normal estimation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OrganizedNormalEstimation {
    /// Half-size of the square pixel window: `(2r+1)²` pixels.
    pub window_radius: usize,
    /// Valid pixels needed in the window (at least 3).
    pub min_valid: usize,
    /// Normals point toward this point, metres.
    pub viewpoint: Point3<f32>,
}

impl Default for OrganizedNormalEstimation {
    fn default() -> Self {
        OrganizedNormalEstimation {
            window_radius: 3,
            min_valid: 6,
            viewpoint: Point3::origin(),
        }
    }
}

/// Normals of an organized cloud from a `(2r+1)²` pixel window around each pixel, in O(1) per
/// pixel via integral images of the coordinates and their products (f64, centred on the
/// cloud's mean for precision). Returns the same grid with `normals` and `curvature` set; NaN
/// where the pixel is invalid or its window has fewer than `min_valid` valid pixels.
///
/// The window does not respect depth edges: near an object's border it mixes surfaces. Use
/// [`estimate_normals`] where that matters.
pub fn estimate_normals_organized(
    cloud: &OrganizedCloud,
    params: &OrganizedNormalEstimation,
) -> Result<OrganizedCloud> {
    if params.min_valid < 3 {
        return Err(CloudError::param(
            "min_valid",
            params.min_valid,
            "a normal needs at least 3 points",
        ));
    }
    if params.window_radius == 0 || params.window_radius > 1000 {
        return Err(CloudError::param(
            "window_radius",
            params.window_radius,
            "must be between 1 and 1000 pixels",
        ));
    }
    if !is_finite(&params.viewpoint) {
        return Err(CloudError::param(
            "viewpoint",
            format!("{:?}", params.viewpoint.coords.as_slice()),
            "must be finite",
        ));
    }
    let (w, h) = (cloud.width(), cloud.height());
    let pts = &cloud.cloud().points;
    let finite = pts.iter().filter(|p| is_finite(p)).count();
    if finite == 0 {
        return Err(CloudError::EmptyCloud {
            op: "organized normal estimation",
            total: pts.len(),
        });
    }
    let centre = pts
        .iter()
        .filter(|p| is_finite(p))
        .fold(Vector3::<f64>::zeros(), |s, p| s + p.coords.cast::<f64>())
        / finite as f64;
    // 10 channels: count, x, y, z, xx, xy, xz, yy, yz, zz. Integral image of (w+1)x(h+1).
    const C: usize = 10;
    let stride = w + 1;
    let mut ii = vec![0.0f64; C * stride * (h + 1)];
    for r in 0..h {
        let mut row = [0.0f64; C];
        for c in 0..w {
            let p = pts[r * w + c];
            if is_finite(&p) {
                let d = p.coords.cast::<f64>() - centre;
                let v = [
                    1.0,
                    d.x,
                    d.y,
                    d.z,
                    d.x * d.x,
                    d.x * d.y,
                    d.x * d.z,
                    d.y * d.y,
                    d.y * d.z,
                    d.z * d.z,
                ];
                for k in 0..C {
                    row[k] += v[k];
                }
            }
            let (dst, src) = (((r + 1) * stride + c + 1) * C, (r * stride + c + 1) * C);
            for k in 0..C {
                ii[dst + k] = ii[src + k] + row[k];
            }
        }
    }
    let rad = params.window_radius;
    let fits: Vec<NormalFit> = (0..w * h)
        .into_par_iter()
        .with_min_len(2048)
        .map(|i| {
            let p = pts[i];
            if !is_finite(&p) {
                return NormalFit::NAN;
            }
            let (r, c) = (i / w, i % w);
            let (r0, r1, c0, c1) = (
                r.saturating_sub(rad),
                (r + rad + 1).min(h),
                c.saturating_sub(rad),
                (c + rad + 1).min(w),
            );
            let at = |rr: usize, cc: usize, k: usize| ii[(rr * stride + cc) * C + k];
            let s = |k: usize| at(r1, c1, k) - at(r0, c1, k) - at(r1, c0, k) + at(r0, c0, k);
            let n = s(0);
            if n < params.min_valid as f64 {
                return NormalFit::NAN;
            }
            let m = Vector3::new(s(1), s(2), s(3)) / n;
            let cov = Matrix3::new(s(4), s(5), s(6), s(5), s(7), s(8), s(6), s(8), s(9)) / n
                - m * m.transpose();
            match fit_covariance(&cov) {
                Some((nv, curv)) => NormalFit {
                    normal: orient(nv, &p, &params.viewpoint),
                    curvature: curv as f32,
                },
                None => NormalFit::NAN,
            }
        })
        .collect();
    let mut out = cloud.cloud().clone();
    out.normals = Some(fits.iter().map(|f| f.normal).collect());
    out.curvature = Some(fits.iter().map(|f| f.curvature).collect());
    OrganizedCloud::new(w, h, out)
}
