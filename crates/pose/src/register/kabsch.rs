//! The rigid transform that best aligns corresponding points in the least-squares sense
//! (Kabsch / Umeyama without scale), in closed form by SVD of the cross-covariance.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

/// `T` minimising `Σ w_i |T src_i - dst_i|²`, or `None` for fewer than 3 pairs, zero total
/// weight or non-finite input. Degenerate (collinear) pairs give one of the optimal rotations.
pub fn kabsch(
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    weights: Option<&[f64]>,
) -> Option<Isometry3<f64>> {
    let n = src.len();
    if n < 3 || dst.len() != n || weights.is_some_and(|w| w.len() != n) {
        return None;
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let total: f64 = (0..n).map(w).sum();
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let cs = (0..n).fold(Vector3::zeros(), |s, i| s + src[i].coords * w(i)) / total;
    let cd = (0..n).fold(Vector3::zeros(), |s, i| s + dst[i].coords * w(i)) / total;
    let mut h = Matrix3::zeros();
    for i in 0..n {
        h += (src[i].coords - cs) * (dst[i].coords - cd).transpose() * w(i);
    }
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_matrix(&r);
    let t = cd - rot * cs;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}
