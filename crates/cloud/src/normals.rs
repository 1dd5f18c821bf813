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

/// Fits a plane to a covariance matrix (any scale): the unit eigenvector of the smallest
/// eigenvalue, and the curvature `λ0 / (λ0 + λ1 + λ2)`. `None` for a non-finite matrix.
///
/// Closed form (trigonometric eigenvalues, eigenvector from the best-conditioned cross product of
/// two rows of `A - λ0 I`), with nalgebra's iterative solver where the smallest eigenvalue is
/// repeated (points on a line or a single point).
pub fn fit_covariance(cov: &Matrix3<f64>) -> Option<(Vector3<f64>, f64)> {
    if !cov.iter().all(|v| v.is_finite()) {
        return None;
    }
    let (a00, a01, a02, a11, a12, a22) = (
        cov[(0, 0)],
        cov[(0, 1)],
        cov[(0, 2)],
        cov[(1, 1)],
        cov[(1, 2)],
        cov[(2, 2)],
    );
    let trace = a00 + a11 + a22;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let q = trace / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p > 0.0 {
        let lmin = smallest_eigenvalue(cov, trace).unwrap_or_else(|| {
            let b = (cov - Matrix3::identity() * q) / p;
            let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
            let phi = r.acos() / 3.0;
            q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos()
        });
        let m = cov - Matrix3::identity() * lmin;
        let (r0, r1, r2) = (
            m.row(0).transpose(),
            m.row(1).transpose(),
            m.row(2).transpose(),
        );
        let cands = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
        let best = cands
            .iter()
            .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))
            .copied()
            .unwrap_or_else(Vector3::zeros);
        let len2 = best.norm_squared();
        // Well conditioned when the two larger eigenvalues stand clear of the smallest.
        let scale = (2.0 * p) * (2.0 * p);
        if len2 > 1e-12 * scale * scale && len2.is_finite() {
            let curvature = if trace > 0.0 {
                (lmin.max(0.0) / trace).min(1.0 / 3.0)
            } else {
                0.0
            };
            return Some((best / len2.sqrt(), curvature));
        }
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

/// The smallest eigenvalue of a symmetric positive semi-definite 3x3 matrix by Newton's method
/// on its characteristic polynomial from 0: `det(A - λI)` is convex and decreasing left of the
/// smallest root, so the iteration climbs to it monotonically. `None` when it does not settle
/// quickly (nearly repeated smallest eigenvalues); the caller then uses the closed form.
fn smallest_eigenvalue(a: &Matrix3<f64>, trace: f64) -> Option<f64> {
    let (a00, a01, a02, a11, a12, a22) = (
        a[(0, 0)],
        a[(0, 1)],
        a[(0, 2)],
        a[(1, 1)],
        a[(1, 2)],
        a[(2, 2)],
    );
    // det(A - λI) = -λ³ + c2 λ² - c1 λ + c0
    let c2 = trace;
    let c1 = a00 * a11 + a00 * a22 + a11 * a22 - a01 * a01 - a02 * a02 - a12 * a12;
    let c0 = a.determinant();
    let mut l = 0.0f64;
    for _ in 0..12 {
        let f = ((-l + c2) * l - c1) * l + c0;
        let df = (-3.0 * l + 2.0 * c2) * l - c1;
        if df >= 0.0 {
            return None;
        }
        let next = l - f / df;
        if !next.is_finite() {
            return None;
        }
        if (next - l).abs() <= 1e-12 * trace.abs().max(f64::MIN_POSITIVE) {
            return Some(next);
        }
        l = next;
    }
    None
}

/// Covariance (divided by the count) of `points`, accumulated in one pass in f64 about `origin`
/// (a point near them, for precision far from the frame's origin).
pub fn covariance_about(
    origin: &Point,
    points: impl Iterator<Item = Point>,
) -> Option<Matrix3<f64>> {
    let o = origin.coords.cast::<f64>();
    let (mut s, mut n) = (Vector3::<f64>::zeros(), 0usize);
    let (mut xx, mut xy, mut xz, mut yy, mut yz, mut zz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords.cast::<f64>() - o;
        s += d;
        xx += d.x * d.x;
        xy += d.x * d.y;
        xz += d.x * d.z;
        yy += d.y * d.y;
        yz += d.y * d.z;
        zz += d.z * d.z;
        n += 1;
    }
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    let m = s / nf;
    Some(Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz) / nf - m * m.transpose())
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
    let fit = |p: &Point, nb: &[crate::Neighbour]| {
        if nb.len() < 3 {
            return NormalFit::NAN;
        }
        match covariance_about(p, nb.iter().map(|n| points[n.index as usize]))
            .and_then(|c| fit_covariance(&c))
        {
            Some((n, curvature)) => NormalFit {
                normal: orient(n, p, &params.viewpoint),
                curvature: curvature as f32,
            },
            None => NormalFit::NAN,
        }
    };
    Ok(match params.neighbourhood {
        Neighbourhood::Knn(k) => tree.map_nearest_k(points, k, |i, nb| fit(&points[i], nb)),
        Neighbourhood::Radius(r) => points
            .par_iter()
            .with_min_len(512)
            .map(|p| fit(p, &tree.within_radius_unsorted(p, r)))
            .collect(),
        Neighbourhood::Hybrid { k, radius } => points
            .par_iter()
            .with_min_len(512)
            .map(|p| fit(p, &tree.nearest_k_within(p, k, radius)))
            .collect(),
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(cov: &Matrix3<f64>) -> (Vector3<f64>, f64) {
        let eig = cov.symmetric_eigen();
        let i = (0..3)
            .min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))
            .unwrap_or(0);
        (
            eig.eigenvectors.column(i).into_owned(),
            eig.eigenvalues[i].max(0.0) / eig.eigenvalues.sum(),
        )
    }

    #[test]
    fn closed_form_matches_iterative_solver() {
        let mut s = 99u64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for t in 0..5000 {
            // Random orthonormal frame and eigenvalues from flat (1e-6) to isotropic.
            let q = nalgebra::Rotation3::from_scaled_axis(Vector3::new(r(), r(), r()) * 6.0);
            let flat = [1e-6, 1e-3, 0.1, 0.5][t % 4];
            let d = Matrix3::from_diagonal(&Vector3::new(flat * (1.0 + r()), 1.0 + r(), 2.0 + r()));
            let cov = q.matrix() * d * q.matrix().transpose() * 1e-4;
            let Some((n, c)) = fit_covariance(&cov) else {
                panic!("case {t}: no fit")
            };
            let (rn, rc) = reference(&cov);
            assert!(n.dot(&rn).abs() > 1.0 - 1e-6, "case {t}: {n:?} vs {rn:?}");
            assert!((c - rc).abs() < 1e-9 + 1e-6 * rc, "case {t}: {c} vs {rc}");
        }
    }

    #[test]
    fn degenerate_covariances() {
        // A line along x: any unit normal perpendicular to x.
        let line = Matrix3::from_diagonal(&Vector3::new(1.0, 0.0, 0.0));
        let Some((n, _)) = fit_covariance(&line) else {
            panic!("line: no fit")
        };
        assert!(n.x.abs() < 1e-9 && (n.norm() - 1.0).abs() < 1e-9);
        let iso = Matrix3::identity();
        let Some((n, c)) = fit_covariance(&iso) else {
            panic!("isotropic: no fit")
        };
        assert!((n.norm() - 1.0).abs() < 1e-9 && (c - 1.0 / 3.0).abs() < 1e-12);
        // All points equal: some unit normal, zero curvature.
        let Some((n, c)) = fit_covariance(&Matrix3::zeros()) else {
            panic!("zeros: no fit")
        };
        assert!((n.norm() - 1.0).abs() < 1e-9 && c == 0.0);
        assert!(fit_covariance(&Matrix3::from_element(f64::NAN)).is_none());
    }
}
